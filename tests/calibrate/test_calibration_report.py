"""Calibration reports: the document names parameters, errors and the views not used; the plots are PNGs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lightscan._core.boards import Board
from lightscan._core.errors import InputError, OutputExistsError
from lightscan._core.types import ImageSize
from lightscan.calibrate.camera import BoardView, calibrate_camera
from lightscan.calibrate.projector import ProjectorView, calibrate_projector_camera
from lightscan.calibrate.report import PLOT_NAMES, coverage_fraction, report_sections, write_calibration_report
from lightscan.geometry.pose import Pose
from lightscan.sim import scaled_rig_model
from lightscan.sim.board import random_board_poses

BOARD = Board("checkerboard", 9, 7, 12.0)
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def stereo():
    rig = scaled_rig_model(0.5)
    gen = np.random.default_rng(0)
    obj = BOARD.object_points()
    views = []
    for k, pose in enumerate(random_board_poses(rig, BOARD, 6, rng=1)):
        pts = pose.apply(obj)
        uv = rig.cameras[0].project(pts) + gen.normal(0, 0.03, (len(obj), 2))
        pp = rig.projector.project(rig.proj_from_world.apply(pts)) + gen.normal(0, 0.03, (len(obj), 2))
        if k == 5:
            uv[:] = np.nan  # a view whose board was lost
        views.append(ProjectorView(f"seq{k}", obj, uv, pp))
    return calibrate_projector_camera(views, rig.cameras[0].size, rig.projector.size)


def test_markdown_report(stereo, tmp_path: Path) -> None:
    path = write_calibration_report(
        tmp_path / "r", stereo, board_text=BOARD.describe(), not_used={"seq9": "board not found"}, extra={"x": 1.5}
    )
    text = path.read_text()
    assert path.name == "report.md"
    for needle in ("seq9", "board not found", "seq5", "only 0 board points", "fx", "baseline (mm)", "| x | 1.5 |"):
        assert needle in text, needle
    assert f"{stereo.camera_rms_px:.4f}" in text and f"{stereo.projector_rms_px:.4f}" in text
    for name in PLOT_NAMES:
        assert (tmp_path / "r" / name).read_bytes()[:8] == PNG_SIGNATURE
        assert f"]({name})" in text
    with pytest.raises(OutputExistsError):
        write_calibration_report(tmp_path / "r", stereo)
    write_calibration_report(tmp_path / "r", stereo, overwrite=True)


def test_html_report_and_camera_only(stereo, tmp_path: Path) -> None:
    path = write_calibration_report(tmp_path / "h", stereo, fmt="html", title="T <1>")
    text = path.read_text()
    assert text.startswith("<!DOCTYPE html>") and "T &lt;1&gt;" in text and '<img src="residuals.png"' in text
    cam = calibrate_camera(
        [BoardView(f"v{i}", BOARD.object_points(), p) for i, p in enumerate(stereo.camera_points)], ImageSize(640, 512)
    )
    sections = report_sections(cam)
    assert [s.name for s in sections] == ["camera"]
    assert 0 < coverage_fraction(sections[0]) <= 1
    assert write_calibration_report(tmp_path / "c", cam).exists()
    with pytest.raises(InputError, match="result"):
        write_calibration_report(tmp_path / "x", Pose.identity())
    with pytest.raises(InputError, match="fmt"):
        write_calibration_report(tmp_path / "y", cam, fmt="pdf")  # type: ignore[arg-type]
