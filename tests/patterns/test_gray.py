"""Binary and Gray-code codec: layout, generate -> decode identity, masks, errors, real captures."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lightscan._core.correspondence import Correspondence
from lightscan._core.errors import InputError, ShapeError
from lightscan._core.types import ImageSize
from lightscan.patterns import Codec, GrayCodeCodec, GrayCodeParams, gray_decode, gray_encode, n_code_bits

#: Standard deviation of the projector coordinate within a stripe one pixel wide (uniform distribution), px.
ONE_PX_STRIPE_STD_PX = 1.0 / math.sqrt(12.0)
#: Synthetic camera: black level, white level and read noise (DN, uint8); the noise is 30x below half the
#: contrast, so a misclassified pixel has probability ~1e-190 and every pixel must decode.
BLACK_DN, WHITE_DN, NOISE_DN = 20.0, 200.0, 3.0


def _codec(size: tuple[int, int], **kw) -> GrayCodeCodec:
    return GrayCodeCodec(GrayCodeParams(ImageSize(*size), **kw))


def _expected_centre(index: np.ndarray, size: int, drop_lsb: int) -> np.ndarray:
    """Centre of the stripe of ``2**drop_lsb`` columns that holds ``index``, clipped to the projector."""
    start = (index >> drop_lsb) << drop_lsb
    end = np.minimum(start + (1 << drop_lsb) - 1, size - 1)
    return (start + end) / 2.0


def _assert_identity(codec: GrayCodeCodec, corr: Correspondence) -> None:
    """The projector looking at itself: camera pixel (r, c) decodes to projector (c, r)."""
    p = codec.params
    height, width = p.projector_size.shape
    assert corr.valid.all()
    rows, cols = np.mgrid[0:height, 0:width]
    if "u" in p.axes:
        np.testing.assert_array_equal(corr.u_proj, _expected_centre(cols, width, p.drop_lsb))
    else:
        assert corr.u_proj is None
    if "v" in p.axes:
        np.testing.assert_array_equal(corr.v_proj, _expected_centre(rows, height, p.drop_lsb))
    else:
        assert corr.v_proj is None


def _camera(frames: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """uint8 captures of ``frames`` through a camera with black/white levels and Gaussian read noise."""
    signal = BLACK_DN + frames.astype(np.float32) / 255.0 * (WHITE_DN - BLACK_DN)
    signal += rng.normal(0.0, NOISE_DN, size=frames.shape).astype(np.float32)
    return np.clip(np.rint(signal), 0, 255).astype(np.uint8)


# --- Gray code helpers ----------------------------------------------------------------------------------------------


def test_gray_encode_decode_and_single_bit_steps() -> None:
    n = np.arange(1 << 16)
    g = gray_encode(n)
    np.testing.assert_array_equal(gray_decode(g), n)
    assert len(np.unique(g)) == n.size
    steps = g[1:] ^ g[:-1]
    assert np.all((steps & (steps - 1)) == 0) and np.all(steps > 0)  # Hamming distance 1 between neighbours


@pytest.mark.parametrize(("size", "bits"), [(1, 1), (2, 1), (3, 2), (1024, 10), (1025, 11), (1280, 11), (1824, 11)])
def test_n_code_bits_is_ceil_log2(size: int, bits: int) -> None:
    assert n_code_bits(size) == bits


# --- layout ---------------------------------------------------------------------------------------------------------


def test_default_layout_1024_columns() -> None:
    codec = _codec((1024, 768))
    labels = codec.frame_labels()
    assert codec.n_frames == len(labels) == 22
    assert labels[:2] == ("u bit 9", "u bit 9 inverse")
    assert labels[-4:] == ("u bit 0", "u bit 0 inverse", "white", "black")
    assert (codec.white_index, codec.black_index) == (20, 21)
    assert codec.name == "gray"
    assert isinstance(codec, Codec)


def test_slstudio_layout_has_references_first_and_no_lsb() -> None:
    codec = _codec((1824, 1140), inverse=False, references="first", drop_lsb=1)
    labels = codec.frame_labels()
    assert labels == ("white", "black", *(f"u bit {b}" for b in range(10, 0, -1)))
    assert (codec.white_index, codec.black_index) == (0, 1)


def test_uv_layout_columns_then_rows() -> None:
    codec = _codec((37, 23), axes="uv", inverse=False)
    assert codec.frame_labels() == (
        *(f"u bit {b}" for b in range(5, -1, -1)),
        *(f"v bit {b}" for b in range(4, -1, -1)),
        "white",
        "black",
    )


def test_generate_matches_the_bit_plane_construction() -> None:
    """Binary planes B1..Bn of the column index, MSB first (B1 switches at 512); Gray G1 = B1, Gi = xor(B(i-1), Bi)."""
    gray = _codec((1024, 8), inverse=False).generate()
    binary = _codec((1024, 8), inverse=False, code="binary").generate()
    assert gray.dtype == np.uint8 and set(np.unique(gray)) == {0, 255}
    b = binary[:10, 0, :] > 0
    g = gray[:10, 0, :] > 0
    assert not b[0, :512].any() and b[0, 512:].all()
    assert not b[9, 0::2].any() and b[9, 1::2].all()  # last binary pattern switches every column
    np.testing.assert_array_equal(g[0], b[0])
    np.testing.assert_array_equal(g[1:], b[:-1] ^ b[1:])
    # every row of a vertical-stripe frame is the same; white all 255, black all 0
    assert (gray[:, :1, :] == gray).all()
    assert (gray[10] == 255).all() and (gray[11] == 0).all()


def test_generate_inverse_frames_are_complements() -> None:
    frames = _codec((100, 30), axes="uv").generate()
    labels = _codec((100, 30), axes="uv").frame_labels()
    for i, label in enumerate(labels):
        if label.endswith("inverse"):
            assert labels[i - 1] == label.removesuffix(" inverse")
            np.testing.assert_array_equal(frames[i], 255 - frames[i - 1])


def test_gray_frames_change_one_bit_between_neighbouring_columns() -> None:
    frames = _codec((1000, 4), inverse=False).generate()[:-2, 0, :] > 0
    assert np.all((frames[:, 1:] != frames[:, :-1]).sum(axis=0) == 1)


# --- generate -> decode identity ------------------------------------------------------------------------------------


@pytest.mark.parametrize("code", ["gray", "binary"])
@pytest.mark.parametrize("axes", ["u", "v", "uv"])
@pytest.mark.parametrize("size", [(1000, 700), (37, 23)])
def test_identity_on_every_projector_pixel(code: str, axes: str, size: tuple[int, int]) -> None:
    codec = _codec(size, code=code, axes=axes)
    corr = codec.decode(codec.generate())
    _assert_identity(codec, corr)
    np.testing.assert_array_equal(corr.uncertainty_px, np.float32(ONE_PX_STRIPE_STD_PX))
    assert corr.contrast.dtype == np.float32 and (corr.contrast == 255).all()
    assert corr.u_proj is None or corr.u_proj.dtype == np.float64


@pytest.mark.parametrize("code", ["gray", "binary"])
@pytest.mark.parametrize("axes", ["u", "v", "uv"])
@pytest.mark.parametrize(("size", "drop_lsb"), [((1000, 700), 1), ((37, 23), 1), ((37, 23), 2)])
def test_identity_with_dropped_lsb_gives_stripe_centre(
    code: str, axes: str, size: tuple[int, int], drop_lsb: int
) -> None:
    codec = _codec(size, code=code, axes=axes, drop_lsb=drop_lsb, inverse=False)
    corr = codec.decode(codec.generate())
    _assert_identity(codec, corr)
    # full stripes have width 2**drop_lsb; a partial last stripe (odd sizes) is narrower
    assert np.isclose(np.nanmax(corr.uncertainty_px), (1 << drop_lsb) * ONE_PX_STRIPE_STD_PX)


def test_slstudio_layout_decodes_column_pairs() -> None:
    codec = _codec((1824, 16), inverse=False, references="first", drop_lsb=1)
    corr = codec.decode(codec.generate())
    np.testing.assert_array_equal(corr.u_proj[0, 0:4], [0.5, 0.5, 2.5, 2.5])
    np.testing.assert_array_equal(corr.u_proj[0, -2:], [1822.5, 1822.5])
    _assert_identity(codec, corr)


@settings(max_examples=60, deadline=None)
@given(
    width=st.integers(1, 300),
    height=st.integers(1, 60),
    code=st.sampled_from(["gray", "binary"]),
    axes=st.sampled_from(["u", "v", "uv"]),
    inverse=st.booleans(),
    references=st.sampled_from(["first", "last"]),
    classify=st.sampled_from(["auto", "global", "per_pixel", "bounds"]),
    drop=st.integers(0, 8),
)
def test_identity_property(width, height, code, axes, inverse, references, classify, drop) -> None:
    max_drop = min(n_code_bits(width) if "u" in axes else 99, n_code_bits(height) if "v" in axes else 99) - 1
    codec = _codec(
        (width, height),
        code=code,
        axes=axes,
        inverse=inverse,
        references=references,
        classify=classify,
        drop_lsb=min(drop, max_drop),
    )
    _assert_identity(codec, codec.decode(codec.generate()))


def test_code_space_beyond_projector_is_invalid() -> None:
    """A 37-column projector uses 6 bits (64 codes): codes 37..63 name no column and must be masked."""
    wide = _codec((64, 5))
    narrow = _codec((37, 5))
    assert wide.n_frames == narrow.n_frames
    corr = narrow.decode(wide.generate())
    assert corr.valid[:, :37].all() and not corr.valid[:, 37:].any()
    np.testing.assert_array_equal(corr.u_proj[0, :37], np.arange(37))
    assert np.isnan(corr.u_proj[:, 37:]).all() and np.isnan(corr.uncertainty_px[:, 37:]).all()


# --- captures through a camera --------------------------------------------------------------------------------------


@pytest.mark.parametrize("classify", ["auto", "global", "per_pixel", "inverse", "bounds"])
def test_noisy_camera_decodes_with_every_method(classify: str) -> None:
    codec = _codec((320, 240), axes="uv", classify=classify)
    captures = _camera(codec.generate(), np.random.default_rng(7))
    _assert_identity(codec, codec.decode(captures))


def test_dtype_is_kept_and_full_scale_sets_default_contrast() -> None:
    codec = _codec((64, 16))
    frames = codec.generate()
    for captures in (frames, frames.astype(np.uint16) * 257, frames.astype(np.float32) / 255, frames / 255.0):
        _assert_identity(codec, codec.decode(captures))
    # a uint16 stack with 8-bit-sized contrast is below 4 % of 65535 = 2621 DN: all masked by default
    assert not codec.decode(frames.astype(np.uint16)).valid.any()
    low = dataclasses.replace(codec.params, min_contrast=100.0)
    _assert_identity(GrayCodeCodec(low), GrayCodeCodec(low).decode(frames.astype(np.uint16)))


def test_low_contrast_pixels_are_masked() -> None:
    codec = _codec((160, 120))
    rng = np.random.default_rng(3)
    captures = _camera(codec.generate(), rng)
    # a region the projector does not reach: only ambient light, equal in every frame; with 1 DN of noise the
    # default minimum contrast (4 % of 255 = 10.2 DN) is 7 sigma of the white - black difference
    ambient = np.clip(np.rint(rng.normal(60.0, 1.0, size=(codec.n_frames, 40, 50))), 0, 255).astype(np.uint8)
    captures[:, 10:50, 20:70] = ambient
    corr = codec.decode(captures)
    region = np.zeros((120, 160), dtype=bool)
    region[10:50, 20:70] = True
    assert not corr.valid[region].any()
    assert corr.valid[~region].all()
    assert np.isnan(corr.u_proj[region]).all()
    np.testing.assert_allclose(corr.contrast[~region], WHITE_DN - BLACK_DN, atol=6 * NOISE_DN)


def test_bounds_marks_ambiguous_pixels_invalid() -> None:
    codec = _codec((64, 8), classify="bounds")
    per_pixel = _codec((64, 8), classify="per_pixel")
    captures = codec.generate().astype(np.float32)
    index = codec.frame_labels().index("u bit 0")
    captures[index, :, 5] = 127.0  # half-way between black and white: an edge pixel
    captures[index + 1, :, 5] = 128.0
    corr = codec.decode(captures)
    assert not corr.valid[:, 5].any()
    assert corr.valid[:, np.arange(64) != 5].all()
    assert per_pixel.decode(captures).valid.all()  # a hard decision keeps it


def test_nan_frames_are_invalid() -> None:
    codec = _codec((32, 6), inverse=False)
    captures = codec.generate().astype(np.float64)
    captures[3, 2, 7] = np.nan
    corr = codec.decode(captures)
    assert not corr.valid[2, 7] and corr.valid.sum() == corr.valid.size - 1


# --- errors ---------------------------------------------------------------------------------------------------------


def test_wrong_frame_count_names_both_numbers() -> None:
    codec = _codec((64, 8))
    with pytest.raises(ShapeError, match=r"expected 14 frames.*got 13"):
        codec.decode(codec.generate()[:-1])


def test_rgb_stacks_are_converted_and_bad_stacks_refused() -> None:
    codec = _codec((16, 4))
    frames = codec.generate()
    grey = codec.decode(frames)
    rgb = codec.decode(np.repeat(frames[..., None], 3, axis=-1))  # through rgb_to_grey
    np.testing.assert_array_equal(rgb.u_proj, grey.u_proj)
    np.testing.assert_array_equal(rgb.valid, grey.valid)
    with pytest.raises(ShapeError, match="channels"):
        codec.decode(np.repeat(frames[..., None], 4, axis=-1))
    with pytest.raises(ShapeError, match="expected shape"):
        codec.decode(frames[0])
    with pytest.raises(InputError, match="dtype"):
        codec.decode(frames > 0)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"axes": "x"}, r"axes: expected one of 'u', 'v', 'uv', got 'x'"),
        ({"code": "ternary"}, r"code: expected one of 'gray', 'binary'"),
        ({"references": "middle"}, r"references: expected one of 'first', 'last'"),
        ({"classify": "otsu"}, r"classify: expected one of 'auto', 'global', 'per_pixel', 'inverse', 'bounds'"),
        ({"drop_lsb": -1}, r"drop_lsb: expected an integer >= 0"),
        ({"drop_lsb": 6}, r"drop_lsb: expected an integer in \[0, 5\]"),
        ({"inverse": False, "classify": "inverse"}, r"classify: 'inverse' needs inverse frames"),
        ({"bounds_margin": 0.5}, r"bounds_margin: expected a number in \[0, 0.5\)"),
        ({"min_contrast": float("nan")}, r"min_contrast: expected a finite number"),
        ({"global_threshold": "high"}, r"global_threshold: expected a finite number"),
        ({"inverse": 1}, r"inverse: expected True or False"),
    ],
)
def test_params_validation_names_the_parameter(kwargs: dict, message: str) -> None:
    with pytest.raises(InputError, match=message):
        GrayCodeParams(ImageSize(37, 23), **kwargs)


def test_params_need_an_image_size() -> None:
    with pytest.raises(InputError, match="projector_size: expected an ImageSize"):
        GrayCodeParams((37, 23))  # type: ignore[arg-type]


def test_auto_method_resolution() -> None:
    assert GrayCodeParams(ImageSize(8, 8)).method == "inverse"
    assert GrayCodeParams(ImageSize(8, 8), inverse=False).method == "per_pixel"
    assert GrayCodeParams(ImageSize(8, 8), classify="bounds").method == "bounds"


# --- serialisation --------------------------------------------------------------------------------------------------


def test_params_and_codec_round_trip_through_json() -> None:
    params = GrayCodeParams(
        ImageSize(1000, 700), axes="uv", code="binary", inverse=False, references="first", drop_lsb=2,
        classify="global", global_threshold=80.0, min_contrast=12.5, bounds_margin=0.2,
    )  # fmt: skip
    data = json.loads(json.dumps(params.to_dict()))
    assert data["projector_size"] == {"width": 1000, "height": 700}
    assert GrayCodeParams.from_dict(data) == params
    codec = GrayCodeCodec(params)
    again = GrayCodeCodec.from_dict(json.loads(json.dumps(codec.to_dict())))
    assert again.params == params and again.name == "binary"


def test_from_dict_errors() -> None:
    good = GrayCodeParams(ImageSize(8, 8)).to_dict()
    with pytest.raises(InputError, match=r"unknown keys \['colour'\]"):
        GrayCodeParams.from_dict({**good, "colour": True})
    with pytest.raises(InputError, match="projector_size"):
        GrayCodeParams.from_dict({"axes": "u"})
    with pytest.raises(InputError, match="code: expected 'binary'"):
        GrayCodeCodec.from_dict({**good, "name": "binary"})


# --- real captures --------------------------------------------------------------------------------------------------

#: SLStudio codes 2 projector columns per stripe.
SLSTUDIO_STRIPE_PX = 2.0
#: Decoded columns against the reference cloud projected into the projector: the reference was triangulated by
#: SLStudio with its own conventions (stripe start rather than centre, resampling), so we allow one stripe for the
#: median and 2.5 stripes for the 90th percentile. Measured: median |du| 1.19 px, p90 3.75 px.
MAX_MEDIAN_ABS_DU_PX = SLSTUDIO_STRIPE_PX
MAX_P90_ABS_DU_PX = 2.5 * SLSTUDIO_STRIPE_PX
#: The foundation issue asks for 95 %; the depth-edge (jump) filter masks ~2.8 % of them.
MIN_VALID_ON_REFERENCE = 0.95


@pytest.mark.realdata
def test_slstudio_skull_columns_agree_with_reference_cloud(slstudio_dir: Path) -> None:
    cv2 = pytest.importorskip("cv2")
    from scipy import io as sio

    frames = np.stack(
        [
            cv2.imread(str(slstudio_dir / "skull_gray" / f"frameSeq_{i:02d}.png"), cv2.IMREAD_UNCHANGED)
            for i in range(12)
        ]
    )
    fs = cv2.FileStorage(str(slstudio_dir / "calibration" / "calibration.xml"), cv2.FILE_STORAGE_READ)
    try:
        kp_mat, kp_dist, rp, tp = (fs.getNode(k).mat().astype(np.float64) for k in ("Kp", "kp", "Rp", "Tp"))
        size = ImageSize(int(fs.getNode("screenResX").real()), int(fs.getNode("screenResY").real()))
    finally:
        fs.release()
    codec = GrayCodeCodec(GrayCodeParams(size, inverse=False, references="first", drop_lsb=1))
    assert frames.shape == (codec.n_frames, 1352, 1688) and frames.dtype == np.uint8
    corr = codec.decode(frames)

    xyz = sio.loadmat(str(slstudio_dir / "skull_gray" / "pointCloud.mat"))["xyz"].astype(np.float64)
    ref = np.isfinite(xyz).all(axis=-1)
    uv_proj, _ = cv2.projectPoints(xyz[ref], cv2.Rodrigues(rp)[0], tp, kp_mat, kp_dist)
    u_ref = uv_proj.reshape(-1, 2)[:, 0]
    ok = corr.valid[ref]
    du = np.abs(u_ref[ok] - corr.u_proj[ref][ok])
    print(
        f"skull: valid {ok.mean():.4f} of the reference pixels, |du| median {np.median(du):.3f} px, "
        f"p90 {np.percentile(du, 90):.3f} px"
    )
    assert ok.mean() >= MIN_VALID_ON_REFERENCE
    assert np.median(du) <= MAX_MEDIAN_ABS_DU_PX
    assert np.percentile(du, 90) <= MAX_P90_ABS_DU_PX
