"""The codec contract, checked on every registered codec family.

Each family is built by :func:`codec_from_name` on a small projector with parameters
under which its own frames decode exactly (the projector looking at itself): generate ->
decode is the identity, RGB captures decode through the one documented conversion,
``to_dict`` round-trips through JSON, and bad captures raise one-line errors that name
what was expected.
"""

from __future__ import annotations

import inspect
import json
import math

import numpy as np
import pytest

import lightscan.patterns as patterns
from lightscan._core.colour import rgb_to_grey
from lightscan._core.errors import InputError, ShapeError
from lightscan._core.types import ImageSize
from lightscan.patterns import CODEC_FAMILIES, Codec, codec_from_dict, codec_from_name
from lightscan.patterns._base import CONTRACT_MEMBERS

SIZE = ImageSize(64, 48)
SEED = 5150

#: Parameters per family under which the codec's own uint8 frames decode to the projector pixel. Fringe codecs:
#: the fine pitch is 8 px and ``saturation_dn=256`` (a uint8 frame at 255 is not saturated light here).
PARAMS: dict[str, dict] = {
    "gray": dict(axes="uv"),
    "binary": dict(axes="uv"),
    "phase": dict(axes="uv", n_steps=3, pitch_px=8, saturation_dn=256),
    "phase_cue": dict(axes="uv", n_steps=3, n_periods=8, saturation_dn=256),
    "heterodyne": dict(axes="uv", n_steps=4, pitch_px=8, saturation_dn=256),
    "gray_phase": dict(axes="uv", n_steps=4, pitch_px=8, saturation_dn=256),
    "xor02": dict(axes="uv"),
    "xor04": dict(axes="uv"),
    "maxminsw": dict(axes="uv"),
    "ensemble": dict(axes="uv"),
    "slstudio_2p1": dict(saturation_dn=256),
    "slstudio_fast_ratio": dict(saturation_dn=256),
    "slstudio_micro": dict(saturation_dn=256),
    "slstudio_modulated": dict(saturation_dn=256),
    "slstudio_descatter": dict(layout="static_carrier", saturation_dn=256),
    "nary": dict(n_levels=4, n_digits=3),
    "stripe_boundary": dict(n_stripes=16),
    "ramp": dict(),
    "rainbow": dict(),
    "debruijn": dict(stripe_width_px=4),
    "marray": dict(),
    "line_sweep": dict(lines_per_frame=4),
    "speckle": dict(),
}
#: Binary codes decode to the stripe centre exactly.
BINARY_CODECS = ("gray", "binary", "xor02", "xor04", "maxminsw", "ensemble")
#: Largest coordinate error accepted for the fringe codecs (px). The frames are rounded to uint8: an error
#: of at most 0.5 DN per frame on a fringe amplitude B = 127.5 DN moves the N-step phase by at most
#: (2 / (N B)) * 0.5 * max_phi sum_k |sin(phi - delta_k)| rad (first order), i.e.
#: pitch / (2 pi) times that in px: 0.0067 px for N = 3 and 0.0071 px for N = 4 at the 8 px pitch
#: (see :func:`_quantization_bound_px`, asserted below the tolerance in the test).
FRINGE_TOLERANCE_PX = 0.01
FRINGE_AMPLITUDE_DN = 127.5
QUANTIZATION_DN = 0.5
#: Fine pitch of the fringe codecs above (px).
FINE_PITCH_PX = 8.0
#: Two decodes of one stack by the compiled phase path may differ by float64 rounding of the coordinate (the
#: spatially unwrapped ``phase`` codec: ~1e-14 px); far below any physical error.
REPEAT_ROUNDING_PX = 1e-9

#: Codecs whose own frames decode within a bound of their own (one axis or both; projector px), from the 8-bit
#: rounding of their levels (0.5 level on a fringe amplitude of 127.5 levels moves a phase by <= 1/127.5 rad per
#: unit of the noise factor). 2+1: pitch = width, phase error <= sqrt(2) * 0.5 / 127.5 rad (the flat frame is exact).
#: Fast ratio: 0.5 level of the 255-level ramp over width - 1 px. Micro: 1/127.5 rad at the 75.02 px pitch.
#: Modulated: the carrier amplitudes M (modulation 63.75 levels) move by <= 1 level: 2/63.75 rad at width/8 px.
#: Descatter (static carrier): 1/B rad at width/16 px, B = 127.5 cos(2 pi 47/200) on the last of the 48 rows.
OWN_BOUND_PX: dict[str, float] = {
    "slstudio_2p1": SIZE.width / (2 * math.pi) * math.sqrt(2) * 0.5 / 127.5,
    "slstudio_fast_ratio": 0.5 * (SIZE.width - 1) / 255,
    "slstudio_micro": 75.02 / (2 * math.pi) / 127.5,
    "slstudio_modulated": SIZE.width / 8 / (2 * math.pi) * 2 / 63.75,
    "slstudio_descatter": SIZE.width / 16 / (2 * math.pi) / (127.5 * math.cos(2 * math.pi * 47 / 200)),
}

#: n-ary (64 stripes on 64 columns) and stripe boundaries (exact edges) decode exactly; the ramp's 255 levels over
#: width - 1 px round by <= 0.5 level; the rainbow's mid channel (0 -> 255 over 60 of the 300 hue degrees) by 0.5.
OWN_BOUND_PX.update(
    {
        "nary": 0.0,
        "stripe_boundary": 1e-9,
        "ramp": 0.5 * (SIZE.width - 1) / 255,
        "rainbow": 0.5 / 255 * 60 / 300 * (SIZE.width - 1),
    }
)
#: De Bruijn stripes: exact edges.
OWN_BOUND_PX["debruijn"] = 1e-9
#: M-array dots: exact centroids.
OWN_BOUND_PX["marray"] = 1e-9
#: The swept line: 1 px lines decode to the column exactly (float64 rounding of the Gray-code unwrap).
OWN_BOUND_PX["line_sweep"] = 1e-9
#: Speckle against its self-reference: the best integer match is exact (ZNCC 1) and the parabola vertex stays
#: within half a pixel of it; blocks must lie wholly inside the image: 11 px blocks leave 64 - 10 of 64 columns.
OWN_BOUND_PX["speckle"] = 0.5
#: Colour codecs: RGB frames and captures.
COLOUR_CODECS = ("rainbow", "debruijn", "marray")
#: Sparse codecs (valid only at some pixels) and the least valid fraction of their own frames: one pixel per
#: 4 px stripe boundary on 15 of 16 boundaries.
SPARSE_VALID_FRACTION = {"stripe_boundary": 15 / 64}
#: De Bruijn stripes of 4 px: one pixel per edge, 15 edges per row.
SPARSE_VALID_FRACTION["debruijn"] = 15 / 64
#: M-array: one pixel per dot, 8x6 dots of an 8 px pitch on 64x48 pixels.
SPARSE_VALID_FRACTION["marray"] = 1 / 64
SPARSE_VALID_FRACTION["speckle"] = (SIZE.width - 10) / SIZE.width

FAMILIES = sorted(CODEC_FAMILIES)


def _codec(name: str) -> Codec:
    return codec_from_name(name, SIZE, **PARAMS[name])


def _quantization_bound_px(pitch_px: float, n_steps: int) -> float:
    """First-order bound of the coordinate error of an N-step fringe whose frames are rounded to integers."""
    phi = np.linspace(0.0, 2.0 * math.pi, 20001)[:, None]
    delta = 2.0 * math.pi * np.arange(n_steps) / n_steps
    worst = float(np.abs(np.sin(phi - delta)).sum(axis=1).max())
    phase_rad = 2.0 / (n_steps * FRINGE_AMPLITUDE_DN) * QUANTIZATION_DN * worst
    return pitch_px / (2.0 * math.pi) * phase_rad


def _assert_same_correspondence(a, b, coord_atol_px: float = 0.0) -> None:
    np.testing.assert_array_equal(a.valid, b.valid)
    for name in ("u_proj", "v_proj", "contrast", "uncertainty_px"):
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is None:
            continue
        if name.endswith("_proj") and coord_atol_px > 0:
            np.testing.assert_allclose(x, y, rtol=0.0, atol=coord_atol_px, err_msg=name)
        else:
            np.testing.assert_array_equal(x, y, err_msg=name)


def _one_line_naming(exc: pytest.ExceptionInfo, *expected: str) -> None:
    message = str(exc.value)
    assert "\n" not in message, message
    assert message.startswith("captures: expected") or message.startswith("image_size: expected"), message
    for text in expected:
        assert text in message, (text, message)


def test_every_family_is_covered() -> None:
    assert set(PARAMS) == set(CODEC_FAMILIES), "give every registered codec family its exact-decode parameters"


# --- generate -> decode ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", FAMILIES)
def test_generate_decode_is_the_identity(name: str) -> None:
    codec = _codec(name)
    frames = codec.generate()
    assert frames.dtype == np.uint8
    assert frames.shape == (codec.n_frames, *SIZE.shape) + (() if codec.frame_channels == 1 else (3,))
    corr = codec.decode(frames)
    if name in SPARSE_VALID_FRACTION:
        assert corr.valid.mean() >= SPARSE_VALID_FRACTION[name]
    else:
        assert corr.valid.all()
    cols = np.broadcast_to(np.arange(SIZE.width, dtype=np.float64), SIZE.shape)
    rows = np.broadcast_to(np.arange(SIZE.height, dtype=np.float64)[:, None], SIZE.shape)
    if name in OWN_BOUND_PX:
        assert corr.u_proj is not None or corr.v_proj is not None
        for coord, truth in ((corr.u_proj, cols), (corr.v_proj, rows)):
            if coord is not None:
                err = np.abs(coord - truth)[corr.valid]
                assert err.max() <= OWN_BOUND_PX[name], (name, err.max())
        return
    assert corr.u_proj is not None and corr.v_proj is not None
    if name in BINARY_CODECS:
        np.testing.assert_array_equal(corr.u_proj, cols)
        np.testing.assert_array_equal(corr.v_proj, rows)
        return
    bound = _quantization_bound_px(FINE_PITCH_PX, codec.params.n_steps)
    assert bound < FRINGE_TOLERANCE_PX
    assert np.abs(corr.u_proj - cols).max() <= bound
    assert np.abs(corr.v_proj - rows).max() <= bound


@pytest.mark.parametrize("name", FAMILIES)
def test_rgb_captures_decode_through_the_documented_conversion(name: str) -> None:
    codec = _codec(name)
    frames = codec.generate()
    if name in COLOUR_CODECS:  # colour codecs decode RGB captures and refuse grey ones
        assert codec.frame_channels == codec.capture_channels == 3
        with pytest.raises(ShapeError) as exc:
            codec.decode(rgb_to_grey(frames))
        _one_line_naming(exc, "expected 3 channels", "got 1")
        return
    assert codec.capture_channels == 1
    rgb = np.repeat(frames[..., None], 3, axis=-1)
    np.testing.assert_array_equal(codec.check_captures(rgb), frames)  # grey stored as RGB converts back exactly
    atol = 0.0 if name in BINARY_CODECS else REPEAT_ROUNDING_PX
    _assert_same_correspondence(codec.decode(rgb), codec.decode(frames), atol)
    # a genuinely coloured stack is converted by rgb_to_grey, dtype kept
    colour = np.random.default_rng(SEED).integers(0, 256, (*frames.shape, 3), dtype=np.uint8)
    grey = codec.check_captures(colour)
    assert grey.dtype == np.uint8
    np.testing.assert_array_equal(grey, rgb_to_grey(colour))


@pytest.mark.parametrize("name", FAMILIES)
def test_grey_captures_pass_unchanged(name: str) -> None:
    codec = _codec(name)
    frames = codec.generate()
    assert codec.check_captures(frames) is frames or np.shares_memory(codec.check_captures(frames), frames)
    assert codec.check_captures(frames, image_size=SIZE).shape == frames.shape
    if name not in COLOUR_CODECS:
        np.testing.assert_array_equal(codec.check_captures(frames[..., None]), frames)  # one channel: squeezed
    for dtype in (np.uint16, np.int32, np.float32, np.float64):
        assert codec.check_captures(frames.astype(dtype)).dtype == dtype


# --- parameters ---------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", FAMILIES)
def test_to_dict_round_trips_through_json(name: str) -> None:
    codec = _codec(name)
    data = json.loads(json.dumps(codec.to_dict()))
    assert data["name"] == name == codec.name
    again = codec_from_dict(data)
    assert type(again) is type(codec)
    assert again.to_dict() == codec.to_dict()
    assert again.params == codec.params
    assert again.frame_labels() == codec.frame_labels()
    assert (again.white_index, again.black_index) == (codec.white_index, codec.black_index)
    np.testing.assert_array_equal(again.generate(), codec.generate())
    assert type(codec).from_dict(data).to_dict() == codec.to_dict()


@pytest.mark.parametrize("name", FAMILIES)
def test_layout_members_agree(name: str) -> None:
    codec = _codec(name)
    labels = codec.frame_labels()
    assert isinstance(labels, tuple) and len(labels) == codec.n_frames
    assert codec.projector_size == SIZE == codec.params.projector_size
    for index, label in ((codec.white_index, "white"), (codec.black_index, "black")):
        assert index is None or labels[index] == label
    assert codec.frame_channels in (1, 3) and codec.capture_channels in (1, 3)


# --- bad captures -------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", FAMILIES)
def test_wrong_frame_count(name: str) -> None:
    codec = _codec(name)
    frames = codec.generate()
    n = codec.n_frames
    for bad in (frames[:-1], np.concatenate([frames, frames[:1]])):
        with pytest.raises(ShapeError) as exc:
            codec.decode(bad)
        _one_line_naming(exc, f"expected {n} frames", f"got {len(bad)}", str(bad.shape))
    with pytest.raises(ShapeError) as exc:
        codec.decode(frames[0])
    _one_line_naming(exc, f"({n}, H, W)" if codec.capture_channels == 1 else f"({n}, H, W, 3)", str(frames[0].shape))


@pytest.mark.parametrize("name", FAMILIES)
def test_wrong_camera_size(name: str) -> None:
    codec = _codec(name)
    frames = codec.generate()
    camera = ImageSize(SIZE.width + 1, SIZE.height)
    with pytest.raises(ShapeError) as exc:
        codec.check_captures(frames, image_size=camera)
    _one_line_naming(exc, str(camera), f"{SIZE.width}x{SIZE.height}")
    with pytest.raises(InputError) as exc:
        codec.check_captures(frames, image_size=(SIZE.width, SIZE.height))  # type: ignore[arg-type]
    _one_line_naming(exc, "ImageSize")


@pytest.mark.parametrize("dtype", [bool, np.complex64, object])
@pytest.mark.parametrize("name", FAMILIES)
def test_wrong_dtype(name: str, dtype) -> None:
    codec = _codec(name)
    bad = codec.generate().astype(dtype)
    with pytest.raises(InputError) as exc:
        codec.decode(bad)
    assert not isinstance(exc.value, ShapeError)
    _one_line_naming(exc, "integer or floating-point dtype", str(bad.dtype))


@pytest.mark.parametrize("channels", [2, 4])
@pytest.mark.parametrize("name", FAMILIES)
def test_wrong_channel_count(name: str, channels: int) -> None:
    codec = _codec(name)
    frames = codec.generate()
    grey = frames if codec.frame_channels == 1 else frames[..., 0]
    bad = np.repeat(grey[..., None], channels, axis=-1)
    with pytest.raises(ShapeError) as exc:
        codec.decode(bad)
    _one_line_naming(exc, "1 (grey) or 3 (RGB) channels", f"got {channels} channels", str(bad.shape))


# --- the contract itself ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", FAMILIES)
def test_no_abstract_member_left_unimplemented(name: str) -> None:
    cls = type(_codec(name))
    assert issubclass(cls, Codec)
    assert not inspect.isabstract(cls), sorted(cls.__abstractmethods__)
    assert cls.__abstractmethods__ == frozenset()


def test_abstract_members_are_contract_members() -> None:
    assert Codec.__abstractmethods__ <= set(CONTRACT_MEMBERS)
    with pytest.raises(TypeError, match="abstract"):
        Codec()  # type: ignore[abstract]


#: The public names of the contract; removing one breaks every caller, so it needs a deprecation path.
EXPECTED_CONTRACT = {
    "name",
    "params",
    "projector_size",
    "n_frames",
    "frame_labels",
    "white_index",
    "black_index",
    "frame_channels",
    "capture_channels",
    "generate",
    "check_captures",
    "check_sequence",
    "decode",
    "to_dict",
    "from_dict",
}


def test_public_contract_names_stay() -> None:
    assert set(CONTRACT_MEMBERS) == EXPECTED_CONTRACT
    assert "Codec" in patterns.__all__ and patterns.Codec is Codec
    for member in EXPECTED_CONTRACT:
        assert hasattr(Codec, member), member
    for name in FAMILIES:
        codec = _codec(name)
        for member in EXPECTED_CONTRACT:
            assert hasattr(codec, member), (name, member)
    signature = inspect.signature(Codec.check_captures)
    assert list(signature.parameters) == ["self", "captures", "image_size"]
    assert signature.parameters["image_size"].kind is inspect.Parameter.KEYWORD_ONLY
