"""N-ary Gray-ordered stripe codes: code table, per-pixel grey-level calibration, plane RMS at quantization.

The plane runs on the quarter-scale virtual rig (320x256 camera, 320x200 projector): 64 stripes
of 5 projector px, each about 7 camera px wide, so blur and noise decide only the pixels right at
a stripe edge, where the Gray order makes either neighbour a legal answer. The decoded u is the
stripe centre: its error is uniform over the stripe, ``sigma_u = width / sqrt(12)`` = 1.44 px
(the level spacing of 1/3 of the contrast is ~30 sigma of the camera noise, so noise adds
nothing). Through the triangulation's sensitivity (mm per projector px,
:func:`~lightscan.geometry.uncertainty.point_sigma_mm`) that is the plane's depth RMS limit;
the measured RMS must lie within a factor 1.5 of it either way.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from lightscan._core.correspondence import Correspondence
from lightscan._core.errors import InputError, SequenceError
from lightscan._core.types import ImageSize
from lightscan.geometry.uncertainty import point_sigma_mm
from lightscan.patterns import NaryCodec, NaryParams, codec_from_dict, codec_from_name
from lightscan.patterns.nary import nary_gray_codes
from lightscan.rig.sequencer import Sequencer
from lightscan.scan.workflow import captures_to_maps
from lightscan.sim.default_rig import make_virtual_rig, scaled_rig_model
from lightscan.sim.renderer import RenderSettings

RIG_SCALE = 0.25
SEED = 31
LIMIT_FACTOR = 1.5
#: A pixel decoded more than this many stripe widths from its true u took a wrong (non-neighbouring) stripe.
WRONG_STRIPE_WIDTHS = 1.5
#: A projector with gamma 2.2 puts grey levels 85 and 170 at 9 % and 41 % of white: nominal levels (1/3, 2/3)
#: misread the first of them; the calibrated levels do not.
GAMMA = 2.2
#: Pixels allowed a wrong stripe with calibration (none expected; blur at occluding edges does not exist on a plane).
MAX_WRONG_CALIBRATED = 1e-3


@pytest.mark.parametrize("levels, digits", [(2, 5), (3, 3), (4, 3), (5, 2)])
def test_code_table_is_a_gray_order(levels: int, digits: int) -> None:
    codes = nary_gray_codes(levels, digits)
    assert codes.shape == (levels**digits, digits)
    assert len({tuple(c) for c in codes}) == len(codes)  # one to one
    steps = np.abs(np.diff(codes, axis=0))
    assert (steps.sum(axis=1) == 1).all()  # neighbours: one digit, one level


def test_default_layout() -> None:
    codec = NaryCodec(NaryParams(ImageSize(320, 8)))
    assert codec.n_stripes == 64 and codec.n_frames == 7
    assert codec.frame_labels() == (
        "u digit 2",
        "u digit 1",
        "u digit 0",
        "white",
        "black",
        "grey level 1",
        "grey level 2",
    )
    assert codec.grey_levels == (0, 85, 170, 255)
    frames = codec.generate()
    assert set(np.unique(frames[:3])) == {0, 85, 170, 255}
    centres = codec.stripe_centres()
    np.testing.assert_allclose(np.diff(centres), 5.0)
    corr = codec.decode(frames)
    assert corr.valid.all()
    np.testing.assert_array_equal(corr.u_proj[0], np.repeat(centres, 5))
    np.testing.assert_allclose(corr.uncertainty_px, 5 / math.sqrt(12), rtol=1e-6)


def _stack(rig, codec):
    return Sequencer(rig.projector, rig.cameras).run(codec.generate()).stacks[0]


def test_plane_rms_is_at_the_quantization_limit() -> None:
    rig = make_virtual_rig("plane", model=scaled_rig_model(RIG_SCALE), rng=SEED)
    codec = codec_from_name("nary", rig.model.projector.size)
    view = captures_to_maps(codec, _stack(rig, codec), rig.model)
    truth = rig.truth(0)
    both = view.pointmap.valid & truth.lit
    err_mm = np.linalg.norm(view.pointmap.points_mm[both] - truth.points_mm[both], axis=-1)
    width = rig.model.projector.size.width / codec.n_stripes
    unit = Correspondence(
        truth.u_proj, None, truth.lit, rig.model.projector.size, uncertainty_px=np.ones(truth.lit.shape, np.float32)
    )
    sens = point_sigma_mm(unit, rig.model)[both]
    limit_mm = float(np.sqrt(np.mean((width / math.sqrt(12) * sens) ** 2)))
    rms_mm = float(np.sqrt(np.mean(err_mm**2)))
    du = (view.correspondence.u_proj - truth.u_proj)[both]
    print(
        f"nary 3x4 levels (64 stripes of {width:g} px, quarter-scale rig): plane RMS {rms_mm:.3f} mm, "
        f"quantization limit {limit_mm:.3f} mm (ratio {rms_mm / limit_mm:.3f}); u RMS {np.sqrt(np.mean(du**2)):.3f} px "
        f"vs {width / math.sqrt(12):.3f} px; valid {both.mean():.3f}"
    )
    assert both.mean() > 0.99
    assert 1 / LIMIT_FACTOR <= rms_mm / limit_mm <= LIMIT_FACTOR
    assert np.abs(du).max() <= WRONG_STRIPE_WIDTHS * width


def test_calibration_absorbs_projector_gamma() -> None:
    settings = RenderSettings(projector_gamma=GAMMA)
    rig = make_virtual_rig("plane", model=scaled_rig_model(RIG_SCALE), rng=SEED, settings=settings)
    codec = codec_from_name("nary", rig.model.projector.size)
    stack = _stack(rig, codec).astype(np.float64)
    truth = rig.truth(0)
    width = rig.model.projector.size.width / codec.n_stripes

    def wrong_fraction(frames: np.ndarray) -> float:
        corr = codec.decode(frames, check=False)
        both = corr.valid & truth.lit
        return float((np.abs(corr.u_proj - truth.u_proj)[both] > WRONG_STRIPE_WIDTHS * width).mean())

    calibrated = wrong_fraction(stack)
    nominal = stack.copy()  # what a decoder assuming the nominal levels sees: linear greys between black and white
    white, black = stack[codec.white_index], stack[codec.black_index]
    for j in range(1, codec.params.n_levels - 1):
        nominal[codec.black_index + j] = black + (white - black) * j / (codec.params.n_levels - 1)
    uncalibrated = wrong_fraction(nominal)
    print(f"nary under projector gamma {GAMMA}: wrong stripes {calibrated:.4f} calibrated, {uncalibrated:.3f} nominal")
    assert calibrated <= MAX_WRONG_CALIBRATED
    assert uncalibrated > 0.2


def test_sequence_check_refuses_swapped_grey_levels() -> None:
    codec = NaryCodec(NaryParams(ImageSize(64, 16)))
    frames = codec.generate()
    codec.check_sequence(frames)
    swapped = frames[[0, 1, 2, 3, 4, 6, 5]]
    with pytest.raises(SequenceError, match="grey level"):
        codec.decode(swapped)
    with pytest.raises(SequenceError, match="darker than"):
        codec.decode(frames[[0, 1, 2, 4, 3, 5, 6]])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(n_levels=1), "n_levels"),
        (dict(n_digits=0), "n_digits"),
        (dict(n_levels=4, n_digits=4), "exceed the projector width"),
        (dict(min_contrast=float("nan")), "min_contrast"),
        (dict(max_jump_stripes=0), "max_jump_stripes"),
    ],
)
def test_bad_parameters_name_themselves(kwargs: dict, match: str) -> None:
    with pytest.raises(InputError, match=match):
        NaryParams(projector_size=ImageSize(100, 8), **kwargs)


def test_round_trip() -> None:
    codec = codec_from_name("nary", ImageSize(81, 8), n_levels=3, n_digits=4)
    again = codec_from_dict(json.loads(json.dumps(codec.to_dict())))
    assert again.params == codec.params and again.n_frames == 4 + 2 + 1
    with pytest.raises(InputError, match="name"):
        NaryCodec.from_dict({**codec.to_dict(), "name": "gray"})


#: On the sphere (depth edges against the back plane, shadows) pixels decoded to a non-neighbouring stripe: blur
#: mixes two surfaces at the occluding edge; the jump mask drops most of them.
MAX_WRONG_ON_SPHERE = 1e-3


def test_depth_edges_on_the_sphere() -> None:
    rig = make_virtual_rig("sphere", model=scaled_rig_model(RIG_SCALE), rng=SEED)
    codec = codec_from_name("nary", rig.model.projector.size)
    corr = codec.decode(_stack(rig, codec))
    truth = rig.truth(0)
    both = corr.valid & truth.lit
    width = rig.model.projector.size.width / codec.n_stripes
    wrong = float((np.abs(corr.u_proj - truth.u_proj)[both] > WRONG_STRIPE_WIDTHS * width).mean())
    print(f"nary on the sphere: valid {both.mean():.3f}, wrong stripes {wrong:.5f}")
    assert both.sum() > 0.9 * truth.lit.sum()
    assert wrong <= MAX_WRONG_ON_SPHERE
