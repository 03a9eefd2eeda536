"""The results database: every measurement lightscan makes, kept and queried over time.

A :class:`MeasurementRun` is one inspection of one scan (what was run, on which rig,
with which calibration and codec, when) with its :class:`MeasurementRecord` rows (one
measured quantity each: value, unit, standard uncertainty, limits, pass/fail, feature).
:class:`ResultsStore` writes runs to a SQL database and reads them back, as runs or as
flat measurement rows, filtered by quantity, inspection, scan and time; it exports CSV
and :func:`plot_trend` draws a quantity over time.

Where the data lives
--------------------
``ResultsStore(url)`` takes a SQLAlchemy URL:

=============================================  ====================================================
URL                                            database
=============================================  ====================================================
``None`` (default)                             ``$LIGHTSCAN_RESULTS_URL`` if set, else the SQLite file
                                               ``lightscan-results.sqlite`` in the current folder
``sqlite:///results.sqlite``                   a SQLite file (relative to the current folder;
                                               ``sqlite:////abs/path.sqlite`` for an absolute path)
``sqlite://``                                  an in-memory database (gone when the store closes)
``postgresql://user:pw@host:5432/name``        a PostgreSQL server (needs ``lightscan[db]``); the
                                               psycopg 3 driver is used
=============================================  ====================================================

A SQLite file is created on first use; its folder must exist. Opening a database
brings its schema up to date (Alembic migrations, applied once even when several
processes open it at the same moment). A database written by a newer lightscan is
refused rather than touched.

Guarantees
----------
- :meth:`ResultsStore.add` writes a run and all its records in one transaction: a writer
  killed halfway leaves nothing of that run behind.
- SQLite runs in WAL mode: several processes write at once, each waiting for the write
  lock (asked for every millisecond, so it passes between the writers' transactions) up
  to ``busy_timeout_s``; readers neither wait for writers nor block them. PostgreSQL
  needs nothing of the kind.
- Values round-trip exactly (float64), times are timezone-aware UTC (microseconds).
- Failures are :class:`~lightscan._core.errors.StoreError` (database unreachable, locked
  past the timeout, foreign or newer schema) or ``InputError`` (bad URL, bad filter);
  passwords are never shown in messages.

Tables
------
``runs`` (one row per run, indexed by inspection, scan and time) and ``measurements``
(one row per record, indexed by quantity, with the run's id and the record's position),
plus Alembic's ``alembic_version``.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import socket
import sqlite3
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
import sqlalchemy as sa
from sqlalchemy import event
from sqlalchemy.engine import URL, Connection, Engine, make_url
from sqlalchemy.exc import ArgumentError, DBAPIError, NoSuchModuleError, SQLAlchemyError

from lightscan import __version__
from lightscan._core.errors import InputError, MissingFileError, StoreError
from lightscan._core.files import atomic_path

__all__ = [
    "CSV_COLUMNS",
    "DEFAULT_SQLITE_FILE",
    "INSERT_CHUNK_ROWS",
    "METADATA",
    "RESULTS_URL_ENV",
    "MeasurementRecord",
    "MeasurementRun",
    "ResultsStore",
    "StoredMeasurement",
    "StoredRun",
    "default_results_url",
    "plot_trend",
]

#: Environment variable with the URL of the results database.
RESULTS_URL_ENV = "LIGHTSCAN_RESULTS_URL"
#: SQLite file used when neither a URL nor the environment variable is given (current folder).
DEFAULT_SQLITE_FILE = "lightscan-results.sqlite"
#: Records inserted per statement (a big run is several statements in one transaction).
INSERT_CHUNK_ROWS = 1000
#: Key of the PostgreSQL advisory lock held while the schema is migrated.
_PG_MIGRATION_LOCK = 0x6C73_7265_7375_6C74  # "lsresult"
_MIGRATIONS = Path(__file__).resolve().parent / "migrations"
_BACKENDS = ("sqlite", "postgresql")
_RECORD_COLUMNS = ("position", "quantity", "value", "unit", "uncertainty", "lower_limit", "upper_limit", "passed",
                   "feature")  # fmt: skip


# -- schema --------------------------------------------------------------------------------------------------------------
class _UTCDateTime(sa.types.TypeDecorator[datetime]):
    """Timezone-aware UTC datetimes on every backend (SQLite keeps naive UTC text)."""

    impl = sa.DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: sa.Dialect) -> datetime | None:
        if value is None:
            return None
        if value.tzinfo is None or value.utcoffset() is None:
            raise InputError(f"time: expected a timezone-aware datetime, got the naive {value.isoformat()}")
        value = value.astimezone(UTC)
        return value.replace(tzinfo=None) if dialect.name == "sqlite" else value

    def process_result_value(self, value: datetime | None, dialect: sa.Dialect) -> datetime | None:
        if value is None:
            return None
        return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)


#: The tables of the results database (the migrations create exactly these).
METADATA = sa.MetaData()
RUNS = sa.Table(
    "runs",
    METADATA,
    sa.Column("id", sa.Integer(), primary_key=True, autoincrement=True),
    sa.Column("inspection", sa.String(), nullable=False),
    sa.Column("scan", sa.String(), nullable=True),
    sa.Column("rig", sa.String(), nullable=False),
    sa.Column("calibration", sa.String(), nullable=True),
    sa.Column("codec", sa.String(), nullable=True),
    sa.Column("measured_at", _UTCDateTime(), nullable=False),
    sa.Column("lightscan_version", sa.String(), nullable=False),
    sa.Column("extra", sa.JSON(), nullable=False),
    sa.Column("station", sa.String(), nullable=True),
    sa.PrimaryKeyConstraint("id", name="pk_runs"),
    sa.Index("ix_runs_inspection", "inspection"),
    sa.Index("ix_runs_scan", "scan"),
    sa.Index("ix_runs_measured_at", "measured_at"),
)
MEASUREMENTS = sa.Table(
    "measurements",
    METADATA,
    sa.Column("id", sa.Integer(), primary_key=True, autoincrement=True),
    sa.Column("run_id", sa.Integer(), nullable=False),
    sa.Column("position", sa.Integer(), nullable=False),
    sa.Column("quantity", sa.String(), nullable=False),
    sa.Column("value", sa.Double(), nullable=False),
    sa.Column("unit", sa.String(), nullable=False),
    sa.Column("uncertainty", sa.Double(), nullable=True),
    sa.Column("lower_limit", sa.Double(), nullable=True),
    sa.Column("upper_limit", sa.Double(), nullable=True),
    sa.Column("passed", sa.Boolean(), nullable=True),
    sa.Column("feature", sa.String(), nullable=True),
    sa.Column("extra", sa.JSON(), nullable=False),
    sa.PrimaryKeyConstraint("id", name="pk_measurements"),
    sa.ForeignKeyConstraint(["run_id"], ["runs.id"], name="fk_measurements_run_id_runs", ondelete="CASCADE"),
    sa.UniqueConstraint("run_id", "position", name="uq_measurements_run_id_position"),
    sa.Index("ix_measurements_quantity", "quantity"),
)


# -- validation helpers --------------------------------------------------------------------------------------------------
def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"{type(obj).__name__} is not JSON-able")


def _clean_extra(extra: Any, name: str) -> dict[str, Any]:
    """A JSON-able dict as it reads back from JSON (NumPy scalars/arrays and tuples become numbers/lists)."""
    if not isinstance(extra, Mapping):
        raise InputError(f"{name}: expected a dict of JSON-able values, got {type(extra).__name__}")
    if not all(isinstance(k, str) for k in extra):
        raise InputError(f"{name}: expected string keys, got {sorted(type(k).__name__ for k in extra)}")
    if not extra:
        return {}
    try:
        return _plain_copy(dict(extra))  # plain JSON values (as read from the database): a copy, no text
    except _NotPlain:
        pass
    try:
        text = json.dumps(dict(extra), default=_json_default, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise InputError(
            f"{name}: expected JSON-able values (str, finite numbers, bool, None, lists, dicts): {exc}"
        ) from None
    cleaned: dict[str, Any] = json.loads(text)
    return cleaned


class _NotPlain(Exception):
    """A value that needs JSON's conversions (NumPy, tuples, subclasses) or is not JSON-able."""


def _plain_copy(obj: Any) -> Any:
    """A copy of a value made of exactly str, int, bool, finite float, None, list and str-keyed dict."""
    kind = type(obj)
    if obj is None or kind is str or kind is bool or kind is int:
        return obj
    if kind is float:
        if not math.isfinite(obj):
            raise _NotPlain
        return obj
    if kind is list:
        return [_plain_copy(v) for v in obj]
    if kind is dict:
        if not all(type(k) is str for k in obj):
            raise _NotPlain
        return {k: _plain_copy(v) for k, v in obj.items()}
    raise _NotPlain


def _text(value: Any, name: str, *, optional: bool) -> str | None:
    if value is None and optional:
        return None
    if isinstance(value, os.PathLike):
        value = os.fspath(value)
    if not isinstance(value, str) or not value.strip():
        what = "a non-empty str or None" if optional else "a non-empty str"
        raise InputError(f"{name}: expected {what}, got {value!r}")
    return value


def _number(value: Any, name: str, *, optional: bool) -> float | None:
    if type(value) is float and math.isfinite(value):  # the common case, first
        return value
    if value is None and optional:
        return None
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | float | np.integer | np.floating):
        what = "a finite number or None" if optional else "a finite number"
        raise InputError(f"{name}: expected {what}, got {value!r}")
    out = float(value)
    if not math.isfinite(out):
        raise InputError(f"{name}: expected a finite number, got {out}")
    return out


def _utc(value: Any, name: str) -> datetime:
    if not isinstance(value, datetime):
        raise InputError(f"{name}: expected a timezone-aware datetime, got {type(value).__name__}")
    if value.tzinfo is None or value.utcoffset() is None:
        raise InputError(f"{name}: expected a timezone-aware datetime (e.g. datetime.now(UTC)), got the naive {value}")
    return value.astimezone(UTC)


def _seconds(value: Any, name: str) -> float:
    out = _number(value, name, optional=False)
    if out is None or out <= 0:
        raise InputError(f"{name}: expected a positive number of seconds, got {value!r}")
    return out


def _run_id(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise InputError(f"{name}: expected a positive int (a run id), got {value!r}")
    return int(value)


def _now() -> datetime:
    return datetime.now(UTC)


# -- records and runs ----------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class MeasurementRecord:
    """One measured quantity of a run.

    ==============  ================  =====================================================
    field           unit              meaning
    ==============  ================  =====================================================
    quantity        --                what was measured (``"step_height"``, ``"P_F"`` ...)
    value           ``unit``          the measured value (finite)
    unit            --                unit of value, uncertainty and limits (``"mm"``)
    uncertainty     ``unit``          standard uncertainty (1 sigma, >= 0) or None
    lower_limit     ``unit``          lowest accepted value or None
    upper_limit     ``unit``          highest accepted value or None
    passed          --                the verdict (True / False) or None when not judged
    feature         --                which feature of the part (``"pin 7"``) or None
    extra           --                anything else, JSON-able (dict with str keys)
    ==============  ================  =====================================================

    Raises
    ------
    InputError
        A field is outside its domain (empty quantity, non-finite value, negative
        uncertainty, ``lower_limit > upper_limit``, non-JSON-able extra ...).
    """

    quantity: str
    value: float
    unit: str = "mm"
    uncertainty: float | None = None
    lower_limit: float | None = None
    upper_limit: float | None = None
    passed: bool | None = None
    feature: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "quantity", _text(self.quantity, "quantity", optional=False))
        set_(self, "value", _number(self.value, "value", optional=False))
        set_(self, "unit", _text(self.unit, "unit", optional=False))
        u = _number(self.uncertainty, "uncertainty", optional=True)
        if u is not None and u < 0:
            raise InputError(f"uncertainty: expected a standard uncertainty >= 0 or None, got {u}")
        set_(self, "uncertainty", u)
        lo = _number(self.lower_limit, "lower_limit", optional=True)
        hi = _number(self.upper_limit, "upper_limit", optional=True)
        if lo is not None and hi is not None and lo > hi:
            raise InputError(f"lower_limit, upper_limit: expected lower_limit <= upper_limit, got {lo} > {hi}")
        set_(self, "lower_limit", lo)
        set_(self, "upper_limit", hi)
        if self.passed is not None and not isinstance(self.passed, bool | np.bool_):
            raise InputError(f"passed: expected True, False or None, got {self.passed!r}")
        set_(self, "passed", None if self.passed is None else bool(self.passed))
        set_(self, "feature", _text(self.feature, "feature", optional=True))
        set_(self, "extra", _clean_extra(self.extra, "extra"))

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict of every field."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> MeasurementRecord:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        InputError
            ``data`` is not a dict, misses ``quantity`` or ``value``, has unknown keys,
            or a value is out of its domain.
        """
        return cls(**_known_keys(cls, data, required=("quantity", "value")))


@dataclass(frozen=True)
class MeasurementRun:
    """One inspection of one scan, with its records.

    ==================  ======================================================================
    field               meaning
    ==================  ======================================================================
    inspection          what was run (``"coplanarity"``, ``"acceptance VDI/VDE 2634-2"`` ...)
    scan                the scan folder (path) or id, or None
    rig                 the rig it was measured on (name or rig file)
    calibration         the calibration used (file or id), or None
    codec               the codec of the scan (``"gray"``, ``"phase"`` ...), or None
    measured_at         when: a timezone-aware datetime, stored as UTC (default: now)
    lightscan_version   the lightscan that measured it (default: this one)
    records             the :class:`MeasurementRecord` rows (a tuple; a list is accepted)
    extra               anything else about the run, JSON-able
    station             the computer that measured it (default: this host name), or None
    ==================  ======================================================================

    Raises
    ------
    InputError
        A field is outside its domain (empty inspection or rig, naive datetime, a record
        that is not a MeasurementRecord, non-JSON-able extra ...).
    """

    inspection: str
    scan: str | None
    rig: str
    calibration: str | None = None
    codec: str | None = None
    measured_at: datetime = field(default_factory=_now)
    lightscan_version: str = __version__
    records: tuple[MeasurementRecord, ...] = ()
    extra: dict[str, Any] = field(default_factory=dict)
    station: str | None = field(default_factory=socket.gethostname)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "inspection", _text(self.inspection, "inspection", optional=False))
        set_(self, "scan", _text(self.scan, "scan", optional=True))
        set_(self, "rig", _text(self.rig, "rig", optional=False))
        set_(self, "calibration", _text(self.calibration, "calibration", optional=True))
        set_(self, "codec", _text(self.codec, "codec", optional=True))
        set_(self, "measured_at", _utc(self.measured_at, "measured_at"))
        set_(self, "lightscan_version", _text(self.lightscan_version, "lightscan_version", optional=False))
        if isinstance(self.records, MeasurementRecord) or not isinstance(self.records, Sequence):
            raise InputError(f"records: expected a tuple of MeasurementRecord, got {type(self.records).__name__}")
        records = tuple(self.records)
        bad = [i for i, r in enumerate(records) if not isinstance(r, MeasurementRecord)]
        if bad:
            raise InputError(
                f"records: expected MeasurementRecord items, got {type(records[bad[0]]).__name__} at index {bad[0]}"
            )
        set_(self, "records", records)
        set_(self, "extra", _clean_extra(self.extra, "extra"))
        set_(self, "station", _text(self.station, "station", optional=True))

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict (``measured_at`` as ISO 8601 with its UTC offset, records as dicts)."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        out["measured_at"] = self.measured_at.isoformat()
        out["records"] = [r.to_dict() for r in self.records]
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> MeasurementRun:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        InputError
            ``data`` is not a dict, misses a required key, has unknown keys, a bad time
            or a value out of its domain.
        """
        kw = _known_keys(cls, data, required=("inspection", "scan", "rig"))
        if "measured_at" in kw:
            kw["measured_at"] = _parse_time(kw["measured_at"], "measured_at")
        if "records" in kw:
            if not isinstance(kw["records"], list | tuple):
                raise InputError(f"records: expected a list of record dicts, got {type(kw['records']).__name__}")
            kw["records"] = tuple(MeasurementRecord.from_dict(r) for r in kw["records"])
        return cls(**kw)


def _known_keys(cls: type, data: Any, required: tuple[str, ...]) -> dict[str, Any]:
    if not isinstance(data, Mapping):
        raise InputError(f"data: expected a dict for {cls.__name__}, got {type(data).__name__}")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise InputError(f"data: unknown keys {unknown} for {cls.__name__}; expected some of {sorted(names)}")
    missing = [k for k in required if k not in data]
    if missing:
        raise InputError(f"data: missing keys {missing} for {cls.__name__}")
    return dict(data)


def _parse_time(value: Any, name: str) -> datetime:
    if isinstance(value, str):
        try:
            value = datetime.fromisoformat(value)
        except ValueError:
            raise InputError(f"{name}: expected an ISO 8601 time with its UTC offset, got {value!r}") from None
    return _utc(value, name)


# -- what the store returns ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class StoredRun:
    """A run as stored: its id in the database and the run (records in the order they were added)."""

    id: int
    run: MeasurementRun

    def __post_init__(self) -> None:
        object.__setattr__(self, "id", _run_id(self.id, "id"))
        if not isinstance(self.run, MeasurementRun):
            raise InputError(f"run: expected a MeasurementRun, got {type(self.run).__name__}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict: ``{"id": ..., "run": run.to_dict()}``."""
        return {"id": self.id, "run": self.run.to_dict()}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> StoredRun:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        InputError
            ``data`` is not a dict with ``id`` and ``run``, or a value is out of its domain.
        """
        kw = _known_keys(cls, data, required=("id", "run"))
        return cls(id=kw["id"], run=MeasurementRun.from_dict(kw["run"]))


@dataclass(frozen=True)
class StoredMeasurement:
    """One stored record with the fields of its run (one flat row, as in the CSV export).

    ``run_extra`` is the run's ``extra``; ``extra`` is the record's. Units as in
    :class:`MeasurementRecord`.
    """

    run_id: int
    measured_at: datetime
    inspection: str
    scan: str | None
    rig: str
    calibration: str | None
    codec: str | None
    lightscan_version: str
    station: str | None
    run_extra: dict[str, Any]
    quantity: str
    value: float
    unit: str
    uncertainty: float | None
    lower_limit: float | None
    upper_limit: float | None
    passed: bool | None
    feature: str | None
    extra: dict[str, Any]

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "run_id", _run_id(self.run_id, "run_id"))
        set_(self, "measured_at", _utc(self.measured_at, "measured_at"))
        record = self.record  # validates the record's fields (and normalizes them)
        for name in ("quantity", "value", "unit", "uncertainty", "lower_limit", "upper_limit", "passed", "feature",
                     "extra"):  # fmt: skip
            set_(self, name, getattr(record, name))
        set_(self, "run_extra", _clean_extra(self.run_extra, "run_extra"))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> StoredMeasurement:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        InputError
            ``data`` is not a dict with every field, has unknown keys or a value out of its domain.
        """
        kw = _known_keys(cls, data, required=CSV_COLUMNS)
        kw["measured_at"] = _parse_time(kw["measured_at"], "measured_at")
        return cls(**kw)

    @property
    def record(self) -> MeasurementRecord:
        """The row's :class:`MeasurementRecord`."""
        return MeasurementRecord(
            quantity=self.quantity, value=self.value, unit=self.unit, uncertainty=self.uncertainty,
            lower_limit=self.lower_limit, upper_limit=self.upper_limit, passed=self.passed,
            feature=self.feature, extra=self.extra,
        )  # fmt: skip

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict of every field (``measured_at`` as ISO 8601 UTC)."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        out["measured_at"] = self.measured_at.isoformat()
        return out


#: Columns of :meth:`ResultsStore.export_csv`, in order (the fields of :class:`StoredMeasurement`).
CSV_COLUMNS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(StoredMeasurement))


def _csv_cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)  # shortest text that reads back as the same float64
    if isinstance(value, datetime):
        return value.isoformat()
    if isinstance(value, dict):
        return json.dumps(value, sort_keys=True)
    return str(value)


# -- the store -----------------------------------------------------------------------------------------------------------
def default_results_url() -> str:
    """The URL used when none is given: ``$LIGHTSCAN_RESULTS_URL``, else ``lightscan-results.sqlite`` here.

    The SQLite file is resolved against the current folder at call time.
    """
    env = os.environ.get(RESULTS_URL_ENV, "").strip()
    if env:
        return env
    return f"sqlite:///{Path.cwd() / DEFAULT_SQLITE_FILE}"


def _safe(url: URL) -> str:
    return url.render_as_string(hide_password=True)


def _first_line(exc: BaseException) -> str:
    orig = getattr(exc, "orig", None)
    text = str(orig if orig is not None else exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


class ResultsStore:
    """Measurement runs in a SQL database (SQLite by default, PostgreSQL by URL).

    Parameters
    ----------
    url : str or None
        SQLAlchemy URL of the database (see the module docstring). None: the
        environment variable ``LIGHTSCAN_RESULTS_URL``, else the SQLite file
        ``lightscan-results.sqlite`` in the current folder.
    busy_timeout_s : float
        How long a SQLite writer waits for another writer's transaction to finish (s).
    connect_timeout_s : float
        How long to wait for a PostgreSQL server to answer (s; whole seconds, at least 1).

    Raises
    ------
    InputError
        ``url`` is not a URL, or names a database other than SQLite or PostgreSQL.
    MissingFileError
        The folder of a SQLite file does not exist.
    StoreError
        The database cannot be opened or reached (not a database file, server down,
        wrong password), is not a lightscan results database, or has a schema newer
        than this lightscan.

    Examples
    --------
    >>> from lightscan.measure.store import MeasurementRecord, MeasurementRun, ResultsStore
    >>> with ResultsStore("sqlite://") as store:
    ...     run_id = store.add(MeasurementRun(
    ...         inspection="flatness", scan="scans/plate", rig="virtual",
    ...         records=(MeasurementRecord("F", 0.012, uncertainty=0.002, upper_limit=0.05, passed=True),)))
    ...     [m.value for m in store.measurements(quantity="F")]
    [0.012]
    """

    def __init__(
        self, url: str | None = None, *, busy_timeout_s: float = 60.0, connect_timeout_s: float = 10.0
    ) -> None:
        busy, connect = _seconds(busy_timeout_s, "busy_timeout_s"), _seconds(connect_timeout_s, "connect_timeout_s")
        self._url = self._parse_url(default_results_url() if url is None else url)
        self._engine = self._create_engine(self._url, busy, connect)
        try:
            self._migrate()
        except BaseException:
            self._engine.dispose()
            raise

    # -- opening ---------------------------------------------------------------------------------------------------------
    @staticmethod
    def _parse_url(text: Any) -> URL:
        if not isinstance(text, str) or not text.strip():
            raise InputError(f"url: expected a database URL such as 'sqlite:///results.sqlite', got {text!r}")
        try:
            url = make_url(text.strip())
        except ArgumentError:
            raise InputError(
                f"url: expected a database URL such as 'sqlite:///results.sqlite' or "
                f"'postgresql://user@host/db', got {text!r}"
            ) from None
        backend = url.get_backend_name()
        if backend == "postgres":
            backend = "postgresql"
        if backend not in _BACKENDS:
            raise InputError(f"url: expected a database of {list(_BACKENDS)}, got {backend!r} ({_safe(url)})")
        if (backend == "postgresql" and "+" not in url.drivername) or url.drivername == "postgres":
            url = url.set(drivername="postgresql+psycopg")  # psycopg 3 unless another driver is named
        elif url.drivername.startswith("postgres+"):
            url = url.set(drivername="postgresql+" + url.drivername.split("+", 1)[1])
        if backend == "sqlite" and url.database not in (None, "", ":memory:"):
            path = Path(url.database)
            if path.is_dir():
                raise InputError(f"url: the SQLite database {str(path)!r} is a folder, expected a file")
            if not path.parent.is_dir():
                raise MissingFileError(f"url: the folder {str(path.parent)!r} of the SQLite database does not exist")
        return url

    @staticmethod
    def _create_engine(url: URL, busy_timeout_s: float, connect_timeout_s: float) -> Engine:
        try:
            if url.get_backend_name() == "sqlite":
                memory = url.database in (None, "", ":memory:")
                engine = sa.create_engine(
                    url,
                    connect_args={"timeout": busy_timeout_s, "check_same_thread": False},
                    poolclass=sa.pool.StaticPool if memory else None,
                )
                _sqlite_events(engine, busy_timeout_s)
                return engine
            connect_args = {"connect_timeout": max(1, round(connect_timeout_s))}
            return sa.create_engine(url, connect_args=connect_args, pool_pre_ping=True)
        except (ModuleNotFoundError, NoSuchModuleError) as exc:
            raise StoreError(
                f"url: the driver for {_safe(url)} is not installed ({exc}); install lightscan[db] for PostgreSQL"
            ) from None

    def _config(self, conn: Connection) -> Any:
        from alembic.config import Config

        cfg = Config()
        cfg.set_main_option("script_location", str(_MIGRATIONS))
        cfg.attributes["connection"] = conn
        return cfg

    def _migrate(self) -> None:
        """Bring the schema to head: a read when it is there already, else once, under a lock.

        The lock is SQLite's write lock (BEGIN IMMEDIATE) or a PostgreSQL advisory lock; the
        state is checked again under it, so of two processes opening a new database at once
        one migrates it and the other finds it done.
        """
        from alembic import command

        try:
            with self._engine.connect() as conn:
                conn.execution_options(lightscan_read=True)
                conn.begin()
                if self._schema_at_head(conn):
                    return
            with self._engine.connect() as conn:
                conn.begin()
                if conn.dialect.name == "postgresql":
                    conn.execute(sa.text("SELECT pg_advisory_xact_lock(:k)"), {"k": _PG_MIGRATION_LOCK})
                if not self._schema_at_head(conn):
                    command.upgrade(self._config(conn), "head")
                conn.commit()
        except DBAPIError as exc:
            raise StoreError(f"url: cannot open the results database {_safe(self._url)}: {_first_line(exc)}") from None
        except SQLAlchemyError as exc:
            raise StoreError(f"url: cannot prepare the results database {_safe(self._url)}: {exc}") from None

    def _schema_at_head(self, conn: Connection) -> bool:
        """Whether the schema is at the latest revision; refuse a foreign or newer schema."""
        from alembic.runtime.migration import MigrationContext
        from alembic.script import ScriptDirectory

        script = ScriptDirectory.from_config(self._config(conn))
        known = {rev.revision for rev in script.walk_revisions()}
        current = set(MigrationContext.configure(conn).get_current_heads())
        if not current:
            tables = set(sa.inspect(conn).get_table_names())
            if tables & {"runs", "measurements"}:
                raise StoreError(
                    f"url: {_safe(self._url)} has tables {sorted(tables)} but no lightscan schema version; "
                    "it is not a lightscan results database (give another URL)"
                )
        newer = sorted(current - known)
        if newer:
            raise StoreError(
                f"url: the results database {_safe(self._url)} has schema revision {', '.join(newer)}, "
                f"newer than this lightscan {__version__} knows (latest {script.get_current_head()}); "
                "upgrade lightscan to use it"
            )
        return current == {script.get_current_head()}

    # -- public API ------------------------------------------------------------------------------------------------------
    @property
    def url(self) -> str:
        """The database URL (password hidden)."""
        return _safe(self._url)

    @property
    def engine(self) -> Engine:
        """The SQLAlchemy engine (for queries the methods do not offer; tables in :data:`METADATA`)."""
        return self._engine

    def add(self, run: MeasurementRun) -> int:
        """Store a run and all its records in one transaction; return the run's id.

        Raises
        ------
        InputError
            ``run`` is not a MeasurementRun.
        StoreError
            The database refused the write or could not be reached (nothing of the run
            is stored then).
        """
        if not isinstance(run, MeasurementRun):
            raise InputError(f"run: expected a MeasurementRun, got {type(run).__name__}")
        row = {c: getattr(run, c) for c in ("inspection", "scan", "rig", "calibration", "codec", "measured_at",
                                             "lightscan_version", "extra", "station")}  # fmt: skip
        try:
            with self._engine.begin() as conn:
                pk = conn.execute(sa.insert(RUNS).values(**row)).inserted_primary_key
                if pk is None or pk[0] is None:
                    raise StoreError(f"cannot add the run to {self.url}: the database returned no run id")
                run_id = int(pk[0])
                rows = [{"run_id": run_id, "position": i, **r.to_dict()} for i, r in enumerate(run.records)]
                for start in range(0, len(rows), INSERT_CHUNK_ROWS):
                    conn.execute(sa.insert(MEASUREMENTS), rows[start : start + INSERT_CHUNK_ROWS])
        except DBAPIError as exc:
            raise StoreError(f"cannot add the run to {self.url}: {_first_line(exc)}") from None
        return run_id

    def runs(
        self,
        inspection: str | None = None,
        scan: str | None = None,
        since: datetime | None = None,
        until: datetime | None = None,
        limit: int | None = None,
    ) -> list[StoredRun]:
        """The stored runs that match every filter given, oldest first.

        Parameters
        ----------
        inspection, scan : str or None
            Exact match on the run's field.
        since, until : datetime or None
            Timezone-aware; runs with ``since <= measured_at < until``.
        limit : int or None
            Keep only the latest ``limit`` runs (still returned oldest first).

        Raises
        ------
        InputError
            A filter of the wrong type, a naive datetime or ``limit < 1``.
        StoreError
            The database could not be read.
        """
        where = self._filters(inspection=inspection, scan=scan, since=since, until=until)
        n = self._limit(limit)
        query = sa.select(RUNS).where(*where).order_by(RUNS.c.measured_at.desc(), RUNS.c.id.desc())
        if n is not None:
            query = query.limit(n)
        with self._read() as conn:
            run_rows = list(conn.execute(query).mappings())[::-1]
            ids = [r["id"] for r in run_rows]
            records: dict[int, list[MeasurementRecord]] = {i: [] for i in ids}
            for start in range(0, len(ids), INSERT_CHUNK_ROWS):
                chunk = ids[start : start + INSERT_CHUNK_ROWS]
                q = (
                    sa.select(MEASUREMENTS)
                    .where(MEASUREMENTS.c.run_id.in_(chunk))
                    .order_by(MEASUREMENTS.c.run_id, MEASUREMENTS.c.position)
                )
                for m in conn.execute(q).mappings():
                    records[m["run_id"]].append(_record(m))
        return [StoredRun(id=r["id"], run=_run(r, tuple(records[r["id"]]))) for r in run_rows]

    def measurements(
        self,
        quantity: str | None = None,
        inspection: str | None = None,
        scan: str | None = None,
        since: datetime | None = None,
        until: datetime | None = None,
        limit: int | None = None,
    ) -> list[StoredMeasurement]:
        """Stored records with their run's fields, oldest first (then by run, then in the run's order).

        Parameters
        ----------
        quantity, inspection, scan : str or None
            Exact match.
        since, until : datetime or None
            Timezone-aware; records of runs with ``since <= measured_at < until``.
        limit : int or None
            Keep only the latest ``limit`` rows (still returned oldest first).

        Raises
        ------
        InputError
            A filter of the wrong type, a naive datetime or ``limit < 1``.
        StoreError
            The database could not be read.
        """
        where = self._filters(quantity=quantity, inspection=inspection, scan=scan, since=since, until=until)
        n = self._limit(limit)
        order = (RUNS.c.measured_at, RUNS.c.id, MEASUREMENTS.c.position)
        record_columns = [MEASUREMENTS.c[name] for name in _RECORD_COLUMNS]
        query = (
            sa.select(RUNS, *record_columns, MEASUREMENTS.c.extra.label("record_extra"))
            .join(MEASUREMENTS, MEASUREMENTS.c.run_id == RUNS.c.id)
            .where(*where)
        )
        query = query.order_by(*(c.desc() for c in order)).limit(n) if n is not None else query.order_by(*order)
        with self._read() as conn:
            rows = list(conn.execute(query).mappings())
        if n is not None:
            rows.reverse()
        return [_stored_measurement(r) for r in rows]

    def export_csv(
        self,
        path: str | os.PathLike[str],
        *,
        overwrite: bool = False,
        quantity: str | None = None,
        inspection: str | None = None,
        scan: str | None = None,
        since: datetime | None = None,
        until: datetime | None = None,
        limit: int | None = None,
    ) -> int:
        """Write the matching measurement rows (see :meth:`measurements`) to a CSV file; return the row count.

        One header row with :data:`CSV_COLUMNS`, then one row per record: floats as the
        shortest text that reads back exactly, times ISO 8601 UTC, ``passed`` as
        ``true``/``false``, ``extra`` and ``run_extra`` as JSON, None as an empty cell.

        Raises
        ------
        OutputExistsError
            ``path`` exists and ``overwrite`` is false.
        MissingFileError
            The folder of ``path`` does not exist.
        InputError, StoreError
            As for :meth:`measurements`.
        """
        rows = self.measurements(quantity=quantity, inspection=inspection, scan=scan, since=since, until=until,
                                 limit=limit)  # fmt: skip
        with atomic_path(path, overwrite=overwrite) as tmp, open(tmp, "x", newline="", encoding="utf-8") as f:
            writer = csv.writer(f)
            writer.writerow(CSV_COLUMNS)
            for r in rows:
                writer.writerow([_csv_cell(getattr(r, c)) for c in CSV_COLUMNS])
        return len(rows)

    def close(self) -> None:
        """Close every connection (the store cannot be used afterwards)."""
        self._engine.dispose()

    def __enter__(self) -> ResultsStore:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"ResultsStore({self.url!r})"

    # -- helpers ---------------------------------------------------------------------------------------------------------
    def _read(self) -> _ReadConnection:
        return _ReadConnection(self)

    @staticmethod
    def _limit(limit: Any) -> int | None:
        if limit is None:
            return None
        if isinstance(limit, bool) or not isinstance(limit, int | np.integer) or limit < 1:
            raise InputError(f"limit: expected a positive int or None, got {limit!r}")
        return int(limit)

    @staticmethod
    def _filters(**filters: Any) -> list[Any]:
        where: list[Any] = []
        for name, column in (("quantity", MEASUREMENTS.c.quantity), ("inspection", RUNS.c.inspection),
                             ("scan", RUNS.c.scan)):  # fmt: skip
            if name not in filters or filters[name] is None:
                continue
            value = filters[name]
            if isinstance(value, os.PathLike):
                value = os.fspath(value)
            if not isinstance(value, str):
                raise InputError(f"{name}: expected a str or None, got {type(value).__name__}")
            where.append(column == value)
        since, until = filters.get("since"), filters.get("until")
        if since is not None:
            where.append(RUNS.c.measured_at >= _utc(since, "since"))
        if until is not None:
            where.append(RUNS.c.measured_at < _utc(until, "until"))
        if since is not None and until is not None and _utc(since, "since") >= _utc(until, "until"):
            raise InputError(f"since, until: expected since < until, got {since.isoformat()} >= {until.isoformat()}")
        return where


class _ReadConnection:
    """A read transaction (SQLite: deferred BEGIN, so readers never wait for writers)."""

    def __init__(self, store: ResultsStore) -> None:
        self._store = store
        self._conn: Connection | None = None

    def __enter__(self) -> Connection:
        try:
            conn = self._store.engine.connect()
            conn.execution_options(lightscan_read=True)
            conn.begin()
        except DBAPIError as exc:
            raise StoreError(f"cannot read {self._store.url}: {_first_line(exc)}") from None
        self._conn = conn
        return conn

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        assert self._conn is not None
        try:
            self._conn.rollback()  # nothing to keep: a read
        except DBAPIError:
            pass  # the connection is gone (server down); the error that matters is raised below or was
        finally:
            self._conn.close()
        if isinstance(exc, DBAPIError):
            raise StoreError(f"cannot read {self._store.url}: {_first_line(exc)}") from None


def _sqlite_events(engine: Engine, timeout_s: float) -> None:
    """WAL journal, busy timeout, foreign keys; transactions begun by SQLAlchemy, writers with BEGIN IMMEDIATE."""

    @event.listens_for(engine, "connect")
    def _connect(dbapi_conn: Any, record: Any) -> None:
        dbapi_conn.isolation_level = None  # SQLAlchemy emits BEGIN itself (below), the driver never does
        cur = dbapi_conn.cursor()
        try:
            cur.execute(f"PRAGMA busy_timeout = {round(timeout_s * 1000)}")
            cur.execute("PRAGMA journal_mode = WAL")
            cur.execute("PRAGMA foreign_keys = ON")
        finally:
            cur.close()

    @event.listens_for(engine, "begin")
    def _begin(conn: Connection) -> None:
        # A reader's deferred BEGIN reads its WAL snapshot without waiting. A writer takes the
        # write lock up front (BEGIN IMMEDIATE), so it waits for its turn instead of failing on a
        # lock upgrade halfway through.
        if conn.get_execution_options().get("lightscan_read", False):
            conn.exec_driver_sql("BEGIN")
            return
        _begin_immediate(conn.connection.dbapi_connection, timeout_s)


#: How often a waiting SQLite writer asks for the write lock (s).
SQLITE_LOCK_POLL_S = 0.001


def _begin_immediate(dbapi_conn: Any, timeout_s: float) -> None:
    """BEGIN IMMEDIATE, asking for the lock every millisecond until ``timeout_s``.

    SQLite's own busy handler sleeps longer and longer (up to 100 ms) between attempts, so a
    writer that commits and begins again back to back keeps the lock for as long as it
    writes; asking often gives a waiting writer the gap between two transactions.
    """
    deadline = time.monotonic() + timeout_s
    cur = dbapi_conn.cursor()
    try:
        cur.execute("PRAGMA busy_timeout = 0")
        while True:
            try:
                cur.execute("BEGIN IMMEDIATE")
                break
            except sqlite3.OperationalError as exc:
                if "locked" not in str(exc) and "busy" not in str(exc):
                    raise StoreError(f"cannot write to the SQLite results database: {exc}") from None
                if time.monotonic() >= deadline:
                    raise StoreError(
                        f"the SQLite results database stayed locked by another writer for {timeout_s:g} s "
                        "(busy_timeout_s); nothing was written"
                    ) from None
                time.sleep(SQLITE_LOCK_POLL_S)
    finally:
        cur.execute(f"PRAGMA busy_timeout = {round(timeout_s * 1000)}")
        cur.close()


def _record(m: Any, extra_key: str = "extra") -> MeasurementRecord:
    return MeasurementRecord(
        quantity=m["quantity"], value=m["value"], unit=m["unit"], uncertainty=m["uncertainty"],
        lower_limit=m["lower_limit"], upper_limit=m["upper_limit"], passed=m["passed"], feature=m["feature"],
        extra=m[extra_key],
    )  # fmt: skip


def _run(r: Any, records: tuple[MeasurementRecord, ...]) -> MeasurementRun:
    return MeasurementRun(
        inspection=r["inspection"], scan=r["scan"], rig=r["rig"], calibration=r["calibration"], codec=r["codec"],
        measured_at=r["measured_at"], lightscan_version=r["lightscan_version"], records=records, extra=r["extra"],
        station=r["station"],
    )  # fmt: skip


def _stored_measurement(r: Any) -> StoredMeasurement:
    return StoredMeasurement(
        run_id=r["id"], measured_at=r["measured_at"], inspection=r["inspection"], scan=r["scan"], rig=r["rig"],
        calibration=r["calibration"], codec=r["codec"], lightscan_version=r["lightscan_version"],
        station=r["station"], run_extra=r["extra"], quantity=r["quantity"], value=r["value"], unit=r["unit"],
        uncertainty=r["uncertainty"], lower_limit=r["lower_limit"], upper_limit=r["upper_limit"],
        passed=r["passed"], feature=r["feature"], extra=r["record_extra"],
    )  # fmt: skip


# -- trend plot ----------------------------------------------------------------------------------------------------------
def plot_trend(
    rows: Sequence[StoredMeasurement],
    path: str | os.PathLike[str],
    *,
    title: str | None = None,
    overwrite: bool = False,
) -> Path:
    """Plot one quantity over time: values with +-1 standard uncertainty bars and the limits; return ``path``.

    One series per feature (features without a name form one series); failed values
    are ringed in red; the limits are drawn as steps (they may change between runs).
    The format follows the suffix of ``path`` (PNG, SVG, PDF ...).

    Parameters
    ----------
    rows : sequence of StoredMeasurement
        Rows of one quantity in one unit, e.g. ``store.measurements(quantity="P_F")``.
    path : path-like
        Output image.
    title : str or None
        Figure title; default the quantity.
    overwrite : bool
        Replace an existing file.

    Raises
    ------
    InputError
        No rows, rows of several quantities or units.
    OutputExistsError, MissingFileError
        As for :func:`lightscan._core.files.atomic_path`.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    rows = list(rows)
    if not rows:
        raise InputError("rows: expected at least one measurement to plot, got none (check the filters)")
    if not all(isinstance(r, StoredMeasurement) for r in rows):
        raise InputError("rows: expected StoredMeasurement items (from ResultsStore.measurements)")
    quantities = sorted({r.quantity for r in rows})
    units = sorted({r.unit for r in rows})
    if len(quantities) > 1 or len(units) > 1:
        raise InputError(f"rows: expected one quantity in one unit, got quantities {quantities} in units {units}")
    rows.sort(key=lambda r: r.measured_at)
    fig = Figure(figsize=(9.0, 4.5), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    ringed = False
    for feature, series in _by_feature(rows):
        t = _times(series)
        y = np.array([r.value for r in series])
        u = np.array([np.nan if r.uncertainty is None else r.uncertainty for r in series])
        label = feature if feature is not None else quantities[0]
        ax.errorbar(t, y, yerr=np.where(np.isnan(u), 0.0, u), fmt="o-", ms=4, lw=1, capsize=3, label=label)
        failed = [i for i, r in enumerate(series) if r.passed is False]
        if failed:
            label_failed = "failed" if not ringed else None
            ax.scatter(t[failed], y[failed], s=90, facecolors="none", edgecolors="red", zorder=3, label=label_failed)
            ringed = True
    times = _times(rows)
    for key, colour in (("lower_limit", "tab:purple"), ("upper_limit", "tab:red")):
        lim = np.array([np.nan if getattr(r, key) is None else getattr(r, key) for r in rows])
        if np.isfinite(lim).any():
            ax.step(times, lim, where="post", ls="--", color=colour, lw=1, label=key.replace("_", " "))
    ax.set_xlabel("measured at (UTC)")
    ax.set_ylabel(f"{quantities[0]} ({units[0]})")
    n_failed = sum(r.passed is False for r in rows)
    ax.set_title(title or f"{quantities[0]}: {len(rows)} values, {n_failed} failed")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    fig.autofmt_xdate()
    dest = Path(path)
    with atomic_path(dest, overwrite=overwrite) as tmp:
        fig.savefig(tmp, dpi=100)
    return dest


def _by_feature(rows: list[StoredMeasurement]) -> Iterator[tuple[str | None, list[StoredMeasurement]]]:
    features: dict[str | None, list[StoredMeasurement]] = {}
    for r in rows:
        features.setdefault(r.feature, []).append(r)
    yield from features.items()


def _times(rows: list[StoredMeasurement]) -> np.ndarray:
    """Times as naive UTC datetime64 (what matplotlib's date axis plots)."""
    return np.array([r.measured_at.replace(tzinfo=None) for r in rows], dtype="datetime64[us]")
