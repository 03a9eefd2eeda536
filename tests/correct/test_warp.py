"""Pre-warped frames: content lands on the virtual boards where it should; failed boards stay dark."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.sensor_boards import SensorBoard
from lightscan._core.types import ImageSize
from lightscan.correct.homography import BoardHomography, fit_homography
from lightscan.correct.warp import (
    FrameWarper,
    board_view,
    content_region,
    corner_misplacement_mm,
    measure_corners,
    prewarp,
)
from lightscan.geometry.pose import Pose
from lightscan.sim import default_rig_model

PROJECTOR = ImageSize(1024, 768)  # the paper's XGA projector
MODEL = default_rig_model(camera_size=ImageSize(320, 256), projector_size=PROJECTOR)
#: the issue's target for the pre-warped image re-rendered on the board (mean corner misplacement, mm)
TARGET_MEAN_MM = 1.0
#: Gray code, 8 frames per axis on 1024 px: 4 px stripes decoded at their centre
STRIPE_PX = 4
#: texel of the re-rendered board view (mm); corner fits are good to a fraction of it
VIEW_MM = 0.2
#: fixed-point remap (1/32 px) against cv2.warpPerspective's own: grey levels of a smooth image (DN)
REMAP_VS_WARP_DN = 3


def board_pose(centre_mm: tuple[float, float, float], tilt_deg: float, board: SensorBoard) -> Pose:
    """Board facing the rig, turned by ``tilt_deg`` about the vertical and 10 degrees about the horizontal."""
    rot, _ = cv2.Rodrigues(np.radians([10.0, tilt_deg, 0.0]))
    t = np.asarray(centre_mm) - rot @ np.array([board.width_mm / 2, board.height_mm / 2, 0.0])
    return Pose(rot, t)


def true_projector_px(pose: Pose, points_mm: np.ndarray) -> np.ndarray:
    """Where board points are in the projector image (true model, distortion included)."""
    pts = np.column_stack([points_mm, np.zeros(len(points_mm))])
    return MODEL.projector.project(MODEL.proj_from_world.apply(pose.apply(pts)))


def gray_quantized(px: np.ndarray) -> np.ndarray:
    """What 8 Gray-code frames per axis decode: the centre of the 4 px stripe holding the pixel."""
    return np.floor(np.round(px) / STRIPE_PX) * STRIPE_PX + (STRIPE_PX - 1) / 2


def homography_of(board: SensorBoard, pose: Pose, quantize: bool) -> BoardHomography:
    px = true_projector_px(pose, board.sensors_mm)
    if quantize:
        px = gray_quantized(px)
    return fit_homography(
        board.sensors_mm, px, board_id=board.board_id, region_mm=(0.0, 0.0, board.width_mm, board.height_mm)
    )


def intended_corners(h: BoardHomography, source: ImageSize) -> np.ndarray:
    x0, y0, x1, y1 = content_region(h.region_mm, source, "letterbox")
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])


@pytest.mark.parametrize(
    ("tilt_deg", "quantize"), [(0.0, False), (45.0, False), (60.0, False), (0.0, True), (30.0, True)]
)
def test_prewarped_image_lands_on_the_board(tilt_deg: float, quantize: bool) -> None:
    board = SensorBoard(0, 160.0, 120.0)
    pose = board_pose((60.0, 0.0, 520.0), tilt_deg, board)
    h = homography_of(board, pose, quantize)
    source = ImageSize(640, 400)  # wider than the board: letterboxed top and bottom
    frame = prewarp(np.full(source.shape, 255, np.uint8), [h], PROJECTOR)
    err = corner_misplacement_mm(frame, MODEL, pose, intended_corners(h, source), mm_per_px=VIEW_MM)
    print(f"tilt {tilt_deg:.0f} deg, {'Gray-quantized' if quantize else 'true'} corners: mean {err.mean():.3f} mm")
    assert err.mean() < TARGET_MEAN_MM
    if not quantize:  # exact correspondences: only the projector's lens distortion and the view's texels remain
        assert err.max() < 0.5 * TARGET_MEAN_MM


def test_two_boards_each_with_its_own_content_and_failed_board_dark() -> None:
    a, b = SensorBoard(0, 160.0, 120.0), SensorBoard(1, 100.0, 100.0)
    pose_a = board_pose((-20.0, -10.0, 520.0), 20.0, a)
    pose_b = board_pose((130.0, 20.0, 480.0), -35.0, b)
    ha, hb = homography_of(a, pose_a, False), homography_of(b, pose_b, False)
    img_a = np.full((300, 400), 200, np.uint8)
    img_b = np.full((100, 100), 90, np.uint8)
    frame = prewarp({0: img_a, 1: img_b}, [ha, hb], PROJECTOR)
    centre_a = ha.board_to_projector(np.array([[80.0, 60.0]]))[0].round().astype(int)
    centre_b = hb.board_to_projector(np.array([[50.0, 50.0]]))[0].round().astype(int)
    assert frame[centre_a[1], centre_a[0]] == 200 and frame[centre_b[1], centre_b[0]] == 90
    view_b = board_view(frame, MODEL, pose_b, (0.0, 0.0, 100.0, 100.0), mm_per_px=0.5)
    assert np.median(view_b) == pytest.approx(90, abs=1)

    # board b failed: only a is warped, and nothing lands on b
    only_a = prewarp(img_a, [ha], PROJECTOR)
    assert only_a[centre_b[1], centre_b[0]] == 0
    view_b = board_view(only_a, MODEL, pose_b, (0.0, 0.0, 100.0, 100.0), mm_per_px=0.5)
    assert view_b.max() == 0
    lit = only_a > 0
    assert lit.mean() < 0.2  # the rest of the frame is black


def test_remap_tables_match_warp_perspective() -> None:
    board = SensorBoard(0, 160.0, 120.0)
    pose = board_pose((40.0, 0.0, 500.0), 30.0, board)
    h = homography_of(board, pose, False)
    yy, xx = np.mgrid[0:480, 0:640]
    smooth = (127 + 100 * np.sin(xx / 23.0) * np.cos(yy / 17.0)).astype(np.uint8)
    source = ImageSize(640, 480)
    warper = FrameWarper([h], PROJECTOR, source)
    frame = warper.warp(np.dstack([smooth] * 3))
    ref = cv2.warpPerspective(
        smooth,
        np.linalg.inv(warper.boards[0].source_from_proj),
        (PROJECTOR.width, PROJECTOR.height),
        flags=cv2.INTER_LINEAR,
    )
    inside = cv2.erode((frame[:, :, 0] > 0).astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    assert inside.sum() > 10_000
    diff = np.abs(frame[:, :, 0].astype(int) - ref.astype(int))[inside]
    assert diff.max() <= REMAP_VS_WARP_DN
    assert np.array_equal(frame[:, :, 0], frame[:, :, 2])
    # the frame buffer is reused and cleared: a second, darker frame leaves nothing of the first
    again = warper.warp(np.zeros((480, 640, 3), np.uint8))
    assert again is frame and again.max() == 0


def test_stretch_fills_the_region_and_letterbox_keeps_aspect() -> None:
    region = (0.0, 0.0, 200.0, 100.0)
    assert content_region(region, ImageSize(100, 100), "stretch") == region
    assert content_region(region, ImageSize(100, 100), "letterbox") == (50.0, 0.0, 150.0, 100.0)
    assert content_region(region, ImageSize(400, 100), "letterbox") == (0.0, 25.0, 200.0, 75.0)


def test_measure_corners_of_a_known_quadrilateral() -> None:
    view = np.zeros((200, 300), np.float32)
    quad = np.array([[40.0, 30.0], [250.0, 45.0], [240.0, 170.0], [55.0, 160.0]])
    # supersampled polygon: the edge is where half of a texel is covered
    big = np.zeros((2000, 3000), np.uint8)
    cv2.fillPoly(big, [np.round((quad + 0.5) * 10 - 0.5).astype(np.int32)], 255)
    view = cv2.resize(big.astype(np.float32), (300, 200), interpolation=cv2.INTER_AREA)
    found = measure_corners(view)
    assert np.abs(found - quad).max() < 0.3  # px


def test_bad_inputs() -> None:
    board = SensorBoard(0, 160.0, 120.0)
    h = homography_of(board, board_pose((0.0, 0.0, 500.0), 0.0, board), False)
    warper = FrameWarper([h, h], PROJECTOR, ImageSize(64, 48))
    with pytest.raises(InputError, match="at least one board"):
        FrameWarper([], PROJECTOR, ImageSize(64, 48))
    with pytest.raises(ShapeError, match="expected shape"):
        warper.warp(np.zeros((10, 10), np.uint8))
    with pytest.raises(InputError, match="uint8"):
        warper.warp(np.zeros((48, 64), np.float32))
    with pytest.raises(InputError, match="one per board"):
        warper.warp([np.zeros((48, 64), np.uint8)] * 3)
    with pytest.raises(InputError, match="missing"):
        warper.warp({1: np.zeros((48, 64), np.uint8)})
    with pytest.raises(ShapeError, match="mix"):
        warper.warp([np.zeros((48, 64), np.uint8), np.zeros((48, 64, 3), np.uint8)])
    with pytest.raises(InputError, match="fit"):
        FrameWarper([h], PROJECTOR, ImageSize(64, 48), fit="crop")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="black"):
        measure_corners(np.zeros((10, 10), np.float32))


@pytest.mark.parametrize("refine", [False, True])
def test_end_to_end_through_the_sensor_boards(refine: bool) -> None:
    from lightscan.correct.detect import detect_boards
    from lightscan.correct.homography import homographies_from_detection
    from lightscan.correct.live import default_virtual_boards
    from lightscan.correct.transport import InProcessTransport
    from lightscan.sim import VirtualProjector
    from lightscan.sim.sensor_boards import VirtualSensorBoards

    placed = default_virtual_boards(MODEL)
    projector = VirtualProjector(PROJECTOR)
    virtual = VirtualSensorBoards(MODEL, projector, placed, rng=11)
    boards = [p.board for p in placed]
    result = detect_boards(boards, InProcessTransport.for_virtual_boards(virtual), projector, refine=refine)
    assert [b.status for b in result.boards] == ["ok", "ok"]
    # content in the rectangle of the corner sensors (5 mm inside the board's edges), measured on
    # the physical boards only: light meant for the neighbouring board does not count
    homs = homographies_from_detection(result)
    source = ImageSize(640, 480)
    frame = prewarp(np.full(source.shape, 255, np.uint8), homs, PROJECTOR)
    means = []
    for p, h in zip(placed, homs, strict=True):
        physical = (0.0, 0.0, p.board.width_mm, p.board.height_mm)
        want = intended_corners(h, source)
        err = corner_misplacement_mm(frame, MODEL, p.world_from_board, want, mm_per_px=VIEW_MM, board_mm=physical)
        means.append(err.mean())
    print(
        f"sensor boards {'with' if refine else 'without'} phase refinement: mean corner misplacement {np.round(means, 3)} mm"
    )
    assert max(means) < TARGET_MEAN_MM


def test_board_beyond_70_degrees_fails_and_stays_dark() -> None:
    import math

    from lightscan.correct.detect import detect_boards
    from lightscan.correct.homography import homographies_from_detection
    from lightscan.correct.live import DEFAULT_BOARDS
    from lightscan.correct.transport import InProcessTransport
    from lightscan.sim import VirtualProjector
    from lightscan.sim.sensor_boards import PlacedBoard, VirtualSensorBoards, board_pose

    big, small = DEFAULT_BOARDS
    upright = board_pose(MODEL, big, centre_px=(300.0, 380.0), distance_mm=520.0, tilt_rad=math.radians(20.0))
    steep = board_pose(MODEL, small, centre_px=(760.0, 400.0), distance_mm=470.0, tilt_rad=math.radians(80.0))
    placed = (PlacedBoard(big, upright), PlacedBoard(small, steep))
    projector = VirtualProjector(PROJECTOR)
    virtual = VirtualSensorBoards(MODEL, projector, placed, rng=4)
    result = detect_boards([big, small], InProcessTransport.for_virtual_boards(virtual), projector)
    assert result.board(0).status == "ok" and result.board(1).status == "failed"
    homs = homographies_from_detection(result, [big, small])
    assert [h.board_id for h in homs] == [0]
    frame = prewarp(np.full((300, 400), 255, np.uint8), homs, PROJECTOR)
    on_steep = board_view(
        frame,
        MODEL,
        steep,
        (0.0, 0.0, small.width_mm, small.height_mm),
        mm_per_px=0.5,
        board_mm=(0.0, 0.0, small.width_mm, small.height_mm),
    )
    on_upright = board_view(frame, MODEL, upright, (0.0, 0.0, big.width_mm, big.height_mm), mm_per_px=0.5)
    assert on_steep.max() == 0 and np.median(on_upright) == 255
