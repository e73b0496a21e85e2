"""review ranking: each generated sample's disagreement, coverage, priority and reasons

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-15 17:20:00.000000
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op
from sqlalchemy.dialects import postgresql

revision: str = "0004"
down_revision: str | None = "0003"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    json_type = sa.JSON().with_variant(postgresql.JSONB(astext_type=sa.Text()), "postgresql")
    with op.batch_alter_table("generated_samples", schema=None) as batch_op:
        batch_op.add_column(
            sa.Column("disagreement", sa.Float(), server_default="0", nullable=False)
        )
        batch_op.add_column(sa.Column("coverage", sa.Float(), server_default="0", nullable=False))
        batch_op.add_column(sa.Column("priority", sa.Float(), server_default="0", nullable=False))
        batch_op.add_column(sa.Column("reasons", json_type, nullable=True))
        batch_op.create_index(
            batch_op.f("ix_generated_samples_review_state_priority"),
            ["review_state", "priority"],
            unique=False,
        )
    # Samples generated before: uncertainty was their only score, so it is their priority.
    op.execute("UPDATE generated_samples SET priority = uncertainty, reasons = '[]'")
    with op.batch_alter_table("generated_samples", schema=None) as batch_op:
        batch_op.alter_column("reasons", existing_type=json_type, nullable=False)


def downgrade() -> None:
    with op.batch_alter_table("generated_samples", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_generated_samples_review_state_priority"))
        batch_op.drop_column("reasons")
        batch_op.drop_column("priority")
        batch_op.drop_column("coverage")
        batch_op.drop_column("disagreement")
