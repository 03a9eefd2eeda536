"""Scan store: sealed scans with checksums, read-only once written, one index row and one run per key, rebuilt from the folders."""

from __future__ import annotations

import json
import stat
from pathlib import Path

import numpy as np
import pytest
import sqlalchemy as sa

from lightscan._core.errors import FileFormatError, InputError, StoreError
from lightscan.batch.store import ITEM_FILE, ScanStore
from lightscan.measure.store import MeasurementRecord, MeasurementRun


def _run(key: str, value: float) -> MeasurementRun:
    return MeasurementRun(
        inspection="flatness",
        scan=f"scans/{key}",
        rig="virtual",
        records=(MeasurementRecord("flatness", value, uncertainty=None), MeasurementRecord("rms", value / 7)),
        extra={"batch_key": key},
    )


def _publish(store: ScanStore, key: str, value: float = 0.01) -> None:
    part = store.new_partial(key)
    (part / "cam0").mkdir()
    np.savez(part / "cam0" / "pointmap.npz", points_mm=np.full((4, 5, 3), value), valid=np.ones((4, 5), bool))
    (part / "manifest.json").write_text(json.dumps({"key": key}))
    store.publish(part, key, item={"kind": "virtual", "seed": 1}, pipeline={"steps": ["decode", "reconstruct"]},
                  summary={"n_points": 20, "valid_fraction": 1.0}, run=_run(key, value))  # fmt: skip


def _n_runs(store: ScanStore) -> int:
    return len(store.results.runs())


def test_publish_verify_record(tmp_path: Path) -> None:
    with ScanStore(tmp_path / "store") as store:
        _publish(store, "a-1")
        assert store.keys() == ["a-1"]
        stored = store.verify("a-1")
        assert stored is not None and set(stored.files) == {"cam0/pointmap.npz", "manifest.json"}
        assert not any((tmp_path / "store" / ".partial").iterdir())
        # sealed: every file is read-only
        for p in (tmp_path / "store" / "scans" / "a-1").rglob("*"):
            if p.is_file():
                assert not p.stat().st_mode & (stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH)
        assert store.entry("a-1") is None
        entry = store.record("a-1")
        assert entry.n_points == 20 and entry.run_id is not None
        again = store.record("a-1")
        assert again == entry
        assert len(store.entries()) == 1 and _n_runs(store) == 1
        run = store.results.runs()[0].run
        assert [r.quantity for r in run.records] == ["flatness", "rms"] and run.extra == {"batch_key": "a-1"}


def test_damaged_scan_is_not_complete(tmp_path: Path) -> None:
    with ScanStore(tmp_path / "store") as store:
        _publish(store, "a-1")
        target = tmp_path / "store" / "scans" / "a-1" / "manifest.json"
        target.chmod(0o644)
        target.write_text(json.dumps({"key": "changed"}))
        assert store.verify("a-1") is None
        with pytest.raises(StoreError, match="not complete"):
            store.record("a-1")
        extra = tmp_path / "store" / "scans" / "a-1" / "stray.txt"
        target.write_text(json.dumps({"key": "a-1"}))
        assert store.verify("a-1") is not None
        extra.write_text("x")
        assert store.verify("a-1") is None  # a file the item does not list


def test_second_publish_of_a_key_keeps_the_first(tmp_path: Path) -> None:
    with ScanStore(tmp_path / "store") as store:
        _publish(store, "a-1", 0.01)
        first = store.read_item("a-1")
        _publish(store, "a-1", 0.02)
        assert store.read_item("a-1") == first
        assert not any((tmp_path / "store" / ".partial").iterdir())


def test_rebuild_index_from_the_folders(tmp_path: Path) -> None:
    root = tmp_path / "store"
    with ScanStore(root) as store:
        for i in range(3):
            _publish(store, f"a-{i}", 0.01 * (i + 1))
            store.record(f"a-{i}")
        values = sorted(m.value for m in store.results.measurements(quantity="flatness"))
    (root / "index.sqlite").unlink()
    for side in ("index.sqlite-wal", "index.sqlite-shm"):
        (root / side).unlink(missing_ok=True)
    with ScanStore(root) as store:
        assert store.entries() == []
        rep = store.rebuild_index()
        assert (rep.n_scans, rep.n_added, rep.n_removed, rep.invalid) == (3, 3, 0, ())
        assert sorted(m.value for m in store.results.measurements(quantity="flatness")) == values
        assert store.rebuild_index().n_added == 0  # idempotent
        # a scan folder removed: its row and its run go
        folder = root / "scans" / "a-1"
        for p in folder.rglob("*"):
            p.chmod(0o755)
        import shutil

        shutil.rmtree(folder)
        rep = store.rebuild_index()
        assert (rep.n_scans, rep.n_added, rep.n_removed) == (2, 0, 1)
        assert [e.key for e in store.entries()] == ["a-0", "a-2"] and _n_runs(store) == 2


def test_unique_key_in_the_index(tmp_path: Path) -> None:
    from lightscan.batch.store import INDEX_TABLE

    with ScanStore(tmp_path / "store") as store:
        _publish(store, "a-1")
        entry = store.record("a-1")
        row = {**entry.to_dict(), "run_id": None}
        with pytest.raises(sa.exc.IntegrityError), store.results.engine.begin() as conn:
            conn.execute(sa.insert(INDEX_TABLE).values(**row))
        assert len(store.entries()) == 1


def test_index_in_a_given_results_database(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'results.sqlite'}"
    with ScanStore(tmp_path / "store", url=url) as store:
        _publish(store, "a-1")
        store.record("a-1")
        assert store.url == url
    assert not (tmp_path / "store" / "index.sqlite").exists()
    from lightscan.measure.store import ResultsStore

    with ResultsStore(url) as results:
        assert [r.run.scan for r in results.runs()] == ["scans/a-1"]


def test_not_a_store(tmp_path: Path) -> None:
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("x")
    with pytest.raises(FileFormatError, match="not a scan store"):
        ScanStore(tmp_path / "other")
    with ScanStore(tmp_path / "store") as store:
        with pytest.raises(InputError, match="key"):
            store.scan_path("../escape")
        with pytest.raises(InputError, match="new_partial"):
            store.publish(tmp_path, "a-1", item={}, pipeline={}, summary={"n_points": 0, "valid_fraction": 0}, run=None)
    assert (tmp_path / "store" / "store.json").is_file()
    assert ITEM_FILE == "item.json"
