"""The initial schema: settings, participants, training queries, validation, post-study.

Revision ID: 0001
Revises:
Create Date: 2026-12-13
"""

import sqlalchemy as sa
from alembic import op

revision = "0001"
down_revision = None
branch_labels = None
depends_on = None

TZ = sa.DateTime(timezone=True)


def upgrade() -> None:
    """Creates every table."""
    op.create_table(
        "settings",
        sa.Column("key", sa.String(64), primary_key=True),
        sa.Column("value", sa.Text(), nullable=False),
    )
    op.create_table(
        "participants",
        sa.Column("id", sa.Integer(), primary_key=True, autoincrement=True),
        sa.Column("code", sa.String(16), nullable=False, unique=True),
        sa.Column("token_hash", sa.String(64), nullable=False, unique=True),
        sa.Column("block_order", sa.String(32), nullable=False),
        sa.Column("seed", sa.BigInteger(), nullable=False),
        sa.Column("simulated", sa.Boolean(), nullable=False),
        sa.Column("created_at", TZ, nullable=False),
        sa.Column("updated_at", TZ, nullable=False),
        sa.Column("completed_at", TZ, nullable=True),
    )
    op.create_table(
        "training_queries",
        sa.Column("id", sa.Integer(), primary_key=True, autoincrement=True),
        sa.Column(
            "participant_id",
            sa.Integer(),
            sa.ForeignKey("participants.id", ondelete="CASCADE"),
            nullable=False,
        ),
        sa.Column("block", sa.String(16), nullable=False),
        sa.Column("position", sa.Integer(), nullable=False),
        sa.Column("query_index", sa.Integer(), nullable=False),
        sa.Column("a_on_left", sa.Boolean(), nullable=False),
        sa.Column("shown_at", TZ, nullable=False),
        sa.Column("answered_at", TZ, nullable=True),
        sa.Column("choice", sa.Integer(), nullable=True),
        sa.Column("feature", sa.Integer(), nullable=True),
        sa.UniqueConstraint("participant_id", "block", "position"),
    )
    op.create_index("ix_training_queries_participant_id", "training_queries", ["participant_id"])
    ratings = [
        sa.Column(f"{method}_q{k}", sa.Integer(), nullable=True)
        for method in ("rich", "comparison")
        for k in range(1, 5)
    ]
    op.create_table(
        "validation_items",
        sa.Column("id", sa.Integer(), primary_key=True, autoincrement=True),
        sa.Column(
            "participant_id",
            sa.Integer(),
            sa.ForeignKey("participants.id", ondelete="CASCADE"),
            nullable=False,
        ),
        sa.Column("position", sa.Integer(), nullable=False),
        sa.Column("situation", sa.Integer(), nullable=False),
        sa.Column("rich_hypothesis", sa.Integer(), nullable=False),
        sa.Column("comparison_hypothesis", sa.Integer(), nullable=False),
        sa.Column("rich_on_left", sa.Boolean(), nullable=False),
        sa.Column("shown_at", TZ, nullable=False),
        sa.Column("answered_at", TZ, nullable=True),
        sa.Column("chosen", sa.String(16), nullable=True),
        *ratings,
        sa.UniqueConstraint("participant_id", "position"),
    )
    op.create_index("ix_validation_items_participant_id", "validation_items", ["participant_id"])
    op.create_table(
        "post_answers",
        sa.Column(
            "participant_id",
            sa.Integer(),
            sa.ForeignKey("participants.id", ondelete="CASCADE"),
            primary_key=True,
        ),
        *[sa.Column(f"q{k}", sa.Integer(), nullable=False) for k in range(1, 6)],
        sa.Column("comment", sa.Text(), nullable=False),
        sa.Column("answered_at", TZ, nullable=False),
    )


def downgrade() -> None:
    """Drops every table."""
    op.drop_table("post_answers")
    op.drop_index("ix_validation_items_participant_id", "validation_items")
    op.drop_table("validation_items")
    op.drop_index("ix_training_queries_participant_id", "training_queries")
    op.drop_table("training_queries")
    op.drop_table("participants")
    op.drop_table("settings")
