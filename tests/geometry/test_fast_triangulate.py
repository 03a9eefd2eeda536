"""TriangulationTable against triangulate() and against the ground truth, in mm."""

from __future__ import annotations

import numpy as np
import pytest

from lightscan._core.correspondence import Correspondence
from lightscan._core.errors import CalibrationError, InputError, ShapeError
from lightscan._core.types import ImageSize
from lightscan.geometry import CameraModel, PointMap, Pose, RigModel, triangulate
from lightscan.geometry.fast_triangulate import TABLE_TOLERANCE_MM, TriangulationTable

CAM = ImageSize(96, 72)
PROJ = ImageSize(120, 80)
#: Agreement with the exact Newton solutions (1e-10 px) and the ground truth at ~500 mm (mm).
TRUTH_TOLERANCE_MM = 1e-6


def _rig(cam_dist, proj_dist, two_cameras: bool = False, axis: str = "u") -> RigModel:
    """Camera and projector 120 mm apart along x (columns triangulate well) or along y (for rows)."""
    cam = CameraModel.from_fov(CAM, 0.8, distortion=cam_dist)
    proj = CameraModel.from_fov(PROJ, 0.7, distortion=proj_dist)
    centre = (120.0, 0.0, 0.0) if axis == "u" else (0.0, 120.0, 0.0)
    proj_from_world = Pose.look_at(centre, (0.0, 0.0, 500.0)).inverse()
    cams = [Pose.identity()]
    if two_cameras:
        cams.append(Pose.look_at((240.0, 10.0, 0.0), (0.0, 0.0, 500.0)).inverse())
    return RigModel(proj, (cam,) * len(cams), proj_from_world, tuple(cams))


def _scene(rig: RigModel, index: int, axis: str, rng) -> tuple[Correspondence, np.ndarray]:
    """Points on a wavy surface seen by camera ``index``, their projector coordinates, and a few invalid pixels."""
    cam = rig.cameras[index]
    grid = cam.pixel_grid()
    depth = 480.0 + 30.0 * np.sin(grid[..., 0] / 15.0) + 0.2 * grid[..., 1]
    points_cam = cam.unproject(grid, depth)
    world_from_cam = rig.cams_from_world[index].inverse()
    points_world = world_from_cam.apply(points_cam)
    uv = rig.projector.project(rig.proj_from_world.apply(points_world))
    coord = uv[..., 0] if axis == "u" else uv[..., 1]
    valid = rig.projector.contains(uv) & (rng.uniform(size=coord.shape) > 0.05)
    coord = np.where(valid, coord, np.nan)
    corr = Correspondence(coord if axis == "u" else None, coord if axis == "v" else None, valid, rig.projector.size)
    return corr, points_world


@pytest.mark.parametrize(
    ("cam_dist", "proj_dist", "axis", "index"),
    [
        ([0, 0, 0, 0, 0], [0, 0, 0, 0, 0], "u", 0),  # affine rays, closed form
        ([-0.05, 0.01, 0, 0, 0], [0, 0, 0, 0, 0], "u", 0),  # tabulated rays
        ([-0.05, 0.01, 1e-3, -5e-4, 0], [0.02, -0.01, 2e-4, 1e-4, 0.001], "u", 0),  # Newton on the projector lens
        ([-0.05, 0, 0, 0, 0], [0.03, 0, 0, 0, 0], "v", 0),
        ([-0.05, 0, 0, 0, 0], [0.02, 0, 0, 0, 0], "u", 1),  # second camera: world frame is not its frame
    ],
)
def test_exact_table_matches_triangulate_and_truth(cam_dist, proj_dist, axis, index):
    rng = np.random.default_rng(11)
    rig = _rig(cam_dist, proj_dist, two_cameras=index == 1, axis=axis)
    corr, truth = _scene(rig, index, axis, rng)
    table = TriangulationTable.build(rig, index, axis, projector_distortion="exact")
    coord = corr.u_proj if axis == "u" else corr.v_proj
    fast = table.points(coord, corr.valid)
    ref = triangulate(corr, rig, index, method=axis)
    assert fast.frame == ref.frame == "world"
    np.testing.assert_array_equal(fast.valid, ref.valid)
    assert fast.valid.mean() > 0.5
    diff = np.abs(fast.points_mm[fast.valid] - ref.points_mm[ref.valid])
    assert diff.max() <= TABLE_TOLERANCE_MM
    assert np.abs(fast.points_mm[fast.valid] - truth[fast.valid]).max() <= TRUTH_TOLERANCE_MM
    assert np.isnan(fast.points_mm[~fast.valid]).all()
    # float32 coordinates: the quantization of u (~1e-5 px) moves points by far less than 0.01 mm
    fast32 = table.points(coord.astype(np.float32), corr.valid)
    np.testing.assert_array_equal(fast32.valid, fast.valid)
    assert np.abs(fast32.points_mm[fast.valid] - truth[fast.valid]).max() < 0.01


@pytest.mark.parametrize("axis", ["u", "v"])
def test_tabulated_correction_error_is_what_build_measured(axis):
    rng = np.random.default_rng(12)
    rig = _rig([-0.05, 0.01, 0, 0, 0], [0.02, -0.01, 2e-4, 1e-4, 0.001], axis=axis)
    corr, truth = _scene(rig, 0, axis, rng)
    table = TriangulationTable.build(rig, 0, axis)
    assert table.projector_distortion == "table"
    assert 0 < table.max_fit_error_px < 1e-3
    coord = corr.u_proj if axis == "u" else corr.v_proj
    fast = table.points(coord, corr.valid)
    ref = triangulate(corr, rig, method=axis)
    np.testing.assert_array_equal(fast.valid, ref.valid)
    # the fit error (px) times the depth sensitivity of this rig (mm per projector px, measured by a finite difference)
    step_px = 1e-3
    shifted = triangulate(
        Correspondence(
            coord + step_px if axis == "u" else None, coord + step_px if axis == "v" else None, corr.valid, PROJ
        ),
        rig,
        method=axis,
    )
    both = fast.valid & shifted.valid
    mm_per_px = np.linalg.norm(shifted.points_mm[both] - ref.points_mm[both], axis=-1) / step_px
    err = np.linalg.norm(fast.points_mm[both] - truth[both], axis=-1)
    assert (err <= 1.05 * table.max_fit_error_px * mm_per_px + TRUTH_TOLERANCE_MM).all()


def test_table_without_mask_and_with_out():
    rng = np.random.default_rng(5)
    rig = _rig([-0.05, 0, 0, 0, 0], [0.02, 0, 0, 0, 0])
    corr, truth = _scene(rig, 0, "u", rng)
    table = TriangulationTable.build(rig, projector_distortion="exact")
    assert table.nbytes == CAM.width * CAM.height * (2 * 8 + 6 * 4)
    out = PointMap(np.zeros((*CAM.shape, 3)), np.zeros(CAM.shape, bool), "world")
    result = table.points(corr.u_proj, out=out)  # NaN coordinates are invalid without a mask
    assert result is out
    np.testing.assert_array_equal(out.valid, corr.valid)
    assert np.abs(out.points_mm[out.valid] - truth[out.valid]).max() <= TRUTH_TOLERANCE_MM


def test_points_behind_a_device_are_invalid():
    rig = _rig([0, 0, 0, 0, 0], [0, 0, 0, 0, 0])
    table = TriangulationTable.build(rig)
    # a column far outside the projector's view intersects the camera rays behind the camera or projector
    coord = np.full(CAM.shape, -5000.0)
    assert not table.points(coord).valid.any()


def test_table_errors():
    rig = _rig([0, 0, 0, 0, 0], [0, 0, 0, 0, 0])
    table = TriangulationTable.build(rig)
    with pytest.raises(CalibrationError):
        table.points(np.zeros((10, 10)))
    with pytest.raises(ShapeError):
        table.points(np.zeros(CAM.shape), np.zeros((3, 3), bool))
    with pytest.raises(InputError):
        table.points(np.zeros(CAM.shape, np.int32))
    with pytest.raises(InputError):
        TriangulationTable.build(rig, axis="uv")
    with pytest.raises(InputError):
        TriangulationTable.build("rig")
    with pytest.raises(InputError):
        TriangulationTable.build(rig, projector_distortion="ignore")
