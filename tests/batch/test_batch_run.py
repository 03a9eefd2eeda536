"""Batch runs: the pipeline into the store, capture folders read where they lie, failures reported, Dask = serial bit for bit."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from lightscan.batch import (
    BatchSpec,
    CaptureItem,
    MeasureStep,
    Pipeline,
    ScanStore,
    VirtualItems,
    run_batch,
)
from lightscan.scan.folder import ScanFolder
from lightscan.scan.workflow import scan_virtual

#: Small virtual rig (160 x 128 camera px): a scan is about a second.
RIG_SCALE = 0.125
FULL = Pipeline(("decode", "reconstruct", "clean", "measure"), measure=MeasureStep("flatness"))


def _maps(root: Path, key: str) -> dict[str, np.ndarray]:
    return ScanFolder.open(root / "scans" / key).read_maps("cam0/pointmap")


def test_serial_batch_fills_the_store_and_the_results(tmp_path: Path) -> None:
    spec = BatchSpec(
        store=str(tmp_path / "store"), virtual=(VirtualItems(rig_scale=RIG_SCALE, count=3),), pipeline=FULL
    )
    seen: list[tuple[int, int]] = []
    result = run_batch(spec, serial=True, progress=lambda stage, done, total: seen.append((done, total)))
    assert [r.status for r in result.items] == ["done"] * 3
    assert seen[0] == (0, 3) and seen[-1] == (3, 3)
    keys = [spec.item_key(i) for i in spec.items()]
    with ScanStore(spec.store) as store:
        entries = store.entries()
        assert sorted(e.key for e in entries) == sorted(keys)
        runs = store.results.runs()
        assert len(runs) == 3 and {r.run.extra["batch_key"] for r in runs} == set(keys)
        # the measure step's value is what the index's run holds
        by_id = {r.id: r.run for r in runs}
        for r in result.items:
            assert by_id[r.run_id].records[0].value == r.values["flatness"]
        for key in keys:
            stored = store.verify(key)
            assert stored is not None and {"clean.npz", "cloud_clean.ply", "cam0/pointmap.npz"} <= set(stored.files)
            keep = ScanFolder.open(store.scan_path(key)).read_maps("clean")["keep"]
            assert not (keep & ~_maps(store.root, key)["valid"]).any()  # the clean step only removes points
    # the seeds make different scans, the same seed the same one
    a, b = (_maps(Path(spec.store), k)["points_mm"] for k in keys[:2])
    assert not np.array_equal(a, b, equal_nan=True)
    again = run_batch(spec, serial=True)
    assert [r.status for r in again.items] == ["skipped"] * 3


def test_capture_folders_read_where_they_lie(tmp_path: Path) -> None:
    import fsspec

    scan = tmp_path / "line" / "part-1"
    scan_virtual(scan, scene="plane", rig_scale=RIG_SCALE, rng=4)
    # the same folder in object storage (fsspec's memory file system), and as bare frames + calibration
    mem = fsspec.filesystem("memory")
    for p in scan.rglob("*"):
        if p.is_file():
            mem.pipe_file(f"/bucket/part-1/{p.relative_to(scan).as_posix()}", p.read_bytes())
    frames = tmp_path / "frames"
    shutil.copytree(scan / "cam0" / "captures", frames)
    items = (
        CaptureItem(str(scan)),
        CaptureItem("memory://bucket/part-1"),
        CaptureItem(str(frames), calibration=str(scan / "rig.json"), codec={"name": "gray"}),
    )
    spec = BatchSpec(store=str(tmp_path / "store"), captures=items)
    result = run_batch(spec, serial=True)
    assert [r.status for r in result.items] == ["done"] * 3, [r.error for r in result.items]
    original = ScanFolder.open(scan).read_maps("cam0/pointmap")
    for item in items:
        maps = _maps(tmp_path / "store", spec.item_key(item))
        for name in ("points_mm", "valid"):
            assert np.array_equal(maps[name], original[name], equal_nan=True), (item.path, name)
    mem.rm("/bucket", recursive=True)


def test_failed_items_are_reported_after_their_retries(tmp_path: Path) -> None:
    good = tmp_path / "good"
    scan_virtual(good, scene="plane", rig_scale=RIG_SCALE, rng=1)
    spec = BatchSpec(
        store=str(tmp_path / "store"),
        captures=(CaptureItem(str(tmp_path / "missing")), CaptureItem(str(good))),
        retries=2,
    )
    result = run_batch(spec, serial=True)
    assert [r.status for r in result.items] == ["failed", "done"]
    assert "MissingFileError" in (result.items[0].error or "") and "missing" in (result.items[0].error or "")
    with ScanStore(spec.store) as store:
        assert [e.key for e in store.entries()] == [spec.item_key(spec.captures[1])]
        assert not any((store.root / ".partial").iterdir())  # a failed attempt leaves nothing behind
    assert run_batch(spec, serial=True).items[1].status == "skipped"


@pytest.mark.slow
def test_forty_scans_on_two_workers_equal_the_serial_run(tmp_path: Path) -> None:
    group = (VirtualItems(scene="plane", rig_scale=RIG_SCALE, seed=100, count=40),)
    serial = BatchSpec(store=str(tmp_path / "serial"), virtual=group, pipeline=FULL)
    dask = BatchSpec(store=str(tmp_path / "dask"), virtual=group, pipeline=FULL, memory_limit="1GiB")
    a = run_batch(serial, serial=True)
    b = run_batch(dask, workers=2)
    assert b.workers == 2 and b.worker_memory_limit == 2**30  # the spec's bound on each worker
    assert [r.status for r in a.items] == [r.status for r in b.items] == ["done"] * 40
    for ra, rb in zip(a.items, b.items, strict=True):
        assert ra.key == rb.key
        ma, mb = _maps(Path(serial.store), ra.key), _maps(Path(dask.store), rb.key)
        assert ma.keys() == mb.keys()
        for name in ma:
            assert ma[name].tobytes() == mb[name].tobytes(), (ra.key, name)  # bit for bit
        assert ra.values == rb.values and ra.n_points == rb.n_points
    with ScanStore(dask.store) as store:
        assert len(store.entries()) == 40 and len(store.results.runs()) == 40


@pytest.mark.slow
def test_existing_cluster_by_its_address(tmp_path: Path) -> None:
    from distributed import LocalCluster

    missing = CaptureItem(str(tmp_path / "missing"))
    spec = BatchSpec(store=str(tmp_path / "store"), virtual=(VirtualItems(rig_scale=RIG_SCALE, count=2),),
                     captures=(missing,), retries=1)  # fmt: skip
    with LocalCluster(n_workers=1, threads_per_worker=1, dashboard_address=None, memory_limit="700MiB") as cluster:
        result = run_batch(spec, scheduler=cluster.scheduler_address)
    assert [r.status for r in result.items] == ["done", "done", "failed"]
    assert result.workers == 1 and result.worker_memory_limit == 700 * 2**20
    assert "MissingFileError" in (result.items[2].error or "")
    with ScanStore(spec.store) as store:
        assert len(store.entries()) == 2
