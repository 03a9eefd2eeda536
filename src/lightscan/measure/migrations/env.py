"""Alembic environment of the results database.

:class:`lightscan.measure.store.ResultsStore` runs the migrations itself on a connection
it has opened and locked (``config.attributes["connection"]``), inside its own
transaction, so two processes opening one database at once migrate it once. Run
without a connection (the ``alembic`` command with ``sqlalchemy.url`` set), this file
opens one from the configuration.
"""

from __future__ import annotations

from alembic import context
from sqlalchemy import engine_from_config, pool
from sqlalchemy.engine import Connection

from lightscan.measure.store import METADATA


def _run(connection: Connection) -> None:
    context.configure(connection=connection, target_metadata=METADATA, compare_type=True)
    with context.begin_transaction():
        context.run_migrations()


def run_migrations_online() -> None:
    config = context.config
    connection = config.attributes.get("connection")
    if connection is not None:
        _run(connection)
        return
    engine = engine_from_config(config.get_section(config.config_ini_section) or {}, prefix="sqlalchemy.",
                                poolclass=pool.NullPool)  # fmt: skip
    with engine.connect() as conn:
        _run(conn)
        conn.commit()


if context.is_offline_mode():  # pragma: no cover - SQL scripts are not a supported way to migrate
    raise SystemExit("the results database is migrated online only (lightscan opens it and upgrades it)")
run_migrations_online()
