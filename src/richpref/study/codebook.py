"""The codebook (data dictionary) of a study's export: every column, its type, unit and values.

A lab hands its data over with a codebook: what each column of each exported table means,
its type, its unit and the values it may take. :func:`codebook` gives it for one study (the
validation table's columns depend on the study's blocks, the feature answers on its
domain's features), as one row per column; :func:`to_markdown` writes it for people.
``richpref study export`` writes both beside the tables, and a test checks that the codebook
names exactly the columns :func:`~richpref.study.service.export_tables` writes.

Timestamps are UTC: Parquet keeps them as timezone-aware timestamps, CSV writes them in
ISO 8601 with the ``Z`` suffix (:func:`~richpref.study._exports.csv_text`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import pandas as pd

from richpref.study.answers import SIDES, UNKNOWN
from richpref.study.config import (
    LIKERT_POINTS,
    MAX_COMMENT,
    POST_ITEMS,
    STATUSES,
    VALIDATION_ITEMS,
)
from richpref.study.protocol import item_statements

TIMESTAMP = "timestamp (UTC; ISO 8601 in CSV)"
"""The type of every time column."""


@dataclass(frozen=True)
class Column:
    """One column of an exported table.

    Attributes:
        table: the table (``participants``, ``training``, ``validation``, ``post``,
            ``protocols``).
        column: the column's name.
        type: ``string``, ``integer``, ``number`` (a real number), ``boolean``, ``JSON text``
            or :data:`TIMESTAMP`.
        meaning: what it holds, in a sentence.
        unit: its unit, where it has one.
        allowed: the values it may take (empty: any of its type); an empty cell always
            means "not (yet) answered" or "does not apply".
    """

    table: str
    column: str
    type: str
    meaning: str
    unit: str = ""
    allowed: str = ""


LIKERT = f"1-{LIKERT_POINTS} (1: strongly disagree, {LIKERT_POINTS}: strongly agree)"
"""The values of every rating."""


def _apartness(table: str) -> list[tuple[str, ...]]:
    """The columns of how different a shown pair looked (``Apartness``), in ``table``."""
    return [
        (
            table,
            "separation",
            "number",
            "how far apart the two trajectories were: on driving, the largest gap between the "
            "two user cars at one time; elsewhere the domain's own distance (measured when shown)",
            "world units on driving; the domain's distance elsewhere",
        ),
        (
            table,
            "travel",
            "number",
            "how far the less displaced of the two user cars ended from where it started "
            "(driving only; rows recorded before 2026-12-24 hold the shorter path length)",
            "world units",
        ),
        (
            table,
            "apart",
            "boolean",
            "whether the pair passed the study's criterion (min_separation and min_travel on "
            "driving, min_distance elsewhere); empty for rows from before it was recorded",
        ),
    ]


def _post_items(questionnaires: Sequence[Sequence[str]]) -> list[tuple[str, ...]]:
    """The post table's ``q{k}`` columns: each item's statement, or its statements by protocol."""
    rows = []
    for k, texts in enumerate(item_statements(questionnaires), start=1):
        if len(texts) == 1:
            meaning = f'post-study item {k}: "{texts[0]}"'
        else:
            quoted = " / ".join(f'"{text}"' for text in texts)
            meaning = f"post-study item {k} of the participant's protocol, one of: {quoted}"
        rows.append(("post", f"q{k}", "integer", meaning, "Likert points", LIKERT))
    return rows


def codebook(
    blocks: Sequence[str],
    feature_names: Sequence[str],
    questionnaires: Sequence[Sequence[str]] = (POST_ITEMS,),
) -> list[Column]:
    """Every exported column of a study with ``blocks`` on a domain with ``feature_names``.

    Args:
        blocks: the study's blocks, in its config's order (``StudyConfig.blocks``).
        feature_names: its domain's features (what a feature answer names).
        questionnaires: the post-study items of every protocol the study served (and Table
            2's, which participants from before protocols answered): ``post`` has a column
            per item of the longest.

    Returns:
        The columns in the order :func:`~richpref.study.service.export_tables` writes them.
    """
    blocks = tuple(blocks)
    block_list = ", ".join(blocks)
    code = ("participant", "string", "the participant's pseudonymous code (8 hex digits)")
    rows: list[tuple[str, ...]] = [
        ("participants", *code),
        ("participants", "number", "integer", "the order of registration, from 1"),
        (
            "participants",
            "external_id",
            "string",
            "a recruitment platform's participant id (e.g. Prolific's PROLIFIC_PID)",
        ),
        ("participants", "external_study", "string", "the platform's study id, as given"),
        ("participants", "external_session", "string", "the platform's session id, as given"),
        (
            "participants",
            "block_order",
            "string",
            "the training blocks in the order this participant met them, comma-separated",
            "",
            f"an order of {block_list}",
        ),
        (
            "participants",
            "simulated",
            "boolean",
            "whether the program answered for them (`study serve --simulate`)",
        ),
        (
            "participants",
            "status",
            "string",
            "a real participant, or the lab's pilot run or test (left out of the analysis "
            "by default)",
            "",
            ", ".join(STATUSES),
        ),
        (
            "participants",
            "consent_version",
            "string",
            "the version of the protocol they consented to (see the protocols table)",
        ),
        (
            "participants",
            "consent_digest",
            "string",
            "the SHA-256 of that protocol's text, in hex: its row in the protocols table "
            "(empty for a participant from before protocols were stored)",
        ),
        (
            "participants",
            "withdrawn_at",
            TIMESTAMP,
            "when they withdrew, under a protocol that keeps withdrawn answers flagged; "
            "withdrawn participants are never analysed",
        ),
        ("participants", "created_at", TIMESTAMP, "when they consented and registered"),
        ("participants", "updated_at", TIMESTAMP, "their record's last change"),
        ("participants", "completed_at", TIMESTAMP, "when they finished; empty if not"),
        ("training", *code),
        ("training", "block", "string", "the training block of the query", "", block_list),
        ("training", "position", "integer", "the query's place in its block, from 0"),
        (
            "training",
            "query_index",
            "integer",
            "the pool query shown (for a synthesised one, its warm start)",
        ),
        (
            "training",
            "synthesised",
            "JSON text",
            "a query synthesised through the simulator, as stored; empty for a pool query",
        ),
        (
            "training",
            "a_on_left",
            "boolean",
            "whether the query's trajectory A was drawn on the left",
        ),
        ("training", "choice", "string", "the trajectory chosen", "", "A, B"),
        ("training", "side", "string", "the side clicked", "", ", ".join(SIDES)),
        (
            "training",
            "feature",
            "string",
            "the feature named as the most responsible (blocks that ask it); unknown: "
            '"I don\'t know"',
            "",
            ", ".join([*feature_names, UNKNOWN]),
        ),
        *_apartness("training"),
        ("training", "shown_at", TIMESTAMP, "when the query was first shown"),
        ("training", "answered_at", TIMESTAMP, "when it was answered; empty if not"),
        ("validation", *code),
        ("validation", "position", "integer", "the validation item's place, from 0"),
        ("validation", "situation", "integer", "the test situation shown (the domain's index)"),
        (
            "validation",
            "left_block",
            "string",
            "the block whose drive is on the left",
            "",
            block_list,
        ),
        (
            "validation",
            "right_block",
            "string",
            "the block whose drive is on the right",
            "",
            block_list,
        ),
        *(
            (
                "validation",
                f"{block}_hypothesis",
                "integer",
                f"the hypothesis the {block} block's belief ranked first (MAP) when the item "
                "was shown, whose drive was shown; empty where the item does not show it",
            )
            for block in blocks
        ),
        ("validation", "chosen", "string", "the block whose drive was preferred", "", block_list),
        *(
            (
                "validation",
                f"{block}_q{k}",
                "integer",
                f'Table 1 item {k} for the {block} block\'s drive: "{question}"',
                "Likert points",
                LIKERT,
            )
            for block in blocks
            for k, question in enumerate(VALIDATION_ITEMS, start=1)
        ),
        *_apartness("validation"),
        ("validation", "shown_at", TIMESTAMP, "when the item was first shown"),
        ("validation", "answered_at", TIMESTAMP, "when it was answered; empty if not"),
        ("post", *code),
        *_post_items(questionnaires),
        (
            "post",
            "questionnaire_items",
            "integer",
            "how many items the participant's protocol asked (q1 to that one are rated; the "
            "protocol is the one participants.consent_digest names)",
        ),
        (
            "post",
            "comment",
            "string",
            f"the free-text comment (at most {MAX_COMMENT} characters, no control characters)",
        ),
        ("post", "answered_at", TIMESTAMP, "when the questionnaire was answered"),
        ("protocols", "digest", "string", "the SHA-256 of the protocol's text, in hex"),
        ("protocols", "version", "string", "the protocol's version (an amendment is a new one)"),
        (
            "protocols",
            "text",
            "JSON text",
            "the protocol as served: investigators, contact, the consent texts, what "
            "withdrawing does, the debrief (richpref.study.protocol.Protocol)",
        ),
        ("protocols", "stored_at", TIMESTAMP, "when the study first served it"),
    ]
    return [Column(*row) for row in rows]


def to_frame(columns: list[Column]) -> pd.DataFrame:
    """The codebook as a table, one row per column (``codebook.csv``)."""
    return pd.DataFrame([asdict(c) for c in columns], columns=list(Column.__dataclass_fields__))


def to_markdown(columns: list[Column]) -> str:
    """The codebook for people (``codebook.md``): a section per table."""
    lines = [
        "# Codebook",
        "",
        "Every column of the study's export. Timestamps are UTC (ISO 8601 in CSV). An empty "
        "cell means not (yet) answered, or does not apply.",
    ]
    table = None
    for column in columns:
        if column.table != table:
            table = column.table
            lines += ["", f"## {table}", "", "| column | type | unit | values | meaning |"]
            lines += ["|---|---|---|---|---|"]
        lines.append(
            f"| `{column.column}` | {column.type} | {column.unit} | {column.allowed} | "
            f"{column.meaning.replace('|', '/')} |"
        )
    return "\n".join(lines) + "\n"
