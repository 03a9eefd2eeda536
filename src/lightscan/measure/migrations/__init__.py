"""Alembic migrations of the results database (applied by :class:`lightscan.measure.store.ResultsStore`)."""
