"""Numba kernels for N-step phase shifting: fast atan2, phase + modulation, two-level temporal unwrapping.

Every kernel and helper here has one source for float32 and float64 arithmetic: the
float type follows the dtype of its inputs (the scalars, or the coefficient arrays a
kernel is given), and numba compiles (and caches) one specialization per type. A
literal constant enters the arithmetic through :func:`as_float` (rounded once, at
compile time, to the float type of its operand); the float32 specialization is the
real-time form (8 lanes per AVX2 vector instead of 4).

The two types differ on purpose in two places, each a compile-time choice by
:func:`is_float32`:

- :func:`_accumulate`: float32 sums the differences to the first frame
  (``sum_k c_k (I_k - I_0)``: the least-squares rows sum to zero, so this takes the
  background out of the rounding); float64 sums the frames themselves.
- :func:`two_level_kernel`: float64 follows the NumPy reference rule for rule (two
  divisions, modulations compared after the square root: the same mask, see
  :func:`_unwrap_px_reference`); float32 uses :func:`_unwrap_px` (one division for both
  phases, squared modulations), as the fused kernel does in both types.

Both kernels run one ``prange`` iteration per block of rows; a row is accumulated
frame by frame into row buffers (contiguous, vectorizable loops), then turned into
phase, modulation (and, for the two-level kernel, the unwrapped projector coordinate
and its mask) in one loop over the columns. Nothing full-size is allocated besides
the outputs. ``fastmath`` is limited to FMA contraction, so NaN tests stay valid.

Kernel arguments come in bundles (numba named tuples): :class:`Fringes` (the
least-squares rows of the fringe sets, whose dtype sets the arithmetic),
:class:`UnwrapConsts` (the unwrapping constants, in the arithmetic's float type, from
:func:`unwrap_constants`), :class:`PhaseOutputs` and :class:`UnwrapOutputs`.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit, prange, types
from numba.extending import overload

__all__ = [
    "ATAN_COEFFS",
    "Fringes",
    "PhaseOutputs",
    "UnwrapConsts",
    "UnwrapOutputs",
    "as_float",
    "atan2_2pi",
    "atan2_2pi_pair",
    "atan2_pi",
    "fast_atan2_kernel",
    "fringes",
    "is_float32",
    "nstep_kernel",
    "two_level_kernel",
    "unwrap_constants",
]

_FASTMATH = {"contract"}
PI = math.pi
HALF_PI = 0.5 * math.pi
TWO_PI = 2.0 * math.pi

#: Odd polynomial ``atan(t) ~ t * sum_k c_k t**(2k)`` on [0, 1] (8 terms, near-minimax by Lawson's
#: iteration on 20001 Chebyshev nodes): max |error| 3.75e-8 rad measured on 2e6 points.
ATAN_COEFFS = (
    0.9999993355803192,
    -0.33329860786788446,
    0.19946565649074602,
    -0.13908629446446796,
    0.09642196901566585,
    -0.05591231932574053,
    0.021862951846567003,
    -0.004054565353339998,
)
_C0, _C1, _C2, _C3, _C4, _C5, _C6, _C7 = ATAN_COEFFS

#: The least-squares rows of the fringe sets: ``cos_f``, ``sin_f`` (``B cos phi``, ``B sin phi`` of the fine
#: set, frames ``first_f + k``), ``cos_c``, ``sin_c`` (the second set, frames ``first_c + k``; the fine rows
#: again for :func:`nstep_kernel`). Their dtype (float32 or float64) is the kernels' arithmetic.
Fringes = namedtuple("Fringes", ["cos_f", "sin_f", "cos_c", "sin_c", "first_f", "first_c"])
#: Constants of the unwrapping, in the arithmetic's float type (:func:`unwrap_constants`): ``to_f``, ``to_c``
#: (px per rad of the fine and the coarse phase), ``pitch_f`` and ``inv_pf`` (the fine pitch, px, and its
#: inverse), ``heterodyne`` (the coarse phase is the beat ``phi_f - phi_2``, else ``phi_2``), ``start`` (rad:
#: the coarse phase is taken in ``[start, start + 2 pi)``), ``origin`` (px: the coordinate of phase 0),
#: ``min_mod`` (DN) and ``min_mod2`` (its square, -1 for a threshold <= 0), ``max_err`` (fine periods), ``lo``,
#: ``hi`` (the projector's coordinate range, px).
UnwrapConsts = namedtuple(
    "UnwrapConsts",
    [
        "to_f",
        "to_c",
        "pitch_f",
        "inv_pf",
        "heterodyne",
        "start",
        "origin",
        "min_mod",
        "min_mod2",
        "max_err",
        "lo",
        "hi",
    ],
)
#: Outputs of :func:`nstep_kernel`: ``phase (H, W)`` (rad), ``modulation (H, W)`` (DN), float32 or float64.
PhaseOutputs = namedtuple("PhaseOutputs", ["phase", "modulation"])
#: Outputs of :func:`two_level_kernel`: ``coord (H, W)`` (px, NaN where invalid), ``modulation (H, W)`` (DN)
#: of the fine set, ``valid (H, W) bool``.
UnwrapOutputs = namedtuple("UnwrapOutputs", ["coord", "modulation", "valid"])


def fringes(
    cos_f: np.ndarray, sin_f: np.ndarray, cos_c: np.ndarray, sin_c: np.ndarray, dtype, first_f: int = 0, first_c=None
) -> Fringes:
    """A :class:`Fringes` bundle of the rows in ``dtype`` (float32 or float64: the kernels' arithmetic).

    ``first_c`` None: the second set follows the fine one (``first_f + N_f``).
    """
    dt = np.dtype(dtype)
    c_f, s_f, c_c, s_c = (np.ascontiguousarray(a, dtype=dt) for a in (cos_f, sin_f, cos_c, sin_c))
    fc = int(first_f) + len(cos_f) if first_c is None else int(first_c)
    return Fringes(c_f, s_f, c_c, s_c, int(first_f), fc)


def unwrap_constants(
    dtype,
    pitch_f: float,
    pitch_c: float,
    heterodyne: bool,
    min_mod: float,
    max_err: float,
    extent: float,
    start: float = 0.0,
    origin: float = 0.0,
) -> UnwrapConsts:
    """The :class:`UnwrapConsts` of a two-level unwrapping in ``dtype``, each rounded once from float64.

    ``pitch_c`` is the coarse pitch (the beat's for a heterodyne pair); the coordinate range is
    ``[-0.5, extent - 0.5]``.
    """
    f = np.float32 if np.dtype(dtype) == np.float32 else float
    return UnwrapConsts(
        f(pitch_f / TWO_PI),
        f(pitch_c / TWO_PI),
        f(pitch_f),
        f(1.0 / pitch_f),
        bool(heterodyne),
        f(start),
        f(origin),
        f(min_mod),
        f(min_mod * min_mod if min_mod > 0 else -1.0),
        f(max_err),
        f(-0.5),
        f(extent - 0.5),
    )


def as_float(like, value):
    """``value`` in the float type of ``like`` (a float scalar or array; compiled: float32 or float64)."""
    return np.asarray(like).dtype.type(value)


@overload(as_float, inline="always")
def _as_float_impl(like, value):
    t = like.dtype if isinstance(like, types.Array) else like
    if t == types.float32:
        return lambda like, value: np.float32(value)
    return lambda like, value: np.float64(value)


def is_float32(like) -> bool:
    """Whether ``like`` (a float scalar or array) is float32: a compile-time constant in the kernels."""
    return np.asarray(like).dtype == np.float32


@overload(is_float32, inline="always")
def _is_float32_impl(like):
    t = like.dtype if isinstance(like, types.Array) else like
    if t == types.float32:
        return lambda like: True
    return lambda like: False


@njit(cache=True, fastmath=_FASTMATH, inline="always", error_model="numpy")
def _octant_poly(t, swap):
    """``atan(t)`` for ``t`` in [0, 1], reflected to ``pi/2 - atan(t)`` when ``swap`` (in ``t``'s float type)."""
    s = t * t
    p = as_float(t, _C7)
    p = p * s + as_float(t, _C6)
    p = p * s + as_float(t, _C5)
    p = p * s + as_float(t, _C4)
    p = p * s + as_float(t, _C3)
    p = p * s + as_float(t, _C2)
    p = p * s + as_float(t, _C1)
    p = p * s + as_float(t, _C0)
    r = p * t
    return as_float(t, HALF_PI) - r if swap else r


@njit(cache=True, fastmath=_FASTMATH, inline="always", error_model="numpy")
def _wrap_2pi(r, y, x):
    """First-octant angle ``r`` of ``(x, y)`` to [0, 2 pi) by the signs; NaN unless both are finite."""
    zero = as_float(r, 0.0)
    two_pi = as_float(r, TWO_PI)
    r = as_float(r, PI) - r if x < zero else r
    r = two_pi - r if y < zero else r
    r = r - two_pi if r >= two_pi else r
    return r + ((x - x) + (y - y))  # branch-free NaN propagation keeps the loops vectorized


@njit(cache=True, fastmath=_FASTMATH, inline="always", error_model="numpy")
def _atan_first_octant(y, x):
    """``atan2(|y|, |x|)`` folded to [0, pi/2] before the quadrant signs."""
    ax = abs(x)
    ay = abs(y)
    swap = ay > ax
    mx = ay if swap else ax
    mn = ax if swap else ay
    return _octant_poly(mn / (mx if mx > as_float(mx, 0.0) else as_float(mx, 1.0)), swap)


@njit(cache=True, fastmath=_FASTMATH, error_model="numpy")
def atan2_pi(y, x):
    """Polynomial ``atan2(y, x)`` in (-pi, pi] (rad); NaN if either is not finite."""
    r = _atan_first_octant(y, x)
    r = PI - r if x < 0.0 else r
    r = -r if y < 0.0 else r
    return r + ((x - x) + (y - y))  # NaN unless both are finite (branch-free, keeps the loop vectorized)


@njit(cache=True, fastmath=_FASTMATH, inline="always", error_model="numpy")
def atan2_2pi(y, x):
    """Polynomial ``atan2(y, x)`` wrapped into [0, 2 pi) (rad); NaN if either is not finite.

    float64: within the polynomial's 4e-8 rad; float32: plus float32 rounding (a few ulp of 2 pi, 4.8e-7 rad).
    """
    return _wrap_2pi(_atan_first_octant(y, x), y, x)


@njit(cache=True, fastmath=_FASTMATH, inline="always", error_model="numpy")
def atan2_2pi_pair(y1, x1, y2, x2):
    """``(atan2_2pi(y1, x1), atan2_2pi(y2, x2))`` with one division for both (the phase kernels' polynomial).

    ``t_i = min_i / max_i`` is computed as ``min_1 max_2 / (max_1 max_2)``: 2 more roundings
    (float64: < 1e-15 rad; float32: <= ~3e-7 rad with the polynomial's error), one division
    fewer. Inputs must be far below the type's overflow (1e150 float64, 1e18 float32; DN sums are).
    """
    zero = as_float(x1, 0.0)
    one = as_float(x1, 1.0)
    ax1 = abs(x1)
    ay1 = abs(y1)
    swap1 = ay1 > ax1
    mx1 = ay1 if swap1 else ax1
    mn1 = ax1 if swap1 else ay1
    mx1 = mx1 if mx1 > zero else one
    ax2 = abs(x2)
    ay2 = abs(y2)
    swap2 = ay2 > ax2
    mx2 = ay2 if swap2 else ax2
    mn2 = ax2 if swap2 else ay2
    mx2 = mx2 if mx2 > zero else one
    inv = one / (mx1 * mx2)
    r1 = _octant_poly(mn1 * mx2 * inv, swap1)
    r2 = _octant_poly(mn2 * mx1 * inv, swap2)
    return _wrap_2pi(r1, y1, x1), _wrap_2pi(r2, y2, x2)


@njit(cache=True, fastmath=_FASTMATH, inline="always", error_model="numpy")
def _coarse_to_px(phf, phc, k):
    """The unwrapped coordinate ``u`` (px, from ``k.origin``) and the disagreement ``err`` (fine periods).

    The coarse phase (in [0, 2 pi)) is moved into ``[k.start, k.start + 2 pi)`` by one step
    (nothing moves for ``start = 0``).
    """
    two_pi = as_float(phf, TWO_PI)
    beat = phf - phc
    beat = beat + two_pi if beat < as_float(beat, 0.0) else beat
    phc = beat if k.heterodyne else phc  # a select, not a branch: the loop stays vectorized
    phc = phc + two_pi if phc < k.start else phc
    phc = phc - two_pi if phc >= k.start + two_pi else phc
    uc = phc * k.to_c
    uf = phf * k.to_f
    u = uf + np.floor((uc - uf) * k.inv_pf + as_float(uf, 0.5)) * k.pitch_f
    return k.origin + u, (uc - u) * k.inv_pf


@njit(cache=True, fastmath=_FASTMATH, inline="always", error_model="numpy")
def _unwrap_px(f1, f2, c1, c2, k):
    """Projector coordinate from the phase sums of both sets, NaN where rejected (the fast rules).

    One division serves both phases (:func:`atan2_2pi_pair`), the modulations are compared
    squared with ``k.min_mod2``: the mask equals :func:`_unwrap_px_reference`'s but at
    pixels on a threshold within rounding.
    """
    phf, phc = atan2_2pi_pair(f2, f1, c2, c1)
    u, err = _coarse_to_px(phf, phc, k)
    mf = f1 * f1 + f2 * f2
    mc = c1 * c1 + c2 * c2
    ok = (mf >= k.min_mod2) & (mc >= k.min_mod2) & (abs(err) <= k.max_err) & (u >= k.lo) & (u <= k.hi)
    return u if ok else as_float(u, np.nan)


@njit(cache=True, fastmath=_FASTMATH, inline="always", error_model="numpy")
def _unwrap_px_reference(f1, f2, c1, c2, mf, k):
    """:func:`_unwrap_px` by the NumPy reference's rules: one ``atan2`` per phase, ``hypot(a1, a2) >= min_mod``.

    ``mf``: the fine modulation ``sqrt(f1**2 + f2**2)`` (the caller's, which it also stores).
    """
    u, err = _coarse_to_px(atan2_2pi(f2, f1), atan2_2pi(c2, c1), k)
    mc = math.sqrt(c1 * c1 + c2 * c2)
    ok = (mf >= k.min_mod) & (mc >= k.min_mod) & (abs(err) <= k.max_err) & (u >= k.lo) & (u <= k.hi)
    return u if ok else as_float(u, np.nan)


@njit(parallel=True, cache=True, fastmath=_FASTMATH, error_model="numpy")
def fast_atan2_kernel(y, x, out):
    """``out = atan2_pi(y, x)`` over flat float64 arrays."""
    n = y.size
    nb = 64 if n >= 65536 else 1
    for b in prange(nb):
        for i in range(b * n // nb, (b + 1) * n // nb):
            out[i] = atan2_pi(y[i], x[i])


def _diff32(a, b):
    """``float32(a - b)`` with the difference taken exactly (integers) or in float64 (floats)."""
    return np.float32(np.float64(a) - np.float64(b))


@overload(_diff32, inline="always")
def _diff32_impl(a, b):
    small = [isinstance(t, types.Integer) and getattr(t, "bitwidth", 64) <= 16 for t in (a, b)]
    if all(small):
        return lambda a, b: np.float32(a) - np.float32(b)  # exact: both and their difference are < 2**24
    return lambda a, b: np.float32(np.float64(a) - np.float64(b))


@njit(cache=True, fastmath=_FASTMATH, error_model="numpy")
def _accumulate(frames, r, first, coef1, coef2, acc1, acc2, W):
    """``acc1 = sum_k coef1[k] I_k`` (and ``acc2``) of row ``r`` over frames ``first + k``, in ``acc1``'s type.

    float32 sums ``coef1[k] (I_k - I_0)`` instead: the least-squares rows for ``B cos`` and
    ``B sin`` sum to zero, so the sums are unchanged in exact arithmetic, but the background
    ``A`` leaves the rounding: the error is ~eps32 times ``|I_k - I_0| <= 2 B``, not times ``A + B``.
    """
    zero = as_float(acc1, 0.0)
    for c in range(W):
        acc1[c] = zero
        acc2[c] = zero
    if is_float32(acc1):
        for k in range(1, coef1.shape[0]):
            k1 = coef1[k]
            k2 = coef2[k]
            for c in range(W):
                v = _diff32(frames[first + k, r, c], frames[first, r, c])
                acc1[c] += k1 * v
                acc2[c] += k2 * v
    else:
        for k in range(coef1.shape[0]):
            k1 = coef1[k]
            k2 = coef2[k]
            for c in range(W):
                v = np.float64(frames[first + k, r, c])
                acc1[c] += k1 * v
                acc2[c] += k2 * v


@njit(parallel=True, cache=True, fastmath=_FASTMATH, error_model="numpy")
def nstep_kernel(frames, fr, nblocks, out):
    """Wrapped phase ``atan2(a2, a1)`` in [0, 2 pi) and modulation ``hypot(a1, a2)`` per pixel.

    ``a1 = sum cos_f[k] I_k = B cos(phi)``, ``a2 = sum sin_f[k] I_k = B sin(phi)`` (``fr``: a
    :class:`Fringes`, whose dtype is the arithmetic; ``out``: a :class:`PhaseOutputs`). float32:
    integer DN are exact (< 2**24), the sums round to ~6e-8 relative, which moves the phase by
    ~6e-8 rad, far below any capture's phase noise (~1e-2 rad).
    """
    H = frames.shape[1]
    W = frames.shape[2]
    phase = out.phase  # output members as locals: stores through a named tuple inside prange are lost
    modulation = out.modulation
    for blk in prange(nblocks):
        acc1 = np.empty(W, fr.cos_f.dtype)
        acc2 = np.empty(W, fr.cos_f.dtype)
        for r in range(blk * H // nblocks, (blk + 1) * H // nblocks):
            _accumulate(frames, r, fr.first_f, fr.cos_f, fr.sin_f, acc1, acc2, W)
            for c in range(W):
                a1 = acc1[c]
                a2 = acc2[c]
                phase[r, c] = atan2_2pi(a2, a1)
                modulation[r, c] = math.sqrt(a1 * a1 + a2 * a2)


@njit(parallel=True, cache=True, fastmath=_FASTMATH, error_model="numpy")
def two_level_kernel(frames, fr, k, nblocks, out):
    """Fine phase unwrapped by a coarse one (a heterodyne beat or a single-period cue), in one pass.

    Frames ``first_f + k`` carry the fine fringes, ``first_c + k`` the second set (``fr``: a
    :class:`Fringes`, whose dtype is the arithmetic; ``k``: :class:`UnwrapConsts` of that
    type; ``out``: :class:`UnwrapOutputs`). float64 follows the NumPy reference's rules
    (:func:`_unwrap_px_reference`: the same mask); float32 the fast ones (:func:`_unwrap_px`:
    the same mask but within float32 rounding of a threshold).
    """
    H = frames.shape[1]
    W = frames.shape[2]
    dt = fr.cos_f.dtype
    coord = out.coord  # output members as locals: stores through a named tuple inside prange are lost
    modulation = out.modulation
    valid = out.valid
    for blk in prange(nblocks):
        f1 = np.empty(W, dt)
        f2 = np.empty(W, dt)
        c1 = np.empty(W, dt)
        c2 = np.empty(W, dt)
        for r in range(blk * H // nblocks, (blk + 1) * H // nblocks):
            _accumulate(frames, r, fr.first_f, fr.cos_f, fr.sin_f, f1, f2, W)
            _accumulate(frames, r, fr.first_c, fr.cos_c, fr.sin_c, c1, c2, W)
            for c in range(W):
                mf = math.sqrt(f1[c] * f1[c] + f2[c] * f2[c])
                if is_float32(f1):
                    u = _unwrap_px(f1[c], f2[c], c1[c], c2[c], k)
                else:
                    u = _unwrap_px_reference(f1[c], f2[c], c1[c], c2[c], mf, k)
                coord[r, c] = u
                modulation[r, c] = mf
                valid[r, c] = u == u
