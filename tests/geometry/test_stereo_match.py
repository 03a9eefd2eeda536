"""Camera-to-camera matching through projector coordinates, and the intersection of the matched rays."""

from __future__ import annotations

import numpy as np
import pytest

from lightscan._core.correspondence import Correspondence
from lightscan._core.errors import InputError
from lightscan._core.types import ImageSize
from lightscan.geometry.pose import Pose
from lightscan.geometry.stereo_match import (
    StereoMatch,
    match_along_epipolar,
    match_projector_coordinates,
    triangulate_matches,
)
from lightscan.sim.default_rig import scaled_rig_model

PROJ = ImageSize(400, 300)
#: Affine maps are fitted exactly: only float64 round-off remains (px).
EXACT_PX = 1e-9
#: Exact rays meet: round-off of the undistortion iterations and the 3x3 solve (mm).
EXACT_MM = 1e-6


def _corr(u: np.ndarray, v: np.ndarray, valid: np.ndarray | None = None) -> Correspondence:
    valid = np.ones(u.shape, bool) if valid is None else valid
    return Correspondence(np.where(valid, u, np.nan), np.where(valid, v, np.nan), valid, PROJ)


def test_affine_maps_are_matched_exactly() -> None:
    """Camera 1 sees the projector through an affine map: every match is its exact inverse."""
    rows, cols = np.mgrid[0:60, 0:80].astype(np.float64)
    ref = _corr(cols + 20.0, rows + 30.0)  # integer projector coordinates, like a Gray code's cells
    a = np.array([[0.8, 0.1], [-0.05, 0.9]])  # projector px per camera-1 px
    r1, c1 = np.mgrid[0:70, 0:90].astype(np.float64)
    u1 = a[0, 0] * c1 + a[0, 1] * r1 + 15.0
    v1 = a[1, 0] * c1 + a[1, 1] * r1 + 25.0
    m = match_projector_coordinates(ref, _corr(u1, v1))
    assert m.count > 0.8 * ref.valid.size
    uv = m.uv[m.valid]
    q = np.stack([ref.u_proj[m.valid] - 15.0, ref.v_proj[m.valid] - 25.0], axis=-1)
    np.testing.assert_allclose(uv, q @ np.linalg.inv(a).T, atol=EXACT_PX)
    np.testing.assert_allclose(m.jacobian[m.valid], np.broadcast_to(np.linalg.inv(a), (m.count, 2, 2)), atol=1e-9)
    # Leverage of a 7x7 fit near its centre: about 1/49, never more than at a window corner.
    assert np.all(m.leverage[m.valid] > 0) and np.median(m.leverage[m.valid]) < 2.0 / 49


def test_quantized_maps_are_matched_to_a_fraction_of_a_pixel() -> None:
    """A Gray code's staircase (coordinates rounded to projector pixels) still gives sub-pixel matches."""
    rows, cols = np.mgrid[0:60, 0:80].astype(np.float64)
    ref = _corr(cols + 20.0, rows + 30.0)
    scale = 0.7  # projector px per camera-1 px: 1.4 camera px per projector pixel
    r1, c1 = np.mgrid[0:140, 0:160].astype(np.float64)
    m = match_projector_coordinates(ref, _corr(np.rint(scale * c1 + 3.3), np.rint(scale * r1 + 5.6)))
    true_x = (ref.u_proj - 3.3) / scale
    true_y = (ref.v_proj - 5.6) / scale
    err = np.hypot(m.uv[..., 0] - true_x, m.uv[..., 1] - true_y)[m.valid]
    # One pixel's quantization is 1/sqrt(12) projector px = 0.41 camera px per axis (0.58 px in 2-D);
    # the window fit at least halves it.
    single_pixel_px = np.sqrt(2) / np.sqrt(12) / scale
    assert m.count > 0.8 * ref.valid.size
    assert float(np.sqrt(np.mean(err**2))) < single_pixel_px / 2


def test_points_on_a_plane_are_recovered_from_exact_matches() -> None:
    """Three cameras of the virtual rig, a plane at 500 mm: rays through exact projections meet at the points."""
    model = scaled_rig_model(0.125, n_cameras=3)
    cams, poses = model.cameras, model.cams_from_world
    shape = cams[0].size.shape
    rows, cols = np.mgrid[0 : shape[0], 0 : shape[1]]
    uv0 = np.stack([cols, rows], axis=-1).astype(np.float64)
    depth = 500.0 + 0.05 * (uv0[..., 0] - shape[1] / 2)  # a tilted plane
    points = cams[0].unproject(uv0, depth)  # world = camera 0
    matches = []
    for k in (1, 2):
        pk = points @ poses[k].rotation.T + poses[k].translation_mm
        uvk = cams[k].project(pk)
        valid = cams[k].contains(uvk)
        if k == 2:
            valid &= cols < shape[1] // 2  # camera 2 matches only the left half
        nan = np.full(shape, np.nan)
        matches.append(
            StereoMatch(np.where(valid[..., None], uvk, np.nan), valid, np.full((*shape, 2, 2), np.nan), nan, nan)
        )
    ref = _corr(uv0[..., 0], uv0[..., 1])
    pts = triangulate_matches(ref, matches, cams, poses)
    assert pts.count == int((matches[0].valid | matches[1].valid).sum())
    np.testing.assert_allclose(pts.points_mm[pts.valid], points[pts.valid], atol=EXACT_MM)
    assert float(np.nanmax(pts.residual_mm)) < EXACT_MM
    assert set(np.unique(pts.n_views[pts.valid]).tolist()) == {2, 3}
    assert pts.sigma_mm is None  # no decoder uncertainty given


def test_bad_inputs() -> None:
    rows, cols = np.mgrid[0:10, 0:10].astype(np.float64)
    both = _corr(cols, rows)
    u_only = Correspondence(cols, None, np.ones((10, 10), bool), PROJ)
    with pytest.raises(InputError, match="both projector coordinates"):
        match_projector_coordinates(u_only, both)
    other_projector = Correspondence(cols, rows, np.ones((10, 10), bool), ImageSize(64, 64))
    with pytest.raises(InputError, match="projector size"):
        match_projector_coordinates(both, other_projector)
    with pytest.raises(InputError, match="window_px"):
        match_projector_coordinates(both, both, window_px=0)
    model = scaled_rig_model(0.125, n_cameras=2)
    with pytest.raises(InputError, match="one match per camera"):
        triangulate_matches(both, [], model.cameras, model.cams_from_world)
    cams = (model.cameras[0], model.cameras[1])
    with pytest.raises(InputError, match="centres coincide"):
        match_along_epipolar(both, both, cams, Pose.identity())
    with pytest.raises(InputError, match="'v' decoded"):
        match_along_epipolar(u_only, u_only, cams, model.cams_from_world[1], axis="v")
