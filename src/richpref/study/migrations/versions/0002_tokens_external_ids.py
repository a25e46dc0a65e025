"""Access tokens in their own table (several per participant); recruitment-platform ids.

Every existing participant keeps their token: its hash moves to ``participant_tokens``.

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-13
"""

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None

TZ = sa.DateTime(timezone=True)


def upgrade() -> None:
    """Creates ``participant_tokens``, moves the token hashes, adds the external ids."""
    op.create_table(
        "participant_tokens",
        sa.Column("token_hash", sa.String(64), primary_key=True),
        sa.Column(
            "participant_id",
            sa.Integer(),
            sa.ForeignKey("participants.id", ondelete="CASCADE"),
            nullable=False,
        ),
        sa.Column("created_at", TZ, nullable=False),
    )
    op.create_index(
        "ix_participant_tokens_participant_id", "participant_tokens", ["participant_id"]
    )
    op.execute(
        "INSERT INTO participant_tokens (token_hash, participant_id, created_at) "
        "SELECT token_hash, id, created_at FROM participants"
    )
    with op.batch_alter_table("participants") as batch:
        batch.drop_column("token_hash")
        batch.add_column(sa.Column("external_id", sa.String(128), nullable=True))
        batch.add_column(sa.Column("external_study", sa.String(128), nullable=True))
        batch.add_column(sa.Column("external_session", sa.String(128), nullable=True))
        batch.create_unique_constraint("uq_participants_external_id", ["external_id"])


def downgrade() -> None:
    """Keeps each participant's first token; drops the external ids."""
    with op.batch_alter_table("participants") as batch:
        batch.drop_constraint("uq_participants_external_id", type_="unique")
        batch.drop_column("external_session")
        batch.drop_column("external_study")
        batch.drop_column("external_id")
        batch.add_column(sa.Column("token_hash", sa.String(64), nullable=True))
    op.execute(
        "UPDATE participants SET token_hash = (SELECT t.token_hash FROM participant_tokens t "
        "WHERE t.participant_id = participants.id ORDER BY t.created_at, t.token_hash LIMIT 1)"
    )
    with op.batch_alter_table("participants") as batch:
        batch.alter_column("token_hash", nullable=False)
        batch.create_unique_constraint("uq_participants_token_hash", ["token_hash"])
    op.drop_index("ix_participant_tokens_participant_id", "participant_tokens")
    op.drop_table("participant_tokens")
