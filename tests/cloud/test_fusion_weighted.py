"""fuse_weighted on synthetic views: inverse-variance precision, occlusions kept, other surfaces never merged."""

from __future__ import annotations

import numpy as np
import pytest

from lightscan._core.errors import InputError, ShapeError
from lightscan.cloud.fusion import FusionSettings, ViewCloud, fuse_weighted

DEPTH_MM = 500.0
SPACING_MM = 0.5
N_SIDE = 80
#: Relative tolerance on standard deviations estimated from ~6400 samples (1/sqrt(2n) ~ 1 %) plus
#: the small spread of the rays' angles: 5 %.
STD_REL_TOL = 0.05


def _grid() -> np.ndarray:
    g = (np.arange(N_SIDE) - N_SIDE / 2) * SPACING_MM
    x, y = np.meshgrid(g, g)
    return np.column_stack([x.ravel(), y.ravel()])


def _sampling(rng: np.random.Generator, shift: float) -> np.ndarray:
    """The grid jittered by up to a quarter spacing: two views never sample the same spots in step."""
    return _grid() + shift + rng.uniform(-SPACING_MM / 4, SPACING_MM / 4, (N_SIDE * N_SIDE, 2))


def _plane_view(centre_x: float, sigma_mm: float, rng: np.random.Generator, shift: float = 0.0) -> ViewCloud:
    """A view of the plane z = DEPTH_MM from a camera at (centre_x, 0, 0), noise along the camera's rays."""
    xy = _sampling(rng, shift)
    true = np.column_stack([xy, np.full(len(xy), DEPTH_MM)])
    centre = np.array([centre_x, 0.0, 0.0])
    rays = (true - centre) / np.linalg.norm(true - centre, axis=1)[:, None]
    noisy = true + rays * rng.normal(0.0, sigma_mm, len(xy))[:, None]
    return ViewCloud(noisy, np.full(len(xy), sigma_mm), centre)


def _z_error_std(points: np.ndarray) -> float:
    return float(np.std(points[:, 2] - DEPTH_MM))


def test_two_equal_views_are_sqrt_two_more_precise() -> None:
    rng = np.random.default_rng(0)
    sigma = 0.1
    views = [_plane_view(-100.0, sigma, rng), _plane_view(100.0, sigma, rng, shift=SPACING_MM / 2)]
    fused = fuse_weighted(views)
    merged = fused.n_views == 2
    assert merged.mean() > 0.9
    single = _z_error_std(views[0].points_mm)
    combined = _z_error_std(fused.points_mm[merged])
    print(f"single view z std {single:.4f} mm, fused {combined:.4f} mm (ratio {single / combined:.3f})")
    assert single / combined == pytest.approx(np.sqrt(2.0), rel=STD_REL_TOL)
    # the stated uncertainty follows: 1 / sqrt(2 / sigma^2) along the ray
    assert np.median(fused.sigma_mm[merged]) == pytest.approx(sigma / np.sqrt(2.0), rel=STD_REL_TOL)
    # one point per spot: about one view's worth of points, not two
    assert fused.count < 1.2 * views[0].count
    assert fused.summary()["duplicates_removed"] == 2 * views[0].count - fused.count


def test_weights_follow_the_uncertainties() -> None:
    """A precise and a noisy view: the fused points are nearly as good as the precise one, and better."""
    rng = np.random.default_rng(1)
    precise, noisy = _plane_view(-100.0, 0.05, rng), _plane_view(100.0, 0.15, rng, shift=SPACING_MM / 2)
    fused = fuse_weighted([noisy, precise])
    merged = fused.n_views == 2
    expected = 1.0 / np.sqrt(1 / 0.05**2 + 1 / 0.15**2)
    assert _z_error_std(fused.points_mm[merged]) == pytest.approx(expected, rel=2 * STD_REL_TOL)
    # the precise view's points are the ones kept
    assert np.mean(fused.view_index[merged] == 1) > 0.9


def test_occlusions_are_filled_and_other_surfaces_not_merged() -> None:
    rng = np.random.default_rng(2)
    a = _plane_view(-100.0, 0.05, rng)
    b = _plane_view(100.0, 0.05, rng, shift=SPACING_MM / 2)
    # view b also sees a patch no one else sees, 60 mm to the side (an occlusion of view a)
    extra = b.points_mm[:400] + np.array([60.0, 0.0, 0.0])
    # and a second surface 5 mm in front of the plane, seen only by b, over part of the overlap
    front = b.points_mm[400:800] - np.array([0.0, 0.0, 5.0])
    pts = np.concatenate([b.points_mm, extra, front])
    b2 = ViewCloud(pts, np.full(len(pts), 0.05), b.centre_mm)
    fused = fuse_weighted([a, b2])
    from_b = fused.view_index == 1
    src = fused.source_index[from_b]
    n_b = b.count
    kept_extra = np.isin(np.arange(n_b, n_b + 400), src)
    assert kept_extra.all()  # the occlusion is filled, as measured
    assert np.all(fused.n_views[from_b][np.isin(src, np.arange(n_b, n_b + 400))] == 1)
    # nothing on the plane moved toward the front surface
    on_plane = np.abs(fused.points_mm[:, 2] - DEPTH_MM) < 1.0
    assert np.all(np.abs(fused.points_mm[on_plane, 2] - DEPTH_MM) < 0.5)


def test_settings_and_inputs() -> None:
    assert FusionSettings.from_dict(FusionSettings(radius_mm=2.0).to_dict()) == FusionSettings(radius_mm=2.0)
    with pytest.raises(InputError, match="gate"):
        FusionSettings(gate=0.0)
    with pytest.raises(InputError, match="max_normal_deg"):
        FusionSettings(max_normal_deg=90.0)
    with pytest.raises(InputError, match="unknown keys"):
        FusionSettings.from_dict({"radius": 1.0})
    with pytest.raises(InputError, match="views"):
        fuse_weighted([])
    with pytest.raises(ShapeError, match="sigma_mm"):
        ViewCloud(np.zeros((3, 3)), np.ones(2), (0, 0, 0))
    with pytest.raises(InputError, match="finite"):
        ViewCloud(np.full((3, 3), np.nan), np.ones(3), (0, 0, 0))
    # unknown uncertainties: points kept as measured, never merged
    rng = np.random.default_rng(3)
    a = _plane_view(-100.0, 0.1, rng)
    unknown = ViewCloud(a.points_mm, np.full(a.count, np.nan), a.centre_mm)
    fused = fuse_weighted([unknown])
    assert fused.count == a.count and np.all(fused.n_views == 1) and np.isnan(fused.sigma_mm).all()
