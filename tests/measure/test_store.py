"""The results database on SQLite and PostgreSQL: round trips, a killed writer, two writers, migrations.

Every test runs on both backends. PostgreSQL tests need a server: set
``LIGHTSCAN_TEST_POSTGRES_URL`` to a database URL whose user may create databases (CI's
``.ci/run`` starts one); each test then works in a fresh database of its own.
"""

from __future__ import annotations

import csv
import itertools
import json
import math
import os
import signal
import socket
import sqlite3
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from datetime import UTC, datetime, timedelta, timezone
from pathlib import Path

import numpy as np
import pytest
import sqlalchemy as sa
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.config import Config
from alembic.runtime.migration import MigrationContext

from lightscan._core.errors import InputError, MissingFileError, OutputExistsError, StoreError
from lightscan.measure import store as store_module
from lightscan.measure.store import (
    CSV_COLUMNS,
    DEFAULT_SQLITE_FILE,
    INSERT_CHUNK_ROWS,
    METADATA,
    RESULTS_URL_ENV,
    MeasurementRecord,
    MeasurementRun,
    ResultsStore,
    StoredMeasurement,
    StoredRun,
)

PG_ENV = "LIGHTSCAN_TEST_POSTGRES_URL"
MIGRATIONS = Path(store_module.__file__).resolve().parent / "migrations"
FIRST_REVISION = "0001"
HEAD_REVISION = "0002"
#: Wait for a subprocess to reach a point (s): generous, the machine is shared.
SUBPROCESS_WAIT_S = 120.0
T0 = datetime(2026, 3, 1, 8, 0, 0, 123456, tzinfo=UTC)


# -- databases -----------------------------------------------------------------------------------------------------------
def _pg_admin_url() -> str:
    url = os.environ.get(PG_ENV, "").strip()
    if not url:
        pytest.skip(f"no PostgreSQL server: set {PG_ENV} (CI's .ci/run starts one)")
    return url


@pytest.fixture(params=["sqlite", "postgresql"])
def db_url(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[str]:
    """The URL of an empty database (not yet opened) on each backend."""
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'results.sqlite'}"
        return
    admin = sa.make_url(_pg_admin_url())
    name = f"lightscan_t_{uuid.uuid4().hex[:12]}"
    engine = sa.create_engine(admin, isolation_level="AUTOCOMMIT", poolclass=sa.pool.NullPool)
    with engine.connect() as conn:
        conn.exec_driver_sql(f'CREATE DATABASE "{name}"')
    try:
        yield admin.set(database=name).render_as_string(hide_password=False)
    finally:
        with engine.connect() as conn:
            conn.exec_driver_sql(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
        engine.dispose()


def _raw_engine(url: str) -> sa.Engine:
    return sa.create_engine(url.replace("postgresql://", "postgresql+psycopg://", 1), poolclass=sa.pool.NullPool)


def _scalar(url: str, sql: str) -> object:
    engine = _raw_engine(url)
    try:
        with engine.connect() as conn:
            return conn.exec_driver_sql(sql).scalar()
    finally:
        engine.dispose()


def _orphans(url: str) -> object:
    return _scalar(url, "SELECT count(*) FROM measurements WHERE run_id NOT IN (SELECT id FROM runs)")


# -- data ----------------------------------------------------------------------------------------------------------------
def _run(i: int, n_records: int = 3, **kw: object) -> MeasurementRun:
    """A run with awkward floats (exact round trip), limits, verdicts, features and extras."""
    records = tuple(
        MeasurementRecord(
            quantity="P_F" if j % 2 == 0 else "step_height",
            value=(0.1 + 0.2) * (i + 1) + j * 1e-13 - (1e-300 if j == 2 else 0.0),
            unit="mm",
            uncertainty=None if j == 1 else 0.002 + j / 3,
            lower_limit=None if j % 2 == 0 else -0.05,
            upper_limit=0.05 * (j + 1),
            passed=[True, False, None][j % 3],
            feature=None if j == 0 else f"pin {j}",
            extra={"points": 20_000 + j, "removed": [j, 0.3 / 7], "note": "ü ñ ✓"},
        )
        for j in range(n_records)
    )
    fields: dict[str, object] = {
        "inspection": "coplanarity" if i % 2 == 0 else "acceptance VDI/VDE 2634-2",
        "scan": f"scans/part-{i % 3}",
        "rig": "virtual-0.25",
        "calibration": None if i == 0 else "rig.json",
        "codec": "gray" if i % 2 else None,
        "measured_at": T0 + timedelta(hours=i, microseconds=i),
        "records": records,
        "extra": {"operator": "lea", "temperature_c": 21.5 + i / 10},
        "station": "line-1",
    }
    fields.update(kw)
    return MeasurementRun(**fields)  # type: ignore[arg-type]


def _flat(run_id: int, run: MeasurementRun) -> list[StoredMeasurement]:
    return [
        StoredMeasurement(
            run_id=run_id,
            measured_at=run.measured_at,
            inspection=run.inspection,
            scan=run.scan,
            rig=run.rig,
            calibration=run.calibration,
            codec=run.codec,
            lightscan_version=run.lightscan_version,
            station=run.station,
            run_extra=run.extra,
            **r.to_dict(),
        )
        for r in run.records
    ]


# -- round trip ----------------------------------------------------------------------------------------------------------
def test_round_trip_with_every_filter(db_url: str) -> None:
    runs = [_run(i) for i in range(6)]
    with ResultsStore(db_url) as store:
        ids = [store.add(r) for r in runs]
        assert len(set(ids)) == 6
        stored = store.runs()
        assert [s.id for s in stored] == ids
        assert [s.run for s in stored] == runs  # every field, records in order, floats and times exact

        def run_ids(**kw: object) -> list[int]:
            return [s.id for s in store.runs(**kw)]  # type: ignore[arg-type]

        assert run_ids(inspection="coplanarity") == [ids[0], ids[2], ids[4]]
        assert run_ids(scan="scans/part-1") == [ids[1], ids[4]]
        assert run_ids(inspection="coplanarity", scan="scans/part-1") == [ids[4]]
        # since is inclusive, until exclusive (to the microsecond)
        assert run_ids(since=runs[2].measured_at) == ids[2:]
        assert run_ids(until=runs[2].measured_at) == ids[:2]
        assert run_ids(since=runs[1].measured_at, until=runs[4].measured_at) == ids[1:4]
        assert run_ids(since=runs[2].measured_at + timedelta(microseconds=1)) == ids[3:]
        # any time zone, compared as the same instant
        plus2 = timezone(timedelta(hours=2))
        assert run_ids(since=runs[3].measured_at.astimezone(plus2)) == ids[3:]
        assert run_ids(limit=2) == ids[4:]  # the latest two, oldest first
        assert run_ids(inspection="acceptance VDI/VDE 2634-2", limit=2) == [ids[3], ids[5]]
        assert run_ids(scan="no such scan") == []

        expected = [m for i, r in zip(ids, runs, strict=True) for m in _flat(i, r)]
        assert store.measurements() == expected
        assert store.measurements(quantity="P_F") == [m for m in expected if m.quantity == "P_F"]
        assert store.measurements(quantity="step_height", scan="scans/part-0") == [
            m for m in expected if m.quantity == "step_height" and m.scan == "scans/part-0"
        ]
        assert store.measurements(inspection="coplanarity", since=runs[2].measured_at, until=runs[5].measured_at) == [
            m for m in expected if m.inspection == "coplanarity" and runs[2].measured_at <= m.measured_at < runs[5].measured_at
        ]  # fmt: skip
        assert store.measurements(limit=4) == expected[-4:]
        assert all(m.measured_at.tzinfo is UTC for m in expected)
        assert store.measurements(quantity="P_F")[0].record == runs[0].records[0]
        assert [StoredMeasurement.from_dict(json.loads(json.dumps(m.to_dict()))) for m in expected] == expected
        assert [StoredRun.from_dict(json.loads(json.dumps(r.to_dict()))) for r in stored] == stored


def test_csv_export_is_exact(db_url: str, tmp_path: Path) -> None:
    runs = [_run(i) for i in range(4)]
    out = tmp_path / "export.csv"
    with ResultsStore(db_url) as store:
        for r in runs:
            store.add(r)
        rows = store.measurements(quantity="P_F")
        assert store.export_csv(out, quantity="P_F") == len(rows) == 8
        with open(out, newline="", encoding="utf-8") as f:
            table = list(csv.reader(f))
        assert tuple(table[0]) == CSV_COLUMNS
        assert len(table) == 1 + len(rows)
        for cells, row in zip(table[1:], rows, strict=True):
            got = dict(zip(CSV_COLUMNS, cells, strict=True))
            assert int(got["run_id"]) == row.run_id
            assert datetime.fromisoformat(got["measured_at"]) == row.measured_at
            for name in ("value", "uncertainty", "lower_limit", "upper_limit"):
                want = getattr(row, name)
                assert (float(got[name]) if got[name] else None) == want  # exact float64
            assert got["passed"] == {True: "true", False: "false", None: ""}[row.passed]
            assert json.loads(got["extra"]) == row.extra and json.loads(got["run_extra"]) == row.run_extra
            for name in ("inspection", "scan", "rig", "calibration", "codec", "station", "quantity", "feature", "unit"):
                assert got[name] == (getattr(row, name) or "")
        before = out.read_bytes()
        with pytest.raises(OutputExistsError, match="overwrite"):
            store.export_csv(out)
        assert out.read_bytes() == before
        assert store.export_csv(out, overwrite=True, scan="scans/part-0") == sum(
            len(r.records) for r in runs if r.scan == "scans/part-0"
        )


# -- a writer killed mid-transaction ---------------------------------------------------------------------------------------
KILLED_WRITER = """
import pathlib, sys, time
from sqlalchemy import event
from lightscan.measure.store import MeasurementRecord, MeasurementRun, ResultsStore

url, signal_file, n = sys.argv[1], pathlib.Path(sys.argv[2]), int(sys.argv[3])
store = ResultsStore(url)
inserts = 0
if store.engine.dialect.name == "sqlite":
    @event.listens_for(store.engine, "begin")
    def small_cache(conn):  # uncommitted pages spill into the WAL file: the kill leaves them on disk
        conn.exec_driver_sql("PRAGMA cache_size = 8")

@event.listens_for(store.engine, "after_cursor_execute")
def pause_halfway(conn, cursor, statement, parameters, context, executemany):
    global inserts
    if statement.lstrip().upper().startswith("INSERT INTO MEASUREMENTS"):
        inserts += 1
        signal_file.write_text(str(inserts))  # the run row and the first chunk of records are written
        time.sleep(3600)                      # ... and the transaction stays open until the kill

records = [MeasurementRecord("P_F", float(i), feature=f"pin {i}") for i in range(n)]
store.add(MeasurementRun("killed", "scans/killed", "rig", records=records))
print("the run was committed: the test hook did not pause", flush=True)
"""


#: SQLite's default page size (bytes) and the fewest pages of the killed transaction that must be
#: in the WAL file at the kill: 1000 records of ~60 bytes fill ~15 pages, the cache holds 8.
SQLITE_PAGE_BYTES = 4096
SPILLED_PAGES = 4


def _wait_for(path: Path, proc: subprocess.Popen[str]) -> None:
    deadline = time.monotonic() + SUBPROCESS_WAIT_S
    while not path.exists():
        if proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"the writer exited ({proc.returncode}) before pausing:\n{out}\n{err}")
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"the writer did not reach the pause within {SUBPROCESS_WAIT_S} s")
        time.sleep(0.02)


@pytest.mark.slow
def test_a_killed_writer_leaves_nothing_behind(db_url: str, tmp_path: Path) -> None:
    committed = [_run(i) for i in range(3)]
    with ResultsStore(db_url) as store:
        ids = [store.add(r) for r in committed]
    n_big = 3 * INSERT_CHUNK_ROWS  # three statements: the kill lands after the first
    signal_file = tmp_path / "halfway"
    wal = Path(db_url.removeprefix("sqlite:///") + "-wal") if db_url.startswith("sqlite") else None
    wal_before = wal.stat().st_size if wal is not None and wal.exists() else 0
    proc = subprocess.Popen(
        [sys.executable, "-c", KILLED_WRITER, db_url, str(signal_file), str(n_big)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    _wait_for(signal_file, proc)
    assert signal_file.read_text() == "1"
    if wal is not None:  # the transaction's pages are on disk, uncommitted, when the kill lands
        assert wal.stat().st_size >= wal_before + SPILLED_PAGES * SQLITE_PAGE_BYTES
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate()
    assert proc.returncode == -signal.SIGKILL

    with ResultsStore(db_url) as store:
        assert [(s.id, s.run) for s in store.runs()] == list(zip(ids, committed, strict=True))
        assert store.runs(inspection="killed") == []
        assert _orphans(db_url) == 0
        assert _scalar(db_url, "SELECT count(*) FROM measurements") == sum(len(r.records) for r in committed)
        new = _run(7, n_records=INSERT_CHUNK_ROWS + 1)  # a write spanning two statements lands after the kill
        new_id = store.add(new)
        assert store.runs(since=new.measured_at)[-1].run == new
        assert [s.id for s in store.runs()] == [*ids, new_id]


# -- two writers at once -----------------------------------------------------------------------------------------------
WRITER = """
import pathlib, sys, time
from lightscan.measure.store import MeasurementRecord, MeasurementRun, ResultsStore

url, folder, writer = sys.argv[1], pathlib.Path(sys.argv[2]), sys.argv[3]
n_runs, n_records, pause_s = int(sys.argv[4]), int(sys.argv[5]), float(sys.argv[6])
(folder / f"ready-{writer}").write_text("")
while not (folder / "go").exists():
    time.sleep(0.005)
store = ResultsStore(url)  # both open the empty database at the same moment: one migrates it
ids = []
for i in range(n_runs):
    records = [MeasurementRecord("q", i * 1000.0 + j + 0.25, feature=f"{writer}-{j}") for j in range(n_records)]
    ids.append(store.add(MeasurementRun("concurrent", f"scans/{writer}", "rig", records=records, extra={"i": i})))
    time.sleep(pause_s)  # a station between two inspections (0: back to back)
store.close()
print(" ".join(map(str, ids)))
"""


#: Fewest hand-overs between the two back-to-back writers (in run-id order, of 2 n - 1 possible):
#: the write lock passes between transactions (70-110 of 119 measured on both backends); a lock
#: that a writer keeps for all its runs gives 1.
MIN_WRITER_SWITCHES = 10


@pytest.mark.slow
def test_two_writers_at_once_both_land(db_url: str, tmp_path: Path) -> None:
    n_runs, n_records = 60, 25
    procs = {
        w: subprocess.Popen(
            [sys.executable, "-c", WRITER, db_url, str(tmp_path), w, str(n_runs), str(n_records), "0"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for w in ("a", "b")
    }
    for w, proc in procs.items():
        _wait_for(tmp_path / f"ready-{w}", proc)
    (tmp_path / "go").write_text("")
    outputs = {w: proc.communicate(timeout=SUBPROCESS_WAIT_S) for w, proc in procs.items()}
    for w, proc in procs.items():
        _out, err = outputs[w]
        assert proc.returncode == 0, f"writer {w} failed:\n{err}"
        assert "locked" not in err.lower()
    reported = {w: [int(x) for x in outputs[w][0].split()] for w in procs}
    assert len(set(reported["a"]) | set(reported["b"])) == 2 * n_runs
    order = [w for _, w in sorted((i, w) for w in procs for i in reported[w])]
    assert sum(a != b for a, b in itertools.pairwise(order)) >= MIN_WRITER_SWITCHES  # they did overlap
    with ResultsStore(db_url) as store:
        for w in procs:
            stored = store.runs(scan=f"scans/{w}")
            assert [s.id for s in stored] == reported[w]
            assert [s.run.extra["i"] for s in stored] == list(range(n_runs))
            for s in stored:
                i = s.run.extra["i"]
                assert [r.value for r in s.run.records] == [i * 1000.0 + j + 0.25 for j in range(n_records)]
                assert [r.feature for r in s.run.records] == [f"{w}-{j}" for j in range(n_records)]
        assert len(store.measurements(quantity="q")) == 2 * n_runs * n_records
    assert _orphans(db_url) == 0
    assert _scalar(db_url, "SELECT count(*) FROM alembic_version") == 1  # migrated once by the two openers


# -- schema and migrations -----------------------------------------------------------------------------------------------
def _alembic(conn: sa.Connection) -> Config:
    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS))
    cfg.attributes["connection"] = conn
    return cfg


def test_migrations_give_exactly_the_models_schema(db_url: str) -> None:
    ResultsStore(db_url).close()
    engine = _raw_engine(db_url)
    try:
        with engine.connect() as conn:
            diff = compare_metadata(MigrationContext.configure(conn, opts={"compare_type": True}), METADATA)
            assert diff == []
            assert MigrationContext.configure(conn).get_current_heads() == (HEAD_REVISION,)
            inspector = sa.inspect(conn)
            assert set(inspector.get_table_names()) == {"runs", "measurements", "alembic_version"}
            indexes = {
                ix["name"]: ix["column_names"] for t in ("runs", "measurements") for ix in inspector.get_indexes(t)
            }
            assert indexes["ix_measurements_quantity"] == ["quantity"]
            assert indexes["ix_runs_scan"] == ["scan"]
            assert indexes["ix_runs_measured_at"] == ["measured_at"]
    finally:
        engine.dispose()


def test_a_database_at_the_first_revision_upgrades(db_url: str) -> None:
    engine = _raw_engine(db_url)
    try:
        with engine.begin() as conn:
            command.upgrade(_alembic(conn), FIRST_REVISION)
        with engine.begin() as conn:
            assert MigrationContext.configure(conn).get_current_heads() == (FIRST_REVISION,)
            assert "station" not in {c["name"] for c in sa.inspect(conn).get_columns("runs")}
            conn.execute(
                sa.text(
                    "INSERT INTO runs (inspection, scan, rig, calibration, codec, measured_at, lightscan_version, extra) "
                    "VALUES ('flatness', 'scans/old', 'rig', NULL, 'gray', :t, '0.0.9', '{}')"
                ),
                {"t": T0 if conn.dialect.name != "sqlite" else T0.replace(tzinfo=None)},
            )
            run_id = conn.exec_driver_sql("SELECT id FROM runs").scalar()
            conn.execute(
                sa.text(
                    "INSERT INTO measurements (run_id, position, quantity, value, unit, extra) "
                    "VALUES (:r, 0, 'F', 0.0125, 'mm', '{\"n\": 3}')"
                ),
                {"r": run_id},
            )
    finally:
        engine.dispose()
    with ResultsStore(db_url) as store:
        (old,) = store.runs()
        assert old.run == MeasurementRun(
            inspection="flatness", scan="scans/old", rig="rig", codec="gray", measured_at=T0, lightscan_version="0.0.9",
            records=(MeasurementRecord("F", 0.0125, extra={"n": 3}),), station=None,
        )  # fmt: skip
        store.add(_run(1))
        assert len(store.runs()) == 2
    assert _scalar(db_url, "SELECT version_num FROM alembic_version") == HEAD_REVISION


def test_a_newer_schema_is_refused(db_url: str) -> None:
    with ResultsStore(db_url) as store:
        store.add(_run(0))
    engine = _raw_engine(db_url)
    with engine.begin() as conn:
        conn.exec_driver_sql("UPDATE alembic_version SET version_num = '9001_future'")
    engine.dispose()
    with pytest.raises(StoreError, match=r"9001_future.*newer than this lightscan.*upgrade lightscan"):
        ResultsStore(db_url)
    assert _scalar(db_url, "SELECT version_num FROM alembic_version") == "9001_future"  # left untouched
    assert _scalar(db_url, "SELECT count(*) FROM runs") == 1


def test_a_foreign_database_is_refused(db_url: str) -> None:
    engine = _raw_engine(db_url)
    with engine.begin() as conn:
        conn.exec_driver_sql("CREATE TABLE runs (id INTEGER PRIMARY KEY, name VARCHAR(20))")
    engine.dispose()
    with pytest.raises(StoreError, match="not a lightscan results database"):
        ResultsStore(db_url)


# -- SQLite specifics, defaults, errors ----------------------------------------------------------------------------------
def test_sqlite_runs_in_wal_mode_with_a_busy_timeout(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'r.sqlite'}"
    with ResultsStore(url, busy_timeout_s=12.5) as store, store.engine.connect() as conn:
        assert conn.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
        assert conn.exec_driver_sql("PRAGMA busy_timeout").scalar() == 12_500
        assert conn.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1


def test_a_writer_locked_out_too_long_gets_a_clear_error(tmp_path: Path) -> None:
    path = tmp_path / "r.sqlite"
    ResultsStore(f"sqlite:///{path}").close()
    holder = sqlite3.connect(path, isolation_level=None)
    holder.execute("BEGIN IMMEDIATE")  # another writer in the middle of a long transaction
    try:
        with ResultsStore(f"sqlite:///{path}", busy_timeout_s=0.2) as store:
            with pytest.raises(StoreError, match=r"stayed locked by another writer for 0.2 s"):
                store.add(_run(0))
            assert store.runs() == []  # readers are not blocked, and nothing of the run was written
            holder.execute("COMMIT")
            store.add(_run(0))
            assert len(store.runs()) == 1
    finally:
        holder.close()


def test_default_url_is_the_environment_or_a_file_here(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv(RESULTS_URL_ENV, raising=False)
    with ResultsStore() as store:
        store.add(_run(0))
    assert (tmp_path / DEFAULT_SQLITE_FILE).is_file()
    other = tmp_path / "elsewhere.sqlite"
    monkeypatch.setenv(RESULTS_URL_ENV, f"sqlite:///{other}")
    with ResultsStore() as store:
        assert store.runs() == []
        assert str(other) in store.url
    assert other.is_file()


def test_in_memory_database(tmp_path: Path) -> None:
    with ResultsStore("sqlite://") as store:
        run_id = store.add(_run(2))
        assert [(s.id, s.run) for s in store.runs()] == [(run_id, _run(2))]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_bad_urls_and_unreachable_databases(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="url: expected a database URL"):
        ResultsStore("not a url")
    with pytest.raises(InputError, match="busy_timeout_s: expected a positive number of seconds"):
        ResultsStore("sqlite://", busy_timeout_s=0)
    with pytest.raises(InputError, match=r"url: expected a database of \['sqlite', 'postgresql'\], got 'mysql'"):
        ResultsStore("mysql://u:secret@host/db")
    with pytest.raises(MissingFileError, match="does not exist"):
        ResultsStore(f"sqlite:///{tmp_path / 'no' / 'such' / 'r.sqlite'}")
    with pytest.raises(InputError, match="is a folder"):
        ResultsStore(f"sqlite:///{tmp_path}")
    junk = tmp_path / "junk.sqlite"
    junk.write_bytes(b"this is not a database file at all, just text" * 40)
    with pytest.raises(StoreError, match="cannot open the results database"):
        ResultsStore(f"sqlite:///{junk}")
    down = f"postgresql://lightscan:secret@127.0.0.1:{_free_port()}/nothing"
    with pytest.raises(StoreError, match="cannot open the results database") as info:
        ResultsStore(down, connect_timeout_s=2)
    assert "secret" not in str(info.value)  # the password is never printed
    with pytest.raises(StoreError, match="cannot open the results database postgresql\\+psycopg://"):
        ResultsStore(f"postgres://127.0.0.1:{_free_port()}/nothing", connect_timeout_s=2)  # the old alias works too


# -- records and runs --------------------------------------------------------------------------------------------------
def test_records_and_runs_validate_and_round_trip_through_json() -> None:
    run = _run(3)
    assert MeasurementRun.from_dict(json.loads(json.dumps(run.to_dict()))) == run
    rec = MeasurementRecord("P_S", np.float32(0.5), extra={"n": np.int64(7), "xy": np.array([1.5, 2.0]), "t": (1, 2)})
    assert rec.value == 0.5 and type(rec.value) is float
    assert rec.extra == {"n": 7, "xy": [1.5, 2.0], "t": [1, 2]}  # as it reads back from the database
    assert MeasurementRun("x", None, "rig").measured_at.tzinfo is UTC
    mine = {"ids": [1, 2], "fit": {"rms": 0.25}}
    copied = MeasurementRecord("q", 1.0, extra=mine)
    mine["ids"].append(3)
    mine["fit"]["rms"] = 9.0
    assert copied.extra == {"ids": [1, 2], "fit": {"rms": 0.25}}  # the record keeps its own copy
    with pytest.raises(InputError, match="value: expected a finite number"):
        MeasurementRecord("q", math.nan)
    with pytest.raises(InputError, match="uncertainty: expected a standard uncertainty >= 0"):
        MeasurementRecord("q", 1.0, uncertainty=-0.1)
    with pytest.raises(InputError, match="lower_limit <= upper_limit"):
        MeasurementRecord("q", 1.0, lower_limit=2.0, upper_limit=1.0)
    with pytest.raises(InputError, match="passed: expected True, False or None"):
        MeasurementRecord("q", 1.0, passed="yes")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="extra: expected JSON-able"):
        MeasurementRecord("q", 1.0, extra={"f": math.inf})
    with pytest.raises(InputError, match="quantity: expected a non-empty str"):
        MeasurementRecord("", 1.0)
    with pytest.raises(InputError, match="measured_at: expected a timezone-aware datetime"):
        MeasurementRun("x", None, "rig", measured_at=datetime(2026, 1, 1))
    with pytest.raises(InputError, match="records: expected MeasurementRecord items, got dict at index 0"):
        MeasurementRun("x", None, "rig", records=({"quantity": "q"},))  # type: ignore[arg-type]
    with pytest.raises(InputError, match="unknown keys"):
        MeasurementRecord.from_dict({"quantity": "q", "value": 1.0, "colour": "red"})
    with ResultsStore("sqlite://") as store:
        with pytest.raises(InputError, match="run: expected a MeasurementRun"):
            store.add(run.to_dict())  # type: ignore[arg-type]
        with pytest.raises(InputError, match="since: expected a timezone-aware datetime"):
            store.runs(since=datetime(2026, 1, 1))
        with pytest.raises(InputError, match="limit: expected a positive int"):
            store.measurements(limit=0)
        with pytest.raises(InputError, match="since < until"):
            store.runs(since=T0, until=T0)


def test_the_migrations_ship_in_the_package() -> None:
    """setuptools finds packages only: every folder of migrations is one, so a wheel carries them."""
    find_packages = pytest.importorskip("setuptools").find_packages
    found = set(find_packages(str(Path(store_module.__file__).resolve().parents[2])))
    assert {"lightscan.measure.migrations", "lightscan.measure.migrations.versions"} <= found
    revisions = sorted(p.name for p in (MIGRATIONS / "versions").glob("[0-9]*.py"))
    assert [name[:4] for name in revisions] == [FIRST_REVISION, HEAD_REVISION]
