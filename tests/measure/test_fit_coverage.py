"""Do the fits' standard uncertainties mean what they say? Coverage over many noise seeds.

For a parameter with estimate ``x``, standard uncertainty ``s`` and true value ``t``, the
fraction of runs with ``|x - t| <= s`` should be 68.27 % and with ``|x - t| <= 2 s`` 95.45 %.
Over ``n`` independent runs the observed fraction is binomial: standard deviation
``sqrt(p (1 - p) / n)``; a check passes within ``Z_BINOMIAL`` of those (about a hundred checks
at a two-sided 4.7e-4 each: a family-wise false alarm of a few percent, and the seeds are
fixed, so a pass is reproducible).

(a) Synthetic: isotropic Gaussian noise on exact points of each shape, a-posteriori covariance
    (no sigma) and a-priori covariance (the true sigma given).
(b) The virtual rig (slow): a sphere and a tilted plane rendered once on ``scaled_rig_model(0.25)``,
    captured with fresh camera noise per seed, decoded with the heterodyne phase codec (its noise
    model set to the camera's), triangulated by the product path, fitted with the scan's own
    ``sigma_mm`` (``point_sigma_mm``) projected onto the surface normals (``viewpoint_mm`` = the
    camera centre). What was found:

    - the camera noise is white (the renderer adds it after the blur): neighbouring points'
      errors are uncorrelated (asserted in ``test_point_uncertainty.py``), so no effective-sample
      correction is needed; with the along-ray sigma projected onto the normals the fits'
      ``chi2_reduced`` is 1.01 and the covariance describes the scatter over the seeds within
      the binomial tolerance (asserted below): measured sd / stated sd 0.91-1.09 for the plane,
      0.79-0.93 for the sphere (its stated uncertainty is on the conservative side);
    - the truth is *not* covered for every parameter: the reconstruction has systematic errors the
      noise covariance cannot contain -- the product path's grid tables (within
      ``FAST_TRIANGULATION_TOLERANCE_MM``: the tilted plane's normal is off by ~1e-4 rad and its
      offset by ~0.01 mm) and the decoding of blurred fringes on the curved sphere (its centre
      moves ~0.02 mm along the baseline, x). With several thousand points the noise standard
      uncertainties are 0.003-0.008 mm, so these biases are several sigma (measured: sphere
      centre x +0.019 mm = 6 sd, radius -0.007 mm = 1.3 sd; plane normal x -9e-5 = 12 sd,
      offset +0.006 mm = 4 sd). The test prints the
      measured coverage of the truth and asserts the systematic errors stay within the
      bounds below; a user needing trueness adds a systematic term (calibration, tables) to the
      fits' noise uncertainty.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage

from lightscan.geometry.grid_triangulate import triangulate_fast
from lightscan.geometry.uncertainty import point_sigma_mm
from lightscan.measure import fit_circle, fit_cylinder, fit_line, fit_plane, fit_sphere
from lightscan.patterns.registry import codec_from_name
from lightscan.sim.default_rig import scaled_rig_model
from lightscan.sim.renderer import Renderer, RenderSettings
from lightscan.sim.scene import Plane, Scene, Sphere

P1 = math.erf(1 / math.sqrt(2))  # 0.6827
P2 = math.erf(2 / math.sqrt(2))  # 0.9545
#: Binomial tolerance in standard deviations of the observed fraction.
Z_BINOMIAL = 3.5
N_SYNTHETIC = 200
N_RIG = 50
NOISE_MM = 0.05


def _tolerance(p: float, n: int) -> float:
    return Z_BINOMIAL * math.sqrt(p * (1 - p) / n)


def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def _basis(d):
    a = np.eye(3)[int(np.argmin(np.abs(d)))]
    e1 = _unit(np.cross(d, a))
    return e1, np.cross(d, e1)


def _closest_on_line(point, direction, q):
    return point + ((q - point) @ direction) * direction


# --------------------------------------------------------------------------- (a) synthetic shapes
#
# Each case: exact points for a seed, and the true parameter vector for a fit (point-like
# parameters depend on the fit's inliers' centroid: the axis point closest to it).

CENTRE = np.array([10.0, -5.0, 450.0])
NORMAL = _unit([0.15, -0.25, -1.0])
AXIS = _unit([1.0, 0.3, 0.1])
LINE_DIR = _unit([0.8, 0.5, 0.3])
LINE_DIR_2D = _unit([0.6, 0.8])


def _sphere(rng):
    d = rng.normal(size=(300, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d[:, 2] = -np.abs(d[:, 2])  # the half facing the camera
    return CENTRE + 15.0 * d, lambda fit, pts: [*CENTRE, 15.0]


def _plane(rng):
    e1, e2 = _basis(NORMAL)
    st = rng.uniform(-40, 40, (300, 2))
    return CENTRE + st[:, :1] * e1 + st[:, 1:] * e2, lambda fit, pts: [*NORMAL, -NORMAL @ CENTRE]


def _cylinder(rng):
    e1, e2 = _basis(AXIS)
    t = rng.uniform(-1.4, 1.4, 400) + np.pi
    h = rng.uniform(-30, 30, 400)
    pts = CENTRE + np.outer(h, AXIS) + 20.0 * (np.outer(np.cos(t), e1) + np.outer(np.sin(t), e2))

    def truth(fit, noisy):
        c = noisy[fit.inliers].mean(axis=0)
        return [*_closest_on_line(CENTRE, AXIS, c), *AXIS, 20.0]

    return pts, truth


def _circle3d(rng):
    e1, e2 = _basis(NORMAL)
    t = rng.uniform(0, 2 * np.pi, 120)
    return CENTRE + 8.0 * (np.outer(np.cos(t), e1) + np.outer(np.sin(t), e2)), lambda fit, pts: [
        *CENTRE,
        *NORMAL,
        8.0,
    ]


def _circle2d(rng):
    t = rng.uniform(0, 2 * np.pi, 120)
    c = np.array([3.0, -4.0])
    return c + 8.0 * np.column_stack([np.cos(t), np.sin(t)]), lambda fit, pts: [*c, 8.0]


def _line3d(rng):
    pts = CENTRE + np.outer(rng.uniform(-40, 40, 100), LINE_DIR)

    def truth(fit, noisy):
        return [*_closest_on_line(CENTRE, LINE_DIR, noisy[fit.inliers].mean(axis=0)), *LINE_DIR]

    return pts, truth


def _line2d(rng):
    p0 = np.array([1.0, 2.0])
    pts = p0 + np.outer(rng.uniform(-40, 40, 100), LINE_DIR_2D)

    def truth(fit, noisy):
        return [*_closest_on_line(p0, LINE_DIR_2D, noisy[fit.inliers].mean(axis=0)), *LINE_DIR_2D]

    return pts, truth


CASES = {
    "sphere": (_sphere, fit_sphere),
    "plane": (_plane, fit_plane),
    "cylinder": (_cylinder, fit_cylinder),
    "circle3d": (_circle3d, fit_circle),
    "circle2d": (_circle2d, fit_circle),
    "line3d": (_line3d, fit_line),
    "line2d": (_line2d, fit_line),
}


def _coverage(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.abs(z)
    return (a <= 1).mean(axis=0), (a <= 2).mean(axis=0)


@pytest.mark.parametrize("with_sigma", [False, True], ids=["a_posteriori", "a_priori"])
@pytest.mark.parametrize("case", list(CASES))
def test_synthetic_coverage(case, with_sigma):
    make, fit_fn = CASES[case]
    zs, names = [], None
    for seed in range(N_SYNTHETIC):
        rng = np.random.default_rng(seed)
        exact, truth_of = make(rng)
        noisy = exact + rng.normal(0, NOISE_MM, exact.shape)
        fit = fit_fn(noisy, sigma_mm=NOISE_MM if with_sigma else None)
        truth = np.asarray(truth_of(fit, noisy))
        est = np.array(list(fit.parameters.values()))
        sd = np.array(list(fit.std.values()))
        names = fit.parameter_names
        zs.append((est - truth) / sd)
    c1, c2 = _coverage(np.array(zs))
    for name, f1, f2 in zip(names, c1, c2, strict=True):
        print(f"{case} {'sigma' if with_sigma else 'no sigma'} {name}: {f1:.3f} within 1 sd, {f2:.3f} within 2 sd")
    assert np.all(np.abs(c1 - P1) < _tolerance(P1, N_SYNTHETIC)), dict(zip(names, c1, strict=True))
    assert np.all(np.abs(c2 - P2) < _tolerance(P2, N_SYNTHETIC)), dict(zip(names, c2, strict=True))


def test_fixed_radius_sphere_coverage():
    zs = []
    for seed in range(N_SYNTHETIC):
        rng = np.random.default_rng(seed)
        exact, _ = _sphere(rng)
        fit = fit_sphere(exact + rng.normal(0, NOISE_MM, exact.shape), radius_mm=15.0, sigma_mm=NOISE_MM)
        zs.append((fit.centre_mm - CENTRE) / [fit.std[n] for n in fit.parameter_names[:3]])
    c1, c2 = _coverage(np.array(zs))
    assert np.all(np.abs(c1 - P1) < _tolerance(P1, N_SYNTHETIC))
    assert np.all(np.abs(c2 - P2) < _tolerance(P2, N_SYNTHETIC))


# --------------------------------------------------------------------------- (b) the virtual rig

RIG_SPHERE_CENTRE = np.array([0.0, 0.0, 500.0])
RIG_SPHERE_RADIUS = 40.0
RIG_PLANE_POINT = np.array([0.0, 0.0, 560.0])
RIG_PLANE_NORMAL = _unit([0.2, -0.1, -1.0])
#: Pixels this far from an object's outline are left out (blur mixes the two surfaces there).
EDGE_MARGIN_PX = 3
#: Bounds of the systematic error (seeds' mean minus truth) on this rig; measured: sphere centre
#: x 0.019 mm (decoding of blurred fringes on the curved surface), the rest <= 0.008 mm; plane
#: normal 9.6e-5 rad and offset 0.006 mm (the grid tables). Twice the measured values.
SPHERE_SYSTEMATIC_MM = 0.04
PLANE_SYSTEMATIC_RAD = 2e-4
PLANE_SYSTEMATIC_MM = 0.02
#: The empirical standard deviation over N_RIG seeds against the mean stated one: the sample sd's
#: relative spread is 1 / sqrt(2 (N_RIG - 1)) = 0.10; 3.5 of those.
SD_RATIO_TOL = 3.5 / math.sqrt(2 * (N_RIG - 1))
#: chi2_reduced of the rig fits with the projected sigma: ~1 (the decoder's noise model is a
#: Gaussian approximation good to a few percent).
CHI2_TOL = 0.1


@pytest.fixture(scope="module")
def rig_runs():
    model = scaled_rig_model(0.25)
    settings = RenderSettings()
    scene = Scene(
        (
            Sphere(RIG_SPHERE_CENTRE, RIG_SPHERE_RADIUS, albedo=0.9),
            Plane(RIG_PLANE_POINT, RIG_PLANE_NORMAL, albedo=0.8),
        )
    )
    renderer = Renderer(scene, model, 0, settings)
    truth = renderer.truth
    codec = codec_from_name(
        "heterodyne",
        model.projector.size,
        axes="u",
        read_noise_dn=settings.read_noise_dn,
        electrons_per_dn=settings.electrons_per_dn,
    )
    frames = codec.generate()
    masks = [ndimage.binary_erosion(truth.object_index == i, iterations=EDGE_MARGIN_PX) for i in (0, 1)]
    camera_centre = np.zeros(3)  # camera 0 at the origin of the world frame
    spheres, planes = [], []
    for seed in range(N_RIG):
        rng = np.random.default_rng(10_000 + seed)
        corr = codec.decode(np.array([renderer.render(f, rng=rng) for f in frames]))
        pm = triangulate_fast(corr, model)
        sigma = point_sigma_mm(corr, model)
        use = [pm.valid & m & np.isfinite(sigma) for m in masks]
        spheres.append(fit_sphere(pm.points_mm[use[0]], sigma_mm=sigma[use[0]], viewpoint_mm=camera_centre))
        planes.append(fit_plane(pm.points_mm[use[1]], sigma_mm=sigma[use[1]], viewpoint_mm=camera_centre))
    return spheres, planes


def _table(fits):
    names = fits[0].parameter_names
    est = np.array([[f.parameters[n] for n in names] for f in fits])
    sd = np.array([[f.std[n] for n in names] for f in fits])
    return names, est, sd


@pytest.mark.slow
def test_rig_covariance_describes_the_scatter(rig_runs):
    """Coverage of the seeds' mean (the reconstruction's expectation) and sd ratio: nominal."""
    for fits in rig_runs:
        names, est, sd = _table(fits)
        chi2 = np.array([f.chi2_reduced for f in fits])
        print(f"{type(fits[0]).__name__}: {fits[0].n_points} points, chi2_reduced {chi2.mean():.3f}")
        assert abs(chi2.mean() - 1.0) < CHI2_TOL
        mean = est.mean(axis=0)
        # the mean is estimated from the same runs: scale by sqrt(n / (n - 1))
        z = (est - mean) / sd * math.sqrt(N_RIG / (N_RIG - 1))
        c1, c2 = _coverage(z)
        ratio = est.std(axis=0, ddof=1) / sd.mean(axis=0)
        for i, n in enumerate(names):
            print(f"  {n}: sd ratio {ratio[i]:.2f}, about the mean {c1[i]:.2f} / {c2[i]:.2f} within 1 / 2 sd")
        assert np.all(np.abs(ratio - 1) < SD_RATIO_TOL)
        assert np.all(np.abs(c1 - P1) < _tolerance(P1, N_RIG))
        assert np.all(np.abs(c2 - P2) < _tolerance(P2, N_RIG))


@pytest.mark.slow
def test_rig_truth_coverage_and_systematic_error(rig_runs):
    """Against the truth: the coverage is reported, the systematic error is bounded."""
    spheres, planes = rig_runs
    truths = (
        np.array([*RIG_SPHERE_CENTRE, RIG_SPHERE_RADIUS]),
        np.array([*RIG_PLANE_NORMAL, -RIG_PLANE_NORMAL @ RIG_PLANE_POINT]),
    )
    for fits, truth in zip((spheres, planes), truths, strict=True):
        names, est, sd = _table(fits)
        c1, c2 = _coverage((est - truth) / sd)
        bias = est.mean(axis=0) - truth
        for i, n in enumerate(names):
            print(
                f"  {n}: bias {bias[i]:+.2e} ({bias[i] / sd[:, i].mean():+.1f} sd), "
                f"truth within 1 / 2 sd in {c1[i]:.2f} / {c2[i]:.2f} of the runs"
            )
    _, est_s, _ = _table(spheres)
    assert np.all(np.abs(est_s.mean(axis=0) - truths[0]) < SPHERE_SYSTEMATIC_MM)
    _, est_p, _ = _table(planes)
    normal = _unit(est_p.mean(axis=0)[:3])
    assert math.acos(min(1.0, float(normal @ RIG_PLANE_NORMAL))) < PLANE_SYSTEMATIC_RAD
    assert abs(est_p.mean(axis=0)[3] - truths[1][3]) < PLANE_SYSTEMATIC_MM
