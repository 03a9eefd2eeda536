"""A scan and a calibration killed with SIGKILL at random points leave no folder, the
previous one, or a complete new one; never a half-written or empty one."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from lightscan._core.files import clean_stale_staging, is_staging_name
from lightscan._core.images import read_image
from lightscan.calibrate.rig_file import load_rig_calibration
from lightscan.cloud.io import read_ply, read_xyz
from lightscan.scan.folder import ScanFolder

pytestmark = pytest.mark.slow

#: Kill points per workflow (the brief of this test: at least ten, spread over the run).
N_KILLS = 10
SEED = 18
LIGHTSCAN = str(Path(sys.executable).with_name("lightscan"))
SCAN_ARGS = ["scan", "--scene", "plane", "--rig-scale", "0.25"]
CALIB_ARGS = ["calibrate", "virtual", "--views", "4", "--scale", "0.25"]
#: Files every rig calibration folder holds when complete.
CALIB_FILES = ("rig.json", "report.md")
PREVIOUS = "the previous state"


def _run(args: list[str], cwd: Path) -> float:
    start = time.monotonic()
    done = subprocess.run([LIGHTSCAN, *args], cwd=cwd, capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    return time.monotonic() - start


def _run_killed(args: list[str], cwd: Path, after_s: float) -> bool:
    """Run ``args`` and SIGKILL it after ``after_s``; return whether it was killed before it finished."""
    proc = subprocess.Popen([LIGHTSCAN, *args], cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        proc.wait(timeout=after_s)
        return False
    except subprocess.TimeoutExpired:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        return True


def _check_scan(path: Path) -> None:
    """A complete scan: the manifest parses and every output it lists loads."""
    folder = ScanFolder.open(path)
    manifest = folder.read_manifest()
    assert manifest.cameras, "a complete scan lists its cameras"
    n_frames = manifest.cameras[0]["n_frames"]
    assert folder.read_captures(0, expected_count=n_frames).shape[0] == n_frames
    for rel in manifest.outputs.values():
        p = folder.path_of(rel)
        assert p.exists(), rel
        if p.suffix == ".ply":
            assert read_ply(p).count > 0
        elif p.suffix == ".xyz":
            assert read_xyz(p).shape[1] == 3
        elif p.suffix == ".npz":
            with np.load(p, allow_pickle=False) as npz:
                assert all(npz[k].size > 0 for k in npz.files)
        elif p.suffix == ".png":
            assert read_image(p).size > 0
        elif p.suffix == ".json":
            load_rig_calibration(p) if p.name == "rig.json" else json.loads(p.read_text())


def _check_calibration(path: Path) -> None:
    for name in CALIB_FILES:
        assert (path / name).is_file(), name
    load_rig_calibration(path / "rig.json")
    assert (path / "report.md").read_text().strip()
    json.loads((path / "trust.json").read_text())
    for png in path.glob("*.png"):
        assert read_image(png).size > 0


def _kill_times(total_s: float, rng: np.random.Generator) -> np.ndarray:
    """``N_KILLS`` times spread over the run: one at random in each of equal slices of it."""
    edges = np.linspace(0.05 * total_s, 1.05 * total_s, N_KILLS + 1)
    return rng.uniform(edges[:-1], edges[1:])


def _mark_previous(path: Path, kind: str) -> None:
    """Make a copied complete folder recognisable as the previous state."""
    if kind == "scan":
        manifest = json.loads((path / "manifest.json").read_text())
        manifest["notes"] = PREVIOUS
        (path / "manifest.json").write_text(json.dumps(manifest))
    else:
        (path / "report.md").write_text(PREVIOUS)


def _is_previous(path: Path, kind: str) -> bool:
    if kind == "scan":
        return bool(ScanFolder.open(path).read_manifest().notes == PREVIOUS)
    return (path / "report.md").read_text() == PREVIOUS


@pytest.mark.parametrize(
    ("kind", "args", "check"),
    [("scan", SCAN_ARGS, _check_scan), ("calibration", CALIB_ARGS, _check_calibration)],
)
def test_kill9_leaves_nothing_the_previous_or_the_complete_output(
    tmp_path: Path, kind: str, args: list[str], check: object
) -> None:
    assert callable(check)
    rng = np.random.default_rng(SEED)
    total = _run([*args, "--out", "reference"], tmp_path)
    check(tmp_path / "reference")
    outcomes = {"absent": 0, "previous": 0, "complete new": 0}
    for i, after in enumerate(_kill_times(total, rng)):
        # Even points: a new folder; odd points: --overwrite over a complete previous one.
        name = f"out{i}"
        replace = i % 2 == 1
        if replace:
            shutil.copytree(tmp_path / "reference", tmp_path / name)
            _mark_previous(tmp_path / name, kind)
        _run_killed([*args, "--out", name, *(["--overwrite"] if replace else [])], tmp_path, after)
        out = tmp_path / name
        if out.exists():
            assert out.is_dir() and any(out.iterdir()), f"{out} is an empty folder"
            check(out)
            outcomes["previous" if _is_previous(out, kind) else "complete new"] += 1
        else:
            assert not replace, "a killed replace removed the previous folder"
            outcomes["absent"] += 1
        # Whatever was left under a staging name is an interrupted write; the next run removes it.
        clean_stale_staging(out)
        assert not [p.name for p in tmp_path.iterdir() if is_staging_name(p.name)]
    print(f"{kind}: {N_KILLS} kills over {total:.1f} s -> {outcomes}")
    assert sum(outcomes.values()) == N_KILLS
