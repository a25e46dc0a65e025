import dataclasses
import sys
from concurrent.futures import ThreadPoolExecutor

import pandas as pd
import pytest
import sqlalchemy as sa
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from sqlalchemy.orm import sessionmaker
from tests.study.conftest import SMALL_STUDY

from richpref.study.config import POST_ITEMS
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
from richpref.study.protocol import DEMONSTRATION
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


VALIDATION_0003 = (
    "id, participant_id, position, situation, rich_hypothesis, comparison_hypothesis, "
    "rich_on_left, chosen, rich_q1, rich_q2, rich_q3, rich_q4, comparison_q1, comparison_q2, "
    "comparison_q3, comparison_q4"
)


def _validation_rows(engine) -> list[tuple]:
    """The validation items in revision 0003's columns (booleans as bool)."""
    with engine.connect() as connection:
        rows = connection.execute(sa.text(f"SELECT {VALIDATION_0003} FROM validation_items"))
        return sorted(tuple(bool(v) if k == 6 else v for k, v in enumerate(r)) for r in rows)


def _check_the_validation_migration(engine) -> None:
    """0003 -> 0004 moves each item's sides, hypotheses and ratings into rows, exactly."""
    migrate(engine, "0003")
    now = "2026-12-13 10:00:00"
    with engine.begin() as connection:
        connection.execute(
            sa.text(
                "INSERT INTO participants (id, code, block_order, seed, simulated, created_at, "
                "updated_at) VALUES (1, 'ABCD', 'comparison,rich', 7, :no, :now, :now)"
            ),
            {"now": now, "no": False},
        )
        items = [  # answered, the rich drive on the left; not yet answered, on the right
            (1, 0, 4, 3, 5, True, "rich", 7, 6, 5, 4, 1, 2, 3, 4),
            (2, 1, 6, 8, 9, False, None, *[None] * 8),
        ]
        for item in items:
            connection.execute(
                sa.text(
                    f"INSERT INTO validation_items ({VALIDATION_0003}, shown_at) VALUES (:id, 1, "
                    ":position, :situation, :rh, :ch, :left, :chosen, :r1, :r2, :r3, :r4, :c1, "
                    ":c2, :c3, :c4, :now)"
                ),
                dict(
                    zip(
                        ("id position situation rh ch left chosen r1 r2 r3 r4 c1 c2 c3 c4").split(),
                        item,
                        strict=True,
                    )
                )
                | {"now": now},
            )
    before = _validation_rows(engine)
    migrate(engine)
    assert _schema_matches(engine) == []
    validation = export_tables(sessionmaker(engine))["validation"].set_index("position")
    first, second = validation.loc[0], validation.loc[1]
    assert (first["left_block"], first["right_block"]) == ("rich", "comparison")
    assert (second["left_block"], second["right_block"]) == ("comparison", "rich")
    assert (first["rich_hypothesis"], first["comparison_hypothesis"]) == (3, 5)
    assert (second["rich_hypothesis"], second["comparison_hypothesis"]) == (8, 9)
    assert first["chosen"] == "rich" and pd.isna(second["chosen"])
    assert [first[f"rich_q{k}"] for k in range(1, 5)] == [7, 6, 5, 4]
    assert [first[f"comparison_q{k}"] for k in range(1, 5)] == [1, 2, 3, 4]
    assert second[[f"rich_q{k}" for k in range(1, 5)]].isna().all()
    downgrade(engine, "0003")
    assert _validation_rows(engine) == before


def test_the_validation_blocks_migration_keeps_every_value(tmp_path):
    engine = make_engine(str(tmp_path / "old.db"))
    _check_the_validation_migration(engine)
    engine.dispose()


def test_the_validation_blocks_migration_on_postgresql(postgres_url):
    engine = make_engine(postgres_url)
    _check_the_validation_migration(engine)
    engine.dispose()


def test_a_downgrade_refuses_blocks_its_columns_cannot_hold(tmp_path):
    engine = make_engine(str(tmp_path / "three.db"))
    migrate(engine)
    with engine.begin() as connection:
        connection.execute(
            sa.text(
                "INSERT INTO participants (id, code, block_order, seed, simulated, created_at, "
                "updated_at) VALUES (1, 'ABCD', 'comparison,rich,other', 7, 0, :now, :now)"
            ),
            {"now": "2026-12-13 10:00:00"},
        )
        connection.execute(
            sa.text(
                "INSERT INTO validation_items (id, participant_id, position, situation, shown_at)"
                " VALUES (1, 1, 0, 0, '2026-12-13 10:00:00')"
            )
        )
        connection.execute(
            sa.text(
                "INSERT INTO validation_shown (item_id, side, block, hypothesis) VALUES "
                "(1, 'left', 'other', 2), (1, 'right', 'rich', 3)"
            )
        )
    with pytest.raises(RuntimeError, match="blocks other than rich and comparison"):
        downgrade(engine, "0003")
    engine.dispose()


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
    # A protocol asking Table 2's five items, which the oldest revisions have columns for.
    table_2 = dataclasses.replace(DEMONSTRATION, version="table-2", questionnaire=POST_ITEMS)
    study = Study(study_domain, sessions, SMALL_STUDY, protocol=table_2)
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
    with engine.connect() as connection:  # the post-study ratings went with the participant
        ratings = connection.execute(sa.text("SELECT COUNT(*) FROM post_ratings")).scalar()
    assert ratings == 5 * len(POST_ITEMS)
    downgrade(engine)
    assert current_revision(engine) is None
    engine.dispose()


@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_control_characters_in_free_text_are_refused_on_each_database(
    backend, request, study_domain, tmp_path
):
    """A comment with U+0000 was a 500 on PostgreSQL (it cannot store one) and was stored raw
    on SQLite: now a 422 that says what to remove on both, the service refuses it too, and
    the participant then finishes with a clean comment."""
    from fastapi.testclient import TestClient
    from tests.study.test_security import Commenting

    from richpref.study._errors import InvalidAnswerError
    from richpref.study.web import create_app

    target = request.getfixturevalue("postgres_url") if backend == "postgresql" else None
    engine, sessions = open_database(target or str(tmp_path / "study.db"))
    study = Study(study_domain, sessions, SMALL_STUDY)
    client = TestClient(create_app(study, allowed_hosts=["testserver"]))
    for comment in ("before\u0000after", "bell\u0007", "escape\u001b[31m", "del\u007f"):
        with pytest.raises(RuntimeError, match="/api/post: 422") as refused:
            run = Commenting(participant_for(study_domain, 0), comment)
            from richpref.study.simulate import http_participant

            http_participant(client, run)
        assert "must not hold control characters" in str(refused.value)
    token, _ = study.create_participant()
    with pytest.raises(InvalidAnswerError, match="U\\+0000 at position 6"):
        study.answer_post(token, [4] * 5, "before\u0000after")  # the service's own check
    code = run_participant(study, Commenting(participant_for(study_domain, 1), "fine\n\tthanks"))
    post = export_tables(sessions)["post"]
    assert post["comment"].tolist() == ["fine\n\tthanks"]
    assert study.participants().set_index("participant").loc[code, "completed_at"] is not None
    engine.dispose()


def _check_the_status_migration(engine) -> None:
    """0004 -> 0005: everyone there is real; a pilot cannot be downgraded into a real one."""
    migrate(engine, "0004")
    with engine.begin() as connection:
        for k in (1, 2):
            connection.execute(
                sa.text(
                    "INSERT INTO participants (id, code, block_order, seed, simulated, "
                    "created_at, updated_at) VALUES (:k, :code, 'comparison,rich', 7, :no, "
                    "'2026-12-13 10:00:00', '2026-12-13 10:00:00')"
                ),
                {"k": k, "code": f"CODE{k}", "no": False},
            )
    migrate(engine)
    assert _schema_matches(engine) == []
    people = export_tables(sessionmaker(engine))["participants"]
    assert people["status"].tolist() == ["real", "real"]
    with engine.begin() as connection:
        connection.execute(sa.text("UPDATE participants SET status = 'pilot' WHERE id = 2"))
    with pytest.raises(RuntimeError, match="1 participants are pilots or tests"):
        downgrade(engine, "0004")
    assert current_revision(engine) == "0005"  # whole, at the revision that refused
    with engine.begin() as connection:
        connection.execute(sa.text("UPDATE participants SET status = 'real'"))
    downgrade(engine, "0004")
    assert current_revision(engine) == "0004"


def test_the_status_migration_on_sqlite(tmp_path):
    engine = make_engine(str(tmp_path / "status.db"))
    _check_the_status_migration(engine)
    engine.dispose()


def test_the_status_migration_on_postgresql(postgres_url):
    engine = make_engine(postgres_url)
    _check_the_status_migration(engine)
    engine.dispose()


def _check_the_post_ratings_migration(engine) -> None:
    """0007 -> 0008 moves q1 ... q5 into rows, exactly; back only for five-item answers."""
    migrate(engine, "0007")
    now = "2026-12-20 10:00:00"
    with engine.begin() as connection:
        for k, ratings in ((1, (1, 2, 3, 4, 5)), (2, (7, 6, 5, 4, 3))):
            connection.execute(
                sa.text(
                    "INSERT INTO participants (id, code, block_order, seed, simulated, status, "
                    "created_at, updated_at) VALUES (:k, :code, 'comparison,rich', 7, :no, "
                    "'real', :now, :now)"
                ),
                {"k": k, "code": f"CODE{k}", "no": False, "now": now},
            )
            connection.execute(
                sa.text(
                    "INSERT INTO post_answers (participant_id, q1, q2, q3, q4, q5, comment, "
                    "answered_at) VALUES (:k, :q1, :q2, :q3, :q4, :q5, 'ok', :now)"
                ),
                {"k": k, "now": now} | {f"q{q}": r for q, r in enumerate(ratings, start=1)},
            )

    def old_rows():
        with engine.connect() as connection:
            query = "SELECT participant_id, q1, q2, q3, q4, q5, comment FROM post_answers"
            return sorted(tuple(r) for r in connection.execute(sa.text(query)))

    before = old_rows()
    migrate(engine)
    assert _schema_matches(engine) == []
    post = export_tables(sessionmaker(engine))["post"].set_index("participant")
    assert [post.loc["CODE1", f"q{q}"] for q in range(1, 6)] == [1, 2, 3, 4, 5]
    assert [post.loc["CODE2", f"q{q}"] for q in range(1, 6)] == [7, 6, 5, 4, 3]
    assert post["questionnaire_items"].tolist() == [5, 5]
    downgrade(engine, "0007")
    assert old_rows() == before
    migrate(engine)
    with engine.begin() as connection:  # a participant of an eight-item protocol
        connection.execute(
            sa.text("INSERT INTO post_ratings (participant_id, question, rating) VALUES (2, 6, 4)")
        )
    with pytest.raises(RuntimeError, match="1 participants rated a questionnaire"):
        downgrade(engine, "0007")
    assert current_revision(engine) == "0008"


def test_the_post_ratings_migration_on_sqlite(tmp_path):
    engine = make_engine(str(tmp_path / "post.db"))
    _check_the_post_ratings_migration(engine)
    engine.dispose()


def test_the_post_ratings_migration_on_postgresql(postgres_url):
    engine = make_engine(postgres_url)
    _check_the_post_ratings_migration(engine)
    engine.dispose()
