"""Validation items name their blocks: who is shown where, and the ratings, as rows.

Until now a validation item had a column per block and rating (``rich_hypothesis``,
``comparison_hypothesis``, ``rich_on_left``, ``rich_q1`` ... ``comparison_q4``), so the two
blocks were wired into the schema. Now each shown trajectory is a ``validation_shown`` row
(the item, the side, the block, its MAP hypothesis) and each rating a ``validation_ratings``
row (the item, the block, the question, the rating): a new kind of block needs no column.

The upgrade moves every existing item's values into the new rows and drops the old columns;
the downgrade moves them back (it refuses items whose blocks are not the paper's two).

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-20
"""

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None

BLOCKS = ("rich", "comparison")
QUESTIONS = (1, 2, 3, 4)


def upgrade() -> None:
    """Creates ``validation_shown`` and ``validation_ratings``, moves the values, drops columns."""
    op.create_table(
        "validation_shown",
        sa.Column("id", sa.Integer(), primary_key=True, autoincrement=True),
        sa.Column(
            "item_id",
            sa.Integer(),
            sa.ForeignKey("validation_items.id", ondelete="CASCADE"),
            nullable=False,
        ),
        sa.Column("side", sa.String(8), nullable=False),
        sa.Column("block", sa.String(16), nullable=False),
        sa.Column("hypothesis", sa.Integer(), nullable=False),
        sa.UniqueConstraint("item_id", "side", name="uq_validation_shown_side"),
        sa.UniqueConstraint("item_id", "block", name="uq_validation_shown_block"),
    )
    op.create_index("ix_validation_shown_item_id", "validation_shown", ["item_id"])
    op.create_table(
        "validation_ratings",
        sa.Column(
            "item_id",
            sa.Integer(),
            sa.ForeignKey("validation_items.id", ondelete="CASCADE"),
            primary_key=True,
        ),
        sa.Column("block", sa.String(16), primary_key=True),
        sa.Column("question", sa.Integer(), primary_key=True),
        sa.Column("rating", sa.Integer(), nullable=False),
    )
    for block in BLOCKS:
        left = "rich_on_left" if block == "rich" else "NOT rich_on_left"
        op.execute(
            "INSERT INTO validation_shown (item_id, side, block, hypothesis) "
            f"SELECT id, CASE WHEN {left} THEN 'left' ELSE 'right' END, '{block}', "
            f"{block}_hypothesis FROM validation_items"
        )
        for question in QUESTIONS:
            column = f"{block}_q{question}"
            op.execute(
                "INSERT INTO validation_ratings (item_id, block, question, rating) "
                f"SELECT id, '{block}', {question}, {column} FROM validation_items "
                f"WHERE {column} IS NOT NULL"
            )
    with op.batch_alter_table("validation_items") as batch:
        for block in BLOCKS:
            batch.drop_column(f"{block}_hypothesis")
            for question in QUESTIONS:
                batch.drop_column(f"{block}_q{question}")
        batch.drop_column("rich_on_left")


def downgrade() -> None:
    """Moves the rows back into ``validation_items``' columns and drops the two tables.

    Raises:
        RuntimeError: when an item shows a block other than the paper's two (the old schema
            has no column for it).
    """
    bind = op.get_bind()
    others = bind.execute(
        sa.text("SELECT COUNT(*) FROM validation_shown WHERE block NOT IN ('rich', 'comparison')")
    ).scalar()
    if others:
        raise RuntimeError(
            f"{others} validation trajectories show blocks other than rich and comparison; "
            "revision 0003 has no columns for them: export the study before downgrading."
        )
    with op.batch_alter_table("validation_items") as batch:
        for block in BLOCKS:
            batch.add_column(sa.Column(f"{block}_hypothesis", sa.Integer(), nullable=True))
            for question in QUESTIONS:
                batch.add_column(sa.Column(f"{block}_q{question}", sa.Integer(), nullable=True))
        batch.add_column(sa.Column("rich_on_left", sa.Boolean(), nullable=True))
    for block in BLOCKS:
        op.execute(
            f"UPDATE validation_items SET {block}_hypothesis = (SELECT hypothesis FROM "
            "validation_shown WHERE validation_shown.item_id = validation_items.id AND "
            f"validation_shown.block = '{block}')"
        )
        for question in QUESTIONS:
            op.execute(
                f"UPDATE validation_items SET {block}_q{question} = (SELECT rating FROM "
                "validation_ratings WHERE validation_ratings.item_id = validation_items.id "
                f"AND validation_ratings.block = '{block}' AND "
                f"validation_ratings.question = {question})"
            )
    op.execute(
        "UPDATE validation_items SET rich_on_left = (SELECT side = 'left' FROM "
        "validation_shown WHERE validation_shown.item_id = validation_items.id AND "
        "validation_shown.block = 'rich')"
    )
    op.drop_table("validation_ratings")
    op.drop_index("ix_validation_shown_item_id", "validation_shown")
    op.drop_table("validation_shown")
