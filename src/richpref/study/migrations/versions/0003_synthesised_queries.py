"""Synthesised training queries: the query itself, stored with the row that shows it.

Existing rows are pool queries: their ``synthesised`` is NULL.

Revision ID: 0003
Revises: 0002
Create Date: 2027-01-20
"""

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    """Adds ``training_queries.synthesised`` (NULL for a pool query)."""
    with op.batch_alter_table("training_queries") as batch:
        batch.add_column(sa.Column("synthesised", sa.Text(), nullable=True))


def downgrade() -> None:
    """Drops ``training_queries.synthesised`` (a synthesised query keeps only its warm start)."""
    with op.batch_alter_table("training_queries") as batch:
        batch.drop_column("synthesised")
