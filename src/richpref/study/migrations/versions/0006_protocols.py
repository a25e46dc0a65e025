"""The study's protocol and each participant's consent to it; withdrawal.

``protocols`` holds every protocol the study served (its digest, version and text), and
``participants.consent_digest`` the one each participant agreed to (empty for participants
from before: their consent was the built-in page's). ``participants.withdrawn_at`` records a
withdrawal under a protocol that keeps the answers flagged rather than deleting them.

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-20
"""

import sqlalchemy as sa
from alembic import op

revision = "0006"
down_revision = "0005"
branch_labels = None
depends_on = None


def upgrade() -> None:
    """Creates ``protocols``; adds ``participants.consent_digest`` and ``withdrawn_at``."""
    op.create_table(
        "protocols",
        sa.Column("digest", sa.String(64), primary_key=True),
        sa.Column("version", sa.String(128), nullable=False, unique=True),
        sa.Column("text", sa.Text(), nullable=False),
        sa.Column("stored_at", sa.DateTime(timezone=True), nullable=False),
    )
    with op.batch_alter_table("participants") as batch:
        batch.add_column(sa.Column("consent_digest", sa.String(64), nullable=True))
        batch.add_column(sa.Column("withdrawn_at", sa.DateTime(timezone=True), nullable=True))


def downgrade() -> None:
    """Drops them, and with them the record of what each participant consented to.

    Export the study first to keep that record.

    Raises:
        RuntimeError: when a participant has withdrawn with their answers kept flagged
            (revision 0005 would analyse them as if they had not).
    """
    withdrawn = (
        op.get_bind()
        .execute(sa.text("SELECT COUNT(*) FROM participants WHERE withdrawn_at IS NOT NULL"))
        .scalar()
    )
    if withdrawn:
        raise RuntimeError(
            f"{withdrawn} participants withdrew, which revision 0005 cannot record (it would "
            "analyse them): delete them, or export the study, before downgrading."
        )
    with op.batch_alter_table("participants") as batch:
        batch.drop_column("withdrawn_at")
        batch.drop_column("consent_digest")
    op.drop_table("protocols")
