"""The fused Gray-code kernel's special paths, each against the NumPy reference (identical, bit for bit).

The kernel folds up to 8 bit frames into 8-bit accumulators (4, 2 or 1 frames per pass,
Gray decoded on the fly), keeps twice the stripe centre as int32 in its ring buffers and
handles image borders (5 px spill window, 4-neighbour jump test) by clipping; these tests
cover tiny images (every border case at once), every classification method, binary and
Gray codes, one and two axes, all capture dtypes, more than two accumulators (18 bits), a
dropped LSB, the float32 output path and the streaming decoder.
"""

from __future__ import annotations

import numpy as np
import pytest

from lightscan._core.types import ImageSize
from lightscan.decode.kernels import StreamingGrayDecoder, decode_gray_fast, decode_gray_into
from lightscan.patterns.gray import GrayCodeCodec, GrayCodeParams

SEED = 7031
PROJECTOR = ImageSize(100, 40)  # 7 + 6 bits: code space beyond the projector, so the range check matters
#: 10 + 9 bits: two 8-bit accumulators per axis (8 + 2 and 8 + 1 bits), the first one's LSB carried into the second.
PROJECTOR_2GROUPS = ImageSize(1000, 300)
#: Camera sizes: every spill-window (5 px) and jump (3 px) border case, and blocks of a few rows.
SHAPES = [(1, 1), (1, 6), (2, 2), (3, 4), (4, 3), (5, 5), (6, 1), (9, 7), (37, 13)]


def _captures(codec: GrayCodeCodec, shape: tuple[int, int], dtype, rng: np.random.Generator) -> np.ndarray:
    """Frames seen through a camera looking at a surface with depth steps (code jumps), dark patches and a
    few pixels that decode beyond the projector (the frames of a projector as wide as the code space)."""
    h, w = shape
    proj = codec.projector_size
    rows, cols = np.mgrid[0:h, 0:w].astype(np.float64)
    u = 3.0 + 1.3 * cols + 0.2 * rows  # about a stripe per camera pixel: below the jump limit
    u += np.where(rng.random((h, 1)) < 0.3, 9.0, 0.0)  # some rows shifted: vertical jumps
    u[:, w // 2 :] += 6.0  # a depth edge: horizontal jump
    v = 2.0 + 0.9 * rows + 0.1 * cols
    ui = np.clip(np.rint(u).astype(int), 0, proj.width - 1)
    vi = np.clip(np.rint(v).astype(int), 0, proj.height - 1)
    seen = codec.generate().astype(np.float64)[:, vi, ui] / 255.0
    code_space = 1 << codec.params.n_bits("u")
    wide = GrayCodeCodec(GrayCodeParams(ImageSize(code_space, proj.height), **_kw_of(codec)))
    beyond = rng.random((h, w)) < 0.05
    seen[:, beyond] = wide.generate().astype(np.float64)[:, vi[beyond], code_space - 8] / 255.0
    albedo = rng.uniform(0.1, 1.0, (h, w))
    albedo[rng.random((h, w)) < 0.1] = 0.02  # fails the contrast mask
    signal = 0.04 + albedo * 0.9 * seen + rng.normal(0.0, 0.02, seen.shape)
    if np.dtype(dtype).kind == "f":
        out = signal.astype(dtype)
        if h * w > 4:
            out[3, 0, 1] = np.nan
            out[codec.black_index, h - 1, w - 1] = np.inf
        return out
    full = np.iinfo(dtype).max
    return np.clip(np.rint(signal * full), 0, full).astype(dtype)


def _kw_of(codec: GrayCodeCodec) -> dict:
    d = codec.params.to_dict()
    d.pop("projector_size")
    return d


def _assert_identical(fast, ref) -> None:
    np.testing.assert_array_equal(fast.valid, ref.valid)
    for name in ("u_proj", "v_proj", "contrast", "uncertainty_px"):
        a, b = getattr(fast, name), getattr(ref, name)
        assert (a is None) == (b is None), name
        if a is not None:
            assert a.dtype == b.dtype, name
            np.testing.assert_array_equal(a, b, err_msg=name)


METHODS = [
    dict(),  # inverse
    dict(code="binary"),
    dict(inverse=False),  # per_pixel
    dict(classify="per_pixel", code="binary"),
    dict(classify="global"),
    dict(classify="global", global_threshold=101.5, inverse=False),
    dict(classify="bounds", bounds_margin=0.05),
    dict(classify="bounds", inverse=False, code="binary"),
    dict(axes="uv", drop_lsb=1),
    dict(axes="v", references="first", max_jump_stripes=1.5),
    dict(axes="uv", max_jump_stripes=None),
    dict(min_relative_contrast=None, max_jump_stripes=0.2),
]


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("kw", METHODS)
def test_tiny_images_every_method(shape, kw):
    rng = np.random.default_rng(SEED)
    codec = GrayCodeCodec(GrayCodeParams(PROJECTOR, **kw))
    captures = _captures(codec, shape, np.uint8, rng)
    _assert_identical(decode_gray_fast(codec, captures), codec.decode(captures, backend="numpy"))


@pytest.mark.parametrize("shape", [(1, 1), (4, 3), (5, 5), (37, 13)])
@pytest.mark.parametrize(
    "kw", [dict(axes="uv"), dict(code="binary"), dict(inverse=False, axes="uv"), dict(classify="global"),
           dict(classify="bounds", axes="uv"), dict(drop_lsb=2)]
)  # fmt: skip
def test_two_accumulators(shape, kw):
    rng = np.random.default_rng(SEED + 5)
    codec = GrayCodeCodec(GrayCodeParams(PROJECTOR_2GROUPS, **kw))
    captures = _captures(codec, shape, np.uint8, rng)
    _assert_identical(decode_gray_fast(codec, captures), codec.decode(captures, backend="numpy"))


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32, np.float64])
@pytest.mark.parametrize("kw", [dict(), dict(inverse=False), dict(classify="global"), dict(classify="bounds")])
def test_every_dtype(dtype, kw):
    rng = np.random.default_rng(SEED + 1)
    codec = GrayCodeCodec(GrayCodeParams(PROJECTOR, axes="uv", **kw))
    captures = _captures(codec, (23, 17), dtype, rng)
    ref = codec.decode(captures, backend="numpy")
    _assert_identical(decode_gray_fast(codec, captures), ref)
    assert 0.05 < ref.valid_fraction < 0.99  # a meaningful case: valid pixels and masked ones


@pytest.mark.parametrize("kw", [dict(), dict(code="binary"), dict(drop_lsb=1), dict(inverse=False)])
def test_more_than_two_accumulators(kw):
    """18 bits (a projector 140000 px wide): three 8-bit accumulators (8 + 8 + 2 bits, or 8 + 8 + 1)."""
    rng = np.random.default_rng(SEED + 2)
    codec = GrayCodeCodec(GrayCodeParams(ImageSize(140_000, 1), axes="u", **kw))
    assert codec.params.n_bits("u") - codec.params.drop_lsb > 2 * 8
    frames = codec.generate()
    cols = int(rng.integers(0, 130_000)) + np.arange(6)[:, None] + np.arange(40) * 2  # 1-2 stripes per pixel
    cols[:, 20:] += 5000  # a jump
    signal = frames[:, 0, cols].astype(np.float64) * rng.uniform(0.2, 0.9, (6, 40)) + 8.0
    captures = np.clip(np.rint(signal + rng.normal(0.0, 3.0, signal.shape)), 0, 255).astype(np.uint8)
    ref = codec.decode(captures, backend="numpy")
    _assert_identical(decode_gray_fast(codec, captures), ref)
    assert 0.5 < ref.valid_fraction < 1.0


@pytest.mark.parametrize("axes", ["u", "uv"])
def test_into_float32_with_quality_maps(axes):
    rng = np.random.default_rng(SEED + 3)
    codec = GrayCodeCodec(GrayCodeParams(PROJECTOR, axes=axes))
    captures = _captures(codec, (19, 21), np.uint8, rng)
    ref = codec.decode(captures, backend="numpy")
    n = len(axes)
    coords = np.full((n, 19, 21), -1.0, np.float32)
    valid = np.zeros((19, 21), bool)
    contrast = np.full((19, 21), -1.0, np.float32)
    uncertainty = np.full((19, 21), -1.0, np.float32)
    decode_gray_into(codec, captures, coords, valid, contrast, uncertainty)
    np.testing.assert_array_equal(valid, ref.valid)
    for a, name in enumerate(axes):
        np.testing.assert_array_equal(coords[a], getattr(ref, f"{name}_proj").astype(np.float32))
    np.testing.assert_array_equal(contrast, ref.contrast)
    np.testing.assert_array_equal(uncertainty, ref.uncertainty_px)


@pytest.mark.parametrize("shape", [(1, 1), (2, 3), (5, 4), (18, 9)])
@pytest.mark.parametrize("kw", [dict(), dict(axes="uv", inverse=False, references="first")])
def test_streaming_tiny_images(shape, kw):
    rng = np.random.default_rng(SEED + 4)
    codec = GrayCodeCodec(GrayCodeParams(PROJECTOR, **kw))
    captures = _captures(codec, shape, np.uint8, rng)
    stream = StreamingGrayDecoder(codec)
    for frame in captures:
        stream.push(frame)
    _assert_identical(stream.result(), codec.decode(captures, backend="numpy"))


def test_scene_is_meaningful():
    """The synthetic captures exercise every mask: valid pixels, contrast, range, jumps."""
    rng = np.random.default_rng(SEED)
    codec = GrayCodeCodec(GrayCodeParams(PROJECTOR, axes="uv"))
    captures = _captures(codec, (37, 13), np.uint8, rng)
    ref = codec.decode(captures, backend="numpy")
    assert 0.3 < ref.valid_fraction < 0.9
    no_jump = GrayCodeCodec(GrayCodeParams(PROJECTOR, axes="uv", max_jump_stripes=None))
    assert no_jump.decode(captures, backend="numpy").valid.sum() > ref.valid.sum()


@pytest.mark.parametrize("max_jump_stripes", [0.6, 0.75, 0.8, 1.0, 4.0])
def test_jump_limit_on_half_pixel_centres(max_jump_stripes):
    """Jumps of 1.5 px at the clipped last stripe of an odd-width projector (centres 96.5 -> 98): the integer
    jump test on twice the centres must agree with the reference's float test for any limit."""
    codec = GrayCodeCodec(GrayCodeParams(ImageSize(99, 8), drop_lsb=1, max_jump_stripes=max_jump_stripes))
    captures = codec.generate()  # the camera sees the projector pixel for pixel
    ref = codec.decode(captures, backend="numpy")
    _assert_identical(decode_gray_fast(codec, captures), ref)
    # the last two stripes differ by 1.5 px: a jump for limits below 1.5 px only
    assert ref.valid[:, 97].all() == (2 * max_jump_stripes >= 1.5)
