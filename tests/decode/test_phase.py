"""N-step phase decoding: exact recovery, closed forms vs least squares, noise formula, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lightscan._core.errors import InputError, ShapeError
from lightscan.decode.phase import (
    IntensityNoise,
    equal_shifts,
    phase_noise_factor,
    phase_noise_std,
    shift_design,
    wrap_phase,
    wrapped_phase,
)

#: Float64 arithmetic on exact fringes (rad, DN).
EXACT_TOL = 1e-9
#: Monte Carlo: 40 000 samples estimate a standard deviation to ~0.35 %; 3 % is > 8 sigma.
MC_REL_TOL = 0.03


def _fringes(phase: np.ndarray, shifts: np.ndarray, a: float | np.ndarray = 100.0, b: float | np.ndarray = 60.0):
    return np.stack([a + b * np.cos(phase - d) for d in shifts])


def _phase_grid(shape=(40, 50), seed=0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0, 2 * np.pi, shape)


def _circular_error(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs(np.angle(np.exp(1j * (a - b))))


@pytest.mark.parametrize("n", [3, 4, 5, 8, 12])
@pytest.mark.parametrize(("start", "direction"), [(0.0, 1), (0.7, 1), (-1.2, -1)])
def test_equal_shifts_recover_phase_background_modulation(n: int, start: float, direction: int) -> None:
    phase = _phase_grid()
    a = np.random.default_rng(1).uniform(20, 200, phase.shape)
    b = np.random.default_rng(2).uniform(5, 50, phase.shape)
    shifts = equal_shifts(n, start_rad=start, direction=direction)
    wp = wrapped_phase(_fringes(phase, shifts, a, b), shifts)
    assert wp.phase.shape == phase.shape and wp.n_steps == n
    assert ((wp.phase >= 0) & (wp.phase < 2 * np.pi)).all()
    assert _circular_error(wp.phase, phase).max() < EXACT_TOL
    assert np.abs(wp.background - a).max() < EXACT_TOL
    assert np.abs(wp.modulation - b).max() < EXACT_TOL
    if n > 3:
        assert wp.residual_rms is not None and wp.residual_rms.max() < EXACT_TOL
    else:
        assert wp.residual_rms is None


@pytest.mark.parametrize("n", [3, 4])
def test_closed_forms_equal_least_squares(n: int) -> None:
    rng = np.random.default_rng(3)
    shifts = equal_shifts(n, start_rad=0.3, direction=-1)
    frames = rng.integers(0, 256, size=(n, 30, 30)).astype(np.uint8)  # any data, not only fringes
    closed = wrapped_phase(frames, shifts, method="three_step" if n == 3 else "four_step")
    lsq = wrapped_phase(frames, shifts, method="lsq")
    auto = wrapped_phase(frames, shifts)
    for wp in (closed, auto):
        assert _circular_error(wp.phase, lsq.phase).max() < 1e-9
        assert np.allclose(wp.modulation, lsq.modulation) and np.allclose(wp.background, lsq.background)


def test_the_readme_formula_of_slstudio() -> None:
    # SLStudio: I_k = 0.5 (1 + cos(phi - shift_k)), shifts 0, 2pi/3, 4pi/3; phi = atan2(sqrt3 (I2 - I3), 2 I1 - I2 - I3)
    phase = _phase_grid()
    shifts = np.array([0.0, 2 * np.pi / 3, 4 * np.pi / 3])
    i1, i2, i3 = _fringes(phase, shifts, 0.5, 0.5)
    readme = np.arctan2(math.sqrt(3) * (i2 - i3), 2 * i1 - i2 - i3)
    wp = wrapped_phase(np.stack([i1, i2, i3]), shifts)
    assert _circular_error(wp.phase, readme).max() < EXACT_TOL


def test_arbitrary_shift_sets() -> None:
    phase = _phase_grid()
    for shifts in (np.array([0.0, 1.0, 2.5]), np.array([0.1, 0.9, 2.0, 4.0, 5.5]), np.array([0, 0.5, 1.0, 1.5])):
        wp = wrapped_phase(_fringes(phase, shifts), shifts)
        assert _circular_error(wp.phase, phase).max() < 1e-8
        assert np.abs(wp.modulation - 60).max() < 1e-8


def test_noise_factor_is_sqrt_2_over_n_for_equal_shifts() -> None:
    for n in (3, 4, 7, 16):
        assert float(phase_noise_factor(equal_shifts(n))) == pytest.approx(math.sqrt(2 / n), rel=1e-12)
        # equal shifts: no dependence on the phase
        f = phase_noise_factor(equal_shifts(n), np.linspace(0, 6, 13))
        assert np.allclose(f, math.sqrt(2 / n))
    assert float(phase_noise_std(50.0, 2.0, equal_shifts(4))) == pytest.approx(math.sqrt(0.5) * 2 / 50)


def test_noise_formula_monte_carlo() -> None:
    rng = np.random.default_rng(4)
    n_px = 40_000
    sigma = 2.0
    for shifts, phase0 in ((equal_shifts(3), 1.0), (equal_shifts(8), 4.0), (np.array([0.0, 0.8, 1.9, 3.0]), 0.4)):
        phase = np.full((1, n_px), phase0)
        frames = _fringes(phase, shifts, 120.0, 40.0) + rng.normal(0, sigma, (shifts.size, 1, n_px))
        wp = wrapped_phase(frames, shifts)
        measured = float(np.std(np.angle(np.exp(1j * (wp.phase - phase0)))))
        predicted = float(phase_noise_std(40.0, sigma, shifts, phase0))
        assert measured == pytest.approx(predicted, rel=MC_REL_TOL), shifts
        # the per-pixel expectation of the result agrees
        assert float(np.median(wp.phase_std(sigma))) == pytest.approx(predicted, rel=MC_REL_TOL)
        if shifts.size > 3:
            # the fit residual estimates sigma * sqrt((N - 3) / N)
            expected_residual = sigma * math.sqrt((shifts.size - 3) / shifts.size)
            assert float(np.sqrt(np.mean(wp.residual_rms**2))) == pytest.approx(expected_residual, rel=MC_REL_TOL)


def test_intensity_noise_model() -> None:
    model = IntensityNoise(read_noise_dn=1.5, electrons_per_dn=40.0, quantization_step_dn=1.0)
    assert float(model.variance(80.0)) == pytest.approx(1.5**2 + 80 / 40 + 1 / 12)
    assert float(model.std(-5.0)) == pytest.approx(math.sqrt(1.5**2 + 1 / 12))  # negative signal counts as 0
    assert IntensityNoise.from_dict(model.to_dict()) == model
    with pytest.raises(InputError, match="read_noise_dn"):
        IntensityNoise(read_noise_dn=-1)
    with pytest.raises(InputError, match="electrons_per_dn"):
        IntensityNoise(electrons_per_dn=0)
    with pytest.raises(InputError, match="unknown keys"):
        IntensityNoise.from_dict({"gain": 3})


def test_wrap_phase_and_nan() -> None:
    x = np.array([-1e-18, 2 * np.pi, -np.pi, 7.0, np.nan])
    w = wrap_phase(x)
    assert ((w[:4] >= 0) & (w[:4] < 2 * np.pi)).all()
    assert np.isnan(w[4])
    shifts = equal_shifts(4)
    frames = _fringes(_phase_grid((4, 4)), shifts)
    frames[2, 1, 1] = np.nan
    wp = wrapped_phase(frames, shifts)
    assert np.isnan(wp.phase[1, 1]) and np.isfinite(np.delete(wp.phase.ravel(), 5)).all()


def test_bad_input() -> None:
    shifts = equal_shifts(4)
    with pytest.raises(ShapeError, match=r"\(4, H, W\)"):
        wrapped_phase(np.zeros((3, 5, 5)), shifts)
    with pytest.raises(ShapeError, match="at least 3"):
        wrapped_phase(np.zeros((2, 5, 5)), np.array([0.0, 1.0]))
    with pytest.raises(InputError, match="distinct"):
        shift_design(np.array([0.0, 2 * np.pi, 4 * np.pi]))
    with pytest.raises(InputError, match="three_step"):
        wrapped_phase(np.zeros((4, 5, 5)), shifts, method="three_step")
    with pytest.raises(InputError, match="method"):
        wrapped_phase(np.zeros((4, 5, 5)), shifts, method="fft")
    with pytest.raises(InputError, match="dtype"):
        wrapped_phase(np.zeros((4, 5, 5), dtype=bool), shifts)
    with pytest.raises(InputError, match="n_steps"):
        equal_shifts(2)
    with pytest.raises(InputError, match="direction"):
        equal_shifts(4, direction=2)
