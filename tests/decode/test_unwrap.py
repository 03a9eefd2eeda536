"""Phase unwrapping: wrap -> unwrap round trips, consistency masks, beat hierarchy, Gray + phase, spatial."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lightscan._core.errors import InputError, ShapeError
from lightscan.decode.phase import wrap_phase
from lightscan.decode.unwrap import (
    DEFAULT_MAX_ERROR_PERIODS,
    beat_hierarchy,
    gray_phase_unwrap,
    heterodyne_pitches,
    heterodyne_unwrap,
    single_period_phase,
    spatial_unwrap,
    unwrap_with_reference,
)

TWO_PI = 2 * math.pi
#: Float64 round trip (rad).
EXACT_TOL = 1e-9


def test_reference_round_trip_and_mask() -> None:
    rng = np.random.default_rng(0)
    absolute = rng.uniform(0, 200, (50, 60))
    noise = rng.uniform(-0.2, 0.2, absolute.shape) * TWO_PI  # < 0.25 period: every pixel accepted
    result, ok = unwrap_with_reference(wrap_phase(absolute), absolute + noise)
    assert ok.all()
    assert np.abs(result - absolute).max() < EXACT_TOL
    # a reference off by 0.3 .. 0.7 periods is masked, never rounded to the wrong period
    off = rng.uniform(0.3, 0.7, absolute.shape) * TWO_PI * rng.choice([-1, 1], absolute.shape)
    result, ok = unwrap_with_reference(wrap_phase(absolute), absolute + off)
    assert not ok.any() and np.isnan(result).all()
    # only beyond 0.75 periods can a wrong order pass: that is what the noise budget must exclude
    result, ok = unwrap_with_reference(wrap_phase(absolute), absolute + 0.8 * TWO_PI)
    assert ok.all() and np.allclose(result - absolute, TWO_PI)
    _, ok = unwrap_with_reference(np.array([1.0, np.nan]), np.array([np.nan, 1.0]))
    assert not ok.any()
    with pytest.raises(ShapeError):
        unwrap_with_reference(np.zeros(3), np.zeros(4))
    with pytest.raises(InputError, match="max_error_periods"):
        unwrap_with_reference(np.zeros(3), np.zeros(3), max_error_periods=0.6)


def test_single_period_phase() -> None:
    phi = np.array([0.0, 3.0, 6.2])
    out = single_period_phase(phi, start_rad=-0.5)
    assert ((out >= -0.5) & (out < -0.5 + TWO_PI)).all()
    assert np.allclose(np.mod(out, TWO_PI), np.mod(phi, TWO_PI))


def test_beat_hierarchy_and_pitch_ladder() -> None:
    levels = beat_hierarchy([16.0, 18.0, 21.0])
    assert len(levels) == 3
    assert levels[1].pitches_px == pytest.approx((144.0, 126.0))
    assert levels[2].pitches_px == pytest.approx((-1008.0,))
    for n in (2, 3, 4):
        pitches = heterodyne_pitches(12.0, 1000.0, n, margin=1.2)
        assert pitches[0] == 12.0 and list(pitches) == sorted(pitches)
        top = beat_hierarchy(pitches)[-1].pitches_px[0]
        assert abs(top) == pytest.approx(1200.0)
        # the ratio between consecutive levels (first elements) is the same at every level
        firsts = [abs(lv.pitches_px[0]) for lv in beat_hierarchy(pitches)]
        ratios = np.array(firsts[1:]) / np.array(firsts[:-1])
        assert np.allclose(ratios, ratios[0])
    with pytest.raises(InputError, match="finest_pitch_px"):
        heterodyne_pitches(600.0, 1000.0)
    with pytest.raises(InputError, match="at least 2"):
        beat_hierarchy([16.0])
    with pytest.raises(InputError, match="no beat"):
        beat_hierarchy([16.0, 16.0])


@pytest.mark.parametrize("pitches", [(16.0, 18.84, 22.18), (20.0, 22.0, 25.0), (10.0, 11.0), (9.0, 10.3, 11.9, 14.0)])
def test_heterodyne_round_trip(pitches) -> None:
    top = abs(beat_hierarchy(pitches)[-1].pitches_px[0])
    u = np.linspace(0, top * 0.99, 3000)[None, :]
    phases = [wrap_phase(TWO_PI * u / p) for p in pitches]
    absolute, ok = heterodyne_unwrap(phases, pitches)
    assert ok.all()
    assert np.abs(absolute - TWO_PI * u / pitches[0]).max() < 1e-8


def test_heterodyne_noise_and_corruption() -> None:
    pitches = heterodyne_pitches(16.0, 640.0)
    rng = np.random.default_rng(1)
    u = rng.uniform(-0.5, 639.5, (200, 200))
    sigma = 0.02  # rad, a realistic phase noise
    phases = [wrap_phase(TWO_PI * u / p + rng.normal(0, sigma, u.shape)) for p in pitches]
    # the top beat (704 px) is noisier (~0.05 rad = 5.6 px): put its seam in the middle of the unused 64 px
    top = abs(beat_hierarchy(pitches)[-1].pitches_px[0])
    start = -TWO_PI * (top - 640) / 2 / top
    absolute, ok = heterodyne_unwrap(phases, pitches, top_start_rad=start)
    assert ok.all()
    err = absolute - TWO_PI * u / pitches[0]
    assert np.abs(err).max() < 10 * sigma  # the fine phase only: no period error
    # a garbage coarsest level: pixels are masked or right, never a period off
    phases[2] = rng.uniform(0, TWO_PI, u.shape)
    absolute, ok = heterodyne_unwrap(phases, pitches, top_start_rad=start)
    period_off = ok & (np.abs(absolute - TWO_PI * u / pitches[0]) > math.pi)
    assert ok.mean() < 0.6
    # a wrong order survives both checks only by chance (each accepts 2 x 0.25 of the circle)
    assert period_off.mean() < (2 * DEFAULT_MAX_ERROR_PERIODS) ** 2
    with pytest.raises(InputError, match="3 phase maps"):
        heterodyne_unwrap(phases[:2], pitches)


def test_gray_phase_unwrap_is_immune_to_code_edges() -> None:
    pitch = 16.0
    u = np.linspace(0.01, 400, 5000)
    absolute = TWO_PI * u / pitch
    phi = wrap_phase(absolute)
    k = np.floor(u / pitch).astype(np.int64)
    k2 = np.floor(u / pitch + 0.5).astype(np.int64)
    result, ok = gray_phase_unwrap(phi, k, k2)
    assert ok.all() and np.abs(result - absolute).max() < EXACT_TOL
    # the period code is wrong by one within a quarter period of its edges (blur): no effect
    near_edge = (np.mod(u, pitch) < pitch / 4) | (np.mod(u, pitch) > 3 * pitch / 4)
    k_blur = k + np.where(near_edge, np.where(np.mod(u, pitch) < pitch / 2, -1, 1), 0)
    result, ok = gray_phase_unwrap(phi, k_blur, k2)
    assert np.abs(result[ok] - absolute[ok]).max() < EXACT_TOL
    # ... and so is the complementary code near its own edges (mid-period)
    mid = np.abs(np.mod(u, pitch) - pitch / 2) < pitch / 4
    k2_blur = k2 + np.where(mid, np.where(np.mod(u, pitch) < pitch / 2, 1, -1), 0)
    result, ok = gray_phase_unwrap(phi, k, k2_blur)
    assert np.abs(result[ok] - absolute[ok]).max() < EXACT_TOL
    # inconsistent codes (k2 - k not 0 or 1) are masked
    _, ok = gray_phase_unwrap(phi, k + 3, k2)
    assert not ok.any()
    with pytest.raises(ShapeError):
        gray_phase_unwrap(phi, k[:10], k2)


def test_spatial_unwrap_of_a_smooth_field() -> None:
    yy, xx = np.mgrid[0:120, 0:160]
    absolute = 0.35 * xx + 0.1 * yy + 0.002 * (xx - 80) ** 2 + 1.0
    valid = np.ones(absolute.shape, bool)
    valid[40:60, 30:50] = False  # a hole
    result, ok = spatial_unwrap(wrap_phase(absolute), valid)
    assert (ok == valid).all()
    offset = result[ok] - absolute[ok]
    assert np.ptp(offset) < 1e-9  # one constant ...
    assert abs(offset[0] / TWO_PI - round(offset[0] / TWO_PI)) < 1e-9  # ... multiple of 2 pi
    assert np.nanmin(result) >= 0 and np.nanmin(result) < TWO_PI
    assert np.isnan(result[~ok]).all()


def test_spatial_unwrap_keeps_the_largest_region_only() -> None:
    absolute = np.tile(np.linspace(0, 40, 100), (50, 1))
    valid = np.ones(absolute.shape, bool)
    valid[:, 60:62] = False  # splits into 60- and 38-column regions
    _result, ok = spatial_unwrap(wrap_phase(absolute), valid)
    assert ok[:, :60].all() and not ok[:, 62:].any()
    none, ok_none = spatial_unwrap(np.zeros((4, 4)), np.zeros((4, 4), bool))
    assert not ok_none.any() and np.isnan(none).all()
    with pytest.raises(ShapeError):
        spatial_unwrap(np.zeros((4, 4)), np.zeros((4, 5), bool))
