import sys
from concurrent.futures import ThreadPoolExecutor

import pytest
import sqlalchemy as sa
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from tests.study.conftest import SMALL_STUDY

from richpref.study.db import (
    DatabaseError,
    current_revision,
    database_url,
    downgrade,
    head_revision,
    make_engine,
    migrate,
    open_database,
)
from richpref.study.models import Base
from richpref.study.service import Study, export_tables
from richpref.study.simulate import participant_for, run_participant


def _schema_matches(engine) -> list:
    with engine.connect() as connection:
        return compare_metadata(MigrationContext.configure(connection), Base.metadata)


def test_the_migration_creates_exactly_the_models_schema(tmp_path):
    engine = make_engine(str(tmp_path / "m.db"))
    assert current_revision(engine) is None
    migrate(engine)
    assert current_revision(engine) == head_revision()
    assert _schema_matches(engine) == []
    migrate(engine)  # idempotent
    downgrade(engine)
    assert current_revision(engine) is None
    assert set(sa.inspect(engine).get_table_names()) <= {"alembic_version"}
    engine.dispose()


def test_the_synthesis_migration_keeps_every_row(tmp_path):
    """0002 -> 0003 adds training_queries.synthesised (NULL: pool queries) and keeps the rows;
    the downgrade drops it and keeps them too."""
    engine = make_engine(str(tmp_path / "old.db"))
    migrate(engine, "0002")
    assert "synthesised" not in {
        c["name"] for c in sa.inspect(engine).get_columns("training_queries")
    }
    with engine.begin() as connection:
        connection.execute(
            sa.text(
                "INSERT INTO participants (id, code, block_order, seed, simulated, created_at, "
                "updated_at) VALUES (1, 'ABCD', 'comparison,rich', 7, 0, :now, :now)"
            ),
            {"now": "2026-12-13 10:00:00"},
        )
        for position, choice in enumerate((0, 1, None)):
            connection.execute(
                sa.text(
                    "INSERT INTO training_queries (participant_id, block, position, query_index, "
                    "a_on_left, shown_at, choice) VALUES (1, 'rich', :p, :q, 1, :now, :c)"
                ),
                {"p": position, "q": 10 + position, "c": choice, "now": "2026-12-13 10:00:00"},
            )
    before = _training_rows(engine)
    migrate(engine, "0003")
    assert current_revision(engine) == "0003"
    with engine.connect() as connection:
        rows = connection.execute(
            sa.text("SELECT position, query_index, choice, synthesised FROM training_queries")
        ).all()
    assert [tuple(r) for r in rows] == [(0, 10, 0, None), (1, 11, 1, None), (2, 12, None, None)]
    assert _training_rows(engine) == before
    migrate(engine)
    assert _schema_matches(engine) == []
    downgrade(engine, "0002")
    assert current_revision(engine) == "0002"
    assert _training_rows(engine) == before
    engine.dispose()


def _training_rows(engine) -> list[tuple]:
    """The training rows' pre-0003 columns."""
    columns = "id, participant_id, block, position, query_index, a_on_left, choice, feature"
    with engine.connect() as connection:
        return [
            tuple(r) for r in connection.execute(sa.text(f"SELECT {columns} FROM training_queries"))
        ]


def test_a_database_from_a_newer_richpref_is_refused(tmp_path):
    engine = make_engine(str(tmp_path / "new.db"))
    migrate(engine)
    with engine.begin() as connection:
        connection.execute(sa.text("UPDATE alembic_version SET version_num = '9999'"))
    with pytest.raises(DatabaseError, match="newer than this richpref"):
        migrate(engine)
    engine.dispose()


def test_database_targets_are_checked(tmp_path):
    assert database_url("postgresql://u@h/db") == "postgresql://u@h/db"
    assert database_url(str(tmp_path / "b.db")) == f"sqlite:///{tmp_path / 'b.db'}"
    with pytest.raises(DatabaseError, match=r"the folder .*a does not exist; create it first"):
        database_url(str(tmp_path / "a" / "b.db"))
    assert not (tmp_path / "a").exists()  # a mistyped folder is never made
    (tmp_path / "file").write_text("")
    with pytest.raises(DatabaseError, match="is a file, not a folder"):
        database_url(str(tmp_path / "file" / "b.db"))
    with pytest.raises(DatabaseError, match="is a directory"):
        database_url(str(tmp_path))
    with pytest.raises(DatabaseError, match="invalid database URL"):
        database_url("nonsense://::")
    with pytest.raises(DatabaseError, match="cannot use database"):
        make_engine("nosuchdialect://u@h/db")


def test_postgresql_without_its_driver_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "psycopg2", None)  # `import psycopg2` now fails
    monkeypatch.setitem(sys.modules, "psycopg", None)
    for url in ("postgresql+psycopg2://u:secret@h/db", "postgresql://u:secret@h/db"):
        with pytest.raises(DatabaseError, match=r"install richpref\[postgres\]") as error:
            make_engine(url)
        assert "secret" not in str(error.value) and "\n" not in str(error.value)
    assert "write the URL as postgresql+psycopg2://" in str(error.value)  # the bare URL's


def test_cascading_deletes_are_on_for_sqlite(tmp_path):
    engine, _ = open_database(str(tmp_path / "fk.db"))
    with engine.connect() as connection:
        assert connection.execute(sa.text("PRAGMA foreign_keys")).scalar() == 1
        assert connection.execute(sa.text("PRAGMA journal_mode")).scalar() == "wal"
    engine.dispose()


def test_postgresql_serves_a_study(postgres_url, study_domain):
    engine, sessions = open_database(postgres_url)
    assert engine.dialect.name == "postgresql"
    assert _schema_matches(engine) == []
    study = Study(study_domain, sessions, SMALL_STUDY)
    with ThreadPoolExecutor(6) as pool:
        codes = list(
            pool.map(lambda k: run_participant(study, participant_for(study_domain, k)), range(6))
        )
    tables = export_tables(sessions)
    assert sorted(tables["participants"]["participant"]) == sorted(codes)
    assert tables["participants"]["completed_at"].notna().all()
    assert len(tables["training"]) == 6 * 2 * SMALL_STUDY.queries_per_block
    study.delete_participant(codes[0])
    assert len(export_tables(sessions)["training"]) == 5 * 2 * SMALL_STUDY.queries_per_block
    downgrade(engine)
    assert current_revision(engine) is None
    engine.dispose()
