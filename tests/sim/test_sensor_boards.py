"""Virtual sensor boards: placement, the light each sensor reads, fall-off, blur, shadows, noise."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.sensor_boards import DEFAULT_SENSOR_MARGIN_MM, SensorBoard
from lightscan._core.types import ImageSize
from lightscan.geometry.pose import Pose
from lightscan.sim import VirtualProjector, default_rig_model
from lightscan.sim.scene import Box, Scene
from lightscan.sim.sensor_boards import (
    PlacedBoard,
    SensorLightModel,
    VirtualSensorBoards,
    board_grid,
    board_pose,
    random_board_placements,
)

PROJECTOR = ImageSize(1024, 768)
DISTANCE_MM = 500.0
#: Geometry is float64 throughout: placements and projections agree to far below a micrometre / pixel.
GEOMETRY_TOL = 1e-6
NOISE_FREE = SensorLightModel(noise_counts=0.0)
#: The blur kernel is cut at 4 sigma + 1 px from the sensor: the light beyond is below 1e-5 of white.
BLUR_TAIL = 1e-5


@pytest.fixture(scope="module")
def rig():
    return default_rig_model(projector_size=PROJECTOR)


def _boards(rig, placed, light=NOISE_FREE, occluders=None, rng=0):
    projector = VirtualProjector(rig.projector.size)
    return projector, VirtualSensorBoards(rig, projector, placed, light=light, occluders=occluders, rng=rng)


def _show(projector, value):
    projector.show(np.full(PROJECTOR.shape, value, np.uint8))


# --- SensorBoard ---------------------------------------------------------------------------------------------------


def test_sensor_board_defaults_to_inset_corners_and_round_trips():
    board = SensorBoard(7, 100.0, 60.0)
    m = DEFAULT_SENSOR_MARGIN_MM
    assert board.sensors_mm.tolist() == [[m, m], [100 - m, m], [100 - m, 60 - m], [m, 60 - m]]
    assert SensorBoard.from_dict(board.to_dict()) == board
    six = SensorBoard(8, 100.0, 60.0, [[0, 0], [50, 0], [100, 0], [100, 60], [50, 60], [0, 60]])
    assert six.n_sensors == 6 and SensorBoard.from_dict(six.to_dict()) == six


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"board_id": 255}, InputError, "board_id"),
        ({"width_mm": 0.0}, InputError, "width_mm"),
        ({"sensors_mm": [[1, 1], [2, 2], [3, 3]]}, InputError, "4..8"),
        ({"sensors_mm": [[1, 1, 0]] * 4}, ShapeError, r"\(K, 2\)"),
        ({"sensors_mm": [[1, 1], [2, 2], [3, 3], [300, 3]]}, InputError, "outside"),
        ({"sensors_mm": [[1, 1], [2, 2], [3, 3], [3, 3]]}, InputError, "distinct"),
    ],
)
def test_sensor_board_rejects_bad_values(kwargs, error, match):
    args = {"board_id": 1, "width_mm": 100.0, "height_mm": 60.0, **kwargs}
    with pytest.raises(error, match=match):
        SensorBoard(**args)


# --- placement -----------------------------------------------------------------------------------------------------


def test_board_pose_puts_the_centre_on_the_pixel_ray_at_the_tilt_asked(rig):
    board = SensorBoard(1, 120.0, 90.0)
    for tilt_deg in (0.0, 30.0, 60.0):
        pose = board_pose(
            rig, board, centre_px=(300.0, 500.0), distance_mm=DISTANCE_MM, tilt_rad=math.radians(tilt_deg)
        )
        centre_world = pose.apply(np.array([[60.0, 45.0, 0.0]]))
        centre_proj = rig.proj_from_world.apply(centre_world)
        assert np.linalg.norm(centre_proj) == pytest.approx(DISTANCE_MM, abs=GEOMETRY_TOL)
        np.testing.assert_allclose(rig.projector.project(centre_proj)[0], [300.0, 500.0], atol=GEOMETRY_TOL)
        to_proj = -centre_world[0] + rig.proj_from_world.inverse().translation_mm
        normal = PlacedBoard(board, pose).normal_world()
        incidence = math.degrees(math.acos(normal @ to_proj / np.linalg.norm(to_proj)))
        assert incidence == pytest.approx(tilt_deg, abs=1e-6)


def test_untilted_board_is_seen_upright_with_x_right_and_y_down(rig):
    board = SensorBoard(1, 120.0, 90.0)
    _projector, boards = _boards(
        rig, [PlacedBoard(board, board_pose(rig, board, centre_px=(511.5, 383.5), distance_mm=DISTANCE_MM))]
    )
    uv = boards.true_proj_px(1)
    tl, tr, _br, bl = uv
    assert tr[0] > tl[0] and abs(tr[1] - tl[1]) < 1.0  # x to the right
    assert bl[1] > tl[1] and abs(bl[0] - tl[0]) < 1.0  # y downward


def test_random_placements_keep_every_board_in_its_cell(rig):
    boards = [SensorBoard(i + 1, 60.0 + 10 * (i % 3), 45.0) for i in range(5)]
    placed = random_board_placements(rig, boards, max_tilt_rad=math.radians(60), distance_mm=DISTANCE_MM, rng=3)
    cols, rows = board_grid(5, PROJECTOR.width, PROJECTOR.height)
    assert (cols, rows) == (3, 2)
    cell_w, cell_h = PROJECTOR.width / cols, PROJECTOR.height / rows
    for i, p in enumerate(placed):
        row, col = divmod(i, cols)
        uv = rig.projector.project(rig.proj_from_world.apply(p.corners_world_mm()))
        assert uv[:, 0].min() >= col * cell_w and uv[:, 0].max() <= (col + 1) * cell_w
        assert uv[:, 1].min() >= row * cell_h and uv[:, 1].max() <= (row + 1) * cell_h
    assert board_grid(2, 1024, 768) == (2, 1) and board_grid(10, 1024, 768) == (4, 3)
    with pytest.raises(InputError, match="does not fit"):
        random_board_placements(rig, [SensorBoard(9, 600.0, 400.0)], max_tilt_rad=0.1, distance_mm=DISTANCE_MM, rng=0)


# --- the light read ------------------------------------------------------------------------------------------------


def test_white_at_normal_incidence_reads_ambient_plus_white(rig):
    board = SensorBoard(1, 40.0, 40.0)
    light = SensorLightModel(noise_counts=0.0, reference_distance_mm=DISTANCE_MM)
    pose = board_pose(rig, board, centre_px=(511.5, 383.5), distance_mm=DISTANCE_MM)
    projector, boards = _boards(rig, [PlacedBoard(board, pose)], light=light)
    _show(projector, 255)
    white = boards.sample(1)
    _show(projector, 0)
    black = boards.sample(1)
    # the sensors sit off the centre ray: their incidence and distance differ a little
    expected = light.white_counts * light.response(boards.incidence_rad(1))
    dist = np.linalg.norm(rig.proj_from_world.apply(PlacedBoard(board, pose).sensors_world_mm()), axis=1)
    expected = expected * (DISTANCE_MM / dist) ** 2
    # integer readings: within half a count of the model
    np.testing.assert_allclose(white - light.ambient_counts, np.rint(expected), atol=1.0)
    np.testing.assert_allclose(black - light.ambient_counts, np.rint(light.projector_black_level * expected), atol=1.0)


def test_light_falls_off_as_the_angular_response_with_tilt(rig):
    board = SensorBoard(1, 40.0, 40.0)
    contrast = []
    for tilt_deg in (0.0, 40.0, 60.0, 75.0):
        pose = board_pose(
            rig, board, centre_px=(511.5, 383.5), distance_mm=DISTANCE_MM, tilt_rad=math.radians(tilt_deg)
        )
        projector, boards = _boards(rig, [PlacedBoard(board, pose)])
        _show(projector, 255)
        w = boards.sample(1).astype(float)
        _show(projector, 0)
        contrast.append((w - boards.sample(1)).mean())
    ratio = np.array(contrast) / contrast[0]
    expected = np.cos(np.radians([0.0, 40.0, 60.0, 75.0])) ** NOISE_FREE.angular_exponent
    # the sensors' own angles differ from the centre's by about 2 degrees at this size and distance
    np.testing.assert_allclose(ratio, expected / expected[0], rtol=0.15, atol=0.01)
    assert contrast[-1] < 30 < contrast[2]  # 75 degrees: below the detection's contrast limit; 60: above


def test_projector_blur_integrates_the_pixels_around_the_sensor(rig):
    board = SensorBoard(1, 40.0, 40.0)
    pose = board_pose(rig, board, centre_px=(511.5, 383.5), distance_mm=DISTANCE_MM)
    for sigma in (0.0, 1.0, 2.0):
        light = SensorLightModel(noise_counts=0.0, blur_sigma_px=sigma, projector_gamma=1.0, projector_black_level=0.0)
        projector, boards = _boards(rig, [PlacedBoard(board, pose)], light=light)
        u = boards.true_proj_px(1)[0, 0]
        edge = math.floor(u) + 0.5  # the pixel edge right of the sensor
        image = np.zeros(PROJECTOR.shape, np.uint8)
        image[:, : math.floor(u) + 1] = 255  # lit up to the sensor's pixel, dark beyond
        projector.show(image)
        got = boards.relative_light(1)[0]
        want = 1.0 if sigma == 0 else 0.5 * math.erfc((u - edge) / (sigma * math.sqrt(2)))
        assert got == pytest.approx(want, abs=BLUR_TAIL)


def test_a_sensor_in_shadow_or_outside_the_image_gets_ambient_only(rig):
    board = SensorBoard(1, 120.0, 90.0)
    placed = PlacedBoard(board, board_pose(rig, board, centre_px=(511.5, 383.5), distance_mm=DISTANCE_MM))
    sensor0 = placed.sensors_world_mm()[0]
    proj_centre = rig.proj_from_world.inverse().translation_mm
    blocker = Box(np.array([8.0, 8.0, 8.0]), Pose(np.eye(3), proj_centre + 0.5 * (sensor0 - proj_centre)))
    projector, boards = _boards(rig, [placed], occluders=Scene((blocker,)))
    assert boards.shadowed(1).tolist() == [True, False, False, False]
    _show(projector, 255)
    reading = boards.sample(1)
    assert reading[0] == NOISE_FREE.ambient_counts and (reading[1:] > 500).all()

    off = PlacedBoard(board, board_pose(rig, board, centre_px=(4.0, 383.5), distance_mm=DISTANCE_MM))
    projector, boards = _boards(rig, [off])
    _show(projector, 255)
    inside = rig.projector.contains(boards.true_proj_px(1))
    assert not inside.all() and inside.any()
    reading = boards.sample(1)
    assert (reading[~inside] == NOISE_FREE.ambient_counts).all() and (reading[inside] > 500).all()


def test_the_back_of_a_board_gets_no_projector_light(rig):
    board = SensorBoard(1, 40.0, 40.0)
    pose = board_pose(rig, board, centre_px=(511.5, 383.5), distance_mm=DISTANCE_MM)
    flipped = Pose(pose.rotation @ np.diag([1.0, -1.0, -1.0]), pose.translation_mm)  # lit face turned away
    projector, boards = _boards(rig, [PlacedBoard(board, flipped)])
    _show(projector, 255)
    assert (boards.sample(1) == NOISE_FREE.ambient_counts).all()


def test_reading_noise_has_the_stated_standard_deviation(rig):
    board = SensorBoard(1, 40.0, 40.0)
    pose = board_pose(rig, board, centre_px=(511.5, 383.5), distance_mm=DISTANCE_MM)
    light = SensorLightModel(noise_counts=3.0)
    projector, boards = _boards(rig, [PlacedBoard(board, pose)], light=light, rng=5)
    _show(projector, 128)
    readings = np.array([boards.sample(1) for _ in range(2000)], dtype=float)
    # rounding adds 1/12 count^2; 2000 draws: the standard deviation is known to ~2 %
    expected = math.sqrt(3.0**2 + 1 / 12)
    np.testing.assert_allclose(readings.std(axis=0), expected, rtol=0.08)


def test_virtual_boards_reject_bad_input(rig):
    board = SensorBoard(1, 40.0, 40.0)
    placed = PlacedBoard(board, board_pose(rig, board, centre_px=(511.5, 383.5), distance_mm=DISTANCE_MM))
    with pytest.raises(InputError, match="distinct board ids"):
        VirtualSensorBoards(rig, VirtualProjector(PROJECTOR), [placed, placed])
    with pytest.raises(InputError, match="size"):
        VirtualSensorBoards(rig, VirtualProjector(ImageSize(640, 480)), [placed])
    boards = VirtualSensorBoards(rig, VirtualProjector(PROJECTOR), [placed])
    with pytest.raises(InputError, match="board_id"):
        boards.sample(2)
    with pytest.raises(InputError, match="tilt_rad"):
        board_pose(rig, board, centre_px=(511.5, 383.5), distance_mm=DISTANCE_MM, tilt_rad=2.0)
    with pytest.raises(InputError, match="centre_px"):
        board_pose(rig, board, centre_px=(-50.0, 383.5), distance_mm=DISTANCE_MM)
