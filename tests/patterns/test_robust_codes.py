"""XOR-02, XOR-04, the wide-stripe Gray code and the ensemble: code tables, round trips, the vote."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lightscan._core.errors import InputError
from lightscan._core.types import ImageSize
from lightscan.patterns import EnsembleCodec, EnsembleParams, RobustGrayCodec, RobustGrayParams, codec_from_dict
from lightscan.patterns.gray import (
    MAXMINSW_BITS,
    ROBUST_CODES,
    gray_decode,
    gray_encode,
    min_stripe_width,
    robust_code_table,
)

SEED = 77
#: The narrowest stripe (between two edges of a bit plane) of each code at 10 bits, in projector px: the XOR
#: codes XOR every plane with a 2 px (XOR-02) or 4 px (XOR-04) base plane, which halves the base's stripes
#: where two edges meet; the conventional Gray code has 2 px; the wide-stripe code 6 px.
NARROWEST_PX = {"xor02": 1, "xor04": 2, "maxminsw": 6}
CONVENTIONAL_GRAY_NARROWEST_PX = 2


@pytest.mark.parametrize("code", ROBUST_CODES)
@pytest.mark.parametrize("n_bits", [4, 10, 11, 12])
def test_code_tables_are_one_to_one(code: str, n_bits: int) -> None:
    table = robust_code_table(code, n_bits)
    assert len(table) == 1 << max(n_bits, MAXMINSW_BITS if code == "maxminsw" else 0)
    assert len(np.unique(table)) == len(table)
    assert table.min() >= 0 and table.max() < len(table)


@pytest.mark.parametrize("n_bits", [10, 11, 12])
def test_wide_stripe_code_is_a_gray_code_with_wide_stripes(n_bits: int) -> None:
    table = robust_code_table("maxminsw", n_bits)
    changed = table[1:] ^ table[:-1]
    assert np.all(changed > 0) and np.all(changed & (changed - 1) == 0)  # one bit between neighbours
    assert min_stripe_width(table) == NARROWEST_PX["maxminsw"]


def test_narrowest_stripes() -> None:
    assert min_stripe_width(gray_encode(np.arange(1024))) == CONVENTIONAL_GRAY_NARROWEST_PX
    for code, width in NARROWEST_PX.items():
        assert min_stripe_width(robust_code_table(code, 10)) == width, code


@pytest.mark.parametrize(("code", "base_bit"), [("xor02", 0), ("xor04", 1)])
def test_xor_codes_undo_to_the_gray_code(code: str, base_bit: int) -> None:
    table = robust_code_table(code, 9)
    base = (table >> base_bit) & 1
    high = ((1 << 9) - 1) & ~((1 << (base_bit + 1)) - 1)
    np.testing.assert_array_equal(gray_decode(table ^ (base * high)), np.arange(512))
    # every plane above the base is as fine as the base: it changes at least as often
    changes = [int(np.count_nonzero(np.diff((table >> b) & 1))) for b in range(9)]
    assert min(changes[base_bit + 1 :]) >= changes[base_bit] - 1


@pytest.mark.parametrize("code", ROBUST_CODES)
@pytest.mark.parametrize("axes", ["u", "v", "uv"])
def test_generate_decode_is_the_identity(code: str, axes: str) -> None:
    size = ImageSize(200, 72)
    codec = RobustGrayCodec(RobustGrayParams(size, code=code, axes=axes))  # type: ignore[arg-type]
    corr = codec.decode(codec.generate())
    cols, rows = np.meshgrid(np.arange(size.width), np.arange(size.height))
    assert corr.valid.all()
    if "u" in axes:
        np.testing.assert_array_equal(corr.u_proj, cols)
    if "v" in axes:
        np.testing.assert_array_equal(corr.v_proj, rows)


def test_constant_planes_are_not_projected() -> None:
    # 4 columns of a 10-bit code: three steps change three bits, the other seven planes are constant
    codec = RobustGrayCodec(RobustGrayParams(ImageSize(4, 4), code="maxminsw"))
    assert codec.n_frames == 2 * 3 + 2
    bits = codec.generate()[: codec.white_index : 2, 0, :]
    assert all(0 < np.count_nonzero(b) < 4 for b in bits)
    assert codec.decode(codec.generate()).valid.all()


@pytest.mark.parametrize("classify", ["per_pixel", "direct_global"])
def test_other_classifications_decode_clean_frames(classify: str) -> None:
    codec = RobustGrayCodec(RobustGrayParams(ImageSize(128, 8), code="xor04", classify=classify))  # type: ignore[arg-type]
    frames = codec.generate().astype(np.float32) * 0.8 + 10.0  # a grey surface with ambient light
    corr = codec.decode(frames)
    assert corr.valid.all()
    np.testing.assert_array_equal(corr.u_proj[0], np.arange(128))


def test_bad_parameters_are_named() -> None:
    size = ImageSize(64, 8)
    with pytest.raises(InputError, match="code"):
        RobustGrayParams(size, code="gray")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="inverse"):
        RobustGrayParams(size, inverse=False, classify="direct_global")
    with pytest.raises(InputError, match="codes"):
        EnsembleParams(size, codes=("gray",))
    with pytest.raises(InputError, match="codes"):
        EnsembleParams(size, codes=("gray", "gray"))
    with pytest.raises(InputError, match="min_agreeing"):
        EnsembleParams(size, codes=("gray", "xor04"), min_agreeing=3)
    with pytest.raises(InputError, match="n_bits"):
        robust_code_table("xor02", 1)


def test_ensemble_round_trips_through_json() -> None:
    codec = EnsembleCodec(EnsembleParams(ImageSize(64, 8), codes=("xor02", "gray"), agree_px=2.0))
    again = codec_from_dict(json.loads(json.dumps(codec.to_dict())))
    assert isinstance(again, EnsembleCodec) and again.params == codec.params
    np.testing.assert_array_equal(again.generate(), codec.generate())


def test_ensemble_shares_one_white_and_black_frame() -> None:
    codec = EnsembleCodec(EnsembleParams(ImageSize(64, 8)))
    assert sum(c.n_frames - 2 for c in codec.members) + 2 == codec.n_frames
    assert codec.frame_labels()[-2:] == ("white", "black")
    for k, member in enumerate(codec.members):
        np.testing.assert_array_equal(codec.member_stack(codec.generate(), k), member.generate())


def test_ensemble_masks_pixels_where_one_code_disagrees() -> None:
    size = ImageSize(128, 16)
    codec = EnsembleCodec(EnsembleParams(size, codes=("gray", "xor04", "xor02")))
    frames = codec.generate().astype(np.float32)
    # a patch where the XOR-04 member sees its frames with columns shifted by 5 px (a wrong code)
    gather = codec._gather[1][:-2]  # the member's bit frames in the ensemble stack
    frames[gather, 4:8, 40:60] = frames[gather, 4:8, 45:65]
    corr = codec.decode(frames, check=False)
    members = codec.decode_members(frames, check=False)
    assert (members[1].u_proj[4:8, 40:60] != np.arange(40, 60)).any()
    assert not corr.valid[4:8, 40:60][members[1].u_proj[4:8, 40:60] != np.arange(40, 60)].any()
    outside = np.ones(corr.shape, bool)
    outside[3:9, 39:61] = False  # the patch and the ring its jumps mask in the XOR-04 member
    assert corr.valid[outside].all()
    np.testing.assert_array_equal(corr.u_proj[outside], np.tile(np.arange(128), (16, 1))[outside])
    # two of three agreeing is enough when asked
    vote = EnsembleCodec(EnsembleParams(size, codes=("gray", "xor04", "xor02"), min_agreeing=2))
    assert vote.decode(frames, check=False).valid.all()
