"""``lightscan cloud clean`` on a real scan cloud: fewer points, same surface, no overwrite without asking."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from lightscan.cli.main import app
from lightscan.cloud.io import read_ply, write_ply

runner = CliRunner()


def _run(*args: str):
    return runner.invoke(app, list(args), catch_exceptions=False)


def test_clean_a_cloud(tmp_path: Path) -> None:
    g = np.arange(0, 30, 0.2)
    x, y = np.meshgrid(g, g)
    surface = np.stack([x.ravel(), y.ravel(), 500 + 0.01 * x.ravel()], axis=1)
    strays = surface[:25] + np.array([0.0, 0.0, 8.0])
    src = write_ply(tmp_path / "in.ply", np.concatenate([surface, strays]), comments=["frame world"])
    out = tmp_path / "out.ply"
    result = _run("cloud", "clean", str(src), "--out", str(out), "--voxel-mm", "1.0", "--outliers-std", "2")
    assert result.exit_code == 0, result.output
    assert "output points" in result.output
    cleaned = read_ply(out)
    assert cleaned.frame == "world"
    assert 0.9 * 30 * 30 <= cleaned.count <= 1.1 * 31 * 31  # one point per 1 mm voxel of the 30 x 30 mm patch
    assert np.abs(cleaned.points_mm[:, 2] - (500 + 0.01 * cleaned.points_mm[:, 0])).max() < 0.05  # strays gone
    before = out.read_bytes()
    again = _run("cloud", "clean", str(src), "--out", str(out), "--voxel-mm", "2.0")
    assert again.exit_code == 1 and "exists" in again.output and out.read_bytes() == before
    same = _run("cloud", "clean", str(src), "--out", str(src), "--voxel-mm", "2.0")
    assert same.exit_code == 1 and "input itself" in same.output
    neither = _run("cloud", "clean", str(src), "--out", str(tmp_path / "n.ply"))
    assert neither.exit_code == 1 and "neither" in neither.output and not (tmp_path / "n.ply").exists()
    missing = _run("cloud", "clean", str(tmp_path / "nope.ply"), "--out", str(tmp_path / "m.ply"), "--voxel-mm", "1")
    assert missing.exit_code == 1 and "nope.ply" in missing.output and "Traceback" not in missing.output
