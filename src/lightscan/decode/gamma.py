"""Projector intensity response: measure it, fit a gamma or a table, pre-distort patterns or correct the phase.

A projector maps level ``L`` (0..255) to light ``b + (1 - b) * r(L)`` with black level
``b`` and response ``r`` (``r(0) = 0``, ``r(255) = 1``; ``r(L) = (L / 255) ** gamma`` for a
pure gamma). The camera adds an offset (ambient) and a gain (albedo, exposure) per
pixel, so the normalized capture ``(I_L - I_0) / (I_255 - I_0)`` of a uniform grey frame
is ``r(L)`` at every pixel: :func:`measure_response` averages it over the lit pixels.

A non-linear response adds harmonics to sinusoidal fringes; N-step decoding aliases
the harmonics ``m = jN +- 1`` onto the fundamental, a phase ripple of ``N`` cycles per
fringe period (3-step: ``sin(3 phi)`` from the 2nd harmonic). Two remedies:

- :func:`predistort`: project ``r^-1(light)`` instead of ``light`` (in the codecs:
  ``predistort_gamma``);
- :func:`correct_gamma_phase`: the phase error depends only on ``r``, the shifts and the
  intensity range (not on albedo, ambient or black level), so it is tabulated from the
  model and inverted (in the codecs: ``phase_correction_gamma``).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.types import ImageSize
from lightscan._core.validation import check_positive
from lightscan.decode.phase import TWO_PI, shift_design, wrap_phase

__all__ = [
    "ProjectorResponse",
    "correct_gamma_phase",
    "fit_gamma",
    "gamma_phase_error",
    "grey_frames",
    "grey_levels",
    "measure_response",
    "predistort",
]

#: Default number of phase samples of the tabulated gamma phase error.
PHASE_TABLE_SAMPLES = 4096


def grey_levels(n_levels: int = 17) -> np.ndarray:
    """``n_levels`` equally spaced projector levels from 0 to 255 (uint8), for measuring the response."""
    if isinstance(n_levels, bool) or not isinstance(n_levels, (int, np.integer)) or n_levels < 3:
        raise InputError(f"n_levels: expected an integer >= 3, got {n_levels!r}")
    return np.rint(np.linspace(0.0, 255.0, int(n_levels))).astype(np.uint8)


def grey_frames(projector_size: ImageSize, levels: np.ndarray) -> np.ndarray:
    """Uniform frames ``(L, Hp, Wp)`` uint8, one per level, to project for :func:`measure_response`."""
    if not isinstance(projector_size, ImageSize):
        raise InputError(f"projector_size: expected an ImageSize, got {type(projector_size).__name__}")
    lv = np.asarray(levels)
    if lv.ndim != 1 or lv.size < 3:
        raise ShapeError(f"levels: expected a 1-D array of at least 3 levels, got shape {lv.shape}")
    h, w = projector_size.shape
    return np.broadcast_to(lv.astype(np.uint8)[:, None, None], (lv.size, h, w)).copy()


def fit_gamma(levels: np.ndarray, response: np.ndarray) -> float:
    """Least-squares gamma of ``response = (levels / 255) ** gamma``.

    Parameters
    ----------
    levels : (L,) array
        Projector levels 0..255.
    response : (L,) array
        Normalized response (0 at level 0, 1 at level 255).

    Returns
    -------
    float
        gamma > 0.

    Raises
    ------
    ShapeError, InputError
        For mismatched or too few usable samples.

    Examples
    --------
    >>> x = np.array([0, 64, 128, 192, 255])
    >>> round(fit_gamma(x, (x / 255) ** 2.2), 6)
    2.2
    """
    from scipy.optimize import least_squares

    x = np.asarray(levels, dtype=np.float64) / 255.0
    y = np.asarray(response, dtype=np.float64)
    if x.shape != y.shape or x.ndim != 1:
        raise ShapeError(f"levels and response: expected two 1-D arrays of one length, got {x.shape} and {y.shape}")
    use = (x > 0) & (x < 1) & np.isfinite(y)
    if use.sum() < 1:
        raise InputError("levels: expected at least one level strictly between 0 and 255 to fit a gamma")
    xs, ys = x[use], y[use]
    pos = ys > 0
    start = float(np.median(np.log(ys[pos]) / np.log(xs[pos]))) if pos.any() else 1.0
    start = min(max(start, 0.05), 20.0)
    fit = least_squares(lambda g: xs ** g[0] - ys, x0=[start], bounds=([1e-3], [50.0]))
    return float(fit.x[0])


@dataclass(frozen=True)
class ProjectorResponse:
    """A measured projector response ``r(L)`` and its fitted gamma.

    Attributes
    ----------
    levels : tuple of int
        Measured projector levels (increasing, first 0 and last 255).
    response : tuple of float
        Normalized response at ``levels`` (0 .. 1).
    gamma : float
        Least-squares gamma of the samples.
    """

    levels: tuple[int, ...]
    response: tuple[float, ...]
    gamma: float

    def __post_init__(self) -> None:
        lv = tuple(int(x) for x in self.levels)
        rs = tuple(float(x) for x in self.response)
        if len(lv) != len(rs) or len(lv) < 3:
            raise ShapeError(f"levels and response: expected equal lengths >= 3, got {len(lv)} and {len(rs)}")
        if lv[0] != 0 or lv[-1] != 255 or any(b <= a for a, b in itertools.pairwise(lv)):
            raise InputError(f"levels: expected increasing levels from 0 to 255, got {list(lv)}")
        if not all(math.isfinite(x) for x in rs):
            raise InputError(f"response: expected finite values, got {list(rs)}")
        object.__setattr__(self, "levels", lv)
        object.__setattr__(self, "response", rs)
        object.__setattr__(self, "gamma", check_positive(self.gamma, "gamma"))

    @classmethod
    def from_gamma(cls, gamma: float, n_levels: int = 17) -> ProjectorResponse:
        """The ideal response of a pure gamma."""
        g = check_positive(gamma, "gamma")
        lv = grey_levels(n_levels)
        return cls(tuple(int(x) for x in lv), tuple(float(x) for x in (lv / 255.0) ** g), g)

    def lut(self) -> np.ndarray:
        """``(256,)`` float64: the response at every level (monotone table from the samples)."""
        return self.light(np.arange(256, dtype=np.float64))

    def light(self, level: np.ndarray | float) -> np.ndarray:
        """Normalized light at (fractional) levels 0..255 by linear interpolation of the monotone samples."""
        r = np.maximum.accumulate(np.asarray(self.response, dtype=np.float64))
        return np.interp(np.asarray(level, dtype=np.float64), np.asarray(self.levels, dtype=np.float64), r)

    def inverse_lut(self) -> np.ndarray:
        """``(256,)`` uint8: the level whose light is closest to ``i / 255`` (for :func:`predistort`)."""
        light = self.lut()
        target = np.arange(256, dtype=np.float64) / 255.0
        idx = np.searchsorted(light, target, side="left").clip(1, 255)
        lower = idx - 1
        choose_lower = np.abs(light[lower] - target) <= np.abs(light[idx] - target)
        return np.where(choose_lower, lower, idx).astype(np.uint8)

    def to_dict(self) -> dict[str, Any]:
        return {"levels": list(self.levels), "response": list(self.response), "gamma": self.gamma}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ProjectorResponse:
        if not isinstance(data, dict) or set(data) != {"levels", "response", "gamma"}:
            raise InputError(f"ProjectorResponse: expected keys ['gamma', 'levels', 'response'], got {data!r}")
        return cls(tuple(data["levels"]), tuple(data["response"]), data["gamma"])


def measure_response(
    captures: np.ndarray,
    levels: np.ndarray,
    *,
    valid: np.ndarray | None = None,
    min_contrast: float | None = None,
) -> ProjectorResponse:
    """Measure the projector response from captures of uniform grey frames.

    Parameters
    ----------
    captures : (L, H, W) array
        One capture per projected level (DN).
    levels : (L,) int
        The projected levels, increasing, from 0 to 255.
    valid : (H, W) bool, optional
        Pixels to use (default: all that pass ``min_contrast``).
    min_contrast : float, optional
        Smallest ``I_255 - I_0`` (DN) of a used pixel; default 10 % of the largest.
        Pixels saturated at level 255 (integer dtype maximum) are left out.

    Returns
    -------
    ProjectorResponse
        Median over the used pixels of ``(I_L - I_0) / (I_255 - I_0)``, and its gamma.

    Raises
    ------
    ShapeError, InputError
        For mismatched shapes, bad levels, or no usable pixel.
    """
    stack = np.asarray(captures)
    lv = np.asarray(levels)
    if stack.ndim != 3 or lv.ndim != 1 or stack.shape[0] != lv.size:
        raise ShapeError(f"captures: expected (L, H, W) with L = len(levels) = {lv.size}, got {stack.shape}")
    f = stack.astype(np.float64)
    dark, bright = f[0], f[-1]
    span = bright - dark
    use = np.isfinite(span)
    if valid is not None:
        v = np.asarray(valid, dtype=bool)
        if v.shape != span.shape:
            raise ShapeError(f"valid: expected shape {span.shape}, got {v.shape}")
        use &= v
    if np.issubdtype(stack.dtype, np.integer):
        use &= stack[-1] < np.iinfo(stack.dtype).max
    limit = 0.1 * float(np.max(span[use])) if use.any() and min_contrast is None else (min_contrast or 0.0)
    use &= span > limit
    if not use.any():
        raise InputError("captures: no pixel with enough contrast between the darkest and brightest level")
    normalized = (f[:, use] - dark[use]) / span[use]
    response = np.median(normalized, axis=1)
    response[0], response[-1] = 0.0, 1.0
    gamma = fit_gamma(lv, response)
    return ProjectorResponse(tuple(int(x) for x in lv), tuple(float(x) for x in response), gamma)


def predistort(frames: np.ndarray, response: ProjectorResponse | float) -> np.ndarray:
    """Pre-distort patterns so that the projected light is linear in the pattern level.

    Parameters
    ----------
    frames : (..., Hp, Wp) uint8
        Patterns whose level ``L`` means the light ``L / 255``.
    response : ProjectorResponse or float
        The measured response, or a gamma.

    Returns
    -------
    uint8 array of the same shape
        ``r^-1(L / 255)`` levels (nearest level of the table).

    Raises
    ------
    InputError
        For a dtype other than uint8.
    """
    f = np.asarray(frames)
    if f.dtype != np.uint8:
        raise InputError(f"frames: expected uint8 patterns, got {f.dtype}")
    resp = response if isinstance(response, ProjectorResponse) else ProjectorResponse.from_gamma(float(response), 256)
    if not isinstance(response, ProjectorResponse):
        levels = np.arange(256, dtype=np.float64) / 255.0
        table = np.clip(np.rint(255.0 * levels ** (1.0 / resp.gamma)), 0, 255).astype(np.uint8)
    else:
        table = resp.inverse_lut()
    return table[f]


def _light_function(response: ProjectorResponse | float):
    if isinstance(response, ProjectorResponse):
        return lambda s: response.light(255.0 * s)
    g = check_positive(response, "response")
    return lambda s: np.clip(s, 0.0, 1.0) ** g


def gamma_phase_error(
    phase: np.ndarray | float,
    response: ProjectorResponse | float,
    shifts: np.ndarray,
    *,
    intensity_range: tuple[float, float] = (0.0, 1.0),
    pitch_px: float | None = None,
    origin_px: float = 0.0,
) -> np.ndarray:
    """Phase error (decoded minus true, rad, in (-pi, pi]) that a projector response causes.

    The fringe ``s_k = lo + (hi - lo) (1 + cos(phi - delta_k)) / 2`` is projected as the
    light ``r(s_k)`` and decoded by least squares; albedo, ambient and black level do
    not change the result (affine camera response).

    With ``pitch_px`` the projector's pixel grid is modelled too: the fringe is
    rounded to uint8 levels at the pixel centres (as the codecs generate it), turned
    into light there and interpolated linearly between pixel centres (how the virtual
    rig samples a pattern). Linear interpolation attenuates the harmonics that the
    response creates (transfer ``sinc(m / pitch)**2`` for harmonic ``m``), which a
    continuous model over-corrects at small pitches. For a non-integer pitch the error
    is averaged over the pixel phases of up to 16 periods.

    Parameters
    ----------
    phase : array or float
        True phase (rad).
    response : ProjectorResponse or float
        Measured response or a gamma.
    shifts : (N,) float
        Phase shifts (rad).
    intensity_range : (lo, hi)
        As in the codecs.
    pitch_px : float, optional
        Fringe pitch in projector pixels (see above); ``None``: continuous fringe.
    origin_px : float
        Projector coordinate of phase 0 (``phase_origin_px`` of the codecs), with ``pitch_px``.

    Returns
    -------
    float64 array of ``phase``'s shape
    """
    operator, _ = shift_design(shifts)
    d = np.asarray(shifts, dtype=np.float64)
    phi = np.asarray(phase, dtype=np.float64)
    lo, hi = intensity_range
    if pitch_px is None:
        light = _light_function(response)
        a1 = np.zeros_like(phi)
        a2 = np.zeros_like(phi)
        for k in range(d.size):
            ik = light(lo + (hi - lo) * 0.5 * (1.0 + np.cos(phi - d[k])))
            a1 += operator[1, k] * ik
            a2 += operator[2, k] * ik
        return np.angle(np.exp(1j * (np.arctan2(a2, a1) - phi)))
    pitch = check_positive(pitch_px, "pitch_px")
    table = (
        response.lut()
        if isinstance(response, ProjectorResponse)
        else (np.arange(256, dtype=np.float64) / 255.0) ** check_positive(response, "response")
    )
    n_rep = 1 if float(pitch).is_integer() else 16
    flat = phi.reshape(-1)
    u0 = float(origin_px)
    u = u0 + pitch * (flat[:, None] / TWO_PI + np.arange(n_rep)[None, :])  # (P, n_rep) projector px
    j0 = np.floor(u)
    frac = u - j0
    a1 = np.zeros(u.shape)
    a2 = np.zeros(u.shape)
    for k in range(d.size):
        levels = []
        for j in (j0, j0 + 1.0):
            s_k = lo + (hi - lo) * 0.5 * (1.0 + np.cos(TWO_PI * (j - u0) / pitch - d[k]))
            levels.append(table[np.clip(np.rint(255.0 * s_k), 0, 255).astype(np.intp)])
        ik = (1.0 - frac) * levels[0] + frac * levels[1]
        a1 += operator[1, k] * ik
        a2 += operator[2, k] * ik
    err = np.exp(1j * (np.arctan2(a2, a1) - TWO_PI * (u - u0) / pitch)).mean(axis=1)
    return np.angle(err).reshape(phi.shape)


def correct_gamma_phase(
    measured_phase: np.ndarray,
    response: ProjectorResponse | float,
    shifts: np.ndarray,
    *,
    intensity_range: tuple[float, float] = (0.0, 1.0),
    pitch_px: float | None = None,
    origin_px: float = 0.0,
    n_samples: int = PHASE_TABLE_SAMPLES,
) -> np.ndarray:
    """Remove the phase ripple of a projector response from decoded (wrapped) phases.

    Tabulates ``measured(phi) = phi + gamma_phase_error(phi)`` over one period and
    inverts it by interpolation (the map is monotone for any realistic response).

    Parameters
    ----------
    measured_phase : array
        Wrapped phases as decoded (rad).
    response, shifts, intensity_range, pitch_px, origin_px
        As in :func:`gamma_phase_error`.
    n_samples : int
        Table size.

    Returns
    -------
    float64 array
        Corrected phases in ``[0, 2 pi)``; NaN stays NaN.

    Raises
    ------
    InputError
        If the tabulated map is not monotone (the response is too far from linear).
    """
    if isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer)) or n_samples < 16:
        raise InputError(f"n_samples: expected an integer >= 16, got {n_samples!r}")
    true = np.linspace(0.0, TWO_PI, int(n_samples), endpoint=False)
    measured = true + gamma_phase_error(
        true, response, shifts, intensity_range=intensity_range, pitch_px=pitch_px, origin_px=origin_px
    )
    if np.any(np.diff(measured) <= 0):
        raise InputError("response: the phase error of this response is not invertible (measured phase not monotone)")
    # periodic extension so every wrapped measured phase falls inside the table
    xs = np.concatenate([measured - TWO_PI, measured, measured + TWO_PI])
    ys = np.concatenate([true - TWO_PI, true, true + TWO_PI])
    m = wrap_phase(np.asarray(measured_phase, dtype=np.float64))
    out = np.interp(np.nan_to_num(m), xs, ys)
    return np.where(np.isfinite(m), wrap_phase(out), np.nan)
