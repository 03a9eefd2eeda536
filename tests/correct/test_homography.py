"""Homographies from board correspondences: exact with four points, least squares with more, failures refused."""

from __future__ import annotations

import numpy as np
import pytest

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.sensor_boards import SensorBoard
from lightscan._core.types import ImageSize
from lightscan.correct.homography import BoardHomography, apply_homography, fit_homography, homographies_from_detection
from lightscan.correct.model import BoardDetection, DetectionResult

#: cv2.findHomography's solve of an exact 4-point set, over a few hundred px (px; ~1e-5 seen)
EXACT_PX = 1e-4
#: Gray code with 8 frames per axis on a 1024 px projector: stripes of 4 px, decoded at their centre (+-2 px)
STRIPE_HALF_PX = 2.0

TRUE_H = np.array([[2.1, 0.3, 150.0], [-0.2, 1.9, 120.0], [2e-4, -3e-4, 1.0]])


def _board_points(k_side: int = 2) -> np.ndarray:
    xs = np.linspace(0.0, 200.0, k_side)
    ys = np.linspace(0.0, 150.0, k_side)
    return np.array([[x, y] for y in ys for x in xs])


def test_four_points_are_exact_and_residual_zero() -> None:
    board = np.array([[0.0, 0.0], [200.0, 0.0], [200.0, 150.0], [0.0, 150.0]])
    proj = apply_homography(TRUE_H, board)
    h = fit_homography(board, proj, board_id=3)
    assert np.allclose(h.board_to_projector(board), proj, atol=EXACT_PX)
    assert h.rms_px < EXACT_PX and h.n_points == 4
    assert h.region_mm == (0.0, 0.0, 200.0, 150.0)
    assert np.allclose(h.corners_px(), proj, atol=EXACT_PX)
    assert np.allclose(h.projector_to_board(proj), board, atol=EXACT_PX)


def test_least_squares_residual_with_more_points() -> None:
    rng = np.random.default_rng(5)
    board = _board_points(4)  # 16 points
    proj = apply_homography(TRUE_H, board)
    noisy = proj + rng.uniform(-STRIPE_HALF_PX, STRIPE_HALF_PX, proj.shape)
    h = fit_homography(board, noisy, board_id=1)
    residual = np.linalg.norm(h.board_to_projector(board) - noisy, axis=1)
    assert h.n_points == 16
    assert h.rms_px == pytest.approx(np.sqrt(np.mean(residual**2)), rel=1e-9)
    assert h.max_px == pytest.approx(residual.max(), rel=1e-9)
    # least squares averages the quantization: the fit is closer to the truth than the points are
    fit_err = np.linalg.norm(h.board_to_projector(board) - proj, axis=1)
    assert np.sqrt(np.mean(fit_err**2)) < np.sqrt(np.mean(np.sum((noisy - proj) ** 2, axis=1)))
    assert 0 < h.rms_px < 2 * STRIPE_HALF_PX


def test_bad_points_are_left_out_and_too_few_refused() -> None:
    board = _board_points(3)  # 9 points
    proj = apply_homography(TRUE_H, board)
    proj[4] = [5000.0, -300.0]  # a wrong reading, flagged as not ok
    ok = np.ones(9, bool)
    ok[4] = False
    h = fit_homography(board, proj, ok, board_id=2)
    assert h.n_points == 8 and h.rms_px < EXACT_PX
    nan = proj.copy()
    nan[:6] = np.nan
    with pytest.raises(InputError, match="at least 4 good"):
        fit_homography(board, nan, board_id=2)
    with pytest.raises(InputError, match="collinear"):
        line = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])
        fit_homography(line, line * 2, board_id=2)
    with pytest.raises(ShapeError, match="proj_px"):
        fit_homography(board, proj[:3], board_id=2)
    with pytest.raises(ShapeError, match="ok"):
        fit_homography(board, proj, np.ones(3, bool), board_id=2)


def test_round_trip_dict() -> None:
    board = _board_points(2)
    h = fit_homography(board, apply_homography(TRUE_H, board), board_id=7, region_mm=(-5.0, -5.0, 205.0, 155.0))
    back = BoardHomography.from_dict(h.to_dict())
    assert np.array_equal(back.proj_from_board, h.proj_from_board)
    assert back.region_mm == h.region_mm and back.board_id == 7 and back.rms_px == h.rms_px
    with pytest.raises(InputError, match="region_mm"):
        BoardHomography.from_dict({**h.to_dict(), "region_mm": [0, 0, -1, 5]})
    with pytest.raises(InputError, match="missing key"):
        BoardHomography.from_dict({"board_id": 1})


def test_failed_boards_get_no_homography() -> None:
    good = SensorBoard(0, 200.0, 150.0)
    bad = SensorBoard(1, 120.0, 90.0)
    proj_good = apply_homography(TRUE_H, good.sensors_mm)
    proj_bad = apply_homography(TRUE_H, bad.sensors_mm)
    proj_bad[2] = np.nan
    ok_bad = np.array([True, True, False, True])
    detection = DetectionResult(
        boards=(
            BoardDetection(0, good.sensors_mm, proj_good, np.ones(4, bool), "ok", None),
            BoardDetection(1, bad.sensors_mm, proj_bad, ok_bad, "failed", "sensor 2: in shadow"),
        ),
        projector_size=ImageSize(1024, 768),
        n_frames=34,
        duration_s_at_60hz=0.6,
    )
    homs = homographies_from_detection(detection)
    assert [h.board_id for h in homs] == [0]
    assert homs[0].region_mm == (5.0, 5.0, 195.0, 145.0)  # spanned by the corner sensors
    full = homographies_from_detection(detection, [good, bad])
    assert full[0].region_mm == (0.0, 0.0, 200.0, 150.0)
    assert np.allclose(full[0].corners_px(), apply_homography(TRUE_H, full[0].corners_mm()), atol=1e-6)
    with pytest.raises(InputError, match="description of board 0"):
        homographies_from_detection(detection, [bad])


@pytest.mark.parametrize(
    ("module", "names"),
    [
        ("lightscan.correct.homography", {"BoardHomography", "fit_homography", "homographies_from_detection"}),
        ("lightscan.correct.warp", {"FrameWarper", "prewarp", "board_view", "corner_misplacement_mm"}),
        ("lightscan.correct.camera_detect", {"detect_boards_camera", "MarkerLayout", "MarkerBoardObject"}),
        ("lightscan.correct.live", {"LiveCorrector", "VirtualDetector", "default_virtual_boards", "warp_file"}),
    ],
)
def test_public_names_stay(module: str, names: set[str]) -> None:
    import importlib

    mod = importlib.import_module(module)
    assert names <= set(mod.__all__)
    assert all(hasattr(mod, name) for name in mod.__all__)
