"""Alembic environment: run by :func:`richpref.study.db.migrate` with a live connection."""

from alembic import context

from richpref.study.models import Base

config = context.config
target_metadata = Base.metadata


def run_migrations_online() -> None:
    """Migrates the connection handed over in ``config.attributes["connection"]``."""
    connection = config.attributes.get("connection")
    if connection is None:
        raise RuntimeError("run migrations through richpref.study.db.migrate(engine).")
    context.configure(
        connection=connection,
        target_metadata=target_metadata,
        render_as_batch=connection.dialect.name == "sqlite",
    )
    with context.begin_transaction():
        context.run_migrations()


run_migrations_online()
