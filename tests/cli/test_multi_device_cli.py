"""``lightscan scan --projector ... --camera A --camera B``: several real cameras from the command line.

The devices are the virtual rig's (the same threaded projector and cameras the device-path
tests use), handed to the command in place of opened displays and cameras.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from lightscan.calibrate.rig_file import RigCalibration, save_rig_calibration
from lightscan.cli.main import app
from lightscan.scan import hardware
from lightscan.scan.workflow import FUSED_CLOUD_NAME
from lightscan.sim.default_rig import make_virtual_rig, scaled_rig_model

runner = CliRunner()
RIG_SCALE = 0.125


@pytest.fixture()
def two_camera_devices(monkeypatch, tmp_path: Path):
    model = scaled_rig_model(RIG_SCALE, n_cameras=2)
    rig = make_virtual_rig("steps", model=model, rng=0)
    opened: list[str] = []

    def fake_camera(spec, **_options):
        opened.append(str(spec))
        return rig.cameras[int(str(spec).removeprefix("virtual:"))]

    monkeypatch.setattr(hardware, "open_projector", lambda spec, **_k: rig.projector)
    monkeypatch.setattr(hardware, "open_camera", fake_camera)
    calib = tmp_path / "rig.json"
    save_rig_calibration(calib, RigCalibration(model, source="virtual rig"))
    return calib, opened


def test_two_cameras_scan_from_the_cli(two_camera_devices, tmp_path: Path) -> None:
    calib, opened = two_camera_devices
    out = tmp_path / "scan"
    args = ["scan", "--projector", "0", "--camera", "virtual:0", "--camera", "virtual:1"]
    args += ["--calibration", str(calib), "--sync", "direct", "--codec", "gray", "--out", str(out)]
    result = runner.invoke(app, args, catch_exceptions=False)
    assert result.exit_code == 0, result.output
    assert opened == ["virtual:0", "virtual:1"]  # in the order given, camera i = calibration camera i
    manifest = json.loads((out / "manifest.json").read_text())
    assert len(manifest["cameras"]) == 2
    for i in (0, 1):
        assert (out / f"cam{i}" / "pointmap.npz").is_file()
    assert (out / FUSED_CLOUD_NAME).is_file()
    n0, n1 = manifest["stats"]["points_per_camera"]
    assert n0 > 0 and n1 > 0
    text = result.output
    assert "cameras virtual:0, virtual:1" in text
    fused = manifest["stats"]["fusion"]["n_points"]
    rows = text.splitlines()
    assert any("all cameras" in row and f"{n0 + n1:,}" in row for row in rows)
    assert any("fused" in row and f"{fused:,}" in row for row in rows)
    assert "cloud_fused.ply, merged by uncertainty" in " ".join(text.split())
    assert fused < n0 + n1  # the overlap's duplicates are gone


def test_one_camera_scans_calibration_camera_0_alone(two_camera_devices, tmp_path: Path) -> None:
    calib, opened = two_camera_devices
    out = tmp_path / "one"
    args = ["scan", "--projector", "0", "--camera", "virtual:0", "--calibration", str(calib)]
    args += ["--sync", "direct", "--codec", "gray", "--out", str(out)]
    result = runner.invoke(app, args, catch_exceptions=False)
    assert result.exit_code == 0, result.output
    assert opened == ["virtual:0"]
    manifest = json.loads((out / "manifest.json").read_text())
    assert len(manifest["cameras"]) == 1
    assert not (out / FUSED_CLOUD_NAME).exists()
    assert "per camera" not in result.output


def test_virtual_camera_count_with_real_cameras_refused(tmp_path: Path) -> None:
    args = [
        "scan",
        "--cameras",
        "2",
        "--projector",
        "0",
        "--camera",
        "a",
        "--camera",
        "b",
        "--out",
        str(tmp_path / "x"),
    ]
    result = runner.invoke(app, args, catch_exceptions=False)
    assert result.exit_code == 2
    assert "--camera" in result.output
    assert not (tmp_path / "x").exists()
