"""Numba kernels for N-step phase shifting: fast atan2, phase + modulation, two-level temporal unwrapping.

Both kernels run one ``prange`` iteration per block of rows; a row is accumulated
frame by frame into row buffers (contiguous, vectorizable loops), then turned into
phase, modulation (and, for the two-level kernel, the unwrapped projector coordinate
and its mask) in one loop over the columns. Nothing full-size is allocated besides
the outputs. ``fastmath`` is limited to FMA contraction, so NaN tests stay valid.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange, types
from numba.extending import overload

__all__ = [
    "ATAN_COEFFS",
    "atan2_2pi",
    "atan2_2pi32",
    "atan2_2pi_pair",
    "atan2_2pi_pair32",
    "atan2_pi",
    "fast_atan2_kernel",
    "nstep_kernel",
    "nstep_kernel32",
    "two_level_kernel",
    "two_level_kernel32",
    "unwrap_constants32",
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


@njit(cache=True, fastmath=_FASTMATH, inline="always", error_model="numpy")
def _octant_poly(t, swap):
    """``atan(t)`` for ``t`` in [0, 1], reflected to ``pi/2 - atan(t)`` when ``swap`` (float64)."""
    s = t * t
    p = _C7
    p = p * s + _C6
    p = p * s + _C5
    p = p * s + _C4
    p = p * s + _C3
    p = p * s + _C2
    p = p * s + _C1
    p = p * s + _C0
    r = p * t
    return HALF_PI - r if swap else r


@njit(cache=True, fastmath=_FASTMATH, inline="always", error_model="numpy")
def _wrap_2pi(r, y, x):
    """First-octant angle ``r`` of ``(x, y)`` to [0, 2 pi) by the signs; NaN unless both are finite."""
    r = PI - r if x < 0.0 else r
    r = TWO_PI - r if y < 0.0 else r
    r = r - TWO_PI if r >= TWO_PI else r
    return r + ((x - x) + (y - y))  # branch-free NaN propagation keeps the loops vectorized


@njit(cache=True, fastmath=_FASTMATH, inline="always", error_model="numpy")
def _atan_first_octant(y, x):
    """``(atan2(|y|, |x|) folded, flags)``: angle in [0, pi/2] before the quadrant signs."""
    ax = abs(x)
    ay = abs(y)
    swap = ay > ax
    mx = ay if swap else ax
    mn = ax if swap else ay
    return _octant_poly(mn / (mx if mx > 0.0 else 1.0), swap)


@njit(cache=True, fastmath=_FASTMATH, error_model="numpy")
def atan2_pi(y, x):
    """Polynomial ``atan2(y, x)`` in (-pi, pi] (rad); NaN if either is not finite."""
    r = _atan_first_octant(y, x)
    r = PI - r if x < 0.0 else r
    r = -r if y < 0.0 else r
    return r + ((x - x) + (y - y))  # NaN unless both are finite (branch-free, keeps the loop vectorized)


@njit(cache=True, fastmath=_FASTMATH, error_model="numpy")
def atan2_2pi(y, x):
    """Polynomial ``atan2(y, x)`` wrapped into [0, 2 pi) (rad); NaN if either is not finite."""
    return _wrap_2pi(_atan_first_octant(y, x), y, x)


@njit(cache=True, fastmath=_FASTMATH, inline="always", error_model="numpy")
def atan2_2pi_pair(y1, x1, y2, x2):
    """``(atan2_2pi(y1, x1), atan2_2pi(y2, x2))`` with one division for both (the phase kernels' polynomial).

    ``t_i = min_i / max_i`` is computed as ``min_1 max_2 / (max_1 max_2)``: 2 more roundings
    (< 1e-15 rad), one division fewer. Inputs must be far below 1e150 (DN sums are).
    """
    ax1 = abs(x1)
    ay1 = abs(y1)
    swap1 = ay1 > ax1
    mx1 = ay1 if swap1 else ax1
    mn1 = ax1 if swap1 else ay1
    mx1 = mx1 if mx1 > 0.0 else 1.0
    ax2 = abs(x2)
    ay2 = abs(y2)
    swap2 = ay2 > ax2
    mx2 = ay2 if swap2 else ax2
    mn2 = ax2 if swap2 else ay2
    mx2 = mx2 if mx2 > 0.0 else 1.0
    inv = 1.0 / (mx1 * mx2)
    r1 = _octant_poly(mn1 * mx2 * inv, swap1)
    r2 = _octant_poly(mn2 * mx1 * inv, swap2)
    return _wrap_2pi(r1, y1, x1), _wrap_2pi(r2, y2, x2)


@njit(cache=True, fastmath=_FASTMATH, inline="always", error_model="numpy")
def _unwrap_px(f1, f2, c1, c2, to_f, to_c, pitch_f, inv_pf, heterodyne, min_mod2, max_err, hi):
    """Projector coordinate from the phase sums of both sets, NaN where rejected (``two_level_kernel``'s rules)."""
    phf, phc = atan2_2pi_pair(f2, f1, c2, c1)
    beat = phf - phc
    beat = beat + TWO_PI if beat < 0.0 else beat
    phc = beat if heterodyne else phc  # a select, not a branch: the loop stays vectorized
    uc = phc * to_c
    uf = phf * to_f
    u = uf + math.floor((uc - uf) * inv_pf + 0.5) * pitch_f
    err = (uc - u) * inv_pf
    mf = f1 * f1 + f2 * f2
    mc = c1 * c1 + c2 * c2
    ok = (mf >= min_mod2) & (mc >= min_mod2) & (abs(err) <= max_err) & (u >= -0.5) & (u <= hi)
    return u if ok else np.nan


@njit(parallel=True, cache=True, fastmath=_FASTMATH, error_model="numpy")
def fast_atan2_kernel(y, x, out):
    """``out = atan2_pi(y, x)`` over flat float64 arrays."""
    n = y.size
    nb = 64 if n >= 65536 else 1
    for b in prange(nb):
        for i in range(b * n // nb, (b + 1) * n // nb):
            out[i] = atan2_pi(y[i], x[i])


@njit(cache=True, fastmath=_FASTMATH, error_model="numpy")
def _accumulate(frames, r, first, coef1, coef2, acc1, acc2, W):
    """``acc1 = sum_k coef1[k] * frames[first + k, r]`` (and acc2), float64."""
    for c in range(W):
        acc1[c] = 0.0
        acc2[c] = 0.0
    for k in range(coef1.shape[0]):
        k1 = coef1[k]
        k2 = coef2[k]
        for c in range(W):
            v = np.float64(frames[first + k, r, c])
            acc1[c] += k1 * v
            acc2[c] += k2 * v


@njit(parallel=True, cache=True, fastmath=_FASTMATH, error_model="numpy")
def nstep_kernel(frames, coef1, coef2, nblocks, phase_out, mod_out):
    """Wrapped phase ``atan2(a2, a1)`` in [0, 2 pi) and modulation ``hypot(a1, a2)`` per pixel.

    ``a1 = sum coef1[k] I_k = B cos(phi)``, ``a2 = sum coef2[k] I_k = B sin(phi)``.
    """
    H = frames.shape[1]
    W = frames.shape[2]
    for blk in prange(nblocks):
        acc1 = np.empty(W, np.float64)
        acc2 = np.empty(W, np.float64)
        for r in range(blk * H // nblocks, (blk + 1) * H // nblocks):
            _accumulate(frames, r, 0, coef1, coef2, acc1, acc2, W)
            for c in range(W):
                a1 = acc1[c]
                a2 = acc2[c]
                phase_out[r, c] = atan2_2pi(a2, a1)
                mod_out[r, c] = math.sqrt(a1 * a1 + a2 * a2)


@njit(parallel=True, cache=True, fastmath=_FASTMATH, error_model="numpy")
def two_level_kernel(
    frames, coef1_f, coef2_f, coef1_c, coef2_c, pitch_f, pitch_c, heterodyne, min_mod, max_err, extent, nblocks,
    coord_out, mod_out, valid_out,
):  # fmt: skip
    """Fine phase unwrapped by a coarse one (a heterodyne beat or a single-period cue), in one pass.

    Frames ``[0, Nf)`` carry the fine fringes (pitch ``pitch_f`` px), ``[Nf, Nf + Nc)``
    the second set. ``heterodyne``: the coarse phase is ``phi_f - phi_2`` with the beat
    pitch ``pitch_c``; else it is ``phi_2`` itself (pitch ``pitch_c``).
    """
    H = frames.shape[1]
    W = frames.shape[2]
    nf = coef1_f.shape[0]
    to_f = pitch_f / TWO_PI
    to_c = pitch_c / TWO_PI
    inv_pf = 1.0 / pitch_f
    hi = extent - 0.5
    for blk in prange(nblocks):
        f1 = np.empty(W, np.float64)
        f2 = np.empty(W, np.float64)
        c1 = np.empty(W, np.float64)
        c2 = np.empty(W, np.float64)
        for r in range(blk * H // nblocks, (blk + 1) * H // nblocks):
            _accumulate(frames, r, 0, coef1_f, coef2_f, f1, f2, W)
            _accumulate(frames, r, nf, coef1_c, coef2_c, c1, c2, W)
            for c in range(W):
                phf = atan2_2pi(f2[c], f1[c])
                phc = atan2_2pi(c2[c], c1[c])
                if heterodyne:
                    beat = phf - phc
                    phc = beat + TWO_PI if beat < 0.0 else beat
                uc = phc * to_c
                uf = phf * to_f
                u = uf + math.floor((uc - uf) * inv_pf + 0.5) * pitch_f
                err = (uc - u) * inv_pf
                mf = math.sqrt(f1[c] * f1[c] + f2[c] * f2[c])
                mc = math.sqrt(c1[c] * c1[c] + c2[c] * c2[c])
                ok = (mf >= min_mod) & (mc >= min_mod) & (abs(err) <= max_err) & (u >= -0.5) & (u <= hi)
                coord_out[r, c] = u if ok else np.nan
                mod_out[r, c] = mf
                valid_out[r, c] = ok


# ---------------------------------------------------------------------------------------------------------------
# float32 arithmetic (8 lanes per AVX2 vector instead of 4): the real-time path
# ---------------------------------------------------------------------------------------------------------------

_F = np.float32
_D0, _D1, _D2, _D3, _D4, _D5, _D6, _D7 = (_F(c) for c in ATAN_COEFFS)
_ZERO = _F(0.0)
_ONE = _F(1.0)
_HALF = _F(0.5)
_PI32 = _F(PI)
_HALF_PI32 = _F(HALF_PI)
_TWO_PI32 = _F(TWO_PI)
_NAN32 = _F(np.nan)


@njit(cache=True, fastmath=_FASTMATH, inline="always", error_model="numpy")
def _octant_poly32(t, swap):
    """float32 :func:`_octant_poly` (every operand float32)."""
    s = t * t
    p = _D7
    p = p * s + _D6
    p = p * s + _D5
    p = p * s + _D4
    p = p * s + _D3
    p = p * s + _D2
    p = p * s + _D1
    p = p * s + _D0
    r = p * t
    return _HALF_PI32 - r if swap else r


@njit(cache=True, fastmath=_FASTMATH, inline="always", error_model="numpy")
def _wrap_2pi32(r, y, x):
    """float32 :func:`_wrap_2pi`."""
    r = _PI32 - r if x < _ZERO else r
    r = _TWO_PI32 - r if y < _ZERO else r
    r = r - _TWO_PI32 if r >= _TWO_PI32 else r
    return r + ((x - x) + (y - y))


@njit(cache=True, fastmath=_FASTMATH, inline="always", error_model="numpy")
def atan2_2pi32(y, x):
    """float32 :func:`atan2_2pi`: the polynomial's 4e-8 rad plus float32 rounding (a few ulp of 2 pi, 4.8e-7 rad)."""
    ax = abs(x)
    ay = abs(y)
    swap = ay > ax
    mx = ay if swap else ax
    mn = ax if swap else ay
    return _wrap_2pi32(_octant_poly32(mn / (mx if mx > _ZERO else _ONE), swap), y, x)


@njit(cache=True, fastmath=_FASTMATH, inline="always", error_model="numpy")
def atan2_2pi_pair32(y1, x1, y2, x2):
    """float32 :func:`atan2_2pi_pair`: error <= ~3e-7 rad (the polynomial's 4e-8 plus float32 rounding)."""
    ax1 = abs(x1)
    ay1 = abs(y1)
    swap1 = ay1 > ax1
    mx1 = ay1 if swap1 else ax1
    mn1 = ax1 if swap1 else ay1
    mx1 = mx1 if mx1 > _ZERO else _ONE
    ax2 = abs(x2)
    ay2 = abs(y2)
    swap2 = ay2 > ax2
    mx2 = ay2 if swap2 else ax2
    mn2 = ax2 if swap2 else ay2
    mx2 = mx2 if mx2 > _ZERO else _ONE
    inv = _ONE / (mx1 * mx2)
    r1 = _octant_poly32(mn1 * mx2 * inv, swap1)
    r2 = _octant_poly32(mn2 * mx1 * inv, swap2)
    return _wrap_2pi32(r1, y1, x1), _wrap_2pi32(r2, y2, x2)


@njit(cache=True, fastmath=_FASTMATH, inline="always", error_model="numpy")
def _unwrap_px32(f1, f2, c1, c2, to_f, to_c, pitch_f, inv_pf, heterodyne, min_mod2, max_err, lo, hi):
    """float32 :func:`_unwrap_px` (every operand float32)."""
    phf, phc = atan2_2pi_pair32(f2, f1, c2, c1)
    beat = phf - phc
    beat = beat + _TWO_PI32 if beat < _ZERO else beat
    phc = beat if heterodyne else phc
    uc = phc * to_c
    uf = phf * to_f
    u = uf + np.floor((uc - uf) * inv_pf + _HALF) * pitch_f
    err = (uc - u) * inv_pf
    mf = f1 * f1 + f2 * f2
    mc = c1 * c1 + c2 * c2
    ok = (mf >= min_mod2) & (mc >= min_mod2) & (abs(err) <= max_err) & (u >= lo) & (u <= hi)
    return u if ok else _NAN32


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
def _accumulate32(frames, r, first, coef1, coef2, acc1, acc2, W):
    """float32 ``acc1 = sum_k coef1[k] (I_k - I_0)`` (and acc2) over frames ``first + k``.

    The least-squares rows for ``B cos`` and ``B sin`` sum to zero, so subtracting the
    first frame leaves the sums unchanged in exact arithmetic; in float32 it takes the
    background ``A`` out of the rounding: the error is ~eps32 times ``|I_k - I_0| <= 2 B``,
    not times ``A + B``.
    """
    for c in range(W):
        acc1[c] = _ZERO
        acc2[c] = _ZERO
    for k in range(1, coef1.shape[0]):
        k1 = coef1[k]
        k2 = coef2[k]
        for c in range(W):
            v = _diff32(frames[first + k, r, c], frames[first, r, c])
            acc1[c] += k1 * v
            acc2[c] += k2 * v


@njit(parallel=True, cache=True, fastmath=_FASTMATH, error_model="numpy")
def nstep_kernel32(frames, coef1, coef2, nblocks, phase_out, mod_out):
    """:func:`nstep_kernel` in float32 arithmetic (``coef1``, ``coef2`` float32; outputs float32).

    Integer DN are exact in float32 (< 2**24); the sums round to ~6e-8 relative, which moves
    the phase by ~6e-8 rad, far below any capture's phase noise (~1e-2 rad).
    """
    H = frames.shape[1]
    W = frames.shape[2]
    for blk in prange(nblocks):
        acc1 = np.empty(W, np.float32)
        acc2 = np.empty(W, np.float32)
        for r in range(blk * H // nblocks, (blk + 1) * H // nblocks):
            _accumulate32(frames, r, 0, coef1, coef2, acc1, acc2, W)
            for c in range(W):
                a1 = acc1[c]
                a2 = acc2[c]
                phase_out[r, c] = atan2_2pi32(a2, a1)
                mod_out[r, c] = math.sqrt(a1 * a1 + a2 * a2)


@njit(cache=True, error_model="numpy")
def unwrap_constants32(pitch_f, pitch_c, extent, min_mod2, max_err):
    """The float32 operands of :func:`_unwrap_px32` after ``(f1, f2, c1, c2)``, from the float64 parameters.

    ``(to_f, to_c, pitch_f, 1 / pitch_f, lo, hi, min_mod2, max_err)``: phase-to-pixel factors
    of both sets, the fine pitch and its inverse, the projector's coordinate range
    ``[-0.5, extent - 0.5]``, the squared-modulation threshold and the 0.25-period test.
    """
    return (
        _F(pitch_f / TWO_PI),
        _F(pitch_c / TWO_PI),
        _F(pitch_f),
        _F(1.0 / pitch_f),
        _F(-0.5),
        _F(extent - 0.5),
        _F(min_mod2),
        _F(max_err),
    )


@njit(parallel=True, cache=True, fastmath=_FASTMATH, error_model="numpy")
def two_level_kernel32(
    frames, coef1_f, coef2_f, coef1_c, coef2_c, pitch_f, pitch_c, heterodyne, min_mod2, max_err, extent, nblocks,
    coord_out, mod_out, valid_out,
):  # fmt: skip
    """:func:`two_level_kernel` in float32 arithmetic (float32 outputs), by :func:`_unwrap_px32`.

    The modulation test compares squared modulations with ``min_mod2`` (``min_modulation_dn ** 2``,
    -1 for a threshold <= 0); the mask equals the float64 kernel's except within float32
    rounding of a threshold (the period choice, the 0.25-period test, the modulation, the edges).
    """
    H = frames.shape[1]
    W = frames.shape[2]
    nf = coef1_f.shape[0]
    to_f, to_c, pf, inv_pf, lo, hi, mm2, me = unwrap_constants32(pitch_f, pitch_c, extent, min_mod2, max_err)
    cf1 = coef1_f.astype(np.float32)
    cf2 = coef2_f.astype(np.float32)
    cc1 = coef1_c.astype(np.float32)
    cc2 = coef2_c.astype(np.float32)
    for blk in prange(nblocks):
        f1 = np.empty(W, np.float32)
        f2 = np.empty(W, np.float32)
        c1 = np.empty(W, np.float32)
        c2 = np.empty(W, np.float32)
        for r in range(blk * H // nblocks, (blk + 1) * H // nblocks):
            _accumulate32(frames, r, 0, cf1, cf2, f1, f2, W)
            _accumulate32(frames, r, nf, cc1, cc2, c1, c2, W)
            for c in range(W):
                u = _unwrap_px32(f1[c], f2[c], c1[c], c2[c], to_f, to_c, pf, inv_pf, heterodyne, mm2, me, lo, hi)
                coord_out[r, c] = u
                mod_out[r, c] = math.sqrt(f1[c] * f1[c] + f2[c] * f2[c])
                valid_out[r, c] = u == u
