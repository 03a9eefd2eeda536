"""``lightscan photometric calibrate | measure | live`` on the virtual LED rig."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from lightscan.cli.main import app

runner = CliRunner()

#: The improved algorithm's object height on the virtual rig at 800x600 (Table 5.3's 16 mm / 4).
OBJECT_TOLERANCE_MM = 4.0


def _run(*args: str):
    return runner.invoke(app, list(args), catch_exceptions=False)


@pytest.fixture(scope="module")
def cal_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("led") / "cal"
    result = _run("photometric", "calibrate", str(out), "--size", "800x600")
    assert result.exit_code == 0, result.output
    assert "slope curve" in result.output
    return out


def test_calibrate_writes_the_folder_and_refuses_to_overwrite(cal_dir: Path) -> None:
    assert {p.name for p in cal_dir.iterdir()} >= {"calibration.json", "normalization.npz", "led_rig.json"}
    result = _run("photometric", "calibrate", str(cal_dir))
    assert result.exit_code == 1 and "error" in result.output and "Traceback" not in result.output


def test_measure_block(cal_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "m"
    result = _run("photometric", "measure", str(cal_dir), "--out", str(out), "--scene", "block")
    assert result.exit_code == 0, result.output
    summary = json.loads((out / "summary.json").read_text())
    assert abs(summary["object_height_mm"] - summary["object_real_mm"]) < OBJECT_TOLERANCE_MM
    with np.load(out / "height.npz") as z:
        assert z["height_mm"].shape == (600, 800)
    assert (out / "level_map.png").stat().st_size > 0 and (out / "height_mesh.ply").stat().st_size > 0
    again = _run("photometric", "measure", str(cal_dir), "--out", str(out))
    assert again.exit_code == 1


def test_measure_rowwise_and_bad_input(cal_dir: Path, tmp_path: Path) -> None:
    result = _run("photometric", "measure", str(cal_dir), "--out", str(tmp_path / "t"), "--algorithm", "rowwise",
                  "--scene", "gutter")  # fmt: skip
    assert result.exit_code == 0, result.output
    bad = _run("photometric", "measure", str(cal_dir), "--out", str(tmp_path / "b"), "--algorithm", "magic")
    assert bad.exit_code == 1 and "algorithm" in bad.output
    missing = _run("photometric", "measure", str(tmp_path / "nope"), "--out", str(tmp_path / "c"))
    assert missing.exit_code == 1 and "calibration.json" in missing.output


def test_live_reports_frames(cal_dir: Path, tmp_path: Path) -> None:
    rep = tmp_path / "live.json"
    result = _run("photometric", "live", str(cal_dir), "--frames", "12", "--scenes", "flat,block", "--report", str(rep))
    assert result.exit_code == 0, result.output
    data = json.loads(rep.read_text())
    assert data["frames_in"] == 12
    assert data["frames_measured"] + data["frames_dropped"] == 12
    assert "platform speed" in result.output


class _VirtualCamera:
    """A camera double for ``live --camera``: virtual LED frames, one every ``period`` s."""

    def __init__(self, frames: list[np.ndarray], period: float) -> None:
        from lightscan._core.types import ImageSize

        self.frames = frames
        self.period = period
        self.size = ImageSize(frames[0].shape[1], frames[0].shape[0])
        self.refused = ("auto_exposure",)
        self.grabs = 0
        self.closed = False

    def grab(self) -> np.ndarray:
        import time

        time.sleep(self.period)
        self.grabs += 1
        return self.frames[self.grabs % len(self.frames)]

    def close(self) -> None:
        self.closed = True


#: The double's frame period (s).
CAMERA_PERIOD_S = 0.03


def test_live_camera_in_real_time(cal_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from lightscan.photometric.virtual import virtual_frame
    from lightscan.scan import hardware
    from lightscan.sim.led_rig import LedRig

    rig = LedRig.from_dict(json.loads((cal_dir / "led_rig.json").read_text()))
    cam = _VirtualCamera([virtual_frame(rig, "block", rng=k) for k in range(2)], CAMERA_PERIOD_S)
    opened: list[str] = []

    def fake_open(spec: str, **options: object) -> _VirtualCamera:
        opened.append(spec)
        return cam

    monkeypatch.setattr(hardware, "open_camera", fake_open)
    rep = tmp_path / "cam.json"
    result = _run("photometric", "live", str(cal_dir), "--camera", "0", "--frames", "8", "--report", str(rep))
    assert result.exit_code == 0, result.output
    assert opened == ["0"] and cam.closed
    assert "auto exposure" in result.output  # the driver refused it: said so
    data = json.loads(rep.read_text())
    assert data["frames_in"] == 8 and data["interrupted"] is False
    assert data["frames_measured"] >= 1
    assert data["frames_measured"] + data["frames_dropped"] == 8
    again = _run("photometric", "live", str(cal_dir), "--camera", "0", "--frames", "2", "--report", str(rep))
    assert again.exit_code == 1 and "exists" in again.output and opened == ["0"]  # refused before opening


def test_live_camera_errors(cal_dir: Path) -> None:
    missing = _run("photometric", "live", str(cal_dir), "--camera", "7", "--frames", "2")
    assert missing.exit_code == 1 and "Traceback" not in missing.output
    assert "camera" in missing.output and len(missing.output.strip().splitlines()) == 1
    both = _run("photometric", "live", str(cal_dir), "--camera", "0", "--video", "x.mp4")
    assert both.exit_code == 1 and "--camera" in both.output
    seconds = _run("photometric", "live", str(cal_dir), "--seconds", "1")
    assert seconds.exit_code == 1 and "seconds" in seconds.output
