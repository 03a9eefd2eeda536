"""The VDI/VDE 2634-2 acceptance test against the physics of the virtual rig.

Rig: ``scaled_rig_model(0.25)`` (320x256 camera, 320x200 projector, the default geometry, so the
same 300 mm measuring volume), the default codec (Gray code + 8-step phase shift).

Expected values:

- **P_S and SD** (signed) have a deterministic part -- the camera's defocus blur (0.5 px) biases
  the phase on the sphere's curved, unevenly lit cap -- and a noise part. The deterministic part
  is the value measured on the noise-free render of the same pose (``RenderSettings(noise=False)``:
  same blur, same 8-bit rounding); the noise part has the fits' standard uncertainty (``std``
  of the radius, the centres' covariance along the axis), combined for the two scans. The
  noisy value must lie within 3 of those sigmas of the noise-free one. With the blur off, the
  noise-free P_S is ~0: the bias is the blur's.
- **P_F and F** are ranges of ``n`` residuals after removing the ``floor(0.003 n)`` largest.
  The rig's point noise along the surface normal is measured per pixel, independently of any
  fit, from two scans of the same pose with independent camera noise: ``(p1 - p2) . n / sqrt(2)``,
  its variance smoothed over 7x7 pixels gives ``sigma_i``. The predicted range is the Monte Carlo
  mean (fixed seed) of the range of ``n`` draws ``N(0, sigma_i)`` after the same 0.3 %
  exclusion; the measured range must be within 1.5x of it. For reference the homoscedastic
  approximation ``2 z(1 - 0.0015) sigma_rms`` is printed too. The report's own prediction
  (the decoder's per-pixel uncertainty carried to each point, ``PoseResult.predicted_range_mm``)
  must agree with the repeat-scan one within 10 %.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage, stats

from lightscan._core.errors import FileFormatError, InputError, ShapeError
from lightscan.measure.acceptance import (
    DEFAULT_CODEC,
    DEFAULT_CODEC_PARAMS,
    OUTLIER_FRACTION,
    AcceptanceLimits,
    AcceptanceReport,
    camera_noise_params,
    evaluate_pose,
    expected_range_mm,
    run_acceptance,
    scan_pose,
    write_acceptance_report,
)
from lightscan.patterns.registry import codec_from_name
from lightscan.sim.artefacts import acceptance_poses, measuring_volume
from lightscan.sim.default_rig import scaled_rig_model
from lightscan.sim.parts import bench_rig_model
from lightscan.sim.renderer import RenderSettings

RIG_SCALE = 0.25
#: The brief's bounds: P_S (and SD) within 3 standard uncertainties of the expected value ...
SIGMA_BOUND = 3.0
#: ... and P_F (and F) within 1.5x of the noise prediction.
RANGE_FACTOR = 1.5
#: Monte Carlo draws of the range prediction.
MC_TRIALS = 300
#: Window (px) over which the per-pixel noise variance is averaged.
NOISE_WINDOW_PX = 7
SEEDS = (11, 12)
#: The decoder's noise model (read + shot noise + rounding, carried through the triangulation)
#: predicts the range within this fraction of the repeat-scan prediction (it ignores the pattern's
#: own 8-bit rounding and the blur's mixing of the fringe with the shading).
LIBRARY_PREDICTION_TOL = 0.10
NOISE_FREE = RenderSettings(noise=False)


@pytest.fixture(scope="module")
def model():
    return scaled_rig_model(RIG_SCALE)


@pytest.fixture(scope="module")
def codec(model):
    """The codec ``run_acceptance`` uses: its decoder knows the virtual camera's noise."""
    return codec_from_name(DEFAULT_CODEC, model.projector.size, **DEFAULT_CODEC_PARAMS, **camera_noise_params())


@pytest.fixture(scope="module")
def poses(model):
    return acceptance_poses(measuring_volume(model))


def _noise_sigma_map(pm1, pm2, normals: np.ndarray) -> np.ndarray:
    """Per-pixel noise along the surface normal from two independent scans, variance smoothed; NaN elsewhere."""
    both = pm1.valid & pm2.valid
    delta = np.zeros(both.shape)
    d = (pm1.points_mm[both] - pm2.points_mm[both]) / math.sqrt(2.0)
    delta[both] = np.einsum("ij,ij->i", d, normals[both])
    w = both.astype(np.float64)
    num = ndimage.uniform_filter(delta**2, NOISE_WINDOW_PX, mode="constant")
    den = ndimage.uniform_filter(w, NOISE_WINDOW_PX, mode="constant")
    with np.errstate(invalid="ignore", divide="ignore"):
        var = np.where(both, num / np.where(den > 0, den, 1.0), np.nan)
    return np.sqrt(np.maximum(var, 0.0))


def _predicted_range(sigmas: np.ndarray, n: int, rng: np.random.Generator) -> float:
    """Monte Carlo mean range of ``n`` draws N(0, sigma_i) (sigma_i resampled to n) after the 0.3 % exclusion."""
    k = math.floor(OUTLIER_FRACTION * n + 1e-9)
    ranges = []
    for _ in range(MC_TRIALS):
        s = sigmas if sigmas.size == n else rng.choice(sigmas, n, replace=True)
        z = rng.standard_normal(n) * s
        keep = np.sort(np.argsort(np.abs(z))[: n - k])
        ranges.append(np.ptp(z[keep]))
    return float(np.mean(ranges))


def _homoscedastic_range(sigma: float) -> float:
    return 2.0 * float(stats.norm.ppf(1 - OUTLIER_FRACTION / 2)) * sigma


def _sphere_normals(pm, centre: np.ndarray) -> np.ndarray:
    rel = pm.points_mm - centre
    return rel / np.linalg.norm(rel, axis=-1, keepdims=True)


def _range_check(label: str, measured: float, sigmas: np.ndarray, n: int, rng) -> float:
    pred = _predicted_range(sigmas, n, rng)
    rms = float(np.sqrt(np.mean(sigmas**2)))
    print(
        f"\n{label}: n={n}, range {measured:.4f} mm, noise prediction {pred:.4f} mm ({measured / pred:.2f}x), "
        f"point sigma RMS {rms:.4f} mm, 2 z(0.9985) sigma {_homoscedastic_range(rms):.4f} mm"
    )
    assert 1 / RANGE_FACTOR <= measured / pred <= RANGE_FACTOR, label
    return pred


def _evaluate(pose, scan):
    return evaluate_pose(pose, scan.points(), sigma_mm=scan.sigmas(), camera_centre_mm=scan.camera_centre_mm, rng=0)


def _check_library_prediction(result, repeat_prediction: float) -> None:
    """The report's own prediction (decoder noise model -> per-point sigma) agrees with the repeat scans'."""
    ratio = result.predicted_range_mm / repeat_prediction
    print(f"   library prediction {result.predicted_range_mm:.4f} mm ({ratio:.3f}x the repeat-scan prediction)")
    assert abs(ratio - 1) <= LIBRARY_PREDICTION_TOL, result.label


@pytest.mark.slow
def test_sphere_size_and_form_against_noise(model, codec, poses) -> None:
    spheres = [p for p in poses if p.kind == "sphere"]
    assert len(spheres) >= 10
    rng = np.random.default_rng(5)
    for pose in spheres:
        s1 = scan_pose(pose, model, codec, rng=SEEDS[0])
        pm1, pm2 = s1.pointmap, scan_pose(pose, model, codec, rng=SEEDS[1]).pointmap
        pm0 = scan_pose(pose, model, codec, settings=NOISE_FREE).pointmap
        r1 = _evaluate(pose, s1)
        r0 = evaluate_pose(pose, pm0.points(), rng=0)
        sigma_ps = math.hypot(r1.uncertainties_mm["P_S"], r0.uncertainties_mm["P_S"])
        print(
            f"\n{pose.label}: P_S {r1.values_mm['P_S']:+.4f} mm, noise-free {r0.values_mm['P_S']:+.4f} mm, "
            f"sigma {sigma_ps:.4f} mm ({(r1.values_mm['P_S'] - r0.values_mm['P_S']) / sigma_ps:+.2f} sigma)"
        )
        assert abs(r1.values_mm["P_S"] - r0.values_mm["P_S"]) <= SIGMA_BOUND * sigma_ps, pose.label
        # P_F against the point noise, on the pixels of the sphere's ROI
        centre = pose.centres_mm[0]
        sig = _noise_sigma_map(pm1, pm2, _sphere_normals(pm1, centre))
        near = np.linalg.norm(pm1.points_mm - centre, axis=-1) < 1.25 * pose.radius_mm
        sigmas = sig[near & np.isfinite(sig)]
        pred = _range_check(f"{pose.label} P_F", r1.values_mm["P_F"], sigmas, r1.n_used + r1.n_removed, rng)
        _check_library_prediction(r1, pred)


@pytest.mark.slow
def test_blur_is_the_size_bias(model, codec, poses) -> None:
    """Without defocus the noise-free P_S is within 3 sigma of 0; with it, clearly positive."""
    pose = next(p for p in poses if p.kind == "sphere")
    sharp = evaluate_pose(
        pose, scan_pose(pose, model, codec, settings=RenderSettings(noise=False, blur_sigma_px=0.0)).points()
    )
    blurred = evaluate_pose(pose, scan_pose(pose, model, codec, settings=NOISE_FREE).points())
    print(
        f"\nnoise-free P_S: sharp {sharp.values_mm['P_S']:+.5f} mm (sigma {sharp.uncertainties_mm['P_S']:.5f}), "
        f"blur 0.5 px {blurred.values_mm['P_S']:+.5f} mm (sigma {blurred.uncertainties_mm['P_S']:.5f})"
    )
    assert abs(sharp.values_mm["P_S"]) <= SIGMA_BOUND * sharp.uncertainties_mm["P_S"]
    assert blurred.values_mm["P_S"] > SIGMA_BOUND * blurred.uncertainties_mm["P_S"]


@pytest.mark.slow
def test_dumbbell_spacing_against_noise(model, codec, poses) -> None:
    dumbbells = [p for p in poses if p.kind == "dumbbell"]
    assert len(dumbbells) == 7
    for pose in dumbbells:
        r1 = evaluate_pose(pose, scan_pose(pose, model, codec, rng=SEEDS[0]).points(), rng=0)
        r0 = evaluate_pose(pose, scan_pose(pose, model, codec, settings=NOISE_FREE).points(), rng=0)
        sigma = math.hypot(r1.uncertainties_mm["SD"], r0.uncertainties_mm["SD"])
        sd1, sd0 = r1.values_mm["SD"], r0.values_mm["SD"]
        print(
            f"\n{pose.label}: SD {sd1:+.4f} mm, noise-free {sd0:+.4f} mm, sigma {sigma:.4f} ({(sd1 - sd0) / sigma:+.2f})"
        )
        assert abs(sd1 - sd0) <= SIGMA_BOUND * sigma, pose.label
        # the bar is left out: the points used are the spheres'
        assert r1.n_segmented_out > 0
        assert r1.n_removed <= OUTLIER_FRACTION * (r1.n_used + r1.n_removed)


@pytest.mark.slow
def test_plane_flatness_against_noise(model, codec, poses) -> None:
    plates = [p for p in poses if p.kind == "plane"]
    assert len(plates) == 6
    rng = np.random.default_rng(6)
    for pose in plates:
        s1 = scan_pose(pose, model, codec, rng=SEEDS[0])
        pm1, pm2 = s1.pointmap, scan_pose(pose, model, codec, rng=SEEDS[1]).pointmap
        r1 = _evaluate(pose, s1)
        normals = np.broadcast_to(pose.plane_normal, pm1.points_mm.shape)
        sig = _noise_sigma_map(pm1, pm2, normals)
        rel = pm1.points_mm - pose.plane_point_mm
        on = np.abs(rel @ pose.plane_normal) < 1.0
        on &= np.abs(rel @ pose.plane_axes[0]) < 0.5 * pose.plane_size_mm[0] * 0.97
        on &= np.abs(rel @ pose.plane_axes[1]) < 0.5 * pose.plane_size_mm[1] * 0.97
        sigmas = sig[on & np.isfinite(sig)]
        pred = _range_check(f"{pose.label} F", r1.values_mm["F"], sigmas, r1.n_used + r1.n_removed, rng)
        _check_library_prediction(r1, pred)


# -- evaluation on synthetic points (no rendering) -------------------------------------------------------------------
def _cap(centre, radius, n, sigma, rng, toward=(0.0, 0.0, -1.0)):
    d = rng.normal(size=(4 * n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d = d[d @ np.asarray(toward) > 0.2][:n]
    return centre + (radius + rng.normal(0, sigma, len(d)))[:, None] * d


def test_evaluate_sphere_synthetic(poses) -> None:
    pose = next(p for p in poses if p.kind == "sphere")
    rng = np.random.default_rng(3)
    sigma = 0.02
    pts = _cap(pose.centres_mm[0], pose.radius_mm, 20_000, sigma, rng)
    outliers = pose.centres_mm[0] + np.array([[0.0, 0.0, -pose.radius_mm - 0.3]] * 10)  # 10 gross outliers
    far = np.array([[1000.0, 0.0, 0.0]])  # outside the ROI
    res = evaluate_pose(pose, np.vstack([pts, outliers, far]), rng=0)
    n_seg = res.n_used + res.n_removed
    assert res.n_roi == 20_010 and res.n_segmented_out == 10  # the band takes the gross outliers
    assert res.n_removed == math.floor(OUTLIER_FRACTION * n_seg)
    assert abs(res.values_mm["P_S"]) <= SIGMA_BOUND * res.uncertainties_mm["P_S"]
    predicted = _predicted_range(np.full(n_seg, sigma), n_seg, np.random.default_rng(0))
    assert res.values_mm["P_F"] == pytest.approx(predicted, rel=0.1)
    assert predicted == pytest.approx(_homoscedastic_range(sigma), rel=0.1)


#: Expected range of 10 standard normals (the control-chart constant d2 for n = 10).
D2_N10 = 3.0775


def test_expected_range_reference_values() -> None:
    assert expected_range_mm(np.ones(10), outlier_fraction=0.0, trials=20_000, rng=0) == pytest.approx(D2_N10, rel=0.01)
    # many points, 0.3 % excluded: 2 z(1 - 0.0015) sigma
    sigma = 0.05
    n = 50_000
    assert expected_range_mm(np.full(n, sigma), trials=20, rng=0) == pytest.approx(
        _homoscedastic_range(sigma), rel=0.01
    )
    # scales with sigma; the noisiest points dominate
    mixed = np.r_[np.full(n // 2, sigma), np.full(n // 2, 2 * sigma)]
    assert expected_range_mm(mixed, trials=20, rng=0) > 1.5 * _homoscedastic_range(sigma)
    with pytest.raises(InputError, match="sigma_mm"):
        expected_range_mm(np.array([1.0]))
    with pytest.raises(InputError, match="outlier_fraction"):
        expected_range_mm(np.ones(5), outlier_fraction=0.7)


def test_evaluate_errors(poses) -> None:
    pose = next(p for p in poses if p.kind == "sphere")
    with pytest.raises(InputError, match="at least 50 points"):
        evaluate_pose(pose, np.zeros((10, 3)))
    with pytest.raises(ShapeError, match="points_mm"):
        evaluate_pose(pose, np.zeros((10, 2)))
    with pytest.raises(InputError, match="pose"):
        evaluate_pose("sphere", np.zeros((10, 3)))  # type: ignore[arg-type]


def test_noise_floor_without_sigma_maps(poses) -> None:
    """Without per-point sigmas the noise floor is the RMS of the plane fits (weighted by their points)."""
    from lightscan.measure.acceptance import _noise_floor

    rng = np.random.default_rng(4)
    plates = [p for p in poses if p.kind == "plane"][:2]
    results = []
    for pose, sigma in zip(plates, (0.01, 0.03), strict=True):
        e1, e2 = pose.plane_axes
        uv = rng.uniform(-0.4, 0.4, (5000, 2)) * np.array(pose.plane_size_mm)
        pts = (
            pose.plane_point_mm + uv[:, :1] * e1 + uv[:, 1:] * e2 + rng.normal(0, sigma, (5000, 1)) * pose.plane_normal
        )
        results.append(evaluate_pose(pose, pts))
    assert all(r.noise_sigma_mm is None and r.predicted_range_mm is None for r in results)
    sigma, source = _noise_floor(results)
    assert sigma == pytest.approx(math.sqrt((0.01**2 + 0.03**2) / 2), rel=0.03)
    assert "plane fits" in source
    assert results[1].values_mm["F"] == pytest.approx(_homoscedastic_range(0.03), rel=0.1)


def test_limits() -> None:
    lim = AcceptanceLimits(p_f_mm=0.1, sd_mm=0.2)
    assert lim.limit("P_F") == 0.1 and lim.limit("P_S") is None
    assert AcceptanceLimits.from_dict(lim.to_dict()) == lim
    with pytest.raises(InputError, match="p_s_mm"):
        AcceptanceLimits(p_s_mm=-1.0)
    with pytest.raises(InputError, match="parameter"):
        lim.limit("Q")
    with pytest.raises(FileFormatError, match="unknown"):
        AcceptanceLimits.from_dict({"mpe": 1.0})


@pytest.mark.slow
def test_run_acceptance_small_rig(tmp_path) -> None:
    calls = []
    limits = AcceptanceLimits(p_f_mm=10.0, p_s_mm=10.0, sd_mm=1e-4, f_mm=None)
    report = run_acceptance(rig_scale=0.125, limits=limits, rng=1, progress=lambda s, d, t: calls.append((s, d, t)))
    assert [p.name for p in report.parameters] == ["P_F", "P_S", "SD", "F"]
    assert len(report.poses) == 24 and calls[-1] == ("acceptance", 24, 24) and len(calls) == 25
    by = {p.name: p for p in report.parameters}
    assert by["P_F"].passed is True and by["SD"].passed is False and by["F"].passed is None
    assert report.passed is False
    sd_values = [abs(p.values_mm["SD"]) for p in report.poses if p.kind == "dumbbell"]
    assert by["SD"].max_abs_mm == max(sd_values)
    assert by["F"].ratio_to_noise == pytest.approx(by["F"].max_abs_mm / report.noise_sigma_mm)
    for p in report.poses:
        assert p.n_removed <= OUTLIER_FRACTION * (p.n_used + p.n_removed)
        assert p.noise_sigma_mm is not None and p.noise_sigma_mm > 0
    assert by["P_F"].predicted_mm is not None and by["F"].predicted_mm is not None
    assert "sigma maps" in report.noise_source
    again = AcceptanceReport.from_dict(report.to_dict())
    assert again.to_dict() == report.to_dict()
    path = write_acceptance_report(report, tmp_path / "acc")
    html = path.read_text()
    assert "P_F" in html and "FAIL" in html and (tmp_path / "acc" / "results.json").is_file()
    with pytest.raises(FileFormatError, match="version"):
        AcceptanceReport.from_dict({**report.to_dict(), "version": 99})


def test_run_acceptance_on_a_given_rig() -> None:
    """Any rig model: the volume, the artefacts and the report follow its geometry."""
    rig = bench_rig_model(0.125)
    report = run_acceptance(rig, kinds=("plane",), rng=2)
    assert [p.name for p in report.parameters] == ["F"] and len(report.poses) == 6
    assert report.volume.diagonal_mm == pytest.approx(measuring_volume(rig).diagonal_mm)
    assert report.settings["rig"] == "given rig model (virtual devices)"
    assert any("plane width" in d for d in report.settings["guideline_departures"])
    f = report.parameter("F")
    assert f.predicted_mm is not None and 1 / RANGE_FACTOR <= f.max_abs_mm / f.predicted_mm <= RANGE_FACTOR
    with pytest.raises(InputError, match="rig_scale"):
        run_acceptance(rig, rig_scale=0.5)


def test_run_acceptance_errors() -> None:
    with pytest.raises(InputError, match="rig_scale"):
        run_acceptance(rig_scale=0)
    with pytest.raises(InputError, match="kinds"):
        run_acceptance(kinds=("cube",))
    with pytest.raises(InputError, match="rig"):
        run_acceptance(rig="default")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="codec"):
        run_acceptance(codec="nope", rig_scale=0.125)
