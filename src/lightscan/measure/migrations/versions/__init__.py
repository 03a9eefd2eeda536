"""Alembic revisions of the results database, oldest first by their number."""
