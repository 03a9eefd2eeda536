"""Projector response: measurement, gamma fit, pre-distortion, phase-ripple model and its correction."""

from __future__ import annotations

import numpy as np
import pytest

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.types import ImageSize
from lightscan.decode.gamma import (
    ProjectorResponse,
    correct_gamma_phase,
    fit_gamma,
    gamma_phase_error,
    grey_frames,
    grey_levels,
    measure_response,
    predistort,
)
from lightscan.decode.phase import equal_shifts, wrapped_phase

#: A gamma fitted to noisy captures (1 DN noise on ~200 DN spans, 17 levels, 10^4 pixels) is this close.
GAMMA_FIT_TOL = 0.01
#: Inverting the 4096-sample phase table by linear interpolation (a piecewise-linear measured
#: response has kinks, where the interpolation error is largest), rad: 0.0003 px at a 16 px pitch.
TABLE_TOL_RAD = 1e-4
#: One projector level in normalized light.
ONE_LEVEL = 1.0 / 255.0


def test_fit_gamma_exact() -> None:
    levels = grey_levels(9)
    for g in (0.8, 1.0, 1.8, 2.2, 2.6):
        assert fit_gamma(levels, (levels / 255.0) ** g) == pytest.approx(g, abs=1e-6)
    with pytest.raises(InputError, match="between 0 and 255"):
        fit_gamma(np.array([0, 255]), np.array([0.0, 1.0]))
    with pytest.raises(ShapeError):
        fit_gamma(np.array([0, 128, 255]), np.array([0.0, 1.0]))


def test_measure_response_despite_albedo_ambient_and_black_level() -> None:
    rng = np.random.default_rng(0)
    levels = grey_levels(17)
    h, w = 80, 120
    albedo = rng.uniform(0.3, 1.0, (h, w))
    ambient = rng.uniform(2, 15, (h, w))
    black, gamma = 0.02, 2.2
    light = black + (1 - black) * (levels / 255.0) ** gamma
    caps = ambient[None] + 200 * albedo[None] * light[:, None, None] + rng.normal(0, 1.0, (levels.size, h, w))
    caps = np.clip(np.rint(caps), 0, 255).astype(np.uint8)
    response = measure_response(caps, levels)
    assert response.gamma == pytest.approx(gamma, abs=GAMMA_FIT_TOL)
    assert np.allclose(response.response, (levels / 255.0) ** gamma, atol=0.01)
    again = ProjectorResponse.from_dict(response.to_dict())
    assert again == response
    with pytest.raises(ShapeError):
        measure_response(caps[:5], levels)
    with pytest.raises(InputError, match="no pixel"):
        measure_response(np.zeros_like(caps), levels)


def test_grey_frames() -> None:
    frames = grey_frames(ImageSize(8, 4), grey_levels(5))
    assert frames.shape == (5, 4, 8) and frames.dtype == np.uint8
    assert frames[:, 0, 0].tolist() == [0, 64, 128, 191, 255]


def test_luts_and_predistortion() -> None:
    response = ProjectorResponse.from_gamma(2.2)
    lut = response.lut()
    assert lut.shape == (256,) and lut[0] == 0 and lut[-1] == 1 and (np.diff(lut) >= 0).all()
    inverse = response.inverse_lut()
    assert inverse.dtype == np.uint8 and (np.diff(inverse.astype(int)) >= 0).all()
    levels = np.arange(256, dtype=np.uint8)
    for resp in (response, 2.2):
        light = (predistort(levels, resp).astype(float) / 255.0) ** 2.2
        # linear within the step of the projector's levels at that light
        step = np.gradient((np.arange(256) / 255.0) ** 2.2)[predistort(levels, resp)]
        interp_slack = 0.002 if isinstance(resp, ProjectorResponse) else 0.0  # 17-sample table vs exact gamma
        assert np.all(np.abs(light - levels / 255.0) <= step + interp_slack + 1e-12)
    with pytest.raises(InputError, match="uint8"):
        predistort(levels.astype(np.uint16), 2.2)
    with pytest.raises(InputError, match="levels"):
        ProjectorResponse((0, 100, 200), (0.0, 0.5, 1.0), 1.0)


def test_the_gamma_ripple_model() -> None:
    shifts = equal_shifts(3)
    phase = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    assert np.abs(gamma_phase_error(phase, 1.0, shifts)).max() < 1e-12
    err = gamma_phase_error(phase, 2.2, shifts)
    # 3-step: the 2nd harmonic aliases onto the fundamental, a ripple of 3 cycles per period
    spectrum = np.abs(np.fft.rfft(err))
    assert int(np.argmax(spectrum)) == 3
    assert 0.1 < np.sqrt(np.mean(err**2)) < 0.4
    # 4-step: harmonics 3 and 5 alias, a smaller ripple of 4 cycles per period
    err4 = gamma_phase_error(phase, 2.2, equal_shifts(4))
    assert int(np.argmax(np.abs(np.fft.rfft(err4)))) == 4
    assert np.sqrt(np.mean(err4**2)) < np.sqrt(np.mean(err**2))
    # the model agrees with decoding a simulated gamma fringe
    frames = np.stack([(0.5 * (1 + np.cos(phase - d))) ** 2.2 for d in shifts])[:, None, :]
    decoded = wrapped_phase(frames, shifts).phase[0]
    assert np.allclose(np.angle(np.exp(1j * (decoded - phase))), err, atol=1e-12)


@pytest.mark.parametrize("n", [3, 4])
@pytest.mark.parametrize("response", [2.2, 1.8, ProjectorResponse.from_gamma(2.4, 33)])
def test_correction_inverts_the_model(n: int, response) -> None:
    shifts = equal_shifts(n, start_rad=0.4)
    phase = np.linspace(0, 2 * np.pi, 500, endpoint=False)
    measured = phase + gamma_phase_error(phase, response, shifts, intensity_range=(0.1, 0.9))
    corrected = correct_gamma_phase(measured, response, shifts, intensity_range=(0.1, 0.9))
    assert np.abs(np.angle(np.exp(1j * (corrected - phase)))).max() < TABLE_TOL_RAD
    assert np.isnan(correct_gamma_phase(np.array([np.nan]), response, shifts))[0]


def test_pixel_grid_model() -> None:
    # the projector's pixels (8-bit levels, linear interpolation between centres) attenuate the harmonics
    shifts = equal_shifts(3)
    phase = np.linspace(0, 2 * np.pi, 256, endpoint=False)
    continuous = gamma_phase_error(phase, 2.2, shifts)
    for pitch in (16.0, 13.7):
        gridded = gamma_phase_error(phase, 2.2, shifts, pitch_px=pitch)
        ratio = np.sqrt(np.mean(gridded**2) / np.mean(continuous**2))
        # linear interpolation passes the 2nd harmonic with sinc(2 / pitch)**2
        expected = np.sinc(2 / pitch) ** 2
        assert ratio == pytest.approx(expected, abs=0.03), pitch
    # at gamma 1 only the 8-bit rounding remains: below (2/N) * 0.5 level / 127.5 levels
    linear = gamma_phase_error(phase, 1.0, shifts, pitch_px=16.0)
    assert np.abs(linear).max() < 1.0 / 127.5 + ONE_LEVEL
    with pytest.raises(InputError, match="n_samples"):
        correct_gamma_phase(phase, 2.2, shifts, n_samples=4)
