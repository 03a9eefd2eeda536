"""Light-plane calibration on the virtual rig: one projector column's light on a plane at four poses.

The quarter-scale rig's projector is made distortion-free, so the light of projector column
``u0`` is exactly the plane :func:`~lightscan.geometry.light_plane.projector_column_plane`
(the truth). A plane at four poses (the known board poses) catches the line; the line's pixels
come from :func:`line_pixels` (line frame minus a dark frame).

Tolerances: the fit's orthogonal residual RMS is the noise of one line point (line detection
through the board's geometry). A least-squares plane of N points with that noise is off the
truth by ``sigma sqrt(3 / N)`` RMS over the points (3 parameters); the line detector's own
sub-pixel bias (a 1 px line on about 1.4 camera px) adds a systematic part, so the test asks
for the calibrated plane to lie within one point's noise of the truth over the calibrated
volume, and its normal within ``atan(sigma / extent)`` of the true one.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from lightscan._core.errors import CalibrationError, FileFormatError, InputError, OutputExistsError, ShapeError
from lightscan.calibrate.light_plane import (
    LightPlaneCalibration,
    LightPlaneView,
    board_plane,
    calibrate_light_plane,
    line_pixels,
)
from lightscan.geometry.camera import CameraModel
from lightscan.geometry.light_plane import Plane, projector_column_plane, stripe_points
from lightscan.geometry.pose import Pose
from lightscan.geometry.rig_model import RigModel
from lightscan.rig.sequencer import Sequencer
from lightscan.sim.default_rig import make_virtual_rig, scaled_rig_model
from lightscan.sim.scene import Plane as ScenePlane
from lightscan.sim.scene import Scene

RIG_SCALE = 0.25
COLUMN = 160
#: Board poses: distance (mm) and the normal's x and y tilt (the normal is (x, y, -1), normalized).
POSES = ((450.0, 0.0, 0.0), (500.0, 0.25, 0.0), (550.0, -0.2, 0.2), (480.0, 0.0, -0.3))


def _rig_model() -> RigModel:
    m = scaled_rig_model(RIG_SCALE)
    projector = CameraModel(m.projector.size, m.projector.matrix, np.zeros(5))
    return RigModel(projector, m.cameras, m.proj_from_world, m.cams_from_world)


@pytest.fixture(scope="module")
def calibration():
    model = _rig_model()
    frames = np.zeros((2, *model.projector.size.shape), np.uint8)
    frames[0, :, COLUMN] = 255
    views = []
    for i, (z, nx, ny) in enumerate(POSES):
        normal = np.array([nx, ny, -1.0])
        normal /= np.linalg.norm(normal)
        rig = make_virtual_rig(Scene((ScenePlane(np.array([0.0, 0.0, z]), normal),)), model=model, rng=100 + i)
        line, dark = Sequencer(rig.projector, rig.cameras).run(frames).stacks[0]
        views.append(LightPlaneView(line_pixels(line, background=dark), Plane.from_point_normal((0, 0, z), normal)))
    truth = projector_column_plane(model.projector, model.proj_from_cam(0).inverse(), COLUMN)
    return model, views, calibrate_light_plane(views, model.cameras[0]), truth


def test_light_plane_is_recovered(calibration) -> None:
    model, views, cal, truth = calibration
    points = np.concatenate([stripe_points(model.cameras[0], v.line_uv, v.plane) for v in views])
    sign = 1.0 if np.dot(cal.plane.normal, truth.normal) > 0 else -1.0
    gap = cal.plane.distance_mm(points) - sign * truth.distance_mm(points)
    gap_rms = float(np.sqrt(np.mean(gap**2)))
    extent = float(np.ptp(points, axis=0).max())
    angle = math.acos(min(1.0, abs(float(np.dot(cal.plane.normal, truth.normal)))))
    print(
        f"light plane: {cal.n_views} views, {cal.fit.n_points} points, residual RMS {cal.fit.rms_mm:.4f} mm "
        f"(max {cal.fit.max_abs_mm:.4f}), calibrated vs true plane {gap_rms:.4f} mm RMS "
        f"(statistical floor {cal.fit.rms_mm * math.sqrt(3 / cal.fit.n_points):.4f}), normal off by "
        f"{math.degrees(angle):.4f} deg over {extent:.0f} mm"
    )
    assert cal.n_views == len(POSES) and cal.fit.n_points == len(points)
    assert all(len(v.line_uv) == model.cameras[0].size.height for v in views)  # the line crosses every row
    assert gap_rms <= cal.fit.rms_mm
    assert angle <= math.atan(cal.fit.rms_mm / extent)


def test_save_load_round_trip(calibration, tmp_path) -> None:
    _, _, cal, _ = calibration
    path = cal.save(tmp_path / "light_plane.json")
    again = LightPlaneCalibration.load(path)
    assert again == cal
    with pytest.raises(OutputExistsError):
        cal.save(path)
    (tmp_path / "bad.json").write_text('{"version": 99}')
    with pytest.raises(FileFormatError, match="version"):
        LightPlaneCalibration.load(tmp_path / "bad.json")


def test_one_pose_or_one_line_is_refused(calibration) -> None:
    model, views, _, _ = calibration
    with pytest.raises(CalibrationError, match="at least 2"):
        calibrate_light_plane(views[:1], model.cameras[0])
    with pytest.raises(CalibrationError, match="one line"):
        calibrate_light_plane([views[0], views[0]], model.cameras[0])
    with pytest.raises(InputError, match="CameraModel"):
        calibrate_light_plane(views, "camera")  # type: ignore[arg-type]


def test_board_plane_from_pose() -> None:
    pose = Pose.from_rvec_tvec([0.2, -0.1, 0.0], [10.0, -5.0, 400.0])
    plane = board_plane(pose)
    corners = pose.apply(np.array([[0.0, 0.0, 0.0], [30.0, 0.0, 0.0], [0.0, 20.0, 0.0]]))
    np.testing.assert_allclose(plane.distance_mm(corners), 0.0, atol=1e-9)


def test_line_pixels_rows_and_columns() -> None:
    image = np.zeros((8, 20))
    cols = np.arange(20)
    centre = 7.3
    image[:] = 100 * np.exp(-0.5 * ((cols - centre) / 1.0) ** 2)
    uv = line_pixels(image)
    np.testing.assert_allclose(uv[:, 0], centre, atol=1e-9)
    np.testing.assert_array_equal(uv[:, 1], np.arange(8))
    uv_t = line_pixels(image.T.copy(), along="columns")
    np.testing.assert_allclose(uv_t[:, 1], centre, atol=1e-9)
    assert len(line_pixels(image * 0.01)) == 0  # below min_peak_dn
    with pytest.raises(ShapeError):
        line_pixels(image, background=np.zeros((3, 3)))
