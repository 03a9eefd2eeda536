"""The Gray decoding plan: what the codec hands the kernels, validated, and enough to decode without the codec."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.types import ImageSize
from lightscan.decode.kernels import StreamingGrayDecoder, decode_gray_fast, decode_gray_into
from lightscan.decode.plan import GrayAxisPlan, GrayDecodeSettings, GrayPlan, GrayPlanSource
from lightscan.patterns.gray import GrayCodeCodec, GrayCodeParams

SEED = 4242
PROJECTOR = ImageSize(100, 40)

LAYOUTS = [
    dict(),
    dict(axes="uv", inverse=False, references="first", drop_lsb=1),
    dict(axes="v", classify="bounds", code="binary"),
    dict(classify="global", max_jump_stripes=None, min_relative_contrast=None),
]


def _captures(codec: GrayCodeCodec, rng: np.random.Generator, shape=(23, 31)) -> np.ndarray:
    """The codec's frames seen at a slant, with albedo, a dark patch and noise (uint8)."""
    h, w = shape
    rows, cols = np.mgrid[0:h, 0:w].astype(np.float64)
    u = np.clip(np.rint(2.0 + 3.1 * cols + 0.3 * rows), 0, PROJECTOR.width - 1).astype(int)
    v = np.clip(np.rint(1.0 + 1.6 * rows + 0.1 * cols), 0, PROJECTOR.height - 1).astype(int)
    seen = codec.generate().astype(np.float64)[:, v, u]
    albedo = rng.uniform(0.2, 0.9, (h, w))
    albedo[3:9, 4:12] = 0.02  # a dark patch: fails the contrast mask
    signal = 10.0 + albedo * seen + rng.normal(0.0, 2.0, seen.shape)
    return np.clip(np.rint(signal), 0, 255).astype(np.uint8)


def _assert_identical(a, b) -> None:
    np.testing.assert_array_equal(a.valid, b.valid)
    for name in ("u_proj", "v_proj", "contrast", "uncertainty_px"):
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is not None:
            np.testing.assert_array_equal(x, y, err_msg=name)


@pytest.mark.parametrize("kw", LAYOUTS)
def test_plan_agrees_with_the_frame_labels(kw) -> None:
    codec = GrayCodeCodec(GrayCodeParams(PROJECTOR, **kw))
    plan = codec.kernel_plan()
    labels = codec.frame_labels()
    assert plan.n_frames == codec.n_frames
    assert labels[plan.white_index] == "white" and labels[plan.black_index] == "black"
    assert plan.axis_names == codec.params.axes and plan.code == codec.params.code
    assert plan.projector_size == PROJECTOR
    for axis in plan.axes:
        bits = range(axis.code_bits - 1, axis.drop_lsb - 1, -1)  # MSB first
        assert [labels[i] for i in axis.bit_frames] == [f"{axis.axis} bit {b}" for b in bits]
        if axis.inverse_frames is None:
            assert not codec.params.inverse
        else:
            assert [labels[i] for i in axis.inverse_frames] == [f"{axis.axis} bit {b} inverse" for b in bits]
        assert axis.code_bits == codec.params.n_bits(axis.axis)
        assert axis.extent_px == (PROJECTOR.width if axis.axis == "u" else PROJECTOR.height)
    s = plan.settings
    assert s.method == codec.params.method
    stripe = 1 << codec.params.drop_lsb
    jump = codec.params.max_jump_stripes
    assert s.max_jump_px == (None if jump is None else jump * stripe)
    assert s.min_relative_contrast == codec.params.min_relative_contrast


@pytest.mark.parametrize("kw", LAYOUTS)
def test_the_plan_alone_decodes_like_the_codec(kw) -> None:
    rng = np.random.default_rng(SEED)
    codec = GrayCodeCodec(GrayCodeParams(PROJECTOR, **kw))
    captures = _captures(codec, rng)
    ref = codec.decode(captures, backend="numpy")
    assert 0.2 < ref.valid_fraction < 1.0
    plan = codec.kernel_plan()
    _assert_identical(decode_gray_fast(plan, captures), ref)
    stream = StreamingGrayDecoder(plan)
    for frame in captures:
        stream.push(frame)
    _assert_identical(stream.result(), ref)
    # the same decoding from a plan rebuilt field by field (nothing hidden in the codec)
    rebuilt = GrayPlan(**{f.name: getattr(plan, f.name) for f in dataclasses.fields(plan)})
    assert rebuilt == plan and hash(rebuilt) == hash(plan)
    _assert_identical(decode_gray_fast(rebuilt, captures), ref)


def test_plan_inputs_are_checked() -> None:
    codec = GrayCodeCodec(GrayCodeParams(PROJECTOR))
    plan = codec.kernel_plan()
    frames = codec.generate()
    with pytest.raises(
        ShapeError, match=rf"captures: expected {plan.n_frames} frames \(gray code, axes u, inverse=True\)"
    ):
        decode_gray_fast(plan, frames[:-1])
    with pytest.raises(ShapeError, match=r"captures: expected shape \(16, H, W\)"):
        decode_gray_fast(plan, np.repeat(frames[..., None], 3, axis=-1))  # the plan path takes grey stacks only
    with pytest.raises(InputError, match="dtype"):
        decode_gray_fast(plan, frames.astype(np.int32))  # no reference to fall back to without the codec
    with pytest.raises(InputError, match="GrayPlan or a Gray-code codec"):
        decode_gray_into("u bit 9", frames, np.empty((1, 1, 1)), np.empty((1, 1), bool))  # type: ignore[arg-type]
    with pytest.raises(InputError, match="GrayCodeCodec"):
        StreamingGrayDecoder(object())  # type: ignore[arg-type]
    # the codec path converts RGB through the codec's check
    corr = decode_gray_fast(codec, np.repeat(frames[..., None], 3, axis=-1))
    _assert_identical(corr, codec.decode(frames, backend="numpy"))


def test_gray_codec_is_a_plan_source() -> None:
    codec = GrayCodeCodec(GrayCodeParams(PROJECTOR))
    assert isinstance(codec, GrayPlanSource)
    assert codec.kernel_plan() is codec.kernel_plan()


def _axis(**kw) -> GrayAxisPlan:
    base = dict(axis="u", bit_frames=(0, 2, 4, 6), inverse_frames=(1, 3, 5, 7), code_bits=4, drop_lsb=0, extent_px=16)
    return GrayAxisPlan(**{**base, **kw})  # type: ignore[arg-type]


def _plan(**kw) -> GrayPlan:
    base = dict(
        n_frames=10,
        white_index=8,
        black_index=9,
        code="gray",
        axes=(_axis(),),
        projector_size=ImageSize(16, 4),
        settings=GrayDecodeSettings("inverse"),
    )
    return GrayPlan(**{**base, **kw})  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        (dict(axis="w"), r"GrayAxisPlan.axis: expected 'u' or 'v', got 'w'"),
        (dict(code_bits=0), r"GrayAxisPlan.code_bits: expected an integer in \[1, 30\], got 0"),
        (dict(drop_lsb=4), r"GrayAxisPlan.drop_lsb: expected an integer in \[0, 3\], got 4"),
        (dict(extent_px=17), r"GrayAxisPlan.extent_px: expected an integer in \[1, 16\] \(4 code bits\), got 17"),
        (dict(bit_frames=(0, 2, 4)), r"GrayAxisPlan.bit_frames: expected a tuple of 4 frame indices"),
        (dict(inverse_frames=[1, 3, 5, 7]), r"GrayAxisPlan.inverse_frames: expected a tuple of 4 frame indices"),
    ],
)
def test_bad_axis_plans(kw, match) -> None:
    with pytest.raises(InputError, match=match):
        _axis(**kw)


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        (dict(white_index=10), r"GrayPlan.white_index: expected an integer in \[0, 9\], got 10"),
        (dict(code="ternary"), r"GrayPlan.code: expected 'gray' or 'binary', got 'ternary'"),
        (dict(axes=(_axis(), _axis())), r"GrayPlan.axes: expected 1 or 2 GrayAxisPlan of distinct axes"),
        (dict(axes=(_axis(extent_px=15),)), r"axis 'u' expected extent_px 16 \(projector 16x4\), got 15"),
        (dict(black_index=8), r"GrayPlan: expected distinct frame indices in \[0, 9\]"),
        (
            dict(axes=(_axis(inverse_frames=None),), n_frames=6, white_index=4, black_index=5),
            r"method 'inverse' needs inverse frames, axis 'u' has none",
        ),
    ],
)
def test_bad_plans(kw, match) -> None:
    with pytest.raises(InputError, match=match):
        _plan(**kw)


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        (dict(method="auto"), r"method: expected one of 'inverse', 'per_pixel', 'global', 'bounds', got 'auto'"),
        (dict(method="bounds", bounds_margin=0.5), r"bounds_margin: expected a number in \[0, 0.5\)"),
        (dict(method="global", global_threshold=float("nan")), r"global_threshold: expected a finite number"),
        (dict(method="inverse", min_relative_contrast=1.0), r"min_relative_contrast: expected a number in \(0, 1\)"),
        (dict(method="inverse", max_jump_px=0.0), r"max_jump_px: expected a number > 0 \(px\) or None"),
        (dict(method="inverse", uncertainty_per_px=-1.0), r"uncertainty_per_px: expected a number > 0"),
    ],
)
def test_bad_settings(kw, match) -> None:
    with pytest.raises(InputError, match=match):
        GrayDecodeSettings(**kw)


def test_public_names() -> None:
    import lightscan.decode as decode
    import lightscan.decode.kernels as kernels

    assert {"GrayAxisPlan", "GrayDecodeSettings", "GrayPlan", "GrayPlanSource", "SPILL_WINDOW_PX"} <= set(
        decode.__all__
    )
    assert {"GraySource", "StreamingGrayDecoder", "decode_gray_fast", "decode_gray_into"} <= set(kernels.__all__)
    for name in decode.__all__:
        assert hasattr(decode, name), name
