"""Phase unwrapping: temporal (reference, phase cue, heterodyne, Gray code) and spatial.

Temporal methods add the integer period order ``k`` to a wrapped phase ``phi`` in
``[0, 2 pi)`` from a coarser, unambiguous estimate of the same absolute phase:

    k = round((Phi_ref - phi) / 2 pi),        Phi = phi + 2 pi k.

The fractional part ``e = (Phi_ref - phi) / 2 pi - k`` is the disagreement between the
levels in periods. A pixel whose reference is off by more than half a period gets the
wrong ``k``; it shows as ``|e|`` near 0.5 unless the error is near a whole period. All
temporal functions therefore return a mask that rejects ``|e| > max_error_periods``
(default 0.25 periods): a pixel is masked rather than wrong by 2 pi, unless its reference
error exceeds 0.75 periods, which the noise budget must make impossible (see the
codecs' pitch choices).

- :func:`unwrap_with_reference`: the core step.
- :func:`heterodyne_unwrap`: multi-frequency heterodyne: the
  beats of neighbouring fringe frequencies form a hierarchy whose top level has one
  period over the field; unwrapping runs back down it.
- :func:`gray_phase_unwrap`: period order from a Gray code with a complementary bit
  (shifted by half a period), so that the edges of the Gray stripes never coincide
  with the phase wrap.
- :func:`spatial_unwrap`: :func:`skimage.restoration.unwrap_phase` on the largest
  connected valid region (single-frequency captures; relative phase only).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.validation import check_positive, check_range
from lightscan.decode.phase import TWO_PI, wrap_phase

__all__ = [
    "DEFAULT_MAX_ERROR_PERIODS",
    "BeatLevel",
    "beat_hierarchy",
    "gray_phase_unwrap",
    "heterodyne_pitches",
    "heterodyne_unwrap",
    "single_period_phase",
    "spatial_unwrap",
    "unwrap_with_reference",
]

#: Largest accepted disagreement between two levels, in periods of the finer one.
DEFAULT_MAX_ERROR_PERIODS = 0.25


def _check_error_limit(max_error_periods: float) -> float:
    limit = check_range(max_error_periods, 0.0, 0.5, "max_error_periods")
    if limit <= 0:
        raise InputError(f"max_error_periods: expected a number in (0, 0.5], got {max_error_periods!r}")
    return limit


def unwrap_with_reference(
    wrapped: np.ndarray,
    reference: np.ndarray,
    *,
    max_error_periods: float = DEFAULT_MAX_ERROR_PERIODS,
) -> tuple[np.ndarray, np.ndarray]:
    """Unwrap ``wrapped`` with an absolute estimate ``reference`` of the same phase.

    Parameters
    ----------
    wrapped : (H, W) float
        Wrapped phase (rad), any range (it is wrapped to ``[0, 2 pi)`` first).
    reference : (H, W) float
        Absolute phase of the same fringe from a coarser level (rad), typically
        ``coarse_phase * coarse_pitch / fine_pitch``.
    max_error_periods : float in (0, 0.5]
        Largest accepted ``|reference - result| / 2 pi``.

    Returns
    -------
    absolute : (H, W) float64
        ``wrapped + 2 pi k`` (rad); NaN where not ``ok``.
    ok : (H, W) bool
        Both inputs finite and the levels agree within ``max_error_periods``.

    Raises
    ------
    ShapeError
        If the shapes differ.

    Examples
    --------
    >>> phi = np.array([0.1, 6.0, 3.0])
    >>> ref = np.array([0.1 + 2 * np.pi * 3, 6.0 - 0.2, 3.0 + np.pi])  # last one disagrees by half a period
    >>> absolute, ok = unwrap_with_reference(phi, ref)
    >>> np.round(absolute[:2] - phi[:2], 6).tolist(), ok.tolist()
    ([18.849556, 0.0], [True, True, False])
    """
    limit = _check_error_limit(max_error_periods)
    phi = np.asarray(wrapped, dtype=np.float64)
    ref = np.asarray(reference, dtype=np.float64)
    if phi.shape != ref.shape:
        raise ShapeError(f"wrapped and reference: expected one shape, got {phi.shape} and {ref.shape}")
    phi = wrap_phase(phi)
    with np.errstate(invalid="ignore"):
        x = (ref - phi) / TWO_PI
        k = np.rint(x)
        ok = np.isfinite(x) & (np.abs(x - k) <= limit)
    absolute = np.where(ok, phi + TWO_PI * np.where(ok, k, 0.0), np.nan)
    return absolute, ok


def single_period_phase(wrapped: np.ndarray, start_rad: float = 0.0) -> np.ndarray:
    """Absolute phase of a fringe with one period over the field: ``wrapped`` moved into ``[start, start + 2 pi)``.

    A one-period fringe (a phase cue, the top heterodyne beat) is absolute as it is,
    but its seam (where it wraps) must lie outside the observed field: choosing
    ``start_rad`` puts the seam there (e.g. half the unused part of the period before
    the first projector pixel).

    Parameters
    ----------
    wrapped : (H, W) float
        Wrapped phase (rad).
    start_rad : float
        Start of the accepted interval (rad).

    Returns
    -------
    (H, W) float64

    Examples
    --------
    >>> single_period_phase(np.array([0.1, 6.2]), start_rad=-0.5).round(4).tolist()
    [0.1, -0.0832]
    """
    start = float(start_rad)
    return wrap_phase(np.asarray(wrapped, dtype=np.float64) - start) + start


@dataclass(frozen=True)
class BeatLevel:
    """One level of a heterodyne beat hierarchy.

    Attributes
    ----------
    pitches_px : tuple of float
        Signed pitch of each (beat) fringe of the level (px); the sign says whether the
        beat phase rises (+) or falls (-) with the projector coordinate.
    """

    pitches_px: tuple[float, ...]


def beat_hierarchy(pitches_px: Sequence[float]) -> tuple[BeatLevel, ...]:
    """The beat hierarchy of fringe pitches: level 0 is the pitches, level l+1 the beats of level l's neighbours.

    The beat of pitches ``a`` and ``b`` is ``1 / (1/a - 1/b)`` (signed); its phase is
    ``phi_a - phi_b``. The top level has a single pitch.

    Parameters
    ----------
    pitches_px : sequence of float
        At least 2 pitches (px), > 0, all different.

    Returns
    -------
    tuple of BeatLevel
        ``len(pitches_px)`` levels.

    Raises
    ------
    InputError
        For fewer than 2 pitches, a non-positive pitch, or two equal neighbours at any level.

    Examples
    --------
    >>> [tuple(round(p, 3) for p in lv.pitches_px) for lv in beat_hierarchy([16, 18, 21])]
    [(16.0, 18.0, 21.0), (144.0, 126.0), (-1008.0,)]
    """
    p = [float(x) for x in pitches_px]
    if len(p) < 2:
        raise InputError(f"pitches_px: expected at least 2 pitches (px), got {list(pitches_px)!r}")
    for x in p:
        if not math.isfinite(x) or x <= 0:
            raise InputError(f"pitches_px: expected finite pitches > 0 (px), got {list(pitches_px)!r}")
    levels = [BeatLevel(tuple(p))]
    freqs = [1.0 / x for x in p]
    while len(freqs) > 1:
        nxt = [a - b for a, b in itertools.pairwise(freqs)]
        if any(abs(f) < 1e-12 for f in nxt):
            raise InputError(f"pitches_px: neighbouring pitches give no beat (equal frequencies) in {p!r}")
        freqs = nxt
        levels.append(BeatLevel(tuple(1.0 / f for f in freqs)))
    return tuple(levels)


def heterodyne_pitches(
    finest_pitch_px: float, extent_px: float, n_frequencies: int = 3, *, margin: float = 1.1
) -> tuple[float, ...]:
    """Pitches of a heterodyne sequence whose beat hierarchy reaches one period over ``extent_px``.

    The first element of every level of the hierarchy has frequency ``f1 / r**l``
    (``f1 = 1 / finest_pitch_px``), a geometric ladder with the same ratio ``r`` at
    every level, so that the noise amplification ``r`` per unwrapping step is as small
    as possible; the top beat pitch is ``margin * extent_px``. Pitches come from the
    forward differences: ``f_j = sum_l C(j, l) (-1)**l f1 / r**l``.

    Parameters
    ----------
    finest_pitch_px : float
        Pitch of the finest fringe (px), > 0.
    extent_px : float
        Field the top beat must cover (px), e.g. the projector width.
    n_frequencies : int
        Number of fringe frequencies (>= 2).
    margin : float
        Top beat pitch over ``extent_px`` (>= 1).

    Returns
    -------
    tuple of float
        Increasing pitches (px), the finest first.

    Raises
    ------
    InputError
        For bad arguments, or a finest pitch so coarse that the ladder degenerates.

    Examples
    --------
    >>> [round(p, 2) for p in heterodyne_pitches(16, 640)]
    [16.0, 18.84, 22.18]
    """
    p1 = check_positive(finest_pitch_px, "finest_pitch_px")
    extent = check_positive(extent_px, "extent_px")
    if isinstance(n_frequencies, bool) or not isinstance(n_frequencies, (int, np.integer)) or n_frequencies < 2:
        raise InputError(f"n_frequencies: expected an integer >= 2, got {n_frequencies!r}")
    m = float(margin)
    if not math.isfinite(m) or m < 1:
        raise InputError(f"margin: expected a number >= 1, got {margin!r}")
    top = extent * m
    if top <= p1 * 2:
        raise InputError(
            f"finest_pitch_px: expected a pitch below half the field ({top / 2:.1f} px), got {finest_pitch_px!r}; "
            "a single frequency with one period over the field needs no unwrapping"
        )
    n = int(n_frequencies)
    r = (top / p1) ** (1.0 / (n - 1))
    g = [(1.0 / p1) / r**lvl for lvl in range(n)]
    freqs = [sum(math.comb(j, lvl) * (-1) ** lvl * g[lvl] for lvl in range(j + 1)) for j in range(n)]
    if any(f <= 0 for f in freqs):
        raise InputError(
            f"n_frequencies: {n} frequencies do not fit a finest pitch of {p1} px over {extent} px; use fewer"
        )
    return tuple(1.0 / f for f in freqs)


def heterodyne_unwrap(
    wrapped: Sequence[np.ndarray],
    pitches_px: Sequence[float],
    *,
    max_error_periods: float = DEFAULT_MAX_ERROR_PERIODS,
    top_start_rad: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Multi-frequency heterodyne unwrapping down the beat hierarchy.

    The top beat (one period over the field) is taken as absolute; each level below
    is unwrapped with the one above (:func:`unwrap_with_reference`, scaled by the pitch
    ratio), down to the finest fringe. All phases must share one origin: ``phi_i =
    2 pi (u - u0) / pitch_i`` modulo 2 pi.

    Parameters
    ----------
    wrapped : sequence of (H, W) float
        Wrapped phases (rad) in the order of ``pitches_px``.
    pitches_px : sequence of float
        Their pitches (px), see :func:`beat_hierarchy`; the absolute phase of the top
        beat must stay within ``[0, 2 pi)`` over the observed field.
    max_error_periods : float
        Consistency limit at every level (periods of the finer level).
    top_start_rad : float
        The top beat's absolute phase is taken in ``[top_start_rad, top_start_rad + 2 pi)``
        (see :func:`single_period_phase`).

    Returns
    -------
    absolute : (H, W) float64
        Absolute phase of ``wrapped[0]`` (rad): ``2 pi (u - u0) / pitches_px[0]``; NaN where not ``ok``.
    ok : (H, W) bool
        Every level agreed with the one above.

    Raises
    ------
    InputError, ShapeError
        For mismatched inputs or pitches (see :func:`beat_hierarchy`).
    """
    levels = beat_hierarchy(pitches_px)
    phases = [wrap_phase(np.asarray(w, dtype=np.float64)) for w in wrapped]
    if len(phases) != len(levels[0].pitches_px):
        raise InputError(f"wrapped: expected {len(levels[0].pitches_px)} phase maps (one per pitch), got {len(phases)}")
    shape = phases[0].shape
    for w in phases:
        if w.shape != shape:
            raise ShapeError(f"wrapped: expected phase maps of one shape, got {[p.shape for p in phases]}")
    # build the beat phases level by level: phase of beat(a, b) = phi_a - phi_b (frequency f_a - f_b)
    level_phases = [phases]
    for _ in range(1, len(levels)):
        prev = level_phases[-1]
        level_phases.append([wrap_phase(a - b) for a, b in itertools.pairwise(prev)])
    # the top beat may have a negative pitch: its phase then falls with u, so flip it
    top_pitch = levels[-1].pitches_px[0]
    top = level_phases[-1][0]
    absolute = single_period_phase(top if top_pitch > 0 else -top, top_start_rad)
    absolute_pitch = abs(top_pitch)
    ok = np.isfinite(absolute)
    for lvl in range(len(levels) - 2, -1, -1):
        pitch = levels[lvl].pitches_px[0]
        phi = level_phases[lvl][0]
        if pitch < 0:
            phi = wrap_phase(-phi)
        reference = absolute * (absolute_pitch / abs(pitch))
        absolute, level_ok = unwrap_with_reference(phi, reference, max_error_periods=max_error_periods)
        absolute_pitch = abs(pitch)
        ok &= level_ok
    absolute = np.where(ok, absolute, np.nan)
    return absolute, ok


def gray_phase_unwrap(
    wrapped: np.ndarray,
    period_index: np.ndarray,
    half_period_index: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Unwrap with a Gray-code period order and its complementary (half-period shifted) order.

    ``period_index`` ``k`` names the period ``floor(Phi / 2 pi)`` and changes where the
    wrapped phase jumps (``phi = 0``), exactly where blur and noise make both the code
    and the phase uncertain. The complementary order ``k2 = floor(Phi / 2 pi + 1/2)``
    changes mid-period (``phi = pi``). Near the wrap (``phi < pi/2`` or ``phi >= 3 pi / 2``)
    the order comes from ``k2``, elsewhere from ``k``, so neither code edge matters:

    - ``phi < pi / 2``: ``Phi = phi + 2 pi k2``;
    - ``pi / 2 <= phi < 3 pi / 2``: ``Phi = phi + 2 pi k``;
    - ``phi >= 3 pi / 2``: ``Phi = phi + 2 pi (k2 - 1)``.

    Consistency: ``k2 - k`` must be 0 or 1 (anything else is a code error, masked).

    Parameters
    ----------
    wrapped : (H, W) float
        Wrapped phase (rad).
    period_index : (H, W) int
        Decoded period order ``k``.
    half_period_index : (H, W) int
        Decoded complementary order ``k2`` (the (n+1)-bit half-period code ``K2``
        gives ``k2 = (K2 + 1) // 2``).

    Returns
    -------
    absolute : (H, W) float64
        Absolute phase (rad), NaN where not ``ok``.
    ok : (H, W) bool

    Raises
    ------
    ShapeError
        If the shapes differ.
    """
    phi = wrap_phase(np.asarray(wrapped, dtype=np.float64))
    k = np.asarray(period_index)
    k2 = np.asarray(half_period_index)
    if not (phi.shape == k.shape == k2.shape):
        raise ShapeError(
            f"wrapped, period_index, half_period_index: expected one shape, got {phi.shape}, {k.shape}, {k2.shape}"
        )
    k = k.astype(np.int64)
    k2 = k2.astype(np.int64)
    order = np.where(phi < 0.5 * math.pi, k2, np.where(phi < 1.5 * math.pi, k, k2 - 1))
    diff = k2 - k
    ok = np.isfinite(phi) & ((diff == 0) | (diff == 1))
    absolute = np.where(ok, phi + TWO_PI * order, np.nan)
    return absolute, ok


def spatial_unwrap(
    wrapped: np.ndarray, valid: np.ndarray, *, rng: np.random.Generator | int | None = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Spatial unwrapping (:func:`skimage.restoration.unwrap_phase`) of the largest connected valid region.

    A single-frequency phase map carries no absolute period order: the result is the
    absolute phase up to one unknown multiple of 2 pi, and only within one connected
    region (regions apart from each other have unrelated offsets, so all but the
    largest 4-connected one are masked). The returned phase is shifted so that its
    smallest value lies in ``[0, 2 pi)``.

    Parameters
    ----------
    wrapped : (H, W) float
        Wrapped phase (rad).
    valid : (H, W) bool
        Pixels to unwrap.
    rng : Generator or int or None
        Passed to ``unwrap_phase`` (it breaks ties at random).

    Returns
    -------
    unwrapped : (H, W) float64
        Continuous phase (rad), NaN outside ``ok``.
    ok : (H, W) bool
        The largest connected region of ``valid``.

    Raises
    ------
    ShapeError
        If the shapes differ or are not 2-D.
    """
    from scipy import ndimage
    from skimage.restoration import unwrap_phase

    phi = np.asarray(wrapped, dtype=np.float64)
    v = np.asarray(valid, dtype=bool)
    if phi.ndim != 2 or phi.shape != v.shape:
        raise ShapeError(f"wrapped and valid: expected two (H, W) arrays of one shape, got {phi.shape} and {v.shape}")
    v = v & np.isfinite(phi)
    labels, n = ndimage.label(v)
    out = np.full(phi.shape, np.nan)
    if n == 0:
        return out, np.zeros(phi.shape, dtype=bool)
    sizes = np.bincount(labels.ravel())[1:]
    ok = labels == (int(np.argmax(sizes)) + 1)
    if ok.sum() < 2:
        out[ok] = wrap_phase(phi[ok])
        return out, ok
    # wrap into (-pi, pi] as skimage expects, unwrap the masked region only
    centred = np.angle(np.exp(1j * np.where(ok, phi, 0.0)))
    masked = np.ma.masked_array(centred, mask=~ok)
    unwrapped = unwrap_phase(masked, rng=rng)
    # take only the period order from skimage (it may work in reduced precision)
    order = np.rint((np.ma.getdata(unwrapped).astype(np.float64) - centred) / TWO_PI)
    values = wrap_phase(phi) + TWO_PI * (order - (centred < 0))
    base = np.floor(values[ok].min() / TWO_PI) * TWO_PI
    out[ok] = values[ok] - base
    return out, ok
