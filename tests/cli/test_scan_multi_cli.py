"""``lightscan scan --cameras 2`` and ``lightscan reconstruct SCAN_FOLDER`` on the small virtual rig."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from lightscan.cli.main import app

runner = CliRunner()

#: 320x256 cameras: a quick scan.
RIG_SCALE = "0.25"


def _run(*args: str):
    return runner.invoke(app, list(args), catch_exceptions=False)


@pytest.fixture(scope="module")
def multi_scan(tmp_path_factory) -> tuple[Path, str]:
    out = tmp_path_factory.mktemp("cli_multi") / "scan"
    result = _run("scan", "--scene", "sphere", "--cameras", "2", "--rig-scale", RIG_SCALE, "--out", str(out))
    assert result.exit_code == 0, result.output
    return out, result.output


def test_scan_prints_per_camera_and_fused_figures(multi_scan) -> None:
    out, text = multi_scan
    manifest = json.loads((out / "manifest.json").read_text())
    assert len(manifest["cameras"]) == 2
    n0, n1 = manifest["stats"]["points_per_camera"]
    fused = manifest["stats"]["valid_pixels"]
    assert fused == n0 + n1
    for label, count in (("camera 0", n0), ("camera 1", n1), ("all cameras", fused)):
        line = next(row for row in text.splitlines() if label in row and f"{count:,}" in row)
        assert "-" not in line.replace("│", " ").split()[-1]  # a truth error is printed
    assert f"{manifest['cameras'][1]['stats']['truth_rms_error_mm']:.4f}" in text
    assert "coverage gain" in text
    for i in (0, 1):
        assert (out / f"cam{i}" / "pointmap.npz").is_file()


def test_reconstruct_a_two_camera_scan_folder(multi_scan, tmp_path: Path) -> None:
    out, _ = multi_scan
    again = tmp_path / "again"
    result = _run("reconstruct", str(out), "--out", str(again))
    assert result.exit_code == 0, result.output
    a = json.loads((out / "manifest.json").read_text())["stats"]
    b = json.loads((again / "manifest.json").read_text())["stats"]
    assert b["points_per_camera"] == a["points_per_camera"]
    assert b["valid_pixels"] == a["valid_pixels"]


def test_frames_folder_still_needs_a_calibration(multi_scan, tmp_path: Path) -> None:
    out, _ = multi_scan
    result = _run("reconstruct", str(out / "cam1" / "captures"), "--out", str(tmp_path / "o"))
    assert result.exit_code != 0
    assert "--calibration" in result.output


def test_camera_count_is_checked(tmp_path: Path) -> None:
    result = _run("scan", "--cameras", "5", "--rig-scale", RIG_SCALE, "--out", str(tmp_path / "a"))
    assert result.exit_code == 2
    assert "--cameras" in result.output
    result = _run("scan", "--cameras", "2", "--projector", "preview", "--camera", "0", "--out", str(tmp_path / "b"))
    assert result.exit_code == 2
    assert "--cameras" in result.output
    assert not (tmp_path / "b").exists()
