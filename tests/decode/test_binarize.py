"""Pixel classification strategies and the contrast mask on synthetic captures with known levels."""

from __future__ import annotations

import numpy as np
import pytest

from lightscan._core.errors import InputError, ShapeError
from lightscan.decode import (
    CLASSIFY_METHODS,
    classify,
    classify_bounds,
    classify_global,
    classify_inverse,
    classify_per_pixel,
    contrast_mask,
    default_min_contrast,
)

SHAPE = (240, 320)
#: Read noise of the synthetic camera (DN). The closest level to any threshold is 30 DN away, i.e. 10 sigma
#: (7 sigma for the difference of two frames), so no pixel may be misclassified.
NOISE_DN = 3.0


def _scene(rng: np.random.Generator, white_lo: float, white_hi: float, black_lo: float = 10.0, black_hi: float = 40.0):
    """Per-pixel white/black levels (ramps across the image, e.g. vignetting and ambient light), random true bits,
    and uint8 captures of white, black, a frame and its inverse."""
    ramp = np.linspace(0.0, 1.0, SHAPE[1])[np.newaxis, :] * np.ones(SHAPE)
    white = white_lo + (white_hi - white_lo) * ramp
    black = black_lo + (black_hi - black_lo) * ramp
    truth = rng.random(SHAPE) < 0.5

    def shoot(bits: np.ndarray) -> np.ndarray:
        signal = black + bits * (white - black) + rng.normal(0.0, NOISE_DN, SHAPE)
        return np.clip(np.rint(signal), 0, 255).astype(np.uint8)

    return shoot(np.ones(SHAPE)), shoot(np.zeros(SHAPE)), truth, shoot(truth), shoot(~truth)


@pytest.fixture
def scene():
    return _scene(np.random.default_rng(11), white_lo=150.0, white_hi=230.0)


def test_every_method_recovers_the_bits(scene) -> None:
    white, black, truth, frame, inverse = scene
    np.testing.assert_array_equal(classify_global(frame, 95.0), truth)
    np.testing.assert_array_equal(classify_per_pixel(frame, white, black), truth)
    np.testing.assert_array_equal(classify_inverse(frame, inverse), truth)
    for inv in (None, inverse):
        bits, uncertain = classify_bounds(frame, white, black, 0.1, inverse=inv)
        assert not uncertain.any()
        np.testing.assert_array_equal(bits, truth)


def test_adaptive_threshold_handles_shading_where_global_fails() -> None:
    """White from 90 to 230 DN, ambient black from 10 to 100 DN: the level ranges overlap, so no single threshold
    separates all pixels, while the per-pixel threshold (at least 40 DN = 13 sigma from either level) does."""
    white, black, truth, frame, inverse = _scene(np.random.default_rng(5), 90.0, 230.0, 10.0, 100.0)
    best_global_error = min((classify_global(frame, t) != truth).mean() for t in range(256))
    assert best_global_error > 0.01
    np.testing.assert_array_equal(classify_per_pixel(frame, white, black), truth)
    np.testing.assert_array_equal(classify_inverse(frame, inverse), truth)


def test_inputs_of_any_real_dtype(scene) -> None:
    white, black, truth, frame, inverse = scene
    for dtype in (np.uint16, np.int32, np.float32, np.float64):
        w, b, f, i = (a.astype(dtype) for a in (white, black, frame, inverse))
        np.testing.assert_array_equal(classify_per_pixel(f, w, b), truth)
        np.testing.assert_array_equal(classify_inverse(f, i), truth)
        np.testing.assert_array_equal(classify_bounds(f, w, b, 0.1)[0], truth)


def test_uint8_arithmetic_does_not_overflow() -> None:
    white = np.full((1, 2), 250, np.uint8)
    black = np.full((1, 2), 240, np.uint8)
    frame = np.array([[246, 244]], np.uint8)  # (250 + 240) / 2 = 245: wraps to 117 in uint8
    np.testing.assert_array_equal(classify_per_pixel(frame, white, black), [[True, False]])


def test_bounds_uncertain_band_without_and_with_inverse() -> None:
    margin = 0.1
    # fractions of the contrast along the row, avoiding the exact band edges
    f = np.linspace(0.0, 1.0, 101)[np.newaxis, :] + 0.001
    white = np.full(f.shape, 220.0)
    black = np.full(f.shape, 20.0)
    frame = black + f * (white - black)
    bits, uncertain = classify_bounds(frame, white, black, margin)
    np.testing.assert_array_equal(uncertain, np.abs(f - 0.5) < margin)
    np.testing.assert_array_equal(bits, f >= 0.5 + margin)
    # with the inverse, frame - inverse = (2 f - 1) C is compared with +-margin C
    inverse = black + (1.0 - f) * (white - black)
    bits, uncertain = classify_bounds(frame, white, black, margin, inverse=inverse)
    np.testing.assert_array_equal(uncertain, np.abs(2 * f - 1) < margin)
    np.testing.assert_array_equal(bits, 2 * f - 1 >= margin)


def test_bounds_on_noisy_edges_flags_only_near_threshold_pixels(scene) -> None:
    white, black, truth, frame, _ = scene
    frame = frame.astype(np.float32)
    contrast = white.astype(np.float32) - black
    edge = np.zeros(SHAPE, dtype=bool)
    edge[::7, ::5] = True  # pixels that straddle a stripe edge: half-lit
    frame[edge] = black[edge] + 0.5 * contrast[edge]
    bits, uncertain = classify_bounds(frame, white, black, 0.1)
    np.testing.assert_array_equal(uncertain, edge)
    np.testing.assert_array_equal(bits[~edge], truth[~edge])
    assert not bits[edge].any()


def test_bounds_with_no_contrast_or_nan_is_uncertain() -> None:
    white = np.array([[10.0, 100.0, np.nan]])
    black = np.array([[10.0, 0.0, 0.0]])
    frame = np.array([[50.0, np.nan, 80.0]])
    bits, uncertain = classify_bounds(frame, white, black, 0.0)
    assert uncertain.all() and not bits.any()


def test_bounds_margin_zero_only_ties_are_uncertain() -> None:
    white, black = np.full((1, 3), 200.0), np.zeros((1, 3))
    bits, uncertain = classify_bounds(np.array([[99.0, 100.0, 101.0]]), white, black, 0.0)
    np.testing.assert_array_equal(uncertain, [[False, True, False]])
    np.testing.assert_array_equal(bits, [[False, False, True]])


@pytest.mark.parametrize("margin", [-0.1, 0.5, 1.0, float("nan")])
def test_bounds_margin_validation(margin: float) -> None:
    ones = np.ones((2, 2))
    with pytest.raises(InputError, match="margin"):
        classify_bounds(ones, ones, ones, margin)


def test_contrast_mask() -> None:
    white = np.array([[200, 30, 15, 0]], np.uint8)
    black = np.array([[10, 20, 5, 10]], np.uint8)
    contrast, mask = contrast_mask(white, black, 10.0)
    assert contrast.dtype == np.float32
    np.testing.assert_array_equal(contrast, [[190, 10, 10, -10]])  # no uint8 wrap-around
    np.testing.assert_array_equal(mask, [[True, True, True, False]])  # the threshold is inclusive
    contrast, mask = contrast_mask(np.array([[np.nan, 1.0]]), np.array([[0.0, 0.5]]), 0.04)
    np.testing.assert_array_equal(mask, [[False, True]])


def test_contrast_mask_removes_unlit_pixels(scene) -> None:
    white, black, *_ = scene
    white = white.copy()
    white[:, :100] = black[:, :100]  # not reached by the projector
    _, mask = contrast_mask(white, black, default_min_contrast(np.uint8))
    assert not mask[:, :100].any() and mask[:, 100:].all()


def test_default_min_contrast_is_4_percent_of_full_scale() -> None:
    assert default_min_contrast(np.uint8) == pytest.approx(10.2)
    assert default_min_contrast(np.uint16) == pytest.approx(2621.4)
    assert default_min_contrast(np.float32) == pytest.approx(0.04)
    with pytest.raises(InputError, match="dtype"):
        default_min_contrast(np.bool_)


def test_nan_pixels_classify_as_dark() -> None:
    frame = np.array([[np.nan, 200.0]])
    white, black = np.full((1, 2), 255.0), np.zeros((1, 2))
    np.testing.assert_array_equal(classify_per_pixel(frame, white, black), [[False, True]])
    np.testing.assert_array_equal(classify_global(frame, 100.0), [[False, True]])


def test_shape_and_value_errors() -> None:
    a, b = np.zeros((4, 5)), np.zeros((5, 4))
    with pytest.raises(ShapeError, match=r"white: expected the shape of frame \(4, 5\), got \(5, 4\)"):
        classify_per_pixel(a, b, a)
    with pytest.raises(ShapeError, match="inverse"):
        classify_inverse(a, b)
    with pytest.raises(ShapeError, match="black"):
        contrast_mask(a, b, 1.0)
    with pytest.raises(InputError, match="threshold"):
        classify_global(a, float("inf"))
    with pytest.raises(InputError, match="min_contrast"):
        contrast_mask(a, a, None)  # type: ignore[arg-type]
    with pytest.raises(InputError, match="frame: expected an integer or floating-point image"):
        classify_global(a > 0, 0.5)


def test_dispatcher_matches_the_functions(scene) -> None:
    white, black, truth, frame, inverse = scene
    bits, uncertain = classify("global", frame, threshold=95.0)
    assert uncertain is None
    np.testing.assert_array_equal(bits, classify_global(frame, 95.0))
    bits, uncertain = classify("per_pixel", frame, white=white, black=black)
    assert uncertain is None
    np.testing.assert_array_equal(bits, truth)
    bits, uncertain = classify("inverse", frame, inverse=inverse)
    assert uncertain is None
    np.testing.assert_array_equal(bits, truth)
    bits, uncertain = classify("bounds", frame, white=white, black=black, inverse=inverse, margin=0.2)
    ref_bits, ref_uncertain = classify_bounds(frame, white, black, 0.2, inverse=inverse)
    np.testing.assert_array_equal(bits, ref_bits)
    np.testing.assert_array_equal(uncertain, ref_uncertain)


def test_dispatcher_errors_list_methods_and_missing_inputs() -> None:
    assert list(CLASSIFY_METHODS) == ["global", "per_pixel", "inverse", "bounds"]
    frame = np.zeros((2, 2))
    with pytest.raises(
        InputError, match=r"method: expected one of 'global', 'per_pixel', 'inverse', 'bounds', got 'otsu'"
    ):
        classify("otsu", frame)
    with pytest.raises(InputError, match="threshold: method 'global' needs threshold"):
        classify("global", frame)
    with pytest.raises(InputError, match="black: method 'per_pixel' needs black"):
        classify("per_pixel", frame, white=frame)
    with pytest.raises(InputError, match="inverse: method 'inverse' needs inverse"):
        classify("inverse", frame, white=frame, black=frame)
    with pytest.raises(InputError, match="white: method 'bounds' needs white"):
        classify("bounds", frame)
