"""Boards: object points, files, and detection on rendered images against the true feature pixels."""

from __future__ import annotations

import numpy as np
import pytest

from lightscan._core.errors import InputError
from lightscan.calibrate.boards import BOARD_KINDS, Board, BoardDetection, detect_board
from lightscan.geometry.pose import Pose
from lightscan.sim import Renderer, RenderSettings, Scene, scaled_rig_model
from lightscan.sim.board import BoardObject

#: Detection error allowed against the true pixels (px): corner/centre finders reach a few
#: hundredths of a pixel on a noisy 8-bit image; 0.15 px leaves room for the worst point.
MAX_DETECTION_ERROR_PX = 0.15
#: RMS detection error allowed (px).
MAX_DETECTION_RMS_PX = 0.06

BOARDS = {
    "checkerboard": Board("checkerboard", 9, 7, 12.0),
    "circles": Board("circles", 7, 6, 15.0),
    "asymmetric_circles": Board("asymmetric_circles", 4, 9, 10.0),
    "charuco": Board("charuco", 8, 6, 15.0, 11.0),
}


def test_object_points_layouts() -> None:
    cb = Board("checkerboard", 13, 9, 10.0)
    pts = cb.object_points()
    assert pts.shape == (117, 3)
    assert np.allclose(pts[1] - pts[0], [10, 0, 0]) and np.allclose(pts[13] - pts[0], [0, 10, 0])
    asym = Board("asymmetric_circles", 4, 11, 5.0).object_points()
    assert asym.shape == (44, 3)
    assert np.allclose(asym[4], [5.0, 5.0, 0.0])  # second row shifted by one pitch
    ch = Board("charuco", 5, 7, 40.0, 20.0)
    assert np.allclose(ch.object_points(), ch.aruco_board().getChessboardCorners())
    for b in BOARDS.values():
        assert b.object_points().shape == (b.n_points, 3)


@pytest.mark.parametrize("kind", BOARD_KINDS)
def test_board_dict_round_trip(kind: str) -> None:
    b = BOARDS[kind]
    assert Board.from_dict(b.to_dict()) == b


def test_board_validation() -> None:
    with pytest.raises(InputError, match=r"Board\.kind"):
        Board("hexagons", 3, 3, 1.0)  # type: ignore[arg-type]
    with pytest.raises(InputError, match=r"Board\.columns"):
        Board("checkerboard", 1, 3, 1.0)
    with pytest.raises(InputError, match=r"Board\.pitch_mm"):
        Board("checkerboard", 3, 3, -1.0)
    with pytest.raises(InputError, match="marker_mm"):
        Board("charuco", 5, 5, 10.0)
    with pytest.raises(InputError, match="marker_mm"):
        Board("checkerboard", 5, 5, 10.0, 5.0)
    with pytest.raises(InputError, match="dictionary"):
        Board("charuco", 5, 5, 10.0, 5.0, "DICT_NOPE")


@pytest.fixture(scope="module")
def rendered() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Each board, tilted, under a white projector image: (image, true feature pixels)."""
    rig = scaled_rig_model(0.5)
    cam = rig.cameras[0]
    out = {}
    white = np.full(rig.projector.size.shape, 255, np.uint8)
    for kind, board in BOARDS.items():
        x0, x1, y0, y1 = board.extent_mm()
        rot = Pose.from_rvec_tvec((0.35, -0.25, 0.1), (0, 0, 0)).rotation
        centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
        pose = Pose(rot, np.array([0.0, 0.0, 480.0]) - rot @ centre)
        scene = Scene((BoardObject(board, pose),))
        image = Renderer(scene, rig, 0, RenderSettings()).render(white, rng=3)
        truth = cam.project(pose.apply(board.object_points()))
        out[kind] = (image, truth)
    return out


@pytest.mark.parametrize("kind", BOARD_KINDS)
def test_detection_matches_truth(rendered, kind: str) -> None:
    image, truth = rendered[kind]
    det = detect_board(image, BOARDS[kind])
    assert det.found, det.reason
    err = det.image_points - truth[det.point_ids]
    if kind in ("checkerboard", "circles") and np.abs(err).max() > 1:  # numbered from the other end
        err = det.image_points[::-1] - truth[det.point_ids]
    rms = float(np.sqrt(np.mean(np.sum(err**2, axis=1))))
    print(f"{kind}: {det.n_points} points, detection RMS {rms:.4f} px, max {np.abs(err).max():.4f} px")
    assert det.n_points >= 0.8 * BOARDS[kind].n_points
    assert rms < MAX_DETECTION_RMS_PX
    assert np.abs(err).max() < MAX_DETECTION_ERROR_PX


def test_not_found_is_a_result(rendered) -> None:
    image, _ = rendered["checkerboard"]
    blank = detect_board(np.zeros((100, 120), np.uint8), BOARDS["checkerboard"])
    assert isinstance(blank, BoardDetection) and not blank.found and blank.reason
    assert blank.image_points.shape == (0, 2)
    wrong = detect_board(image, Board("checkerboard", 11, 8, 12.0))  # wrong size
    assert not wrong.found and "11x8" in wrong.reason
