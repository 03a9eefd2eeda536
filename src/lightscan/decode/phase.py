"""Wrapped phase, background and modulation from N phase-shifted fringe images.

The fringe model of frame ``k`` of an N-step sequence is

    I_k = A + B * cos(phi - delta_k),         k = 0 .. N-1,

with background ``A`` (DN), modulation ``B`` (DN), the sought phase ``phi`` (rad) and
the known phase shifts ``delta_k`` (rad). Writing ``I_k = a0 + a1 cos(delta_k) + a2
sin(delta_k)`` makes it linear in ``(a0, a1, a2) = (A, B cos(phi), B sin(phi))``; the
least-squares solution for any N >= 3 and any shift set that spans the circle is a
fixed linear combination of the frames (the pseudo-inverse of the design matrix), so
decoding costs three multiply-adds per frame and pixel. For the equally spaced sets
``delta_k = start + direction * 2 pi k / N`` it is the discrete Fourier transform at
the fringe frequency; the classic 3-step formula ``atan2(sqrt(3) (I1 - I2), 2 I0 - I1
- I2)`` and 4-step formula ``atan2(I1 - I3, I0 - I2)`` are fast paths of it.

Noise (Gaussian, independent between frames, standard deviation ``sigma_I`` DN): the
phase error is ``(cos(phi) da2 - sin(phi) da1) / B``, with ``cov(a1, a2) = sigma_I**2 *
C`` where ``C`` is the lower-right 2x2 block of ``(X^T X)^-1``. For equally spaced shifts
``C = 2/N * identity`` and

    sigma_phi = sqrt(2 / N) * sigma_I / B        (rad),

so the projector coordinate of a fringe of pitch ``p`` px has ``sigma_u = p / (2 pi) *
sigma_phi``. :class:`IntensityNoise` models ``sigma_I`` of a camera (read noise, shot
noise, quantization).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Literal

import numpy as np

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.validation import check_choice, check_positive

__all__ = [
    "PHASE_METHODS",
    "IntensityNoise",
    "WrappedPhase",
    "equal_shifts",
    "phase_noise_factor",
    "phase_noise_std",
    "shift_design",
    "wrap_phase",
    "wrapped_phase",
]

TWO_PI = 2.0 * math.pi
PHASE_METHODS = ("auto", "lsq", "three_step", "four_step")
#: Relative tolerance when recognising the standard 3- and 4-step shift sets.
_SHIFT_MATCH_TOL = 1e-9
#: Smallest reciprocal condition number of the design matrix accepted for a shift set.
_MIN_RCOND = 1e-6


def wrap_phase(phase: np.ndarray | float) -> np.ndarray:
    """Wrap phases into ``[0, 2 pi)`` (rad); NaN stays NaN."""
    p = np.asarray(phase, dtype=np.float64)
    out = np.mod(p, TWO_PI)
    # np.mod can return exactly 2 pi for tiny negative inputs
    return np.where(out >= TWO_PI, out - TWO_PI, out)


def equal_shifts(n_steps: int, *, start_rad: float = 0.0, direction: int = 1) -> np.ndarray:
    """Equally spaced phase shifts ``start + direction * 2 pi k / N`` (rad).

    Parameters
    ----------
    n_steps : int
        Number of steps N >= 3.
    start_rad : float
        Shift of the first frame (rad).
    direction : {1, -1}
        Sign of the shift increment.

    Returns
    -------
    (N,) float64

    Raises
    ------
    InputError
        If ``n_steps`` < 3, ``direction`` is not +-1 or ``start_rad`` is not finite.

    Examples
    --------
    >>> np.round(equal_shifts(4), 4).tolist()
    [0.0, 1.5708, 3.1416, 4.7124]
    """
    if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 3:
        raise InputError(f"n_steps: expected an integer >= 3, got {n_steps!r}")
    check_choice(direction, (1, -1), "direction")
    start = float(start_rad)
    if not math.isfinite(start):
        raise InputError(f"start_rad: expected a finite angle (rad), got {start_rad!r}")
    return start + direction * TWO_PI * np.arange(int(n_steps), dtype=np.float64) / int(n_steps)


def _check_shifts(shifts: Any) -> np.ndarray:
    d = np.asarray(shifts, dtype=np.float64)
    if d.ndim != 1 or d.size < 3:
        raise ShapeError(f"shifts: expected a 1-D array of at least 3 phase shifts (rad), got shape {d.shape}")
    if not np.all(np.isfinite(d)):
        raise InputError(f"shifts: expected finite angles (rad), got {d.tolist()}")
    return d


def shift_design(shifts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares operator and covariance of the fringe model for ``shifts``.

    Parameters
    ----------
    shifts : (N,) float
        Phase shifts ``delta_k`` (rad), N >= 3.

    Returns
    -------
    operator : (3, N) float64
        ``(a0, a1, a2) = operator @ I`` (``A``, ``B cos(phi)``, ``B sin(phi)``).
    covariance : (3, 3) float64
        ``(X^T X)^-1``: the covariance of ``(a0, a1, a2)`` per unit intensity variance.

    Raises
    ------
    InputError
        If the shifts do not determine the model (fewer than 3 distinct angles).
    """
    d = _check_shifts(shifts)
    x = np.stack([np.ones_like(d), np.cos(d), np.sin(d)], axis=1)
    xtx = x.T @ x
    if 1.0 / np.linalg.cond(xtx) < _MIN_RCOND:
        raise InputError(
            f"shifts: expected at least 3 distinct phase shifts modulo 2 pi, got {np.round(d, 6).tolist()} rad"
        )
    cov = np.linalg.inv(xtx)
    return cov @ x.T, cov


def phase_noise_factor(shifts: np.ndarray, phase: np.ndarray | float | None = None) -> np.ndarray:
    """``sigma_phi * B / sigma_I`` for a shift set: ``sqrt(2/N)`` for equally spaced shifts.

    Parameters
    ----------
    shifts : (N,) float
        Phase shifts (rad).
    phase : array or float, optional
        Phase at which to evaluate (rad); for unequal shifts the factor depends on it.
        ``None`` gives the root mean square over all phases.

    Returns
    -------
    array (shape of ``phase``) or 0-d array
    """
    _, cov = shift_design(shifts)
    c11, c22, c12 = cov[1, 1], cov[2, 2], cov[1, 2]
    if phase is None:
        return np.asarray(math.sqrt(0.5 * (c11 + c22)))
    p = np.asarray(phase, dtype=np.float64)
    s, c = np.sin(p), np.cos(p)
    return np.sqrt(np.maximum(c * c * c22 + s * s * c11 - 2.0 * s * c * c12, 0.0))


def phase_noise_std(
    modulation: np.ndarray | float,
    intensity_std_dn: np.ndarray | float,
    shifts: np.ndarray,
    phase: np.ndarray | float | None = None,
) -> np.ndarray:
    """Expected standard deviation of the decoded phase (rad).

    ``sigma_phi = factor(shifts, phase) * sigma_I / B``, with ``factor = sqrt(2/N)`` for
    equally spaced shifts (see :func:`phase_noise_factor`).

    Parameters
    ----------
    modulation : array or float
        ``B`` in DN (> 0 for a finite answer; 0 gives inf).
    intensity_std_dn : array or float
        ``sigma_I`` in DN, per frame.
    shifts : (N,) float
        Phase shifts (rad).
    phase : array or float, optional
        See :func:`phase_noise_factor`.

    Returns
    -------
    array of float64 (broadcast shape), rad
    """
    factor = phase_noise_factor(shifts, phase)
    b = np.asarray(modulation, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        return factor * np.asarray(intensity_std_dn, dtype=np.float64) / b


@dataclass(frozen=True)
class IntensityNoise:
    """Noise model of a camera pixel: ``sigma_I**2 = read**2 + mean / gain + step**2 / 12`` (DN**2).

    ====================== ======= ==================================================
    attribute              unit    meaning
    ====================== ======= ==================================================
    read_noise_dn          DN      read noise standard deviation (>= 0)
    electrons_per_dn       e-/DN   conversion gain; shot noise variance is
                                   ``mean_dn / electrons_per_dn``; ``None``: no shot
                                   noise term
    quantization_step_dn   DN      ADC step (1 for integer captures, 0 for none)
    ====================== ======= ==================================================
    """

    read_noise_dn: float = 1.0
    electrons_per_dn: float | None = None
    quantization_step_dn: float = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "read_noise_dn", check_positive(self.read_noise_dn, "IntensityNoise.read_noise_dn", allow_zero=True)
        )
        if self.electrons_per_dn is not None:
            object.__setattr__(
                self, "electrons_per_dn", check_positive(self.electrons_per_dn, "IntensityNoise.electrons_per_dn")
            )
        object.__setattr__(
            self,
            "quantization_step_dn",
            check_positive(self.quantization_step_dn, "IntensityNoise.quantization_step_dn", allow_zero=True),
        )

    def variance(self, mean_dn: np.ndarray | float) -> np.ndarray:
        """``sigma_I**2`` (DN**2) at mean signal ``mean_dn`` (negative means count as 0)."""
        m = np.maximum(np.asarray(mean_dn, dtype=np.float64), 0.0)
        var = self.read_noise_dn**2 + self.quantization_step_dn**2 / 12.0 + np.zeros_like(m)
        if self.electrons_per_dn is not None:
            var = var + m / self.electrons_per_dn
        return var

    def std(self, mean_dn: np.ndarray | float) -> np.ndarray:
        """``sigma_I`` (DN) at mean signal ``mean_dn``."""
        return np.sqrt(self.variance(mean_dn))

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> IntensityNoise:
        if not isinstance(data, dict):
            raise InputError(f"IntensityNoise: expected a mapping, got {type(data).__name__}")
        names = set(cls.__dataclass_fields__)
        unknown = sorted(set(data) - names)
        if unknown:
            raise InputError(f"IntensityNoise: unknown keys {unknown}; expected some of {sorted(names)}")
        return cls(**data)


@dataclass(frozen=True)
class WrappedPhase:
    """Per-pixel result of N-step phase decoding.

    Attributes
    ----------
    phase : (H, W) float64
        Wrapped phase ``phi`` in ``[0, 2 pi)`` (rad), NaN where a frame is not finite.
    background : (H, W) float64
        ``A`` (DN): the mean level.
    modulation : (H, W) float64
        ``B`` (DN): the fringe amplitude (half the peak-to-peak swing).
    residual_rms : (H, W) float64 or None
        RMS of the least-squares fit residual (DN) when N > 3 (a direct estimate of
        ``sigma_I * sqrt((N - 3) / N)``), else ``None``.
    shifts : (N,) float64
        The phase shifts used (rad).
    """

    phase: np.ndarray
    background: np.ndarray
    modulation: np.ndarray
    residual_rms: np.ndarray | None
    shifts: np.ndarray

    @property
    def n_steps(self) -> int:
        return int(self.shifts.size)

    def phase_std(self, intensity_std_dn: np.ndarray | float) -> np.ndarray:
        """Expected phase noise (rad) per pixel for intensity noise ``intensity_std_dn`` (DN)."""
        return phase_noise_std(self.modulation, intensity_std_dn, self.shifts, self.phase)


def _standard_set(d: np.ndarray) -> tuple[int, float, int] | None:
    """``(N, start, direction)`` if ``d`` is an equally spaced set, else None."""
    n = d.size
    for direction in (1, -1):
        ref = d[0] + direction * TWO_PI * np.arange(n) / n
        err = np.angle(np.exp(1j * (d - ref)))
        if np.all(np.abs(err) < _SHIFT_MATCH_TOL * max(1.0, float(np.max(np.abs(d))))):
            return n, float(d[0]), direction
    return None


def resolve_phase_method(
    method: str, shifts_rad: np.ndarray
) -> tuple[Literal["three_step", "four_step", "lsq"], tuple[int, float, int] | None]:
    """The formula :func:`wrapped_phase` uses for ``method`` and these shifts, and the standard set they form.

    ``"auto"`` takes the closed 3- or 4-step form for 3 or 4 equally spaced shifts, else least
    squares. Returns ``(formula, standard)`` with ``standard = (N, start_rad, direction)`` or
    ``None`` when the shifts are not equally spaced.

    Raises
    ------
    InputError
        For a closed form that does not apply to the shifts.
    """
    d = np.asarray(shifts_rad, dtype=np.float64)
    standard = _standard_set(d)
    if method == "auto":
        if standard is not None and standard[0] == 3:
            return "three_step", standard
        if standard is not None and standard[0] == 4:
            return "four_step", standard
        return "lsq", standard
    if method in ("three_step", "four_step"):
        want = 3 if method == "three_step" else 4
        if standard is None or standard[0] != want:
            raise InputError(
                f"method: {method!r} needs {want} equally spaced shifts, got {np.round(d, 6).tolist()} rad; use 'lsq'"
            )
        return method, standard  # type: ignore[return-value]
    return "lsq", standard


def wrapped_phase(
    frames: np.ndarray,
    shifts: np.ndarray,
    *,
    method: Literal["auto", "lsq", "three_step", "four_step"] = "auto",
) -> WrappedPhase:
    """Wrapped phase, background and modulation of an N-step phase-shift stack.

    Parameters
    ----------
    frames : (N, H, W) array, integer or float
        The captures ``I_k`` (DN) in the order of ``shifts``.
    shifts : (N,) float
        Phase shift of each frame (rad), model ``I_k = A + B cos(phi - delta_k)``.
    method : {"auto", "lsq", "three_step", "four_step"}
        ``"lsq"``: least squares for any shift set; ``"three_step"`` / ``"four_step"``:
        the closed forms for equally spaced 3 or 4 shifts (any start and direction);
        ``"auto"`` picks a closed form when it applies, else least squares. All give
        the same answer up to rounding.

    Returns
    -------
    WrappedPhase

    Raises
    ------
    ShapeError
        If ``frames`` is not ``(N, H, W)`` with N = ``len(shifts)``.
    InputError
        For bad shifts, a non-numeric dtype, or a closed form that does not apply.

    Examples
    --------
    >>> x = np.arange(8.0)
    >>> shifts = equal_shifts(4)
    >>> frames = np.stack([100 + 50 * np.cos(2 * np.pi * x / 8 - d) for d in shifts])[:, None, :]
    >>> wp = wrapped_phase(frames, shifts)
    >>> np.allclose(wp.phase[0], 2 * np.pi * x / 8), np.allclose(wp.modulation, 50)
    (True, True)
    """
    d = _check_shifts(shifts)
    check_choice(method, PHASE_METHODS, "method")
    stack = np.asarray(frames)
    if stack.ndim != 3 or stack.shape[0] != d.size:
        raise ShapeError(f"frames: expected shape ({d.size}, H, W) for {d.size} shifts, got {stack.shape}")
    if stack.dtype == np.bool_ or not (
        np.issubdtype(stack.dtype, np.integer) or np.issubdtype(stack.dtype, np.floating)
    ):
        raise InputError(f"frames: expected an integer or floating-point dtype, got {stack.dtype}")
    method, standard = resolve_phase_method(method, d)
    f = [stack[k].astype(np.float64) for k in range(d.size)]
    if method == "three_step":
        _, start, direction = standard  # type: ignore[misc]
        s = math.sqrt(3.0) * (f[1] - f[2])
        c = 2.0 * f[0] - f[1] - f[2]
        # standard set (0, 2pi/3, 4pi/3): c = 3B cos(psi), s = 3B sin(psi), psi = phi - start (direction +1)
        psi = np.arctan2(s, c)
        modulation = np.hypot(s, c) / 3.0
        background = (f[0] + f[1] + f[2]) / 3.0
        phase = start + direction * psi
        residual = None
    elif method == "four_step":
        _, start, direction = standard  # type: ignore[misc]
        s = f[1] - f[3]
        c = f[0] - f[2]
        psi = np.arctan2(s, c)
        modulation = 0.5 * np.hypot(s, c)
        background = 0.25 * (f[0] + f[1] + f[2] + f[3])
        phase = start + direction * psi
        fit = [background + modulation * np.cos(psi - TWO_PI * k / 4) for k in range(4)]
        residual = np.sqrt(sum((fk - mk) ** 2 for fk, mk in zip(f, fit, strict=True)) / 4.0)
    else:
        operator, _ = shift_design(d)
        a0 = sum(operator[0, k] * f[k] for k in range(d.size))
        a1 = sum(operator[1, k] * f[k] for k in range(d.size))
        a2 = sum(operator[2, k] * f[k] for k in range(d.size))
        phase = np.arctan2(a2, a1)
        modulation = np.hypot(a1, a2)
        background = a0
        residual = None
        if d.size > 3:
            rss = sum((f[k] - (a0 + a1 * math.cos(d[k]) + a2 * math.sin(d[k]))) ** 2 for k in range(d.size))
            residual = np.sqrt(rss / d.size)
    return WrappedPhase(
        phase=wrap_phase(phase),
        background=np.asarray(background, dtype=np.float64),
        modulation=np.asarray(modulation, dtype=np.float64),
        residual_rms=residual,
        shifts=d.copy(),
    )
