"""Phase-shifting codecs: generate -> decode identity, layout, parameters, masks, SLStudio's calibration frames."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy import ndimage

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.types import ImageSize
from lightscan.patterns._base import Codec
from lightscan.patterns.phase_shift import (
    GrayPhaseCodec,
    GrayPhaseParams,
    HeterodyneParams,
    PhaseCueCodec,
    PhaseCueParams,
    PhaseShiftParams,
    fringe_line,
)
from lightscan.patterns.registry import (
    CODEC_FAMILIES,
    codec_from_dict,
    codec_from_name,
    slstudio_calibration_params,
)

SIZE = ImageSize(320, 200)
FRINGE_CODECS = ("phase", "phase_cue", "heterodyne", "gray_phase")
#: The brief's identity tolerance at a 16 px pitch (projector px).
IDENTITY_TOL_PX = 0.01
#: Rounding a fringe of amplitude 127.5 levels to integers moves each frame by <= 0.5 level;
#: the least-squares phase moves by at most (2/N) * sum_k |e_k| / B <= 1 / 127.5 rad, i.e.
#: pitch / (2 pi * 127.5) projector px: the bound of the identity at any pitch.
QUANTIZATION_BOUND_RAD = 1.0 / 127.5
#: "No saturation check": the frames themselves reach 255, which a camera would call saturated.
NO_SATURATION = 256.0


def _identity_errors(codec: Codec) -> dict[str, float]:
    corr = codec.decode(codec.generate())
    assert corr.valid.all(), f"{codec.name}: {np.count_nonzero(~corr.valid)} pixels invalid on its own frames"
    h, w = codec.projector_size.shape
    out = {}
    if corr.u_proj is not None:
        out["u"] = float(np.max(np.abs(corr.u_proj - np.arange(w)[None, :])))
    if corr.v_proj is not None:
        out["v"] = float(np.max(np.abs(corr.v_proj - np.arange(h)[:, None])))
    return out


@pytest.mark.parametrize("name", FRINGE_CODECS)
@pytest.mark.parametrize("n_steps", [3, 4, 8])
def test_generate_decode_identity_every_column_and_row(name: str, n_steps: int) -> None:
    codec = codec_from_name(name, SIZE, axes="uv", n_steps=n_steps, pitch_px=16.0, saturation_dn=NO_SATURATION)
    errors = _identity_errors(codec)
    assert set(errors) == {"u", "v"}
    for axis, err in errors.items():
        assert err < IDENTITY_TOL_PX, (name, n_steps, axis, err)


@pytest.mark.parametrize(
    ("name", "params"),
    [
        ("phase_cue", {"n_periods": 8, "n_steps": 3}),  # 40 px pitch on u, 25 px on v
        ("phase_cue", {"pitch_px": 10.5, "n_steps": 5, "cue_n_steps": 4}),
        ("heterodyne", {"pitch_px": 9.0, "n_steps": 4, "n_frequencies": 4}),
        ("heterodyne", {"pitches_px": (20.0, 22.0, 25.0), "n_steps": 3}),
        ("gray_phase", {"pitch_px": 24.0, "n_steps": 6, "phase_origin_px": -3.0}),
        ("phase", {"pitch_px": 21.0, "n_steps": 4, "start_phase_rad": 1.0, "shift_direction": -1}),
        ("gray_phase", {"pitch_px": 12.0, "n_steps": 3, "intensity_range": (0.2, 0.8)}),
    ],
)
def test_identity_at_other_pitches_within_the_pattern_quantization_bound(name: str, params: dict) -> None:
    codec = codec_from_name(name, SIZE, axes="uv", saturation_dn=NO_SATURATION, **params)
    lo, hi = codec.params.intensity_range
    amplitude_levels = 127.5 * (hi - lo)
    for axis, err in _identity_errors(codec).items():
        pitch = codec.params.pitch_for(axis)
        bound = pitch / (2 * math.pi) * QUANTIZATION_BOUND_RAD * 127.5 / amplitude_levels
        assert err <= bound, (name, axis, err, bound)


def test_fringe_line_follows_the_convention() -> None:
    u = np.arange(100)
    for shift in (0.0, 2.0):
        line = fringe_line(100, 12.5, shift, origin_px=3.0)
        ideal = 255 * 0.5 * (1 + np.cos(2 * np.pi * (u - 3.0) / 12.5 - shift))
        assert line.dtype == np.uint8
        assert np.max(np.abs(line - ideal)) <= 0.5 + 1e-9
    pre = fringe_line(100, 12.5, 0.0, predistort_gamma=2.2).astype(float)
    light = (pre / 255) ** 2.2
    ideal = 0.5 * (1 + np.cos(2 * np.pi * u / 12.5))
    # one level of 255 at the steepest point of x**(1/2.2) near black is the worst case
    assert np.max(np.abs(light - ideal)) < 0.02


def test_frame_counts_and_labels() -> None:
    cue = codec_from_name("phase_cue", SIZE, axes="uv", n_steps=3, pitch_px=16)
    assert cue.n_frames == 12
    assert cue.frame_labels()[:6] == tuple(
        [f"u fine step {k}" for k in range(3)] + [f"u cue step {k}" for k in range(3)]
    )
    het = codec_from_name("heterodyne", SIZE, axes="u", n_steps=4, pitch_px=16, n_frequencies=3)
    assert het.n_frames == 12 and het.frame_labels()[4] == "u f1 step 0"
    gp = codec_from_name("gray_phase", SIZE, axes="u", n_steps=4, pitch_px=16)
    # half-period code K2 = floor(2 u / 16) <= 39 needs 6 bits
    assert gp.n_frames == 4 + 6
    assert gp.frame_labels()[4] == "u gray bit 5" and gp.frame_labels()[-1] == "u gray bit 0 complementary"
    ps = codec_from_name("phase", SIZE, axes="v", n_steps=5, references=True)
    assert ps.n_frames == 7 and (ps.white_index, ps.black_index) == (5, 6)
    frames = ps.generate()
    assert frames.shape == (7, 200, 320) and frames.dtype == np.uint8
    assert (frames[5] == 255).all() and (frames[6] == 0).all()
    # v fringes are constant along each row
    assert (frames[0] == frames[0][:, :1]).all()
    for codec in (cue, het, gp, ps):
        assert isinstance(codec, Codec)
        assert len(codec.frame_labels()) == codec.n_frames == codec.generate().shape[0]


def test_gray_phase_bits_are_complementary() -> None:
    codec = GrayPhaseCodec(GrayPhaseParams(SIZE, pitch_px=16))
    frames = codec.generate()
    bits = frames[4:, 0, :] > 127
    # every column change of the code flips exactly one bit (Gray code) ...
    changes = np.count_nonzero(bits[:, 1:] != bits[:, :-1], axis=0)
    assert set(changes.tolist()) <= {0, 1}
    # ... at every half period: the LSB (complementary bit) flips mid-period, the others at period edges
    where_lsb = np.flatnonzero(bits[-1, 1:] != bits[-1, :-1]) + 1
    assert (where_lsb % 16 == 8).all()
    where_high = np.flatnonzero(np.any(bits[:-1, 1:] != bits[:-1, :-1], axis=0)) + 1
    assert (where_high % 16 == 0).all()


def test_shift_direction_and_start_phase_matter() -> None:
    size = ImageSize(64, 4)
    forward = codec_from_name("phase_cue", size, n_steps=3, pitch_px=8, saturation_dn=NO_SATURATION)
    backward = codec_from_name(
        "phase_cue", size, n_steps=3, pitch_px=8, shift_direction=-1, saturation_dn=NO_SATURATION
    )
    frames = backward.generate()
    assert np.max(np.abs(backward.decode(frames).u_proj[0] - np.arange(64))) < IDENTITY_TOL_PX
    # decoded with the wrong direction the phase is mirrored: not the identity
    wrong = forward.decode(frames)
    assert not np.allclose(np.nan_to_num(wrong.u_proj[0], nan=-1), np.arange(64), atol=1)
    shifted = codec_from_name(
        "phase_cue", size, n_steps=3, pitch_px=8, start_phase_rad=0.7, saturation_dn=NO_SATURATION
    )
    assert not np.array_equal(shifted.generate(), forward.generate())
    assert np.max(np.abs(shifted.decode(shifted.generate()).u_proj[0] - np.arange(64))) < IDENTITY_TOL_PX


@pytest.mark.parametrize("name", FRINGE_CODECS)
def test_round_trip_through_the_registry_and_json(name: str) -> None:
    codec = codec_from_name(name, SIZE, axes="uv", n_steps=5, pitch_px=20.0, min_modulation=3.0)
    data = json.loads(json.dumps(codec.to_dict()))
    assert data["name"] == name
    again = codec_from_dict(data)
    assert type(again) is type(codec)
    assert again.params == codec.params
    assert np.array_equal(again.generate(), codec.generate())


def test_registry_lists_the_families() -> None:
    for name in FRINGE_CODECS:
        assert name in CODEC_FAMILIES
    with pytest.raises(InputError, match=r"unknown parameters \['stripes'\]"):
        codec_from_name("heterodyne", SIZE, stripes=3)


@pytest.mark.parametrize(
    ("cls", "kwargs", "match"),
    [
        (PhaseShiftParams, {"n_steps": 2}, "n_steps"),
        (PhaseShiftParams, {"axes": "w"}, "axes"),
        (PhaseShiftParams, {"pitch_px": 1.0}, "pitch_px"),
        (PhaseShiftParams, {"pitch_px": 10.0, "n_periods": 4}, "pitch_px, n_periods"),
        (PhaseShiftParams, {"n_periods": 500}, "n_periods"),
        (PhaseShiftParams, {"shift_direction": 0}, "shift_direction"),
        (PhaseShiftParams, {"intensity_range": (0.8, 0.2)}, "intensity_range"),
        (PhaseShiftParams, {"phase_method": "three_step"}, "phase_method"),
        (PhaseShiftParams, {"max_error_periods": 0.7}, "max_error_periods"),
        (PhaseShiftParams, {"min_relative_modulation": 1.5}, "min_relative_modulation"),
        (PhaseShiftParams, {"start_phase_rad": float("nan")}, "start_phase_rad"),
        (PhaseCueParams, {"cue_pitch_px": 100.0}, "cue_pitch_px"),
        (PhaseCueParams, {"cue_n_steps": 2}, "cue_n_steps"),
        (HeterodyneParams, {"pitches_px": (16.0, 17.0), "n_frequencies": 2}, "top beat"),
        (HeterodyneParams, {"pitches_px": (16.0, 20.0, 25.0), "n_frequencies": 2}, "pitches_px"),
        (HeterodyneParams, {"pitches_px": (16.0, 18.0), "pitch_px": 16.0}, "pitches_px"),
        (HeterodyneParams, {"n_frequencies": 1}, "n_frequencies"),
        (GrayPhaseParams, {"phase_origin_px": 2.0}, "phase_origin_px"),
    ],
)
def test_bad_parameters_name_themselves(cls, kwargs: dict, match: str) -> None:
    with pytest.raises(InputError, match=match):
        cls(SIZE, **kwargs)


def test_bad_captures() -> None:
    codec = codec_from_name("heterodyne", SIZE)
    frames = codec.generate()
    with pytest.raises(ShapeError, match="12 frames"):
        codec.decode(frames[:5])
    with pytest.raises(ShapeError, match="channels"):
        codec.decode(np.repeat(frames[..., None], 4, axis=-1))
    with pytest.raises(InputError, match="dtype"):
        codec.decode(frames > 0)
    with pytest.raises(InputError, match="params"):
        PhaseCueCodec(PhaseShiftParams(SIZE))


def _camera_like(frames: np.ndarray, gain: float = 0.7, offset: float = 10.0) -> np.ndarray:
    return (offset + gain * frames.astype(np.float64)).round().astype(np.uint8)


def test_masks_low_modulation_saturation_and_non_finite() -> None:
    codec = codec_from_name("gray_phase", SIZE, axes="u", n_steps=4, pitch_px=16)
    caps = _camera_like(codec.generate())
    caps[:, 10:30, 10:30] = 50  # no fringe at all: B = 0
    caps[:, 50:60, :] = _camera_like(codec.generate(), gain=0.03, offset=100)[:, 50:60, :]  # B ~ 4 DN < 5.1
    caps[1, 100:110, 100:110] = 255  # saturated in one frame
    corr = codec.decode(caps)
    assert not corr.valid[10:30, 10:30].any()
    assert not corr.valid[50:60].any()
    assert not corr.valid[100:110, 100:110].any()
    assert np.isnan(corr.u_proj[~corr.valid]).all() and np.isnan(corr.uncertainty_px[~corr.valid]).all()
    good = corr.valid
    assert good.mean() > 0.8
    assert np.nanmax(np.abs(corr.u_proj - np.arange(320)[None, :])[good]) < 0.05
    assert np.allclose(corr.contrast[150, :], 2 * 0.7 * 127.5, atol=2)
    floats = codec.generate().astype(np.float32)
    floats[2, 0, 0] = np.nan
    assert not codec.decode(floats).valid[0, 0]


@pytest.mark.parametrize("name", ["phase_cue", "heterodyne", "gray_phase"])
def test_a_corrupted_coarse_level_is_masked_not_wrong(name: str) -> None:
    codec = codec_from_name(name, SIZE, axes="u", n_steps=4, pitch_px=16)
    caps = _camera_like(codec.generate())
    labels = codec.frame_labels()
    rng = np.random.default_rng(0)
    # scramble the coarse frames (cue, lower frequencies, Gray bits) in a block
    coarse = [i for i, lab in enumerate(labels) if not (lab.startswith("u step") or " f0 " in lab or "fine" in lab)]
    assert coarse
    block = caps[:, 60:140, 60:260].copy()
    for i in coarse:
        block[i] = rng.permutation(block[i].ravel()).reshape(block[i].shape)
    caps[:, 60:140, 60:260] = block
    corr = codec.decode(caps)
    truth = np.broadcast_to(np.arange(320.0)[None, :], SIZE.shape)
    err = np.abs(corr.u_proj - truth)
    wrong = corr.valid & (err > 8)
    # a wrong period order survives only where the scrambled levels happen to agree with the fine phase
    # (chance ~ 2 * max_error_periods per level); such pixels are isolated and caught by the jump mask
    assert wrong.sum() <= 0.005 * corr.valid[60:140, 60:260].size, (name, int(wrong.sum()))
    assert corr.valid[:50].all()


def test_uncertainty_follows_the_noise_model() -> None:
    codec = codec_from_name("phase", SIZE, axes="u", n_steps=4, pitch_px=16, read_noise_dn=2.0, electrons_per_dn=None)
    caps = _camera_like(codec.generate(), gain=0.5, offset=20)
    corr = codec.decode(caps)
    # sigma_u = p / (2 pi) * sqrt(2 / N) * sqrt(read**2 + 1/12) / B
    expected = 16 / (2 * np.pi) * math.sqrt(2 / 4) * math.sqrt(4 + 1 / 12) / (0.5 * 127.5)
    assert np.nanmedian(corr.uncertainty_px) == pytest.approx(expected, rel=0.02)


def test_slstudio_calibration_params() -> None:
    size = ImageSize(1824, 1140)
    params = slstudio_calibration_params(size)
    codec = codec_from_name("phase_cue", size, **params)
    assert codec.n_frames == 12
    assert codec.fringe_pitches("u") == {"fine": 114.0, "cue": 1824.0}
    assert codec.fringe_pitches("v") == {"fine": 71.25, "cue": 1140.0}
    frames = codec.generate()
    x = np.arange(1824)
    for k, shift in enumerate((0.0, 2 * np.pi / 3, 4 * np.pi / 3)):
        ideal = 255 * 0.5 * (1 + np.cos(2 * np.pi * x / 114.0 - shift))
        assert np.max(np.abs(frames[k, 0].astype(float) - ideal)) <= 0.5 + 1e-9
    with pytest.raises(InputError):
        slstudio_calibration_params(ImageSize(20, 20))


#: On the board the decoded maps must be smooth: neighbouring pixels differ by the local slope
#: (~1 projector px per camera px) plus noise (predicted median 0.25-0.5 px, from uncertainty_px);
#: a wrong period order would show as a jump of a whole fine period (114 or 71 px).
SMOOTH_JUMP_PX = 10.0


@pytest.mark.realdata
def test_slstudio_calseq1_decodes_to_smooth_maps(slstudio_dir: Path) -> None:
    size = ImageSize(1824, 1140)
    codec = codec_from_name("phase_cue", size, **slstudio_calibration_params(size))
    folder = slstudio_dir / "calibration" / "calseq1"
    stack = np.array([cv2.imread(str(folder / f"frameSeq_{i:02d}.png"), cv2.IMREAD_UNCHANGED) for i in range(12)])
    corr = codec.decode(stack)
    # the board: the largest bright region of the fringe modulation, away from its border
    bright = ndimage.binary_closing(corr.contrast > 40, iterations=5)
    labels, _ = ndimage.label(bright)
    sizes = np.bincount(labels.ravel())
    sizes[0] = 0
    board = ndimage.binary_erosion(labels == np.argmax(sizes), iterations=10)
    assert board.sum() > 500_000
    on = board & corr.valid
    valid_on_board = on.sum() / board.sum()
    u, v = corr.u_proj, corr.v_proj
    print(
        f"\ncalseq1: board {board.sum()} px, valid {valid_on_board:.4f}, u {np.nanmin(u[on]):.0f}..{np.nanmax(u[on]):.0f},"
        f" v {np.nanmin(v[on]):.0f}..{np.nanmax(v[on]):.0f}, median uncertainty {np.nanmedian(corr.uncertainty_px[on]):.3f} px"
    )
    assert valid_on_board > 0.99
    # spans: the board covers about half the projector width and nearly its full height
    assert np.nanmax(u[on]) - np.nanmin(u[on]) > 800
    assert np.nanmax(v[on]) - np.nanmin(v[on]) > 1000
    for coord, axis in ((u, 1), (v, 0)):
        both = on & np.roll(on, -1, axis=axis)
        step = (np.roll(coord, -1, axis=axis) - coord)[both]
        # u grows along the camera's rows, v down its columns
        assert np.median(step) > 0.5
        assert np.mean(np.abs(step - np.median(step)) > SMOOTH_JUMP_PX) < 1e-4
