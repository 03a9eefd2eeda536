"""Correction frames: layout, reuse of the Gray codec's frames, per-sensor decoding (round trips)."""

from __future__ import annotations

import numpy as np
import pytest

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.types import ImageSize
from lightscan.correct.patterns import CorrectionPatterns, PatternParams
from lightscan.patterns import GrayCodeCodec, GrayCodeParams

SIZE = ImageSize(1024, 768)
#: Phase refinement of ideal readings: only the projector's 8-bit fringe levels limit it
#: (half a level of a 127.5-level amplitude: ~0.004 rad, ~0.01 px at a 16 px pitch).
IDEAL_PHASE_TOL_PX = 0.02


def _readings_at_pixels(frames: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """(K, T) readings of ideal sensors at pixel centres ``uv`` (K, 2): the frame levels themselves."""
    return frames[:, uv[:, 1], uv[:, 0]].T.astype(np.float64)


def test_layout_white_black_then_x_then_y_gray_code_then_phase():
    pats = CorrectionPatterns(PatternParams(SIZE))
    labels = pats.frame_labels()
    assert pats.n_frames == 18 and labels[:2] == ("white", "black")
    assert labels[2:10] == tuple(f"u bit {b}" for b in range(9, 1, -1))
    assert labels[10:18] == tuple(f"v bit {b}" for b in range(9, 1, -1))
    assert pats.stripe_px("u") == 4 and pats.stripe_px("v") == 4
    refined = CorrectionPatterns(PatternParams(SIZE, refine=True, phase_steps=4))
    assert refined.n_frames == 18 + 8 and refined.frame_labels()[18:20] == ("u phase 0", "u phase 1")
    assert CorrectionPatterns(PatternParams(SIZE, bits=5)).n_frames == 12


def test_gray_frames_are_the_gray_codecs():
    pats = CorrectionPatterns(PatternParams(SIZE, bits=6))
    frames = pats.generate()
    codec = GrayCodeCodec(GrayCodeParams(SIZE, axes="v", inverse=False, drop_lsb=4))
    expected = codec.generate()[:6]
    np.testing.assert_array_equal(frames[8:14], expected)
    assert (frames[0] == 255).all() and (frames[1] == 0).all()


@pytest.mark.parametrize("bits", [8, 6, 10])
def test_every_column_and_row_decodes_to_its_stripe_centre(bits):
    pats = CorrectionPatterns(PatternParams(SIZE, bits=bits))
    frames = pats.generate()
    u = np.arange(SIZE.width)
    v = np.arange(SIZE.width) % SIZE.height
    decoded = pats.decode(_readings_at_pixels(frames, np.column_stack([u, v])), min_contrast=10.0)
    assert decoded.ok.all()
    stripe = 2 ** (10 - bits)
    np.testing.assert_array_equal(decoded.proj_px[:, 0], (u // stripe) * stripe + (stripe - 1) / 2)
    np.testing.assert_array_equal(decoded.proj_px[:, 1], (v // stripe) * stripe + (stripe - 1) / 2)
    assert np.abs(decoded.proj_px - np.column_stack([u, v])).max() == (stripe - 1) / 2  # the ±stripe/2 bound


def test_phase_refinement_of_ideal_readings_is_sub_pixel_everywhere():
    pats = CorrectionPatterns(PatternParams(SIZE, refine=True))
    frames = pats.generate()
    u = np.arange(SIZE.width)
    v = (np.arange(SIZE.width) * 7) % SIZE.height
    decoded = pats.decode(_readings_at_pixels(frames, np.column_stack([u, v])), min_contrast=10.0)
    assert decoded.ok.all()
    err = np.abs(decoded.proj_px - np.column_stack([u, v]))
    assert err.max() < IDEAL_PHASE_TOL_PX


def test_sensors_without_contrast_fail_with_the_reason():
    pats = CorrectionPatterns(PatternParams(SIZE))
    frames = pats.generate()
    samples = _readings_at_pixels(frames, np.array([[10, 10], [20, 20], [30, 30], [40, 40]]))
    samples[1] = 60.0 + 0.05 * samples[1]  # contrast 12.75: too low
    samples[2] = 60.0  # no projector light
    samples[3] = 60.0 + 0.2 * samples[3]  # contrast 51: fine
    decoded = pats.decode(samples, min_contrast=30.0, shadow_contrast=12.0)
    assert decoded.ok.tolist() == [True, False, False, True]
    samples[2] = 2.0  # not even room light
    assert pats.decode(samples, min_contrast=30.0, shadow_contrast=12.0, dark_level=9.0).reasons[2] == (
        "sensor 2: dark (white reads 2 counts: covered or not connected)"
    )
    assert decoded.reasons[0] is None and decoded.reasons[3] is None
    assert "sensor 1: contrast too low (12.8 < 30 counts)" == decoded.reasons[1]
    assert decoded.reasons[2].startswith("sensor 2: shadowed or outside the image")
    assert np.isnan(decoded.proj_px[1:3]).all() and np.isfinite(decoded.proj_px[[0, 3]]).all()


def test_phase_that_disagrees_with_the_gray_code_fails_the_sensor():
    pats = CorrectionPatterns(PatternParams(SIZE, refine=True))
    frames = pats.generate()
    samples = _readings_at_pixels(frames, np.array([[100, 100], [200, 200]]))
    phase_u = [i for i, x in enumerate(pats.frame_labels()) if x.startswith("u phase")]
    samples[1, phase_u] = np.roll(samples[1, phase_u], 4)  # half a period off
    decoded = pats.decode(samples, min_contrast=10.0)
    assert decoded.ok.tolist() == [True, False]
    assert "u phase disagrees with the Gray code" in decoded.reasons[1]


def test_a_code_beyond_the_projector_fails():
    size = ImageSize(1000, 768)  # 10 bits for 1000 columns: codes 1000..1023 do not exist
    pats = CorrectionPatterns(PatternParams(size, bits=10))
    frames = pats.generate()
    samples = _readings_at_pixels(frames, np.array([[999, 5], [5, 5]]))
    u_bits = [i for i, x in enumerate(pats.frame_labels()) if x.startswith("u bit")]
    # Gray code of 1023 (= 1000000000 binary-reflected) in the u bit frames
    gray_1023 = 1023 ^ (1023 >> 1)
    samples[0, u_bits] = [255.0 * ((gray_1023 >> b) & 1) for b in range(9, -1, -1)]
    decoded = pats.decode(samples, min_contrast=10.0)
    assert decoded.ok.tolist() == [False, True]
    assert decoded.reasons[0] == "sensor 0: decoded outside the projector image"


def test_parameters_are_checked_and_round_trip():
    p = PatternParams(SIZE, bits=7, refine=True, phase_steps=5, phase_pitch_px=40.0)
    assert PatternParams.from_dict(p.to_dict()) == p
    assert p.pitch_px("u") == 40.0 and PatternParams(SIZE, bits=7).pitch_px("v") == 32.0
    with pytest.raises(InputError, match="bits"):
        PatternParams(SIZE, bits=11)
    with pytest.raises(InputError, match="bits"):
        PatternParams(SIZE, bits=0)
    with pytest.raises(InputError, match="phase_steps"):
        PatternParams(SIZE, phase_steps=2)
    with pytest.raises(InputError, match="phase_pitch_px"):
        PatternParams(SIZE, phase_pitch_px=6.0)
    pats = CorrectionPatterns(PatternParams(SIZE))
    with pytest.raises(ShapeError, match=r"\(K, 18\)"):
        pats.decode(np.zeros((4, 17)), min_contrast=10.0)
    with pytest.raises(InputError, match="finite"):
        pats.decode(np.full((4, 18), np.nan), min_contrast=10.0)
