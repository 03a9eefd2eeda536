"""rgb_to_grey: the one conversion of RGB captures to grey (Rec. 601 luma, dtype kept)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from lightscan._core.colour import LUMA_WEIGHTS_RGB, rgb_to_grey
from lightscan._core.errors import InputError, ShapeError

SEED = 601
#: OpenCV's RGB2GRAY works in fixed point (weights scaled by 2**14 for uint8, coarser for uint16): its
#: rounding differs from the exact float64 sum by at most this much (DN).
CV2_FIXED_POINT_DN = {np.uint8: 1, np.uint16: 2}


def test_reference_values() -> None:
    rgb = np.array([[[255, 0, 0], [0, 255, 0], [0, 0, 255], [255, 255, 255], [0, 0, 0]]], np.uint8)
    # 0.299 * 255 = 76.245, 0.587 * 255 = 149.685, 0.114 * 255 = 29.07
    assert rgb_to_grey(rgb).tolist() == [[76, 150, 29, 255, 0]]
    assert LUMA_WEIGHTS_RGB == (0.299, 0.587, 0.114)
    assert sum(LUMA_WEIGHTS_RGB) == pytest.approx(1.0, abs=1e-15)


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_agrees_with_opencv(dtype) -> None:
    rng = np.random.default_rng(SEED)
    full = np.iinfo(dtype).max
    rgb = rng.integers(0, full + 1, (3, 40, 50, 3)).astype(dtype)
    grey = rgb_to_grey(rgb)
    assert grey.dtype == dtype and grey.shape == (3, 40, 50)
    ref = np.stack([cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) for f in rgb])
    assert np.abs(grey.astype(np.int64) - ref).max() <= CV2_FIXED_POINT_DN[dtype]
    exact = rgb.astype(np.float64) @ np.array(LUMA_WEIGHTS_RGB)
    assert np.abs(grey - exact).max() <= 0.5 + 1e-9  # rounded to the nearest integer


def test_grey_stored_as_rgb_converts_back_exactly() -> None:
    rng = np.random.default_rng(SEED + 1)
    for grey in (
        rng.integers(0, 256, (4, 6, 7), dtype=np.uint8),
        rng.integers(0, 65536, (4, 6, 7)).astype(np.uint16),
        rng.random((4, 6, 7)).astype(np.float32),
        rng.normal(0.0, 1e3, (4, 6, 7)),
    ):
        back = rgb_to_grey(np.repeat(grey[..., None], 3, axis=-1))
        assert back.dtype == grey.dtype
        np.testing.assert_array_equal(back, grey)


def test_float_stays_float_and_nan_propagates() -> None:
    rgb = np.array([[0.5, 0.25, 1.0], [np.nan, 0.0, 0.0], [0.0, np.inf, 0.0]], np.float32)
    grey = rgb_to_grey(rgb)
    assert grey.dtype == np.float32 and grey.shape == (3,)
    assert grey[0] == pytest.approx(0.299 * 0.5 + 0.587 * 0.25 + 0.114 * 1.0, rel=1e-6)
    assert np.isnan(grey[1]) and np.isinf(grey[2])


def test_batch_shapes() -> None:
    rng = np.random.default_rng(SEED + 2)
    stack = rng.integers(0, 256, (2, 3, 5, 4, 3), dtype=np.uint8)
    grey = rgb_to_grey(stack)
    assert grey.shape == (2, 3, 5, 4)
    np.testing.assert_array_equal(grey[1, 2], rgb_to_grey(stack[1, 2]))
    assert rgb_to_grey(np.array([10, 20, 30], np.uint8)).shape == ()


def test_signed_integers_stay_in_range() -> None:
    rgb = np.array([[-128, -128, -128], [127, 127, 127], [-128, 127, 0]], np.int8)
    grey = rgb_to_grey(rgb)
    assert grey.dtype == np.int8
    assert grey.tolist() == [-128, 127, round(-128 * 0.299 + 127 * 0.587)]


@pytest.mark.parametrize("shape", [(4, 5), (4, 5, 4), (2, 4, 5, 1)])
def test_wrong_channel_count(shape) -> None:
    with pytest.raises(ShapeError, match=r"stack: expected RGB images of shape \(\.\.\., 3\), got shape"):
        rgb_to_grey(np.zeros(shape, np.uint8))


@pytest.mark.parametrize("dtype", [bool, np.complex64, object])
def test_wrong_dtype(dtype) -> None:
    with pytest.raises(InputError, match="stack: expected an integer or floating-point dtype"):
        rgb_to_grey(np.zeros((2, 2, 3), dtype))
