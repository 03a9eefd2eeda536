"""Phase-shifting codecs on the virtual rig: the four "What it must show" points of issue 3.

Rig: ``scaled_rig_model(0.5)`` (640x512 camera, 640x400 projector, 150 mm baseline,
500 mm working distance), fringes of 16 projector px.

1. Noise limit. With independent Gaussian intensity noise ``sigma_I`` per frame, N-step
   least squares gives ``sigma_phi = sqrt(2/N) sigma_I / B``. The renderer's noise per
   pixel is ``sigma_I**2 = read**2 + I / gain + 1/12`` (read noise, shot noise of the
   signal ``I`` in DN at ``gain = full_well / 255`` e-/DN, uniform rounding to integer DN);
   averaged over the N frames ``I`` is the background ``A`` (for N = 3 the shot term
   has a small ``cos 3 phi`` dependence that averages out over the many phases of a
   plane). ``A`` and ``B`` are those of the noise-free render (``Renderer.expected``,
   float, not rounded). The measured phase error is against the decoding of that
   noise-free render, so blur, sampling and the patterns' own 8-bit rounding (the same
   in both) do not count as noise; the patterns' rounding is shown negligible separately
   (< 0.005 px RMS at this pitch, against ~0.04 px of camera noise).
   Propagation: ``sigma_u = pitch / (2 pi) sigma_phi`` (projector px, the phase of the
   finest fringe is all that the unwrapped coordinate carries), ``sigma_z = |dz/du|
   sigma_u`` with ``dz/du`` from triangulating the true coordinate +- 0.5 px per pixel.
2. Unwrapping on depth steps and spheres (with a dark one): period errors < 0.01 % of the
   valid pixels for heterodyne and Gray + phase, while nearly every lit pixel stays valid.
3. Gamma 2.2: the 3-step ripple is shown, and removed both by pre-distortion and by phase
   correction with the response measured from grey-level captures, to within 1.5x of the
   noise limit.
4. A plane at the working distance: flatness and RMS for Gray code and each phase codec.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage

from lightscan._core.correspondence import Correspondence
from lightscan.decode.gamma import gamma_phase_error, grey_frames, grey_levels, measure_response
from lightscan.decode.phase import IntensityNoise
from lightscan.geometry.pose import Pose
from lightscan.geometry.triangulate import triangulate
from lightscan.patterns.registry import codec_from_name
from lightscan.sim.default_rig import scaled_rig_model
from lightscan.sim.renderer import Renderer, RenderSettings
from lightscan.sim.scene import Plane, Scene, Sphere, make_scene, step_block

PITCH_PX = 16.0
#: Issue 3: measured noise within 1.2x of the prediction (both ways).
NOISE_FACTOR = 1.2
#: Issue 3: period errors below 0.01 % of the valid pixels.
MAX_PERIOD_ERROR_FRACTION = 1e-4
#: Issue 3: gamma-corrected phase error within 1.5x of the noise limit.
GAMMA_FACTOR = 1.5
#: Lit pixels a temporal codec must keep valid on the step scene (the rest: edges, shadows' rims).
MIN_COVERAGE = 0.97
#: Outliers removed before the flatness range (issue 3).
FLATNESS_OUTLIER_FRACTION = 0.003
#: Pixels used for noise statistics: well lit, unsaturated.
MIN_MODULATION_DN = 20.0

SETTINGS = RenderSettings(read_noise_dn=1.0, full_well_electrons=10_000.0, blur_sigma_px=0.5, bit_depth=8)


@pytest.fixture(scope="module")
def model():
    return scaled_rig_model(0.5)


@pytest.fixture(scope="module")
def plane_renderer(model) -> Renderer:
    return Renderer(make_scene("plane", working_distance_mm=500.0), model, 0, SETTINGS)


def _render(renderer: Renderer, frames: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    return np.array([renderer.render(f, rng=rng) for f in frames])


def _expected(renderer: Renderer, frames: np.ndarray) -> np.ndarray:
    return np.array([renderer.expected(f) for f in frames])


def _noise() -> IntensityNoise:
    return IntensityNoise(SETTINGS.read_noise_dn, SETTINGS.electrons_per_dn, 1.0)


def _wrap(x: np.ndarray) -> np.ndarray:
    return np.angle(np.exp(1j * x))


# --- 1. noise limit ---------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("n_steps", [3, 4, 8])
def test_phase_noise_at_the_limit(plane_renderer: Renderer, n_steps: int) -> None:
    codec = codec_from_name("phase", plane_renderer.projector_size, n_steps=n_steps, pitch_px=PITCH_PX)
    frames = codec.generate()
    clean = codec.wrapped(_expected(plane_renderer, frames), "u")
    caps = _render(plane_renderer, frames, np.random.default_rng(100 + n_steps))
    noisy = codec.wrapped(caps, "u")
    use = plane_renderer.truth.lit & (clean.modulation > MIN_MODULATION_DN) & (caps.max(axis=0) < SETTINGS.max_dn)
    err = _wrap(noisy.phase - clean.phase)[use]
    predicted = (math.sqrt(2.0 / n_steps) * _noise().std(clean.background) / clean.modulation)[use]
    measured_rms = float(np.sqrt(np.mean(err**2)))
    predicted_rms = float(np.sqrt(np.mean(predicted**2)))
    ratio = measured_rms / predicted_rms
    print(
        f"\nN={n_steps}: sigma_phi measured {measured_rms:.5f} rad, sqrt(2/N) sigma_I/B {predicted_rms:.5f} rad, "
        f"ratio {ratio:.3f} (median B {np.median(clean.modulation[use]):.1f} DN, {use.sum()} px)"
    )
    assert 1 / NOISE_FACTOR <= ratio <= NOISE_FACTOR
    # the decoder's own expectation per pixel (WrappedPhase.phase_std) agrees too
    own = noisy.phase_std(_noise().std(noisy.background))[use]
    assert 1 / NOISE_FACTOR <= measured_rms / float(np.sqrt(np.mean(own**2))) <= NOISE_FACTOR


def test_pattern_quantization_is_negligible(plane_renderer: Renderer) -> None:
    codec = codec_from_name("heterodyne", plane_renderer.projector_size, n_steps=4, pitch_px=PITCH_PX)
    _hp, wp = codec.projector_size.shape
    corr = codec.decode(codec.generate().astype(np.float64))  # the projector looking at itself, no saturation
    pattern_rms = float(np.sqrt(np.mean((corr.u_proj - np.arange(wp)[None, :]) ** 2)))
    camera_sigma_u = PITCH_PX / (2 * math.pi) * math.sqrt(2 / 4) * float(_noise().std(90.0)) / 83.0
    print(f"\npattern 8-bit rounding: {pattern_rms:.4f} px RMS vs camera noise ~{camera_sigma_u:.4f} px")
    # adds (pattern/camera)**2 / 2 < 1 % to the noise in quadrature
    assert pattern_rms < 0.15 * camera_sigma_u


def test_noise_propagates_to_projector_px_and_depth(plane_renderer: Renderer, model) -> None:
    codec = codec_from_name(
        "heterodyne",
        model.projector.size,
        n_steps=4,
        pitch_px=PITCH_PX,
        read_noise_dn=SETTINGS.read_noise_dn,
        electrons_per_dn=SETTINGS.electrons_per_dn,
    )
    frames = codec.generate()
    clean = codec.decode(_expected(plane_renderer, frames))
    noisy = codec.decode(_render(plane_renderer, frames, np.random.default_rng(7)))
    use = clean.valid & noisy.valid & (clean.contrast > 2 * MIN_MODULATION_DN)
    du = (noisy.u_proj - clean.u_proj)[use]
    sigma_u = noisy.uncertainty_px[use].astype(np.float64)
    ratio_u = float(np.sqrt(np.mean(du**2)) / np.sqrt(np.mean(sigma_u**2)))

    size = model.projector.size

    def depth(u: np.ndarray) -> np.ndarray:
        return triangulate(Correspondence(np.where(use, u, np.nan), None, use.copy(), size), model, 0).depth_mm

    dz = (depth(noisy.u_proj) - depth(clean.u_proj))[use]
    dz_du = (depth(clean.u_proj + 0.5) - depth(clean.u_proj - 0.5))[use]
    predicted_z = np.abs(dz_du) * sigma_u
    ratio_z = float(np.sqrt(np.mean(dz**2)) / np.sqrt(np.mean(predicted_z**2)))
    print(
        f"\nsigma_u measured {np.sqrt(np.mean(du**2)):.4f} px vs uncertainty_px {np.sqrt(np.mean(sigma_u**2)):.4f} px"
        f" (ratio {ratio_u:.3f}); sigma_z measured {np.sqrt(np.mean(dz**2)) * 1000:.1f} um vs |dz/du| sigma_u"
        f" {np.sqrt(np.mean(predicted_z**2)) * 1000:.1f} um (ratio {ratio_z:.3f}), median dz/du {np.median(dz_du):.3f} mm/px"
    )
    assert 1 / NOISE_FACTOR <= ratio_u <= NOISE_FACTOR
    assert 1 / NOISE_FACTOR <= ratio_z <= NOISE_FACTOR


# --- 2. unwrapping ----------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def step_renderer(model) -> Renderer:
    d = 500.0
    table_z = d + 20.0
    block = step_block(Pose(np.diag([1.0, -1.0, -1.0]), np.array([20.0, 0.0, table_z])))
    scene = Scene(
        (
            *block,
            Sphere(np.array([-55.0, 10.0, d]), 25.0, albedo=0.9),
            Sphere(np.array([-45.0, -55.0, d + 5.0]), 12.0, albedo=0.15),  # dark: low modulation
            Plane(np.array([0.0, 0.0, table_z]), np.array([0.0, 0.0, -1.0]), albedo=0.8),
        )
    )
    return Renderer(scene, model, 0, RenderSettings(read_noise_dn=1.0, blur_sigma_px=0.8))


def _period_errors(coord: np.ndarray, valid: np.ndarray, truth_coord: np.ndarray, lit: np.ndarray) -> np.ndarray:
    """Valid pixels whose coordinate is more than half a period from every surface they see.

    A camera pixel sees, through the lens blur, the surfaces of its 3x3 neighbourhood: at a
    depth edge a pixel legitimately takes the coordinate of the brighter surface next to it
    (the Gray-code codec has the same effect); that is a mixing error at the edge, not a
    wrong period order. A period error is a decoded coordinate off by more than half a
    period from the true coordinate of every lit pixel around it (or with no lit pixel around).
    """
    lo = ndimage.minimum_filter(np.where(lit, truth_coord, np.inf), size=3)
    hi = ndimage.maximum_filter(np.where(lit, truth_coord, -np.inf), size=3)
    with np.errstate(invalid="ignore"):
        inside = (coord >= lo - PITCH_PX / 2) & (coord <= hi + PITCH_PX / 2)
    return valid & ~inside


@pytest.mark.parametrize("name", ["heterodyne", "gray_phase"])
def test_unwrapping_errors_are_masked(step_renderer: Renderer, name: str) -> None:
    codec = codec_from_name(name, step_renderer.projector_size, axes="uv", n_steps=4, pitch_px=PITCH_PX)
    corr = codec.decode(_render(step_renderer, codec.generate(), np.random.default_rng(3)))
    truth = step_renderer.truth
    valid = corr.valid
    wrong = _period_errors(corr.u_proj, valid, truth.u_proj, truth.lit)
    wrong |= _period_errors(corr.v_proj, valid, truth.v_proj, truth.lit)
    # the strict count: against the pixel's own surface only (includes the depth-edge mixing)
    with np.errstate(invalid="ignore"):
        strict = valid & ~truth.lit
        strict |= valid & truth.lit & (np.abs(corr.u_proj - truth.u_proj) > PITCH_PX / 2)
        strict |= valid & truth.lit & (np.abs(corr.v_proj - truth.v_proj) > PITCH_PX / 2)
    fraction = wrong.sum() / valid.sum()
    coverage = (valid & truth.lit).sum() / truth.lit.sum()
    print(
        f"\n{name}: {codec.n_frames} frames, valid {valid.sum()} px ({coverage:.4f} of lit), "
        f"period errors {wrong.sum()} ({fraction * 100:.5f} %); off their own pixel's surface by > half a period "
        f"(or decoded in the 1-px rim of a shadow): {strict.sum()} ({strict.sum() / valid.sum() * 100:.3f} %)"
    )
    assert fraction < MAX_PERIOD_ERROR_FRACTION
    assert coverage > MIN_COVERAGE


# --- 3. gamma ---------------------------------------------------------------------------------------------------------


def test_gamma_ripple_shown_and_removed(model, plane_renderer: Renderer) -> None:
    gamma_settings = RenderSettings(
        read_noise_dn=SETTINGS.read_noise_dn,
        full_well_electrons=SETTINGS.full_well_electrons,
        blur_sigma_px=SETTINGS.blur_sigma_px,
        projector_gamma=2.2,
    )
    renderer = Renderer(make_scene("plane", working_distance_mm=500.0), model, 0, gamma_settings)
    rng = np.random.default_rng(21)
    lit = renderer.truth.lit
    levels = grey_levels(17)
    response = measure_response(_render(renderer, grey_frames(model.projector.size, levels), rng), levels, valid=lit)
    assert response.gamma == pytest.approx(2.2, abs=0.02)

    n = 3
    linear = codec_from_name("phase", model.projector.size, n_steps=n, pitch_px=PITCH_PX)
    reference = linear.wrapped(_expected(plane_renderer, linear.generate()), "u").phase  # a linear projector
    shifts = linear.params.shifts()
    results = {}
    for label, extra in (
        ("uncorrected", {}),
        ("pre-distorted", {"predistort_gamma": response.gamma}),
        ("phase-corrected", {"phase_correction_gamma": response.gamma}),
    ):
        codec = codec_from_name("phase", model.projector.size, n_steps=n, pitch_px=PITCH_PX, **extra)
        caps = _render(renderer, codec.generate(), rng)
        wp = codec.wrapped(caps, "u")
        use = lit & (wp.modulation > MIN_MODULATION_DN) & (caps.max(axis=0) < gamma_settings.max_dn)
        err = _wrap(wp.phase - reference)[use]
        limit = (math.sqrt(2 / n) * _noise().std(wp.background) / wp.modulation)[use]
        results[label] = (float(np.sqrt(np.mean(err**2))), float(np.sqrt(np.mean(limit**2))), err, reference[use])
    for label, (rms, limit, _, _) in results.items():
        print(
            f"\ngamma 2.2, 3-step, {label}: phase error {rms:.4f} rad RMS, noise limit {limit:.4f} ({rms / limit:.2f}x)"
        )
    rms, limit, err, phase = results["uncorrected"]
    assert rms > 5 * limit, "the ripple must be visible without correction"
    # it is the gamma ripple: 3 cycles per fringe period, as the model predicts
    model_err = gamma_phase_error(phase, 2.2, shifts)
    assert np.corrcoef(err, model_err)[0, 1] > 0.95
    for label in ("pre-distorted", "phase-corrected"):
        rms, limit, _, _ = results[label]
        assert rms <= GAMMA_FACTOR * limit, label


# --- 4. plane flatness ------------------------------------------------------------------------------------------------


def _flatness(points: np.ndarray) -> tuple[float, float]:
    """Range and RMS of the residuals of a least-squares plane, after removing the 0.3 % largest residuals."""

    def fit(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        centre = p.mean(axis=0)
        normal = np.linalg.svd(p - centre, full_matrices=False)[2][2]
        return centre, normal

    centre, normal = fit(points)
    res = (points - centre) @ normal
    keep = np.abs(res) <= np.quantile(np.abs(res), 1.0 - FLATNESS_OUTLIER_FRACTION)
    centre, normal = fit(points[keep])
    res = (points[keep] - centre) @ normal
    return float(res.max() - res.min()), float(np.sqrt(np.mean(res**2)))


PLANE_CODECS = (
    ("gray", {}),
    ("phase", {"n_steps": 4, "pitch_px": PITCH_PX}),
    ("phase_cue", {"n_steps": 4, "pitch_px": PITCH_PX}),
    ("heterodyne", {"n_steps": 4, "pitch_px": PITCH_PX}),
    ("gray_phase", {"n_steps": 4, "pitch_px": PITCH_PX}),
    ("heterodyne", {"n_steps": 8, "pitch_px": PITCH_PX}),
)


def test_plane_flatness_table(plane_renderer: Renderer, model) -> None:
    rng = np.random.default_rng(11)
    rows = []
    stats = {}
    for name, params in PLANE_CODECS:
        extra = (
            {}
            if name == "gray"
            else {"read_noise_dn": SETTINGS.read_noise_dn, "electrons_per_dn": SETTINGS.electrons_per_dn}
        )
        codec = codec_from_name(name, model.projector.size, **params, **extra)
        corr = codec.decode(_render(plane_renderer, codec.generate(), rng))
        pmap = triangulate(corr, model, 0)
        flat, rms = _flatness(pmap.points_mm[pmap.valid])
        label = f"{name} N={params['n_steps']}" if params else name
        rows.append(
            f"| {label:16s} | {codec.n_frames:6d} | {pmap.valid.mean():6.3f} | {flat * 1000:11.1f} | {rms * 1000:8.1f} |"
        )
        stats[label] = (rms, corr)
    print(
        "\n| codec            | frames | valid  | flatness um | RMS um   |\n|---|---|---|---|---|\n" + "\n".join(rows)
    )

    gray_rms = stats["gray"][0]
    # predicted RMS of a phase codec: the projector-coordinate noise through the triangulation
    truth = plane_renderer.truth
    lit = truth.lit & np.isfinite(truth.u_proj)
    size = model.projector.size

    def depth(u: np.ndarray) -> np.ndarray:
        return triangulate(Correspondence(np.where(lit, u, np.nan), None, lit.copy(), size), model, 0).depth_mm

    dz_du = depth(truth.u_proj + 0.5) - depth(truth.u_proj - 0.5)
    for label, (rms, corr) in stats.items():
        if label == "gray":
            continue
        use = corr.valid & lit
        predicted = float(np.sqrt(np.mean((dz_du[use] * corr.uncertainty_px[use]) ** 2)))
        # the plane faces the camera: the residual along its normal is the depth error (cos ~ 1)
        assert rms <= NOISE_FACTOR * predicted, (label, rms, predicted)
        assert rms < 0.25 * gray_rms, label
