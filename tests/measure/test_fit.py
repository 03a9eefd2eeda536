"""Geometric fits: exact round trips, noisy fits within their uncertainties, RANSAC, errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lightscan._core.errors import FileFormatError, InputError, ShapeError
from lightscan.measure import (
    CircleFit,
    CylinderFit,
    LineFit,
    PlaneFit,
    SphereFit,
    fit_circle,
    fit_cylinder,
    fit_from_dict,
    fit_line,
    fit_plane,
    fit_sphere,
)

#: Exact points -> parameters (mm, and for unit vectors dimensionless).
EXACT_TOL = 1e-9
#: Point noise of the noisy tests (mm).
NOISE_MM = 0.02
#: A parameter of a noisy fit lies within this many of its standard deviations (a 1e-4 two-sided
#: Gaussian tail per parameter; the seeds are fixed).
Z_NOISY = 4.0
#: RANSAC on 25 % outliers against the clean least-squares fit, in units of the clean fit's sigma.
#: The consensus fit uses the same inliers up to the few outliers that land within the threshold,
#: so it may differ by about one sigma; 3 leaves room and still catches an outlier-dragged fit
#: (the plain least squares of the same data is off by hundreds of sigma).
Z_RANSAC = 3.0
OUTLIER_FRACTION = 0.25

CENTRE = np.array([12.0, -7.0, 420.0])
RADIUS = 15.0


def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def _basis(d):
    a = np.eye(3)[int(np.argmin(np.abs(d)))]
    e1 = _unit(np.cross(d, a))
    return e1, np.cross(d, e1)


def sphere_cap(n, rng, half_angle=1.22):  # 70 degrees
    """Points on the camera-facing cap of the sphere (the part a camera at the origin sees)."""
    cos_t = rng.uniform(np.cos(half_angle), 1.0, n)
    phi = rng.uniform(0, 2 * np.pi, n)
    sin_t = np.sqrt(1 - cos_t**2)
    d = np.column_stack([sin_t * np.cos(phi), sin_t * np.sin(phi), -cos_t])
    return CENTRE + RADIUS * d


NORMAL = _unit([0.15, -0.25, -1.0])


def plane_points(n, rng):
    e1, e2 = _basis(NORMAL)
    st = rng.uniform(-60, 60, (n, 2))
    return CENTRE + st[:, :1] * e1 + st[:, 1:] * e2


AXIS = _unit([1.0, 0.3, 0.1])
AXIS_POINT = np.array([0.0, 5.0, 380.0])
CYL_RADIUS = 20.0


def cylinder_points(n, rng, arc=2.8):  # 160 degrees
    e1, e2 = _basis(AXIS)
    t = rng.uniform(-arc / 2, arc / 2, n) + np.pi  # the side facing -z roughly
    h = rng.uniform(-40, 40, n)
    return AXIS_POINT + np.outer(h, AXIS) + CYL_RADIUS * (np.outer(np.cos(t), e1) + np.outer(np.sin(t), e2))


CIRCLE_NORMAL = _unit([0.2, 0.1, -1.0])
CIRCLE_RADIUS = 8.0


def circle_points_3d(n, rng):
    e1, e2 = _basis(CIRCLE_NORMAL)
    t = rng.uniform(0, 2 * np.pi, n)
    return CENTRE + CIRCLE_RADIUS * (np.outer(np.cos(t), e1) + np.outer(np.sin(t), e2))


def circle_points_2d(n, rng):
    t = rng.uniform(0, 2 * np.pi, n)
    return np.array([3.0, -4.0]) + CIRCLE_RADIUS * np.column_stack([np.cos(t), np.sin(t)])


LINE_DIR = _unit([0.8, 0.5, 0.3])


def line_points_3d(n, rng):
    return CENTRE + np.outer(rng.uniform(-50, 50, n), LINE_DIR)


def _z(fit, name, truth):
    return abs(fit.parameters[name] - truth) / fit.std[name]


# --------------------------------------------------------------------------- exact round trips


def test_plane_exact():
    p = plane_points(200, np.random.default_rng(1))
    fit = fit_plane(p)
    assert isinstance(fit, PlaneFit)
    assert np.allclose(fit.normal, NORMAL, atol=EXACT_TOL)
    assert fit.normal[2] < 0
    assert abs(fit.offset_mm - (-NORMAL @ CENTRE)) < EXACT_TOL
    assert np.abs(fit.residuals_mm).max() < EXACT_TOL
    assert np.allclose(fit.point_mm, p.mean(axis=0), atol=EXACT_TOL)


def test_sphere_exact_free_and_fixed_radius():
    p = sphere_cap(300, np.random.default_rng(2))
    fit = fit_sphere(p)
    assert np.allclose(fit.centre_mm, CENTRE, atol=EXACT_TOL)
    assert abs(fit.radius_mm - RADIUS) < EXACT_TOL
    fixed = fit_sphere(p, radius_mm=RADIUS)
    assert fixed.radius_fixed and fixed.std["radius_mm"] == 0.0
    assert np.allclose(fixed.centre_mm, CENTRE, atol=EXACT_TOL)


def test_cylinder_exact():
    p = cylinder_points(400, np.random.default_rng(3))
    fit = fit_cylinder(p)
    assert np.allclose(fit.axis_direction, AXIS, atol=EXACT_TOL)
    assert abs(fit.radius_mm - CYL_RADIUS) < EXACT_TOL
    # axis point: on the true axis, and the closest axis point to the centroid
    w = fit.axis_point_mm - AXIS_POINT
    assert np.linalg.norm(w - (w @ AXIS) * AXIS) < EXACT_TOL
    assert abs((p.mean(axis=0) - fit.axis_point_mm) @ fit.axis_direction) < EXACT_TOL


def test_circle_exact_3d_and_2d():
    rng = np.random.default_rng(4)
    fit = fit_circle(circle_points_3d(100, rng))
    assert np.allclose(fit.centre_mm, CENTRE, atol=EXACT_TOL)
    assert fit.normal is not None and np.allclose(fit.normal, CIRCLE_NORMAL, atol=EXACT_TOL)
    assert abs(fit.radius_mm - CIRCLE_RADIUS) < EXACT_TOL
    fit2 = fit_circle(circle_points_2d(50, rng))
    assert fit2.normal is None and fit2.centre_mm.shape == (2,)
    assert np.allclose(fit2.centre_mm, [3.0, -4.0], atol=EXACT_TOL)
    assert abs(fit2.radius_mm - CIRCLE_RADIUS) < EXACT_TOL


def test_line_exact_3d_and_2d_signed():
    rng = np.random.default_rng(5)
    p = line_points_3d(50, rng)
    fit = fit_line(p)
    assert np.allclose(fit.direction, LINE_DIR, atol=EXACT_TOL)
    w = fit.point_mm - CENTRE
    assert np.linalg.norm(w - (w @ LINE_DIR) * LINE_DIR) < EXACT_TOL
    p2 = np.array([1.0, 2.0]) + np.outer(rng.uniform(-10, 10, 30), [0.6, 0.8])
    fit2 = fit_line(p2)
    assert np.allclose(fit2.direction, [0.6, 0.8], atol=EXACT_TOL)
    # signed in 2-D: positive on the left of the direction
    d = fit2.distance(np.array([[1.0 - 0.8, 2.0 + 0.6], [1.0 + 0.8, 2.0 - 0.6]]))
    assert np.allclose(d, [1.0, -1.0], atol=EXACT_TOL)
    # unsigned in 3-D
    e1, _ = _basis(LINE_DIR)
    assert np.allclose(fit.distance(np.array([CENTRE + 2 * e1, CENTRE - 2 * e1])), [2.0, 2.0], atol=EXACT_TOL)


# --------------------------------------------------------------------------- noisy fits


def _noisy(p, rng):
    return p + rng.normal(0, NOISE_MM, p.shape)


def test_noisy_fits_within_their_uncertainty():
    rng = np.random.default_rng(6)
    sphere = fit_sphere(_noisy(sphere_cap(2000, rng), rng))
    for name, truth in zip(sphere.parameter_names, [*CENTRE, RADIUS], strict=True):
        assert _z(sphere, name, truth) < Z_NOISY, name
    plane = fit_plane(_noisy(plane_points(2000, rng), rng))
    for name, truth in zip(plane.parameter_names, [*NORMAL, -NORMAL @ CENTRE], strict=True):
        assert _z(plane, name, truth) < Z_NOISY, name
    cyl = fit_cylinder(_noisy(cylinder_points(2000, rng), rng))
    assert _z(cyl, "radius_mm", CYL_RADIUS) < Z_NOISY
    for i, a in enumerate("xyz"):
        assert _z(cyl, f"axis_direction_{a}", AXIS[i]) < Z_NOISY
    circ = fit_circle(_noisy(circle_points_3d(500, rng), rng))
    assert _z(circ, "radius_mm", CIRCLE_RADIUS) < Z_NOISY
    for i, a in enumerate("xyz"):
        assert _z(circ, f"centre_{a}_mm", CENTRE[i]) < Z_NOISY
    line = fit_line(_noisy(line_points_3d(500, rng), rng))
    for i, a in enumerate("xyz"):
        assert _z(line, f"direction_{a}", LINE_DIR[i]) < Z_NOISY


def test_a_posteriori_and_a_priori_covariance():
    """Without sigma the covariance is scaled by the residual variance; with sigma it is a-priori + chi2."""
    rng = np.random.default_rng(7)
    p = _noisy(sphere_cap(3000, rng), rng)
    post = fit_sphere(p)
    prior = fit_sphere(p, sigma_mm=NOISE_MM)
    assert post.chi2_reduced is None
    assert prior.chi2_reduced is not None
    # the residual variance estimates NOISE_MM**2: chi2 ~ 1 within 4 sd of its sampling spread sqrt(2/dof)
    assert abs(prior.chi2_reduced - 1.0) < 4 * np.sqrt(2 / prior.dof)
    assert np.allclose(post.covariance, prior.covariance * prior.chi2_reduced, rtol=1e-6)
    # a stated sigma 10x too small shows as chi2 ~ 100
    small = fit_sphere(p, sigma_mm=NOISE_MM / 10)
    assert small.chi2_reduced is not None and small.chi2_reduced > 50
    assert small.std["radius_mm"] < post.std["radius_mm"] / 5


def test_per_point_sigma_weights_the_fit():
    """Points with a large stated sigma barely pull the fit: a few displaced points, down-weighted."""
    rng = np.random.default_rng(8)
    p = _noisy(plane_points(1000, rng), rng)
    p[:20] += 2.0 * NORMAL  # 20 points 2 mm off the plane
    sigma = np.full(len(p), NOISE_MM)
    sigma[:20] = 100.0
    weighted = fit_plane(p, sigma_mm=sigma)
    plain = fit_plane(p)
    truth = -NORMAL @ CENTRE
    assert abs(weighted.offset_mm - truth) < Z_NOISY * weighted.std["offset_mm"]
    assert abs(plain.offset_mm - truth) > 10 * weighted.std["offset_mm"]


# --------------------------------------------------------------------------- RANSAC


def _with_outliers(p, rng, scale_mm=4.0):
    q = p.copy()
    k = int(OUTLIER_FRACTION * len(q))
    idx = rng.choice(len(q), k, replace=False)
    q[idx] += rng.uniform(-scale_mm, scale_mm, (k, q.shape[1]))
    q[idx] += np.sign(rng.uniform(-1, 1, (k, 1))) * 1.0  # at least ~1 mm off
    return q, idx


def _reanchored(fit, ref):
    """``fit``'s parameters with a line's or axis' point moved to the one closest to ``ref``'s point.

    A line's point is the one closest to the inliers' centroid; the two fits have different
    inliers, so their points differ along the line by design, not by error.
    """
    params = dict(fit.parameters)
    for point, direction in (("axis_point", "axis_direction"), ("point", "direction")):
        names = [n for n in fit.parameter_names if n.startswith(point + "_")]
        if not names or direction + "_x" not in params:
            continue
        p = np.array([params[n] for n in names])
        d = np.array([params[n] for n in fit.parameter_names if n.startswith(direction + "_")])
        p_ref = np.array([ref.parameters[n] for n in names])
        p = p + ((p_ref - p) @ d) * d
        params.update(zip(names, p, strict=True))
    return params


@pytest.mark.parametrize(
    ("make", "fit"),
    [
        (sphere_cap, fit_sphere),
        (plane_points, fit_plane),
        (cylinder_points, fit_cylinder),
        (circle_points_3d, fit_circle),
        (circle_points_2d, fit_circle),
        (line_points_3d, fit_line),
    ],
    ids=["sphere", "plane", "cylinder", "circle3d", "circle2d", "line3d"],
)
@pytest.mark.parametrize("with_sigma", [False, True], ids=["lmeds", "sigma"])
def test_ransac_matches_the_clean_fit(make, fit, with_sigma):
    rng = np.random.default_rng(9)
    clean = _noisy(make(800, rng), rng)
    dirty, idx = _with_outliers(clean, rng)
    sigma = NOISE_MM if with_sigma else None
    ref = fit(clean, sigma_mm=sigma)
    robust = fit(dirty, method="ransac", sigma_mm=sigma, rng=1)
    naive = fit(dirty, sigma_mm=sigma)
    assert robust.method == "ransac"
    # nearly every outlier rejected, nearly every clean point kept
    assert robust.inliers[idx].mean() < 0.1
    keep = np.ones(len(dirty), bool)
    keep[idx] = False
    assert robust.inliers[keep].mean() > 0.97
    got = _reanchored(robust, ref)
    for name in ref.parameter_names:
        sd = ref.std[name]
        if sd == 0:
            continue
        assert abs(got[name] - ref.parameters[name]) < Z_RANSAC * sd, name
    worst_naive = max(
        abs(naive.parameters[n] - ref.parameters[n]) / ref.std[n] for n in ref.parameter_names if ref.std[n] > 0
    )
    assert worst_naive > 10 * Z_RANSAC  # the outliers do matter: the test would catch a non-robust fit
    # residuals are reported for every point, outliers included
    assert robust.residuals_mm.shape == (len(dirty),)
    assert np.allclose(robust.residuals_mm, robust.distance(dirty), atol=1e-9)


def test_ransac_threshold_and_trim():
    rng = np.random.default_rng(10)
    dirty, _ = _with_outliers(_noisy(plane_points(600, rng), rng), rng)
    fit = fit_plane(dirty, method="ransac", threshold_mm=4 * NOISE_MM)
    assert fit.threshold_mm == pytest.approx(4 * NOISE_MM)
    assert np.all(np.abs(fit.residuals_mm[fit.inliers]) <= 4 * NOISE_MM)
    trimmed = fit_plane(dirty, method="ransac", threshold_mm=4 * NOISE_MM, trim_sigma=2.5)
    assert 0 < trimmed.n_inliers < fit.n_inliers
    # the trimming stops when every inlier is within 2.5 RMS of its own fit
    assert np.all(np.abs(trimmed.residuals_mm[trimmed.inliers]) <= 2.5 * trimmed.rms_mm)
    # trimming applies to plain least squares too, with sigma: 2.5 sigma_i
    lsq = fit_plane(_noisy(plane_points(600, rng), rng), sigma_mm=NOISE_MM, trim_sigma=2.5)
    assert lsq.method == "lsq" and lsq.n_inliers < lsq.n_points


def test_ransac_is_reproducible():
    rng = np.random.default_rng(11)
    dirty, _ = _with_outliers(_noisy(sphere_cap(400, rng), rng), rng)
    a = fit_sphere(dirty, method="ransac", rng=5)
    b = fit_sphere(dirty, method="ransac", rng=np.random.default_rng(5))
    assert np.array_equal(a.inliers, b.inliers) and np.array_equal(a.centre_mm, b.centre_mm)


# --------------------------------------------------------------------------- errors


def test_degenerate_inputs_raise_input_error():
    rng = np.random.default_rng(12)
    line = line_points_3d(20, rng)
    with pytest.raises(InputError, match="collinear"):
        fit_plane(line)
    with pytest.raises(InputError, match="coplanar"):
        fit_sphere(plane_points(50, rng))
    with pytest.raises(InputError, match="coplanar"):
        fit_cylinder(plane_points(50, rng))
    with pytest.raises(InputError, match="collinear"):
        fit_circle(line)
    with pytest.raises(InputError, match="collinear"):
        fit_circle(line[:, :2])
    with pytest.raises(InputError, match="identical"):
        fit_line(np.ones((5, 3)))
    with pytest.raises(InputError, match="at least 4 points, got 3"):
        fit_sphere(sphere_cap(3, rng))
    with pytest.raises(InputError, match="at least 3 points, got 2"):
        fit_plane(plane_points(2, rng))
    with pytest.raises(InputError, match="collinear"):
        fit_sphere(line, radius_mm=5.0)


def test_bad_inputs_raise_with_a_message_naming_the_parameter():
    rng = np.random.default_rng(13)
    p = plane_points(20, rng)
    bad = p.copy()
    bad[3, 1] = np.nan
    with pytest.raises(InputError, match=r"points_mm: expected finite coordinates, got 1 of 20"):
        fit_plane(bad)
    with pytest.raises(ShapeError, match=r"points_mm: expected shape \(N, 3\), got \(20, 2\)"):
        fit_plane(p[:, :2])
    with pytest.raises(ShapeError, match=r"sigma_mm: expected a scalar or shape \(20,\)"):
        fit_plane(p, sigma_mm=np.ones(5))
    with pytest.raises(InputError, match="sigma_mm: expected finite values > 0"):
        fit_plane(p, sigma_mm=0.0)
    with pytest.raises(InputError, match="method: expected one of 'lsq', 'ransac', got 'huber'"):
        fit_plane(p, method="huber")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="threshold_mm"):
        fit_plane(p, method="ransac", threshold_mm=-1.0)
    with pytest.raises(InputError, match="radius_mm"):
        fit_sphere(sphere_cap(20, rng), radius_mm=0.0)


# --------------------------------------------------------------------------- results


def test_result_fields_and_dict_round_trip():
    rng = np.random.default_rng(14)
    fits = [
        fit_plane(_noisy(plane_points(100, rng), rng)),
        fit_sphere(_noisy(sphere_cap(100, rng), rng), sigma_mm=NOISE_MM),
        fit_cylinder(_noisy(cylinder_points(200, rng), rng), method="ransac"),
        fit_circle(_noisy(circle_points_3d(60, rng), rng)),
        fit_circle(_noisy(circle_points_2d(60, rng), rng)),
        fit_line(_noisy(line_points_3d(60, rng), rng)),
    ]
    types = (PlaneFit, SphereFit, CylinderFit, CircleFit, CircleFit, LineFit)
    for fit, kind in zip(fits, types, strict=True):
        assert isinstance(fit, kind)
        n = fit.n_points
        assert fit.residuals_mm.shape == (n,) and fit.inliers.shape == (n,)
        assert fit.n_inliers == int(fit.inliers.sum())
        k = len(fit.parameter_names)
        assert fit.covariance.shape == (k, k)
        assert set(fit.std) == set(fit.parameter_names)
        assert fit.rms_mm == pytest.approx(np.sqrt(np.mean(fit.residuals_mm[fit.inliers] ** 2)))
        text = json.dumps(fit.to_dict())
        back = fit_from_dict(json.loads(text))
        assert type(back) is type(fit)
        assert np.array_equal(back.residuals_mm, fit.residuals_mm)
        assert np.array_equal(back.covariance, fit.covariance)
        assert back.parameters == fit.parameters
        assert back.chi2_reduced == fit.chi2_reduced
        with pytest.raises(AttributeError):
            fit.method = "lsq"  # type: ignore[misc]
    with pytest.raises(FileFormatError, match="kind"):
        fit_from_dict({"kind": "torus"})
    with pytest.raises(FileFormatError, match="version"):
        fit_from_dict({**fits[0].to_dict(), "version": 99})
    data = fits[0].to_dict()
    del data["normal"]
    with pytest.raises(FileFormatError, match="normal"):
        fit_from_dict(data)


def test_unit_vector_covariance_is_tangent():
    """The covariance of a fitted unit normal has no component along the normal (the unit constraint)."""
    rng = np.random.default_rng(15)
    fit = fit_plane(_noisy(plane_points(300, rng), rng))
    cov_n = fit.covariance[:3, :3]
    assert abs(fit.normal @ cov_n @ fit.normal) < 1e-6 * np.trace(cov_n)


def test_viewpoint_projects_the_along_ray_sigma():
    """Noise along the camera rays: the residual's sd is sigma |cos theta|; with the viewpoint chi2 ~ 1."""
    rng = np.random.default_rng(16)
    p = sphere_cap(4000, rng, half_angle=1.4)
    rays = p / np.linalg.norm(p, axis=1, keepdims=True)  # camera at the origin
    noisy = p + rays * rng.normal(0, NOISE_MM, (len(p), 1))
    plain = fit_sphere(noisy, sigma_mm=NOISE_MM)
    projected = fit_sphere(noisy, sigma_mm=NOISE_MM, viewpoint_mm=[0.0, 0.0, 0.0])
    assert plain.chi2_reduced is not None and projected.chi2_reduced is not None
    assert plain.chi2_reduced < 0.8  # the along-ray sigma overstates oblique residuals
    assert abs(projected.chi2_reduced - 1.0) < 4 * np.sqrt(2 / projected.dof)
    assert projected.viewpoint_mm is not None and plain.viewpoint_mm is None
    assert projected.std["radius_mm"] < plain.std["radius_mm"]
    assert _z(projected, "radius_mm", RADIUS) < Z_NOISY
    with pytest.raises(InputError, match="viewpoint_mm"):
        fit_sphere(noisy, viewpoint_mm=[0.0, 0.0, 0.0])
    back = fit_from_dict(json.loads(json.dumps(projected.to_dict())))
    assert np.array_equal(back.viewpoint_mm, projected.viewpoint_mm)
