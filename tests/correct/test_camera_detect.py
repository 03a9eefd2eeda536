"""Camera variant: boards found by their ArUco markers, projector coordinates read from the decoded Gray code."""

from __future__ import annotations

import numpy as np
import pytest

from lightscan._core.errors import InputError
from lightscan._core.sensor_boards import SensorBoard
from lightscan._core.types import ImageSize
from lightscan.correct.camera_detect import MarkerBoardObject, MarkerLayout, detect_boards_camera
from lightscan.correct.homography import homographies_from_detection
from lightscan.correct.live import default_virtual_boards
from lightscan.correct.model import DetectionResult
from lightscan.geometry.camera import CameraModel
from lightscan.geometry.pose import Pose
from lightscan.geometry.rig_model import RigModel
from lightscan.sim import Scene, make_virtual_rig, scaled_rig_model

#: mean and worst error of a point against the truth (projector px): the fit averages the 1 px
#: stripes over ~100 pixels; what remains is mostly the camera's lens distortion in the marker
#: homography. Both far inside the +-4 px of 8 sensor frames per axis.
CAMERA_MEAN_TOL_PX = 0.5
CAMERA_MAX_TOL_PX = 1.0

BASE = scaled_rig_model(0.5)  # 640x400 projector
# a camera that sees both boards of the default scene (wider than the default rig's)
CAMERA = CameraModel.from_fov(ImageSize(800, 600), fov_x_rad=2 * np.arctan(260 / 500), distortion=(-0.05, 0, 0, 0, 0))
MODEL = RigModel(
    BASE.projector, (CAMERA,), BASE.proj_from_world, (Pose.look_at((0.0, 0.0, 0.0), (-20.0, 0.0, 500.0)).inverse(),)
)


@pytest.fixture(scope="module")
def scene_and_result() -> tuple[tuple, DetectionResult]:
    placed = default_virtual_boards(MODEL)
    rig = make_virtual_rig(
        Scene(tuple(MarkerBoardObject(p.board, p.world_from_board) for p in placed)), model=MODEL, rng=3
    )
    absent = SensorBoard(7, 100.0, 100.0)  # not in the scene: its markers cannot be found
    result = detect_boards_camera(rig.projector, rig.cameras[0], [p.board for p in placed] + [absent])
    return placed, result


def test_points_match_the_truth(scene_and_result) -> None:
    placed, result = scene_and_result
    errors = []
    for p in placed:
        b = result.board(p.board.board_id)
        assert b.status == "ok", b.reason
        truth = MODEL.projector.project(MODEL.proj_from_world.apply(p.sensors_world_mm()))
        errors.append(np.linalg.norm(b.proj_px - truth, axis=1))
    err = np.concatenate(errors)
    print(f"camera variant vs truth: mean {err.mean():.3f} px, max {err.max():.3f} px over {err.size} points")
    assert err.mean() < CAMERA_MEAN_TOL_PX and err.max() < CAMERA_MAX_TOL_PX
    codec_frames = 2 * (10 + 9) + 2  # u and v (640 and 400 px: 10 and 9 bits) with inverses, white, black
    assert result.n_frames == codec_frames and result.duration_s_at_60hz == pytest.approx(codec_frames / 60)


def test_board_not_seen_fails_and_is_not_warped(scene_and_result) -> None:
    placed, result = scene_and_result
    absent = result.board(7)
    assert absent.status == "failed" and "markers [28, 29, 30, 31] not found" in (absent.reason or "")
    assert np.isnan(absent.proj_px).all() and not absent.ok.any()
    homs = homographies_from_detection(result)
    assert sorted(h.board_id for h in homs) == [p.board.board_id for p in placed]
    round_trip = DetectionResult.from_dict(result.to_dict())
    assert round_trip.board(7).reason == absent.reason


def test_layout_and_bad_input() -> None:
    layout = MarkerLayout()
    board = SensorBoard(2, 120.0, 90.0)
    corners = layout.marker_corners_mm(board)
    assert corners.shape == (4, 4, 2) and layout.marker_ids(board) == (8, 9, 10, 11)
    assert corners[2, 2].tolist() == [120.0 - 12.0, 90.0 - 12.0]
    img = layout.image(board, 4.0)
    assert img.shape == (360, 480) and img.min() == 0 and img[0, 0] == 255
    with pytest.raises(InputError, match="markers"):
        layout.marker_corners_mm(SensorBoard(0, 50.0, 50.0))
    with pytest.raises(InputError, match="dictionary"):
        MarkerLayout(dictionary="DICT_NOPE")
    rig = make_virtual_rig("plane", model=BASE, rng=0)
    with pytest.raises(InputError, match="at least one"):
        detect_boards_camera(rig.projector, rig.cameras[0], [])
