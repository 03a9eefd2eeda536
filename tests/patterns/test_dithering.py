"""Binary patterns for 1-bit projectors: temporal dithering (phase error vs K) and binary defocusing (vs defocus).

Rig: ``scaled_rig_model(0.25)`` (320x256 camera, 320x200 projector, plane at 500 mm), read
noise 1 DN, full well 10 000 e-, camera blur 0.5 px; fringes of 16 projector px, 4 steps.

Temporal dithering: the camera integrates the K subframes of one exposure, each lit for
1/K of it. The renderer is linear in the projected light, so the noise-free exposure is
the mean of the K subframes' noise-free renders (``Renderer.expected``); the camera's
noise (shot noise of the whole exposure, read noise once, rounding) is then added once,
as ``Renderer.render`` adds it to a single frame. Prediction of the phase error against
the grey (8-bit) fringes' noise-free phase: the camera noise ``sqrt(2/N) sigma_I / B`` and
the dither's own error in quadrature; the dither's error is measured on the projector
grid (its subframe means decoded against the grey frames, no camera) and can only shrink
through the camera's blur and sampling, so the measured error must lie between the
noise term and 1.5x the quadrature sum.

Binary defocusing: the projector's Gaussian defocus ``sigma_p`` attenuates the
fundamental of a square wave of pitch ``p`` by ``exp(-2 pi**2 sigma_p**2 / p**2)`` and its
k-th harmonic by ``exp(-2 pi**2 sigma_p**2 k**2 / p**2)``; with N = 4 steps the 3rd and 5th
harmonics alias onto the phase. In focus the square wave's phase error is the alias of the
3rd harmonic (1/3 of the fundamental: up to ~1/3 rad); from ``sigma_p = p / 8`` the 3rd
harmonic relative to the fundamental is down to 2 % of its in-focus ratio and the binary
fringes decode as the sinusoidal ones under the same defocus (slightly better: a square
wave's fundamental is about 4/pi of the sinusoid's amplitude). The wrapped codec is Gray
code + phase (its Gray bits are binary anyway); the ideal codec is the same with grey fringes.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.types import ImageSize
from lightscan.decode.phase import IntensityNoise
from lightscan.patterns import codec_from_dict, codec_from_name
from lightscan.patterns.dithering import BinaryDefocusCodec, bayer_matrix, binarize, temporal_dither
from lightscan.sim.default_rig import scaled_rig_model
from lightscan.sim.renderer import Renderer, RenderSettings
from lightscan.sim.scene import make_scene

PITCH_PX = 16.0
N_STEPS = 4
SETTINGS = RenderSettings(read_noise_dn=1.0, full_well_electrons=10_000.0, blur_sigma_px=0.5, bit_depth=8)
#: The measured error lies within this factor of its prediction.
FACTOR = 1.5
#: Pixels used for the phase statistics: well lit.
MIN_MODULATION_DN = 20.0
K_VALUES = (2, 4, 8, 16, 32, 64)
#: Window of the local mean that error diffusion preserves better than rounding (px, along the fringe).
LOCAL_MEAN_PX = 5
DEFOCUS_PX = (0.0, 1.0, 2.0, 3.0, 4.0)
#: The projector's sampled Gaussian (a discrete kernel, reflected at the edges) matches the continuous one within this.
DEFOCUS_REL_TOL = 0.02
#: Defocus (projector px) from which the square wave decodes as well as the sinusoid: the 3rd harmonic's ratio to
#: the fundamental drops by exp(-2 pi**2 sigma**2 (9 - 1) / p**2) = 0.021 at sigma = 2 px = p / 8.
SQUARE_MATCHES_FROM_PX = (2.0, 3.0, 4.0)


def _wrap(x: np.ndarray) -> np.ndarray:
    return np.angle(np.exp(1j * x))


@pytest.fixture(scope="module")
def model():
    return scaled_rig_model(0.25)


@pytest.fixture(scope="module")
def renderer(model) -> Renderer:
    return Renderer(make_scene("plane", working_distance_mm=500.0), model, 0, SETTINGS)


def _exposure(renderer: Renderer, subframes: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One camera exposure spanning ``subframes`` (K, Hp, Wp): the mean of their light, then the camera's noise."""
    image = np.mean([renderer.expected(s) for s in subframes], axis=0, dtype=np.float64)
    s = renderer.settings
    variance = np.maximum(image, 0.0) / s.electrons_per_dn + s.read_noise_dn**2
    image = image + np.sqrt(variance) * rng.standard_normal(image.shape)
    return np.clip(np.rint(image), 0, s.max_dn).astype(s.dtype)


# --- the subframes ------------------------------------------------------------------------------------------------------


def test_temporal_dither_is_binary_and_averages_to_the_frame() -> None:
    codec = codec_from_name("phase", ImageSize(64, 16), n_steps=N_STEPS, pitch_px=PITCH_PX)
    frames = codec.generate()
    for k in (1, 3, 8):
        ordered = temporal_dither(frames, k, method="ordered")
        assert ordered.shape == (len(frames), k, 16, 64) and set(np.unique(ordered)) <= {0, 255}
        mean = ordered.mean(axis=1)
        # ordered: every pixel at the nearest of the K + 1 levels
        assert np.abs(mean - frames).max() <= 255 / (2 * k) + 1e-9
        diffused = temporal_dither(frames, k, method="error_diffusion").mean(axis=1)

        # error diffusion: the local mean follows the frame better than one pixel can
        def local(x: np.ndarray) -> np.ndarray:
            return ndimage.uniform_filter1d(x.astype(np.float64), LOCAL_MEAN_PX, axis=-1)

        err_ordered = np.sqrt(np.mean((local(mean) - local(frames.astype(float))) ** 2))
        err_diffused = np.sqrt(np.mean((local(diffused) - local(frames.astype(float))) ** 2))
        assert err_diffused < err_ordered, (k, err_diffused, err_ordered)
    # the on-subframes of a pixel are spread over the exposure: a half-grey pixel alternates
    half = temporal_dither(np.full((1, 1), 128, np.uint8), 8, method="ordered")[:, 0, 0]
    assert half.tolist() == [255, 0, 255, 0, 255, 0, 255, 0] or np.count_nonzero(np.diff(half)) >= 6


def test_binarize_and_bayer() -> None:
    m = bayer_matrix(3)
    assert m.shape == (8, 8) and sorted(((m * 64) - 0.5).round().astype(int).ravel().tolist()) == list(range(64))
    # a uniform grey: the mean of the binary image is the level within the dither's resolution
    # (Bayer 8x8: 64 thresholds, 255 / 64 levels; Floyd-Steinberg: its error stays in the last row and column)
    for level in (3, 64, 100, 128, 200, 250):
        grey = np.full((64, 64), level, np.uint8)
        for method, tol in (("bayer", 255 / 64), ("floyd_steinberg", 255 / 32)):
            b = binarize(grey, method=method)
            assert set(np.unique(b)) <= {0, 255}
            assert abs(b.mean() - level) <= tol, (method, level, b.mean())
    grey = np.zeros((4, 4), np.uint8)
    with pytest.raises(InputError, match="uint8"):
        binarize(grey.astype(float))
    with pytest.raises(ShapeError):
        temporal_dither(np.zeros((1, 2, 3, 4), np.uint8), 2)
    with pytest.raises(InputError, match="n_subframes"):
        temporal_dither(grey, 0)


def test_binary_defocus_codec_wraps_a_fringe_codec() -> None:
    inner = codec_from_name("heterodyne", ImageSize(64, 8), n_steps=N_STEPS, pitch_px=PITCH_PX)
    codec = BinaryDefocusCodec(inner, "bayer")
    assert codec.frame_labels() == inner.frame_labels() and codec.n_frames == inner.n_frames
    frames = codec.generate()
    assert frames.shape == inner.generate().shape and set(np.unique(frames)) <= {0, 255}
    again = BinaryDefocusCodec.from_dict(codec.to_dict())
    assert again.to_dict() == codec.to_dict() and isinstance(codec_from_dict(codec.to_dict()["codec"]), type(inner))
    with pytest.raises(InputError, match="method"):
        BinaryDefocusCodec(inner, "halftone")


# --- temporal dithering on the rig --------------------------------------------------------------------------------------


def test_phase_error_vs_subframes(renderer: Renderer) -> None:
    codec = codec_from_name("phase", renderer.projector_size, n_steps=N_STEPS, pitch_px=PITCH_PX)
    frames = codec.generate()
    clean = codec.wrapped(np.array([renderer.expected(f) for f in frames]), "u")
    use = renderer.truth.lit & (clean.modulation > MIN_MODULATION_DN)
    noise = IntensityNoise(SETTINGS.read_noise_dn, SETTINGS.electrons_per_dn, 1.0)
    noise_rms = float(
        np.sqrt(np.mean((math.sqrt(2 / N_STEPS) * noise.std(clean.background) / clean.modulation)[use] ** 2))
    )
    grey_on_grid = codec.wrapped(frames.astype(np.float64), "u").phase
    rng = np.random.default_rng(77)
    rows = []
    results: dict[tuple[str, int], float] = {}
    for method in ("ordered", "error_diffusion"):
        for k in K_VALUES:
            sub = temporal_dither(frames, k, method=method)
            # the dither's own phase error on the projector grid (no camera)
            grid = codec.wrapped(sub.mean(axis=1), "u").phase
            pattern_rms = float(np.sqrt(np.mean(_wrap(grid - grey_on_grid) ** 2)))
            caps = np.array([_exposure(renderer, s, rng) for s in sub])
            err = _wrap(codec.wrapped(caps, "u").phase - clean.phase)[use]
            rms = float(np.sqrt(np.mean(err**2)))
            predicted = math.hypot(noise_rms, pattern_rms)
            results[(method, k)] = rms
            rows.append(
                f"| {method:15s} | {k:3d} | {pattern_rms:.4f} | {rms:.4f} | {predicted:.4f} | {rms / noise_rms:5.2f} |"
            )
            assert noise_rms / FACTOR <= rms <= FACTOR * predicted, (method, k, rms, predicted)
    print(
        f"\ncamera noise limit sqrt(2/N) sigma_I / B = {noise_rms:.4f} rad\n"
        "| method          |   K | dither on grid rad | measured rad | predicted rad | x noise |\n|---|---|---|---|---|---|\n"
        + "\n".join(rows)
    )
    for method in ("ordered", "error_diffusion"):
        errors = [results[(method, k)] for k in K_VALUES]
        assert errors[0] > 2 * errors[-1], method  # fewer subframes, larger error
        assert errors[-1] <= FACTOR * noise_rms, method  # 64 subframes: at the camera's noise limit
    # error diffusion needs fewer subframes for the same error (the camera's blur averages its pattern)
    assert results[("error_diffusion", 8)] < results[("ordered", 8)]


# --- binary defocusing on the rig ---------------------------------------------------------------------------------------


def _u_error(model, sigma_p: float, codec, rng) -> tuple[float, float, float]:
    settings = RenderSettings(
        read_noise_dn=SETTINGS.read_noise_dn,
        full_well_electrons=SETTINGS.full_well_electrons,
        blur_sigma_px=SETTINGS.blur_sigma_px,
        projector_blur_sigma_px=sigma_p,
    )
    r = Renderer(make_scene("plane", working_distance_mm=500.0), model, 0, settings)
    corr = codec.decode(np.array([r.render(f, rng=rng) for f in codec.generate()]))
    lit = r.truth.lit
    use = corr.valid & lit
    err = (corr.u_proj - r.truth.u_proj)[use]
    return (
        float(np.sqrt(np.mean(err**2))),
        float(np.sqrt(np.mean(corr.uncertainty_px[use] ** 2))),
        float(use.sum() / lit.sum()),
    )


def test_phase_rms_vs_projector_defocus(model) -> None:
    size = model.projector.size
    params = {
        "n_steps": N_STEPS,
        "pitch_px": PITCH_PX,
        "read_noise_dn": SETTINGS.read_noise_dn,
        "electrons_per_dn": SETTINGS.electrons_per_dn,
    }
    sinusoid = codec_from_name("gray_phase", size, **params)
    codecs = {"sinusoid": sinusoid} | {
        m: BinaryDefocusCodec(sinusoid, m) for m in ("square", "bayer", "floyd_steinberg")
    }
    rng = np.random.default_rng(5)
    table: dict[tuple[str, float], tuple[float, float, float]] = {}
    for sigma_p in DEFOCUS_PX:
        for name, codec in codecs.items():
            table[(name, sigma_p)] = _u_error(model, sigma_p, codec, rng)
    header = "| defocus px | " + " | ".join(f"{n} RMS px (valid)" for n in codecs) + " | sinusoid noise limit px |"
    lines = [
        f"| {s:4.1f} | "
        + " | ".join(f"{table[(n, s)][0]:.4f} ({table[(n, s)][2]:.3f})" for n in codecs)
        + f" | {table[('sinusoid', s)][1]:.4f} |"
        for s in DEFOCUS_PX
    ]
    print("\n" + header + "\n|" + "---|" * (len(codecs) + 2) + "\n" + "\n".join(lines))
    for s in DEFOCUS_PX:
        rms, limit, _ = table[("sinusoid", s)]
        assert rms <= FACTOR * limit, (s, rms, limit)  # the ideal codec is at its noise limit at every defocus
    # in focus, the square wave's 3rd harmonic dominates; defocused by p / 8 or more it matches the sinusoid
    assert table[("square", 0.0)][0] > 3 * table[("sinusoid", 0.0)][0]
    for s in SQUARE_MATCHES_FROM_PX:
        assert table[("square", s)][0] <= FACTOR * table[("sinusoid", s)][0], s
        assert table[("square", s)][2] > 0.99
    # the spatial dithers are not shift-invariant (the dither does not move with the fringe): they keep an error
    # the blur does not remove, Floyd-Steinberg's smaller than Bayer's
    for s in DEFOCUS_PX[1:]:
        assert table[("floyd_steinberg", s)][0] < table[("bayer", s)][0], s


def test_projector_defocus_attenuates_a_fringe_as_a_gaussian(model) -> None:
    """The renderer's projector defocus: a fringe of pitch p keeps exp(-2 pi**2 sigma**2 / p**2) of its modulation."""
    codec = codec_from_name("phase", model.projector.size, n_steps=N_STEPS, pitch_px=PITCH_PX)
    frames = codec.generate()
    modulation = {}
    for sigma_p in (0.0, 3.0):
        settings = RenderSettings(blur_sigma_px=0.0, noise=False, projector_blur_sigma_px=sigma_p)
        r = Renderer(make_scene("plane", working_distance_mm=500.0), model, 0, settings)
        wp = codec.wrapped(np.array([r.expected(f) for f in frames]), "u")
        modulation[sigma_p] = float(np.median(wp.modulation[r.truth.lit]))
    ratio = modulation[3.0] / modulation[0.0]
    predicted = math.exp(-2 * math.pi**2 * 3.0**2 / PITCH_PX**2)
    print(f"\nprojector defocus 3 px on a 16 px fringe: modulation x{ratio:.4f}, Gaussian {predicted:.4f}")
    # the camera's bilinear sampling of the projector pixels adds its own (small, sigma-independent) loss
    assert ratio == pytest.approx(predicted, rel=DEFOCUS_REL_TOL)
