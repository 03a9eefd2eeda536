"""GridTriangulationTable: the coarse-grid interpolation error bounds, and points against triangulate(), in mm."""

from __future__ import annotations

import numpy as np
import pytest

from lightscan._core.correspondence import Correspondence
from lightscan._core.errors import CalibrationError, InputError, ShapeError
from lightscan._core.types import ImageSize
from lightscan.geometry import CameraModel, PointMap, RigModel, triangulate
from lightscan.geometry.fast_triangulate import CORRECTION_DEGREE, TriangulationTable
from lightscan.geometry.grid_triangulate import (
    GRID_CORRECTION_TOLERANCE_PX,
    GRID_RAY_TOLERANCE_PX,
    GRID_STEP_PX,
    GridTriangulationTable,
)
from lightscan.sim.default_rig import default_rig_model

#: A projector lens far stronger than the default rig's k1 = 0.02 (about 2.5 % radial at the corners).
STRONG_PROJECTOR_DISTORTION = (0.1, 0.05, 1e-3, -1e-3, 0.0)
#: Deepest point of the test scenes (mm).
Z_MAX_MM = 560.0
#: Margin on the depth sensitivity z^2 / (f b) for the toe-in and the lateral part of the motion.
SENSITIVITY_MARGIN = 1.25
#: float32 rounding of a point at <= 1 m (6e-8 relative) and of the depth's denominator (~x6), mm.
F32_POINT_ROUNDING_MM = 5e-4


def _mm_per_px(rig: RigModel) -> float:
    """Bound on the point motion (mm) per px of camera-ray or projector-coordinate error: z^2 / (f b) at Z_MAX_MM.

    1.45 mm/px for the default rig (f >= 1800 px, b = 150 mm).
    """
    f = min(rig.cameras[0].matrix[0, 0], rig.projector.matrix[0, 0])
    baseline = np.linalg.norm(rig.proj_from_cam(0).translation_mm)
    return SENSITIVITY_MARGIN * Z_MAX_MM**2 / (f * baseline)


def _with_projector_distortion(rig: RigModel, distortion) -> RigModel:
    p = rig.projector
    return RigModel(CameraModel(p.size, p.matrix, np.asarray(distortion)), rig.cameras, rig.proj_from_world,
                    rig.cams_from_world)  # fmt: skip


def _bilinear(grid: np.ndarray, table: GridTriangulationTable, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """The test's own bilinear interpolation of ``grid (Gy, Gx, Q)`` at integer pixels -> (N, Q)."""
    nr, nc = table.node_rows, table.node_cols
    i = np.clip(np.searchsorted(nr, rows, side="right") - 1, 0, nr.size - 2)
    j = np.clip(np.searchsorted(nc, cols, side="right") - 1, 0, nc.size - 2)
    fy = ((rows - nr[i]) / (nr[i + 1] - nr[i]))[:, None]
    fx = ((cols - nc[j]) / (nc[j + 1] - nc[j]))[:, None]
    top = grid[i, j] * (1 - fx) + grid[i, j + 1] * fx
    bot = grid[i + 1, j] * (1 - fx) + grid[i + 1, j + 1] * fx
    return top * (1 - fy) + bot * fy


@pytest.mark.parametrize("distortion", [None, STRONG_PROJECTOR_DISTORTION], ids=["default_k1_0.02", "strong"])
def test_coarse_grid_correction_error_bound(distortion):
    """Independent of the build's own check: random pixels, random depths, exact forward projections."""
    rig = default_rig_model()
    if distortion is not None:
        rig = _with_projector_distortion(rig, distortion)
    table = GridTriangulationTable.build(rig)
    assert table.step_px == GRID_STEP_PX
    assert 0 < table.max_correction_error_px < GRID_CORRECTION_TOLERANCE_PX
    assert 0 < table.max_ray_error_px < GRID_RAY_TOLERANCE_PX
    cam, proj = rig.cameras[0], rig.projector
    rng = np.random.default_rng(3)
    n = 20000
    h, w = cam.size.shape
    rows, cols = rng.integers(0, h, n), rng.integers(0, w, n)
    uv = np.stack([cols, rows], axis=-1).astype(np.float64)
    depth = rng.uniform(350.0, 700.0, n)
    points_cam = cam.unproject(uv, depth)
    points_proj = rig.proj_from_cam(0).apply(points_cam)
    u_d = proj.project(points_proj)[:, 0]  # what the projector's distorted column is
    k = proj.matrix
    u = k[0, 0] * points_proj[:, 0] / points_proj[:, 2] + k[0, 1] * points_proj[:, 1] / points_proj[:, 2] + k[0, 2]
    on = proj.contains(proj.project(points_proj))
    coef = _bilinear(table.correction_grid, table, rows, cols)
    s = (u_d - (proj.size.width - 1) / 2) / (proj.size.width / 2)
    pred = coef[:, CORRECTION_DEGREE]
    for p in range(CORRECTION_DEGREE - 1, -1, -1):
        pred = pred * s + coef[:, p]
    err = np.abs(u_d + pred - u)[on]
    assert on.mean() > 0.5
    assert err.max() < GRID_CORRECTION_TOLERANCE_PX
    # and the build's check at the cell centres saw the same order of error
    assert err.max() <= 1.5 * table.max_correction_error_px
    # the interpolated rays against the exact undistortion, in camera px
    rays = _bilinear(table.rays_grid, table, rows, cols)
    exact = points_cam[:, :2] / points_cam[:, 2:]
    assert np.abs(rays - exact).max() * cam.matrix[0, 0] <= table.max_ray_error_px * 1.01 + 1e-9


def _scene(rig: RigModel, rng) -> tuple[Correspondence, np.ndarray]:
    """A tilted wavy surface at ~500 mm seen by camera 0: projector columns, a few invalid pixels, the truth."""
    cam = rig.cameras[0]
    grid = cam.pixel_grid()
    h, w = cam.size.shape
    depth = 470.0 + 40.0 * grid[..., 0] / w + 20.0 * np.sin(grid[..., 1] / 37.0)
    points = cam.unproject(grid, depth)
    uv = rig.projector.project(rig.proj_from_cam(0).apply(points))
    valid = rig.projector.contains(uv) & (rng.uniform(size=(h, w)) > 0.05)
    coord = np.where(valid, uv[..., 0], np.nan)
    return Correspondence(coord, None, valid, rig.projector.size), points


@pytest.mark.parametrize("distortion", [None, STRONG_PROJECTOR_DISTORTION], ids=["default", "strong"])
def test_grid_points_match_exact_triangulate_in_mm(distortion):
    rig = default_rig_model()
    if distortion is not None:
        rig = _with_projector_distortion(rig, distortion)
    corr, truth = _scene(rig, np.random.default_rng(4))
    ref = triangulate(corr, rig, 0, method="u", projector_distortion="exact")
    table = GridTriangulationTable.build(rig)
    # the bound from what the build measured: ray error (camera px) and correction error (projector px) x mm/px
    bound_mm = _mm_per_px(rig) * (table.max_ray_error_px + table.max_correction_error_px)
    fast = table.points(corr.u_proj, corr.valid, dtype=np.float64)
    np.testing.assert_array_equal(fast.valid, ref.valid)
    assert fast.frame == "world" and fast.points_mm.dtype == np.float64
    diff = np.linalg.norm(fast.points_mm[fast.valid] - ref.points_mm[ref.valid], axis=-1)
    assert diff.max() <= bound_mm
    assert bound_mm < 0.01  # far below the ~0.04 mm a 3-step phase noise gives
    assert np.isnan(fast.points_mm[~fast.valid]).all()
    # float32 points (the default): the same plus the float32 rounding
    fast32 = table.points(corr.u_proj, corr.valid)
    assert fast32.points_mm.dtype == np.float32
    np.testing.assert_array_equal(fast32.valid, ref.valid)
    d32 = np.linalg.norm(fast32.points_mm[ref.valid] - ref.points_mm[ref.valid], axis=-1)
    assert d32.max() <= bound_mm + F32_POINT_ROUNDING_MM
    # "exact": Newton on the projector lens, only the ray interpolation is left
    exact = GridTriangulationTable.build(rig, projector_distortion="exact").points(corr.u_proj, corr.valid, dtype=float)
    np.testing.assert_array_equal(exact.valid, ref.valid)
    de = np.linalg.norm(exact.points_mm[ref.valid] - truth[ref.valid], axis=-1)
    assert de.max() <= _mm_per_px(rig) * table.max_ray_error_px + 1e-6


def test_grid_table_is_small_and_step_one_is_the_per_pixel_table():
    rig = default_rig_model(camera_size=ImageSize(1920, 1200), projector_size=ImageSize(1024, 768))
    table = GridTriangulationTable.build(rig)
    assert table.nbytes < 1_000_000  # vs 92 MB for the per-pixel TriangulationTable
    small = default_rig_model(camera_size=ImageSize(64, 48), projector_size=ImageSize(80, 50))
    corr, _ = _scene(small, np.random.default_rng(5))
    per_pixel = TriangulationTable.build(small).points(corr.u_proj, corr.valid)
    dense = GridTriangulationTable.build(small, step_px=1)
    assert dense.max_ray_error_px < 1e-9
    pm = dense.points(corr.u_proj, corr.valid, dtype=np.float64)
    np.testing.assert_array_equal(pm.valid, per_pixel.valid)
    # the same per-pixel polynomial (float64 here, float32 there: ~1e-6 px x 1 mm/px)
    assert np.abs(pm.points_mm[pm.valid] - per_pixel.points_mm[pm.valid]).max() < 1e-4


def test_grid_table_out_without_mask_and_no_distortion():
    rig = _with_projector_distortion(
        default_rig_model(camera_size=ImageSize(96, 72), projector_size=ImageSize(120, 80)), np.zeros(5)
    )
    corr, truth = _scene(rig, np.random.default_rng(6))
    table = GridTriangulationTable.build(rig, step_px=4)
    assert table.correction_grid.shape == (0, 0, CORRECTION_DEGREE + 1)
    assert table.max_correction_error_px == 0.0
    out = PointMap(np.zeros((72, 96, 3), np.float32), np.zeros((72, 96), bool), "world")
    assert table.points(corr.u_proj, out=out) is out
    np.testing.assert_array_equal(out.valid, corr.valid)
    err = np.linalg.norm(out.points_mm[out.valid] - truth[out.valid], axis=-1)
    assert err.max() <= _mm_per_px(rig) * table.max_ray_error_px + F32_POINT_ROUNDING_MM


def test_grid_table_errors():
    rig = default_rig_model(camera_size=ImageSize(32, 24), projector_size=ImageSize(40, 30))
    table = GridTriangulationTable.build(rig, step_px=4)
    with pytest.raises(CalibrationError):
        table.points(np.zeros((10, 10)))
    with pytest.raises(ShapeError):
        table.points(np.zeros((24, 32)), np.zeros((3, 3), bool))
    with pytest.raises(InputError):
        table.points(np.zeros((24, 32), np.int32))
    with pytest.raises(InputError, match="dtype"):
        table.points(np.zeros((24, 32)), dtype=np.int16)
    with pytest.raises(ShapeError):
        table.points(
            np.zeros((24, 32)), out=PointMap(np.zeros((24, 32, 3), np.int32), np.zeros((24, 32), bool), "world")
        )
    with pytest.raises(InputError, match="step_px"):
        GridTriangulationTable.build(rig, step_px=0)
    with pytest.raises(InputError):
        GridTriangulationTable.build(rig, axis="uv")
    with pytest.raises(InputError):
        GridTriangulationTable.build("rig")
