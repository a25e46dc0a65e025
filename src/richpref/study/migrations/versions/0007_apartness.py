"""How different each shown pair of trajectories looked: separation, travel, and the verdict.

Every training query and validation item now records, when it is shown, the separation of
its two trajectories (the driving domain's: the largest gap between the two user cars at one
time, in world units; another domain's: its source's ``distance``), the shorter of the two
trajectories' travel where the domain defines it, and whether the pair passed the study's
criterion. Rows from before are empty (NULL): their pairs were not measured.

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-20
"""

import sqlalchemy as sa
from alembic import op

revision = "0007"
down_revision = "0006"
branch_labels = None
depends_on = None

TABLES = ("training_queries", "validation_items")


def upgrade() -> None:
    """Adds ``separation``, ``travel`` and ``apart`` to both tables (NULL for old rows)."""
    for table in TABLES:
        with op.batch_alter_table(table) as batch:
            batch.add_column(sa.Column("separation", sa.Float(), nullable=True))
            batch.add_column(sa.Column("travel", sa.Float(), nullable=True))
            batch.add_column(sa.Column("apart", sa.Boolean(), nullable=True))


def downgrade() -> None:
    """Drops them (the measurements can be made again from the domain)."""
    for table in TABLES:
        with op.batch_alter_table(table) as batch:
            batch.drop_column("apart")
            batch.drop_column("travel")
            batch.drop_column("separation")
