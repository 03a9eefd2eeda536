"""``lightscan cloud fuse | register``: a two-camera scan folder fused, two poses of a surface registered."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from lightscan.cli.main import app
from lightscan.cloud.io import read_ply, write_ply
from lightscan.geometry.pose import Pose
from lightscan.scan.workflow import scan_virtual

runner = CliRunner()
RIG_SCALE = 0.125
#: The synthetic surface below is exact (no noise): registration recovers its pose to far better
#: than the scans' 0.1 deg; 0.01 deg leaves room for the voxel and ICP stopping tolerances.
EXACT_ROTATION_TOL_DEG = 0.01


def _run(*args: str):
    return runner.invoke(app, list(args), catch_exceptions=False)


@pytest.fixture(scope="module")
def two_camera_folder(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("fuse") / "scan"
    scan_virtual(out, scene="steps", n_cameras=2, rig_scale=RIG_SCALE, codec="phase_cue")
    return out


def test_fuse_a_scan_folder(two_camera_folder: Path, tmp_path: Path) -> None:
    out = tmp_path / "fused.ply"
    result = _run("cloud", "fuse", str(two_camera_folder), "--out", str(out))
    assert result.exit_code == 0, result.output
    assert "output points" in result.output and "camera 1" in result.output
    fused = read_ply(out)
    manifest = json.loads((two_camera_folder / "manifest.json").read_text())
    # the same fusion the scan wrote
    assert fused.count == manifest["stats"]["fusion"]["n_points"]
    assert fused.uncertainty_mm is not None and np.all(fused.uncertainty_mm > 0)
    again = _run("cloud", "fuse", str(two_camera_folder), "--out", str(out))
    assert again.exit_code == 1 and "--overwrite" in again.output


def test_fuse_needs_several_cameras(tmp_path: Path) -> None:
    one = tmp_path / "one"
    scan_virtual(one, scene="plane", rig_scale=RIG_SCALE)
    result = _run("cloud", "fuse", str(one), "--out", str(tmp_path / "f.ply"))
    assert result.exit_code == 1
    assert "two or more cameras" in result.output and "Traceback" not in result.output


def test_register_two_files(tmp_path: Path) -> None:
    xy = np.random.default_rng(3).uniform(-40, 40, (15000, 2))
    z = 500 + 6 * np.sin(xy[:, 0] / 8) * np.cos(xy[:, 1] / 11) + 0.1 * xy[:, 1]
    surface = np.column_stack([xy, z])
    moved = Pose.from_rvec_tvec((0.0, np.deg2rad(10.0), 0.0), (0.0, 0.0, 0.0))
    centre = np.array([0.0, 0.0, 500.0])
    second = moved.apply(surface - centre) + centre  # the same surface turned 10 deg about its centre
    a = write_ply(tmp_path / "a.ply", surface)
    b = write_ply(tmp_path / "b.ply", second)
    out = tmp_path / "reg"
    result = _run("cloud", "register", str(a), str(b), "--out", str(out), "--voxel-mm", "2")
    assert result.exit_code == 0, result.output
    assert "1 -> 0" in result.output
    record = json.loads((out / "registration.json").read_text())
    pose = Pose(
        np.array(record["world_from_scan"][1]["rotation"]), np.array(record["world_from_scan"][1]["translation_mm"])
    )
    turn = np.rad2deg(np.linalg.norm(pose.rvec))
    assert abs(turn - 10.0) < EXACT_ROTATION_TOL_DEG
    merged = read_ply(out / "merged.ply")
    assert merged.count == 2 * len(surface)
    np.testing.assert_allclose(read_ply(out / "scan1.ply").points_mm, surface, atol=0.05)


def test_register_needs_two_inputs(tmp_path: Path) -> None:
    a = write_ply(tmp_path / "a.ply", np.random.default_rng(0).normal(size=(50, 3)))
    result = _run("cloud", "register", str(a), "--out", str(tmp_path / "r"))
    assert result.exit_code == 1 and "at least two" in result.output
