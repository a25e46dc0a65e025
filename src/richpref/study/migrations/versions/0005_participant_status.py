"""A participant's status: a real participant, a pilot run, or a test.

Pilot runs (the lab trying the study) and tests (load tests, demonstrations) used to look
like real participants and entered the analysis. ``participants.status`` says which each is
(``real`` for every existing participant); the analysis leaves pilots and tests out unless
asked, and counts them.

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-20
"""

import sqlalchemy as sa
from alembic import op

revision = "0005"
down_revision = "0004"
branch_labels = None
depends_on = None


def upgrade() -> None:
    """Adds ``participants.status``, ``real`` for everyone there."""
    with op.batch_alter_table("participants") as batch:
        batch.add_column(sa.Column("status", sa.String(8), nullable=False, server_default="real"))


def downgrade() -> None:
    """Drops ``participants.status``.

    Raises:
        RuntimeError: when a participant is a pilot or a test (revision 0004 cannot tell
            them from real participants, so the analysis would count them).
    """
    marked = (
        op.get_bind()
        .execute(sa.text("SELECT COUNT(*) FROM participants WHERE status != 'real'"))
        .scalar()
    )
    if marked:
        raise RuntimeError(
            f"{marked} participants are pilots or tests, which revision 0004 cannot mark: "
            "delete them, or export the study, before downgrading."
        )
    with op.batch_alter_table("participants") as batch:
        batch.drop_column("status")
