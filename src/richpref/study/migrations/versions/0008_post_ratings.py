"""Post-study ratings as rows: a protocol chooses its questionnaire's items.

Until now ``post_answers`` had a column per Table 2 item (``q1`` ... ``q5``), so the paper's
five items were wired into the schema. Now each rating is a ``post_ratings`` row (the
participant, the item's 1-based number in their protocol's questionnaire, the rating), and a
protocol's ``[questionnaire]`` may ask any number of items (the template adds the paper's
Fig. 6(c) items to Table 2's).

The upgrade moves every stored rating into the rows and drops the columns; the downgrade
moves them back (it refuses questionnaires that are not five items).

Revision ID: 0008
Revises: 0007
Create Date: 2026-12-24
"""

import sqlalchemy as sa
from alembic import op

revision = "0008"
down_revision = "0007"
branch_labels = None
depends_on = None

QUESTIONS = (1, 2, 3, 4, 5)


def upgrade() -> None:
    """Creates ``post_ratings``, moves ``q1`` ... ``q5`` into it, drops the columns."""
    op.create_table(
        "post_ratings",
        sa.Column(
            "participant_id",
            sa.Integer(),
            sa.ForeignKey("post_answers.participant_id", ondelete="CASCADE"),
            primary_key=True,
        ),
        sa.Column("question", sa.Integer(), primary_key=True),
        sa.Column("rating", sa.Integer(), nullable=False),
    )
    for question in QUESTIONS:
        op.execute(
            "INSERT INTO post_ratings (participant_id, question, rating) "
            f"SELECT participant_id, {question}, q{question} FROM post_answers "
            f"WHERE q{question} IS NOT NULL"
        )
    with op.batch_alter_table("post_answers") as batch:
        for question in QUESTIONS:
            batch.drop_column(f"q{question}")


def downgrade() -> None:
    """Moves the rows back into ``q1`` ... ``q5`` and drops ``post_ratings``.

    Raises:
        RuntimeError: when a participant rated other than five items (revision 0007 has a
            column for each of Table 2's five only).
    """
    bind = op.get_bind()
    others = bind.execute(
        sa.text(
            "SELECT COUNT(*) FROM post_answers WHERE (SELECT COUNT(*) FROM post_ratings WHERE "
            "post_ratings.participant_id = post_answers.participant_id AND "
            "post_ratings.question BETWEEN 1 AND 5) != 5 OR EXISTS (SELECT 1 FROM "
            "post_ratings WHERE post_ratings.participant_id = post_answers.participant_id "
            "AND post_ratings.question > 5)"
        )
    ).scalar()
    if others:
        raise RuntimeError(
            f"{others} participants rated a questionnaire of other than Table 2's five items; "
            "revision 0007 has no columns for them: export the study before downgrading."
        )
    with op.batch_alter_table("post_answers") as batch:
        for question in QUESTIONS:
            batch.add_column(sa.Column(f"q{question}", sa.Integer(), nullable=True))
    for question in QUESTIONS:
        op.execute(
            f"UPDATE post_answers SET q{question} = (SELECT rating FROM post_ratings WHERE "
            "post_ratings.participant_id = post_answers.participant_id AND "
            f"post_ratings.question = {question})"
        )
    op.drop_table("post_ratings")
