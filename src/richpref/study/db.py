"""Database engines and schema migrations.

SQLite (a file path or ``sqlite:///study.db``) is the embedded default; any SQLAlchemy URL
works, PostgreSQL included (``postgresql+psycopg2://user:pass@host/db``, with the driver from
the ``postgres`` extra: ``pip install 'richpref[postgres]'``). :func:`open_database`
migrates the schema to the newest revision with Alembic before anything is read.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import Connection, Engine, create_engine, event, text
from sqlalchemy.engine import make_url
from sqlalchemy.exc import ArgumentError
from sqlalchemy.orm import Session, sessionmaker

from richpref.errors import DatabaseError
from richpref.paths import OutputPathError, check_file_folder

MIGRATIONS = Path(__file__).parent / "migrations"
MIGRATION_LOCK = 0x72696368
"""The PostgreSQL advisory lock key that serialises migrations ("rich")."""


# DatabaseError: defined in richpref.errors (the one error root), re-exported here.


def database_url(target: str) -> str:
    """A SQLAlchemy URL from ``target``: a URL as is, or a file path for SQLite.

    A file path's folder must exist: a mistyped ``--db`` is refused instead of silently
    starting a study in a new folder.

    Raises:
        DatabaseError: for an invalid URL, a directory, or a path whose folder is missing.
    """
    if "://" in target:
        try:
            make_url(target)
        except (ArgumentError, ValueError) as error:
            raise DatabaseError(f"invalid database URL {target!r}: {error}") from None
        return target
    path = Path(target).expanduser().resolve()
    if path.is_dir():
        raise DatabaseError(f"{path} is a directory; give a file such as {path / 'study.db'}.")
    try:
        check_file_folder(path)
    except OutputPathError as error:
        raise DatabaseError(str(error)) from None
    return f"sqlite:///{path}"


def _sqlite_pragmas(dbapi_connection, _record) -> None:
    cursor = dbapi_connection.cursor()
    cursor.execute("PRAGMA foreign_keys=ON")
    cursor.execute("PRAGMA journal_mode=WAL")
    cursor.execute("PRAGMA synchronous=FULL")
    cursor.close()


def make_engine(target: str) -> Engine:
    """An engine for ``target`` (see :func:`database_url`).

    SQLite gets foreign keys (for cascading deletes), write-ahead logging (readers don't
    block the writer), full fsync on commit and a 30 s busy timeout, so concurrent
    participants queue for the write lock instead of failing.
    """
    url = database_url(target)
    try:
        if url.startswith("sqlite"):
            engine = create_engine(url, connect_args={"timeout": 30, "check_same_thread": False})
            event.listen(engine, "connect", _sqlite_pragmas)
        else:
            engine = create_engine(url, pool_pre_ping=True, pool_size=10, max_overflow=30)
    except ModuleNotFoundError as error:
        shown = make_url(url).render_as_string(hide_password=True)
        extra = (
            "install richpref[postgres] (pip install 'richpref[postgres]', or "
            "pip install -e '.[postgres]' in a checkout)"
        )
        missing = (error.name or "").split(".")[0]
        if missing == "psycopg2":
            raise DatabaseError(
                f"cannot use database {shown!r}: the PostgreSQL driver psycopg2 is not "
                f"installed; {extra}."
            ) from None
        if missing == "psycopg":  # SQLAlchemy's default for a bare postgresql:// URL
            raise DatabaseError(
                f"cannot use database {shown!r}: it asks for the PostgreSQL driver psycopg "
                f"(version 3), which is not installed; write the URL as "
                f"postgresql+psycopg2://... and {extra}, or install psycopg."
            ) from None
        raise DatabaseError(f"cannot use database {shown!r}: {error}") from None
    except ArgumentError as error:
        shown = make_url(url).render_as_string(hide_password=True)
        raise DatabaseError(f"cannot use database {shown!r}: {error}") from None
    return engine


def _alembic_config() -> Config:
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS))
    return config


def head_revision() -> str:
    """The newest schema revision this version of richpref knows."""
    return ScriptDirectory.from_config(_alembic_config()).get_current_head()


def current_revision(engine: Engine) -> str | None:
    """The database's schema revision (``None`` for an empty database)."""
    with engine.connect() as connection:
        return MigrationContext.configure(connection).get_current_revision()


def migrate(engine: Engine, revision: str = "head") -> None:
    """Upgrades the schema to ``revision`` (default: the newest)."""
    config = _alembic_config()
    current = current_revision(engine)
    known = {s.revision for s in ScriptDirectory.from_config(config).walk_revisions()}
    if current is not None and current not in known:
        raise DatabaseError(
            f"the database's schema revision {current!r} is newer than this richpref "
            f"(which knows up to {head_revision()!r}); upgrade richpref."
        )
    with _migrating(engine) as connection:
        if connection.dialect.name == "postgresql":
            # Server processes starting together on one database migrate one at a time (the
            # lock is held until this transaction, which holds the whole migration, ends).
            connection.execute(text("SELECT pg_advisory_xact_lock(:key)"), {"key": MIGRATION_LOCK})
        config.attributes["connection"] = connection
        command.upgrade(config, revision)


def downgrade(engine: Engine, revision: str = "base") -> None:
    """Downgrades the schema to ``revision`` (default: empty; every table is dropped).

    One revision at a time, each in its own transaction: SQLite does not roll back a
    table's rebuild, so a later revision that refuses (a downgrade that would lose what its
    schema cannot hold) leaves the database whole at the revision above it, never between
    two. Each revision's downgrade checks before it changes anything.
    """
    config = _alembic_config()
    script = ScriptDirectory.from_config(config)
    target = None if revision == "base" else script.get_revision(revision).revision
    while (current := current_revision(engine)) not in (None, target):
        below = script.get_revision(current).down_revision
        with _migrating(engine) as connection:
            config.attributes["connection"] = connection
            command.downgrade(config, below or "base")


@contextmanager
def _migrating(engine: Engine) -> Iterator[Connection]:
    """A connection in a transaction for a migration.

    On SQLite, foreign keys are off while it runs: a batch migration rebuilds a table by
    copying it and dropping the original, and with foreign keys on, dropping ``participants``
    would cascade-delete every answer. They are checked once the migration is done.
    """
    with engine.connect() as connection:
        sqlite = connection.dialect.name == "sqlite"
        if sqlite:
            connection.exec_driver_sql("PRAGMA foreign_keys=OFF")
            connection.commit()
        try:
            with connection.begin():
                yield connection
            if sqlite:
                broken = connection.exec_driver_sql("PRAGMA foreign_key_check").all()
                connection.commit()
                if broken:
                    raise DatabaseError(f"the migration left broken foreign keys: {broken[:5]}")
        finally:
            if sqlite:
                connection.exec_driver_sql("PRAGMA foreign_keys=ON")
                connection.commit()


def open_database(target: str) -> tuple[Engine, sessionmaker[Session]]:
    """An engine on ``target`` migrated to the newest schema, and its session factory."""
    engine = make_engine(target)
    migrate(engine)
    return engine, sessionmaker(engine, expire_on_commit=False)
