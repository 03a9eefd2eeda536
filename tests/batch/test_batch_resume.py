"""A batch whose driver is killed (SIGKILL) halfway and restarted completes with exactly one result per scan."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest

from lightscan.batch import BatchSpec, MeasureStep, Pipeline, ScanStore, VirtualItems, run_batch

#: Small virtual rig (160 x 128 camera px).
RIG_SCALE = 0.125
#: How long the test waits for the killed batch to get halfway (s): a bound, not a measurement.
WAIT_S = 240.0

DRIVER = """
import sys
from lightscan.batch import BatchSpec, run_batch
import json
spec = BatchSpec.from_dict(json.loads(sys.argv[1]))
if sys.argv[2] == "serial":
    run_batch(spec, serial=True)
else:
    run_batch(spec, workers=int(sys.argv[2]))
"""


def _spec(root: Path, count: int) -> BatchSpec:
    return BatchSpec(
        store=str(root / "store"),
        virtual=(VirtualItems(scene="plane", rig_scale=RIG_SCALE, seed=7, count=count),),
        pipeline=Pipeline(("decode", "reconstruct", "measure"), measure=MeasureStep("flatness")),
    )


def _kill_halfway(spec: BatchSpec, mode: str, at: int) -> int:
    """Start the batch in a subprocess, SIGKILL its driver once ``at`` scans are in the store; return how many were."""
    import json

    scans = Path(spec.store) / "scans"
    proc = subprocess.Popen(
        [sys.executable, "-c", DRIVER, json.dumps(spec.to_dict()), mode],
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + WAIT_S
        while time.monotonic() < deadline and proc.poll() is None:
            if scans.is_dir() and len(list(scans.iterdir())) >= at:
                break
            time.sleep(0.05)
        assert proc.poll() is None, "the batch finished before it could be killed"
        n = len(list(scans.iterdir()))
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    # the driver's worker processes (same session) go with it; make sure before restarting
    for _ in range(200):
        try:
            os.killpg(proc.pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.05)
    else:
        os.killpg(proc.pid, signal.SIGKILL)
    return n


def _check_one_result_per_scan(spec: BatchSpec) -> None:
    keys = [spec.item_key(i) for i in spec.items()]
    with ScanStore(spec.store) as store:
        entries = store.entries()
        assert sorted(e.key for e in entries) == sorted(keys)
        runs = store.results.runs()
        per_key = Counter(r.run.extra["batch_key"] for r in runs)
        assert per_key == Counter(keys)  # exactly one run per scan
        assert sorted(e.run_id for e in entries) == sorted(r.id for r in runs)
        assert all(store.verify(k) is not None for k in keys)
        assert not any((store.root / ".partial").iterdir())


def test_serial_batch_killed_and_restarted(tmp_path: Path) -> None:
    spec = _spec(tmp_path, 6)
    before = _kill_halfway(spec, "serial", at=2)
    assert 2 <= before < 6
    result = run_batch(spec, serial=True)
    statuses = Counter(r.status for r in result.items)
    assert statuses["failed"] == 0
    # scans sealed before the kill are kept (one more may have been sealed between the count and the kill)
    assert statuses["skipped"] + statuses["recorded"] >= before and statuses["done"] <= 6 - before
    assert statuses["skipped"] + statuses["recorded"] + statuses["done"] == 6
    _check_one_result_per_scan(spec)


@pytest.mark.slow
def test_dask_batch_killed_and_restarted(tmp_path: Path) -> None:
    spec = _spec(tmp_path, 12)
    before = _kill_halfway(spec, "2", at=5)
    assert 5 <= before < 12
    result = run_batch(spec, workers=2)
    statuses = Counter(r.status for r in result.items)
    assert statuses["failed"] == 0 and statuses["done"] <= 12 - before
    assert statuses["skipped"] + statuses["recorded"] + statuses["done"] == 12
    _check_one_result_per_scan(spec)
    again = run_batch(spec, serial=True)
    assert Counter(r.status for r in again.items) == Counter({"skipped": 12})
    _check_one_result_per_scan(spec)


def test_lost_and_damaged_scans_are_made_again(tmp_path: Path) -> None:
    import shutil

    spec = _spec(tmp_path, 3)
    first = run_batch(spec, serial=True)
    keys = [r.key for r in first.items]
    root = Path(spec.store) / "scans"
    damaged = root / keys[0] / "manifest.json"
    damaged.chmod(0o644)
    damaged.write_text(damaged.read_text().replace("virtual", "tampered"))
    for p in [root / keys[1], *(root / keys[1]).rglob("*")]:
        p.chmod(0o755)
    shutil.rmtree(root / keys[1])
    again = run_batch(spec, serial=True)
    assert [r.status for r in again.items] == ["done", "done", "skipped"]
    assert again.items[2].run_id == first.items[2].run_id
    assert again.items[0].values == first.items[0].values  # the same scan, made again
    _check_one_result_per_scan(spec)
