"""The export's codebook names exactly its columns, with types and values the data has."""

import io
import re

import pandas as pd
from typer.testing import CliRunner

from richpref.cli import app
from richpref.study import codebook
from richpref.study._exports import csv_text, export_codebook
from richpref.study.service import export_tables
from richpref.study.simulate import participant_for, run_participant

ISO_UTC = re.compile(r"^\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d{6}Z$")


def _study_with_answers(make_study, study_domain):
    study = make_study()
    run_participant(study, participant_for(study_domain, 0))  # finished
    run_participant(study, participant_for(study_domain, 1), until="validation")  # midway
    study.register(status="pilot")  # registered, nothing answered
    return study


def test_the_codebook_describes_every_exported_column_and_its_values(make_study, study_domain):
    study = _study_with_answers(make_study, study_domain)
    tables = export_tables(study.sessions)
    columns = export_codebook(study.sessions)
    for name, table in tables.items():
        described = [c for c in columns if c.table == name]
        assert [c.column for c in described] == list(table.columns), name
        for column in described:
            values = table[column.column].dropna()
            assert column.meaning, column
            if column.type == "integer":
                assert pd.api.types.is_integer_dtype(values), column
            elif column.type == "boolean":
                assert values.map(type).isin([bool]).all(), column
            elif column.type == "number":
                assert pd.api.types.is_float_dtype(values) and (values >= 0).all(), column
            elif column.type == codebook.TIMESTAMP:
                dtype = table[column.column].dtype
                assert isinstance(dtype, pd.DatetimeTZDtype) and str(dtype.tz) == "UTC", column
            if column.type == "string" and column.allowed and "," in column.allowed:
                allowed = {v.strip() for v in column.allowed.split(",")}
                if column.column == "block_order":  # an order of the blocks
                    assert values.map(lambda v: set(v.split(",")) == {"comparison", "rich"}).all()
                else:
                    assert set(values) <= allowed, (column, set(values) - allowed)
            if column.allowed.startswith("1-7"):
                assert values.between(1, 7).all(), column
    assert set(tables["training"]["feature"].dropna()) - {"unknown"}  # features are named
    assert {c.table for c in columns} == set(tables)


def test_exports_carry_utc_iso_timestamps_and_the_codebook(make_study, study_domain, tmp_path):
    study = _study_with_answers(make_study, study_domain)
    tables = export_tables(study.sessions)
    training = pd.read_csv(io.StringIO(csv_text(tables["training"])))
    shown = training["shown_at"].dropna()
    assert len(shown) and shown.map(lambda v: bool(ISO_UTC.match(v))).all()
    assert training["answered_at"].dropna().map(lambda v: bool(ISO_UTC.match(v))).all()
    db = str(tmp_path / "study.db")  # make_study's database
    out = tmp_path / "export"
    result = CliRunner().invoke(app, ["study", "export", "--db", db, "--out", str(out)])
    assert result.exit_code == 0, result.output
    book = pd.read_csv(out / "codebook.csv")
    assert list(book.columns) == ["table", "column", "type", "meaning", "unit", "allowed"]
    for name in tables:
        exported = pd.read_csv(out / f"{name}.csv")
        assert book.loc[book.table == name, "column"].tolist() == list(exported.columns)
    text = (out / "codebook.md").read_text()
    assert "## validation" in text and "`rich_q1`" in text and "Likert points" in text
    assert "codebook.md" in result.output
    parquet = CliRunner().invoke(
        app, ["study", "export", "--db", db, "--out", str(tmp_path / "pq"), "--format", "parquet"]
    )
    assert parquet.exit_code == 0, parquet.output
    stored = pd.read_parquet(tmp_path / "pq" / "participants.parquet")
    assert str(stored["created_at"].dtype).endswith("UTC]")
