"""``lightscan calibrate`` on a local typer app: folders on disk (SLStudio layout) and the virtual rig."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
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
N_VIEWS = 5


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
    """SLStudio-style sequences of the virtual rig (3-step phase, 16 periods + cue, columns then rows)."""
    rig = scaled_rig_model(0.25)
    codec = slstudio_calibration_codec(rig.projector.size)
    poses = random_board_poses(rig, BOARD, N_VIEWS, rng=7)
    cs = render_calibration_captures(rig, BOARD, poses, codec, rng=8)
    root = tmp_path_factory.mktemp("calib")
    for k, v in enumerate(cs.views):
        write_image_stack(root / f"calseq{k + 1}", v.stacks[0], prefix="frameSeq_")
    return root


def _run(app: typer.Typer, args: list[str]):
    return CliRunner().invoke(app, args)


def test_rig_from_folder(app, folder: Path, tmp_path: Path) -> None:
    out = tmp_path / "rig"
    res = _run(app, ["calibrate", "rig", str(folder), "--projector-size", "320x200", "--out", str(out), *BOARD_ARGS])
    assert res.exit_code == 0, res.output
    assert "projector RMS" in res.output and (out / "rig.json").exists() and (out / "report.md").exists()
    doc = json.loads((out / "rig.json").read_text())
    assert doc["format"] == "lightscan-rig" and doc["rig"]["projector"]["size"] == {"width": 320, "height": 200}
    # the projector command writes the same rig file
    res = _run(app, ["calibrate", "projector", str(folder), "--projector-size", "320x200", "--out", str(tmp_path / "p"),
                     *BOARD_ARGS, "--refine", "separate", "--report-format", "html"])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert (tmp_path / "p" / "report.html").exists()


def test_camera_from_folder(app, folder: Path, tmp_path: Path) -> None:
    res = _run(app, ["calibrate", "camera", str(folder), "--out", str(tmp_path / "c"), *BOARD_ARGS])
    assert res.exit_code == 0, res.output
    doc = json.loads((tmp_path / "c" / "camera.json").read_text())
    assert doc["format"] == "lightscan-camera" and len(doc["views"]) == N_VIEWS


def _one_line_error(res, needle: str) -> None:
    assert res.exit_code == 1
    assert needle in res.output
    assert "Traceback" not in res.output


def test_board_of_the_wrong_size(app, folder: Path, tmp_path: Path) -> None:
    res = _run(app, ["calibrate", "rig", str(folder), "--projector-size", "320x200", "--out", str(tmp_path / "x"),
                     "--columns", "10", "--rows", "7", "--pitch-mm", "12"])  # fmt: skip
    _one_line_error(res, "board not found in any of the 5 views")
    res = _run(app, ["calibrate", "camera", str(folder), "--out", str(tmp_path / "y"), "--columns", "0"])
    _one_line_error(res, "Board.columns")


def test_too_few_views(app, folder: Path, tmp_path: Path) -> None:
    res = _run(app, ["calibrate", "rig", str(folder), "--projector-size", "320x200", "--out", str(tmp_path / "x"),
                     *BOARD_ARGS, "--min-views", "6"])  # fmt: skip
    _one_line_error(res, "too few views")


def test_mixed_image_sizes(app, folder: Path, tmp_path: Path) -> None:
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    for d in sorted(folder.iterdir()):
        (mixed / d.name).symlink_to(d)
    write_image_stack(mixed / "calseq9", np.zeros((12, 100, 120), np.uint8), prefix="frameSeq_")
    res = _run(app, ["calibrate", "rig", str(mixed), "--projector-size", "320x200", "--out", str(tmp_path / "x"),
                     *BOARD_ARGS])  # fmt: skip
    _one_line_error(res, "mixed image sizes: calseq9 is 120x100 px")


def test_missing_folder_and_bad_size(app, tmp_path: Path) -> None:
    res = _run(app, ["calibrate", "rig", str(tmp_path / "nope"), "--out", str(tmp_path / "x")])
    _one_line_error(res, "does not exist")
    res = _run(app, ["calibrate", "rig", str(tmp_path), "--projector-size", "big"])
    assert res.exit_code != 0 and "WIDTHxHEIGHT" in res.output


def test_virtual_rig(app, tmp_path: Path) -> None:
    res = _run(app, ["calibrate", "virtual", "--out", str(tmp_path / "v"), "--views", "5", "--scale", "0.25"])
    assert res.exit_code == 0, res.output
    assert "camera fx rel error" in res.output and (tmp_path / "v" / "rig.json").exists()


def test_help_lists_the_commands(app) -> None:
    res = _run(app, ["calibrate", "--help"])
    assert res.exit_code == 0
    for name in ("camera", "projector", "rig", "virtual"):
        assert name in res.output
