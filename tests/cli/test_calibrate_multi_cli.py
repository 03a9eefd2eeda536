"""``lightscan calibrate virtual --cameras 2`` and ``lightscan calibrate rig`` on a cam0/cam1 folder."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from lightscan._core.boards import Board
from lightscan._core.images import write_image_stack
from lightscan.calibrate.workflow import slstudio_calibration_codec
from lightscan.cli import calibrate_cmd
from lightscan.sim import scaled_rig_model
from lightscan.sim.board import random_board_poses, render_calibration_captures

BOARD = Board("checkerboard", 9, 7, 12.0)
BOARD_ARGS = ["--columns", "9", "--rows", "7", "--pitch-mm", "12"]
N_VIEWS = 6
PROJECTOR_ARGS = ["--projector-size", "320x200"]


@pytest.fixture(scope="module")
def app() -> typer.Typer:
    app = typer.Typer()
    calibrate_cmd.register(app)

    @app.command()
    def other() -> None:  # a second command keeps "calibrate" a sub-command group
        pass

    return app


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    """SLStudio-style sequences of the virtual 2-camera rig in cam0/ and cam1/."""
    rig = scaled_rig_model(0.25, n_cameras=2)
    codec = slstudio_calibration_codec(rig.projector.size)
    poses = random_board_poses(rig, BOARD, N_VIEWS, rng=3)
    cs = render_calibration_captures(rig, BOARD, poses, codec, rng=4)
    root = tmp_path_factory.mktemp("calib2")
    for k, v in enumerate(cs.views):
        for i, stack in enumerate(v.stacks):
            write_image_stack(root / f"cam{i}" / f"calseq{k + 1}", stack, prefix="frameSeq_")
    return root


def _run(app: typer.Typer, args: list[str]):
    return CliRunner().invoke(app, args)


def _one_line_error(res, needle: str) -> None:
    assert res.exit_code == 1, res.output
    assert needle in res.output
    assert "Traceback" not in res.output


def test_rig_from_cam_folders(app, folder: Path, tmp_path: Path) -> None:
    out = tmp_path / "rig"
    res = _run(app, ["calibrate", "rig", str(folder), *PROJECTOR_ARGS, "--out", str(out), *BOARD_ARGS])
    assert res.exit_code == 0, res.output
    for needle in ("multi-camera rig calibration", "camera 0", "camera 1", "projector", "RMS (px)", "stereo RMS"):
        assert needle in res.output
    doc = json.loads((out / "rig.json").read_text())
    assert len(doc["rig"]["cameras"]) == 2 and len(doc["errors"]["camera_rms_px"]) == 2
    assert doc["rig"]["cameras"][0]["cam_from_world"]["translation_mm"] == pytest.approx([0, 0, 0], abs=1e-12)
    assert "camera 1" in (out / "report.md").read_text()
    # existing outputs are kept unless --overwrite
    again = ["calibrate", "rig", str(folder), *PROJECTOR_ARGS, "--out", str(out), *BOARD_ARGS]
    _one_line_error(_run(app, again), "not empty")
    res = _run(app, [*again, "--overwrite", "--cameras", "2"])
    assert res.exit_code == 0, res.output


def test_rig_layout_errors(app, folder: Path, tmp_path: Path) -> None:
    res = _run(app, ["calibrate", "rig", str(folder), *PROJECTOR_ARGS, "--out", str(tmp_path / "x"), *BOARD_ARGS,
                     "--cameras", "3"])  # fmt: skip
    _one_line_error(res, "cam2 is missing")
    apart = tmp_path / "apart"
    (apart / "cam0").mkdir(parents=True)
    (apart / "cam1").mkdir()
    (apart / "cam0" / "calseq1").symlink_to(folder / "cam0" / "calseq1")
    (apart / "cam1" / "pose1").symlink_to(folder / "cam1" / "calseq1")
    res = _run(app, ["calibrate", "rig", str(apart), *PROJECTOR_ARGS, "--out", str(tmp_path / "y"), *BOARD_ARGS])
    _one_line_error(res, "the cameras share no sequence")
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


def test_virtual_two_cameras(app, tmp_path: Path) -> None:
    out = tmp_path / "v"
    res = _run(app, ["calibrate", "virtual", "--cameras", "2", "--out", str(out), "--views", "6", "--scale", "0.25"])
    assert res.exit_code == 0, res.output
    for needle in ("virtual 2-camera rig calibration", "camera 1", "errors against the true rig", "rot. (deg)"):
        assert needle in res.output
    doc = json.loads((out / "rig.json").read_text())
    assert len(doc["rig"]["cameras"]) == 2
    assert "Errors against the true rig" in (out / "report.md").read_text()
    res = _run(app, ["calibrate", "virtual", "--cameras", "5"])
    assert res.exit_code != 0 and "Traceback" not in res.output
