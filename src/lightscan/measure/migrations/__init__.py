"""Alembic migrations of the results database, applied by :class:`lightscan.measure.store.ResultsStore`.

Opening a store upgrades its database to the newest revision in ``versions/``. A change
of the tables in :data:`lightscan.measure.store.METADATA` comes with a new revision file
``versions/NNNN_what.py`` (``revision = "NNNN"``, ``down_revision`` = the previous one)
that makes exactly that change; the store tests check that the migrations give exactly
the tables of ``METADATA`` on SQLite and PostgreSQL. Every folder here is a Python
package so that an installed lightscan carries the revisions.
"""
