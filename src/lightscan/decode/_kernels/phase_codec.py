"""Numba kernels behind the phase codecs' default decode: phases, unwrapping and every mask, compiled.

:func:`phase_axis_kernel` decodes one axis of a phase codec per pixel: the wrapped
phase, background and modulation of each fringe (the closed 3- and 4-step forms or
least squares, exactly as :func:`lightscan.decode.phase.wrapped_phase` picks them), the
modulation / saturation / finite masks, the temporal unwrapping (single period, phase
cue, heterodyne beat hierarchy of any depth, Gray code with a complementary bit), the
projector coordinate, its range check and the noise model's ``uncertainty_px``.
:func:`neighbour_masks_kernel` then applies the jump, spill and support masks in three
row-parallel passes. The arithmetic is float64 and follows the NumPy reference
operation for operation but in two places: ``atan2`` is the polynomial of
:mod:`lightscan.decode._kernels.phase` (within 5e-8 rad), and the modulation thresholds
are compared squared (``s**2 + c**2 >= (k min_mod)**2``: the same mask but at ties
within rounding).

Speed: one ``prange`` iteration per block of rows, and every loop over the columns is
written to vectorize (inlined helpers, selects instead of branches, no ``np.mod`` or
``math.floor`` inside them, the spill window's maxima on int32 bits); per fringe one
loop computes phase, modulation and pixel mask together.

The arguments come in bundles (numba named tuples), built by
:mod:`lightscan.decode.kernels` from a :class:`~lightscan.decode.phase_plan.PhaseDecodePlan`:

- :class:`Levels`: the fringes of the axis (frame indices, least-squares rows, formula);
- :class:`Unwrap`: the unwrapping method and its constants;
- :class:`PixelMasks`: the per-pixel thresholds and the coordinate conversion;
- :class:`Noise`: the noise model of ``uncertainty_px``;
- :class:`Neighbours`: the jump / spill / support settings.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit, prange

from lightscan.decode._kernels.phase import PI, TWO_PI, _atan_first_octant

__all__ = [
    "FORMULA_FOUR_STEP",
    "FORMULA_LSQ",
    "FORMULA_THREE_STEP",
    "UNWRAP_CODES",
    "Levels",
    "Neighbours",
    "Noise",
    "PixelMasks",
    "Unwrap",
    "invalidate_kernel",
    "neighbour_masks_kernel",
    "phase_axis_kernel",
]

_FASTMATH = {"contract"}
HALF_PI = 0.5 * math.pi
SQRT3 = math.sqrt(3.0)
THIRD = 1.0 / 3.0

FORMULA_LSQ = 0
FORMULA_THREE_STEP = 3
FORMULA_FOUR_STEP = 4
_SPATIAL, _SINGLE, _CUE, _HETERODYNE, _GRAY = 0, 1, 2, 3, 4
#: Kernel code of each unwrapping method of :data:`lightscan.decode.phase_plan.PHASE_UNWRAP_METHODS`.
UNWRAP_CODES = {"spatial": _SPATIAL, "single_period": _SINGLE, "cue": _CUE, "heterodyne": _HETERODYNE, "gray": _GRAY}

#: The fringes of one axis. ``idx (L, N) int64`` frame of step k of level l (-1 padded),
#: ``nsteps (L,)``, ``formula (L,)`` (``FORMULA_*``), ``op (L, 3, N) float64`` the least-squares
#: rows (A, B cos, B sin), ``start (L,)`` / ``direction (L,)`` of the closed forms (rad, +-1).
Levels = namedtuple("Levels", ["idx", "nsteps", "formula", "op", "start", "direction"])
#: ``method`` (``UNWRAP_CODES``), ``start`` (rad) of the one-period phase, ``ratio`` = cue pitch / fine
#: pitch, ``beat_pitch (L,)`` signed first beat pitch per hierarchy level (px), ``gray_idx (B,)`` Gray bit
#: frames (MSB first), ``gray_max`` largest valid code, ``max_err`` (periods).
Unwrap = namedtuple("Unwrap", ["method", "start", "ratio", "beat_pitch", "gray_idx", "gray_max", "max_err"])
#: ``min_mod2`` (DN**2) the squared threshold on ``a1**2 + a2**2`` (least squares), ``min_mod2_three`` /
#: ``min_mod2_four`` on ``s**2 + c**2`` of the closed forms (``(3 min_mod)**2``, ``(2 min_mod)**2``; -1 for
#: ``min_mod <= 0``), ``sat`` (DN; +inf: no saturation level), ``float_frames`` (check Gray frames are finite),
#: ``pitch`` (px), ``origin`` (px), ``lo`` / ``hi`` the coordinate range (px).
PixelMasks = namedtuple(
    "PixelMasks",
    ["min_mod2", "min_mod2_three", "min_mod2_four", "sat", "float_frames", "pitch", "origin", "lo", "hi"],
)
#: ``var0 = read**2 + step**2 / 12`` (DN**2), ``inv_gain`` (DN/e-, 0: no shot noise), the phase
#: covariance ``c11, c22, c12`` of the finest fringe's shifts and ``isotropic`` (c11 == c22, c12 == 0).
Noise = namedtuple("Noise", ["var0", "inv_gain", "c11", "c22", "c12", "isotropic"])
#: ``jump_on``, ``limit`` (px), ``spill_on``, ``ratio`` (float32), ``half`` (window half side, px), ``min_support``.
Neighbours = namedtuple("Neighbours", ["jump_on", "limit", "spill_on", "ratio", "half", "min_support"])


@njit(cache=True, fastmath=_FASTMATH, inline="always", error_model="numpy")
def _wrap(p):
    """``wrap_phase``: into [0, 2 pi), NaN stays NaN; bit for bit ``np.mod`` (exact steps) for |p| < 4 pi."""
    if -2.0 * TWO_PI <= p < 2.0 * TWO_PI:
        r = p + TWO_PI if p < 0.0 else p
        r = r + TWO_PI if r < 0.0 else r
        r = r - TWO_PI if r >= TWO_PI else r
        return r - TWO_PI if r >= TWO_PI else r
    out = np.mod(p, TWO_PI)
    return out - TWO_PI if out >= TWO_PI else out


@njit(cache=True, fastmath=_FASTMATH, inline="always", error_model="numpy")
def _wrap_closed(start, direction, psi):
    """``wrap_phase(start + direction * psi)`` for ``psi`` in [-pi, pi] and ``|start| <= 2 pi`` (the closed forms)."""
    return _wrap_small(start + direction * psi)


@njit(cache=True, fastmath=_FASTMATH, inline="always", error_model="numpy")
def _atan2(y, x):
    """:func:`~lightscan.decode._kernels.phase.atan2_pi` inlined into the column loops (they stay vectorized)."""
    r = _atan_first_octant(y, x)
    r = PI - r if x < 0.0 else r
    r = -r if y < 0.0 else r
    return r + ((x - x) + (y - y))


@njit(cache=True, fastmath=_FASTMATH, inline="always", error_model="numpy")
def _pixel_ok(ok, phase, mod2, min_mod2, fmax, sat):
    """``ok`` and finite phase, ``sqrt(mod2) >= min_mod`` (compared squared) and the brightest frame below ``sat``."""
    return ok & (phase - phase == 0.0) & (mod2 >= min_mod2) & ~(fmax >= sat)


@njit(cache=True, fastmath=_FASTMATH, inline="always", error_model="numpy")
def _four_step(f0, f1, f2, f3, start, direction):
    """Wrapped phase of the closed 4-step form and ``s**2 + c**2`` (= 4 B**2)."""
    s = f1 - f3
    co = f0 - f2
    return _wrap_small(start + direction * _atan2(s, co)), s * s + co * co


@njit(cache=True, fastmath=_FASTMATH, inline="always", error_model="numpy")
def _three_step(f0, f1, f2, start, direction):
    """Wrapped phase of the closed 3-step form and ``s**2 + c**2`` (= 9 B**2)."""
    s = SQRT3 * (f1 - f2)
    co = 2.0 * f0 - f1 - f2
    return _wrap_small(start + direction * _atan2(s, co)), s * s + co * co


@njit(cache=True, fastmath=_FASTMATH, error_model="numpy")
def _level_row(frames, lv, lvl, r, W, pm, finest, phase, mod, bg, a1, a2, ok):
    """Row ``r`` of fringe ``lvl``: ``phase``, ``mod`` (B) and ``bg`` (A) as ``wrapped_phase`` computes them, ``ok &=`` its mask.

    One loop over the columns per formula (least squares: one per frame, then one): the phase
    (polynomial atan2), the modulation and the pixel mask (finite phase, ``B >= min_mod`` compared
    squared, no frame at or above ``sat``; ``sat`` is +inf without a saturation level). ``mod`` and
    ``bg`` only of the ``finest`` fringe with a closed form (the others need neither). ``a1``, ``a2``
    are scratch rows (least squares).
    """
    formula = lv.formula[lvl]
    idx = lv.idx
    start = lv.start[lvl]
    direction = lv.direction[lvl]
    sat = pm.sat
    if formula == FORMULA_FOUR_STEP:
        mm2 = pm.min_mod2_four
        r0 = frames[idx[lvl, 0], r]
        r1 = frames[idx[lvl, 1], r]
        r2 = frames[idx[lvl, 2], r]
        r3 = frames[idx[lvl, 3], r]
        if finest:
            for c in range(W):
                f0, f1, f2, f3 = np.float64(r0[c]), np.float64(r1[c]), np.float64(r2[c]), np.float64(r3[c])
                p, m2 = _four_step(f0, f1, f2, f3, start, direction)
                phase[c] = p
                mod[c] = 0.5 * math.sqrt(m2)
                bg[c] = 0.25 * (f0 + f1 + f2 + f3)
                ok[c] = _pixel_ok(ok[c], p, m2, mm2, max(max(f0, f1), max(f2, f3)), sat)
        else:  # a coarser fringe: its phase and mask only
            for c in range(W):
                f0, f1, f2, f3 = np.float64(r0[c]), np.float64(r1[c]), np.float64(r2[c]), np.float64(r3[c])
                p, m2 = _four_step(f0, f1, f2, f3, start, direction)
                phase[c] = p
                ok[c] = _pixel_ok(ok[c], p, m2, mm2, max(max(f0, f1), max(f2, f3)), sat)
    elif formula == FORMULA_THREE_STEP:
        mm2 = pm.min_mod2_three
        r0 = frames[idx[lvl, 0], r]
        r1 = frames[idx[lvl, 1], r]
        r2 = frames[idx[lvl, 2], r]
        if finest:
            for c in range(W):
                f0, f1, f2 = np.float64(r0[c]), np.float64(r1[c]), np.float64(r2[c])
                p, m2 = _three_step(f0, f1, f2, start, direction)
                phase[c] = p
                mod[c] = math.sqrt(m2) * THIRD
                bg[c] = (f0 + f1 + f2) / 3.0
                ok[c] = _pixel_ok(ok[c], p, m2, mm2, max(max(f0, f1), f2), sat)
        else:
            for c in range(W):
                f0, f1, f2 = np.float64(r0[c]), np.float64(r1[c]), np.float64(r2[c])
                p, m2 = _three_step(f0, f1, f2, start, direction)
                phase[c] = p
                ok[c] = _pixel_ok(ok[c], p, m2, mm2, max(max(f0, f1), f2), sat)
    else:
        mm2 = pm.min_mod2
        o0 = lv.op[lvl, 0, 0]
        o1 = lv.op[lvl, 1, 0]
        o2 = lv.op[lvl, 2, 0]
        row = frames[idx[lvl, 0], r]
        for c in range(W):
            f = np.float64(row[c])
            bg[c] = o0 * f
            a1[c] = o1 * f
            a2[c] = o2 * f
            mod[c] = f  # the brightest frame so far
        for k in range(1, lv.nsteps[lvl]):
            o0 = lv.op[lvl, 0, k]
            o1 = lv.op[lvl, 1, k]
            o2 = lv.op[lvl, 2, k]
            row = frames[idx[lvl, k], r]
            for c in range(W):
                f = np.float64(row[c])
                bg[c] += o0 * f
                a1[c] += o1 * f
                a2[c] += o2 * f
                mod[c] = max(mod[c], f)
        for c in range(W):
            x = a1[c]
            y = a2[c]
            m2 = x * x + y * y
            p = _wrap_small(_atan2(y, x))
            phase[c] = p
            ok[c] = _pixel_ok(ok[c], p, m2, mm2, mod[c], sat)
            mod[c] = math.sqrt(m2)


INV_TWO_PI = 1.0 / TWO_PI


@njit(cache=True, fastmath=_FASTMATH, inline="always", error_model="numpy")
def _wrap_small(p):
    """``wrap_phase`` for ``|p| < 4 pi`` (every phase difference here): the exact steps of ``np.mod``."""
    r = p + TWO_PI if p < 0.0 else p
    r = r + TWO_PI if r < 0.0 else r
    r = r - TWO_PI if r >= TWO_PI else r
    return r - TWO_PI if r >= TWO_PI else r


@njit(cache=True, fastmath=_FASTMATH, inline="always", error_model="numpy")
def _wrap_start(p, start, small):
    """``wrap_phase(p - start) + start`` for a phase ``p`` in [0, 2 pi); ``small``: ``|start| <= 2 pi``."""
    return (_wrap_small(p - start) if small else _wrap(p - start)) + start


@njit(cache=True, fastmath=_FASTMATH, inline="always", error_model="numpy")
def _reference_step(phi, reference, max_err):
    """``unwrap_with_reference`` for one pixel: ``phi + 2 pi k`` or NaN where the levels disagree.

    ``k = floor(x + 1/2)`` instead of ``rint(x)``: they differ only at ``|x - k| = 1/2``, which the
    ``max_err <= 1/2`` test rejects with either (NaN propagates: every comparison is False).
    """
    x = (reference - phi) * INV_TWO_PI
    k = np.floor(x + 0.5)  # np.floor and a named test: the loops vectorize (math.floor's do not)
    good = abs(x - k) <= max_err
    return phi + TWO_PI * k if good else np.nan


@njit(cache=True, fastmath=_FASTMATH, error_model="numpy")
def _unwrap_row(frames, uw, pm, r, W, phases, bg, work, tri, code, bit, finite, absolute):
    """Row ``r``'s absolute phase of the finest fringe (rad), NaN where the unwrapping rejects it.

    ``work``, ``tri (L, W)``, ``code``, ``bit (W,) int64`` and ``finite (W,) bool`` are scratch.
    Methods as ``lightscan.decode.unwrap``: single period, cue, heterodyne (the beat hierarchy
    built row by row, then unwrapped top-down), Gray code with a complementary bit.
    """
    method = uw.method
    start = uw.start
    small = abs(start) <= TWO_PI
    n_lv = phases.shape[0]
    if method == _SINGLE:
        if small:
            for c in range(W):
                absolute[c] = _wrap_start(phases[0, c], start, True)
        else:
            for c in range(W):
                absolute[c] = _wrap_start(phases[0, c], start, False)
    elif method == _CUE:
        ratio = uw.ratio
        me = uw.max_err
        if small:
            for c in range(W):
                absolute[c] = _reference_step(phases[0, c], _wrap_start(phases[1, c], start, True) * ratio, me)
        else:
            for c in range(W):
                absolute[c] = _reference_step(phases[0, c], _wrap_start(phases[1, c], start, False) * ratio, me)
    elif method == _HETERODYNE:
        me = uw.max_err
        _beats(phases, work, tri, W)
        top_pitch = uw.beat_pitch[n_lv - 1]
        if top_pitch < 0:  # the top beat runs the other way: wrap(-beat), in [0, 2 pi) like the beat
            for c in range(W):
                work[n_lv - 1, c] = _wrap_small(-work[n_lv - 1, c])
        if small:
            for c in range(W):
                absolute[c] = _wrap_start(work[n_lv - 1, c], start, True)
        else:
            for c in range(W):
                absolute[c] = _wrap_start(work[n_lv - 1, c], start, False)
        abs_pitch = abs(top_pitch)
        for lvl in range(n_lv - 2, -1, -1):
            pitch = uw.beat_pitch[lvl]
            scale = abs_pitch / abs(pitch)
            if pitch < 0:
                for c in range(W):
                    absolute[c] = _reference_step(_wrap_small(-work[lvl, c]), absolute[c] * scale, me)
            else:
                for c in range(W):
                    absolute[c] = _reference_step(work[lvl, c], absolute[c] * scale, me)
            abs_pitch = abs(pitch)
    else:  # _GRAY
        for c in range(W):
            code[c] = 0
            bit[c] = 0
            finite[c] = True
        for b in range(uw.gray_idx.shape[0]):
            row = frames[uw.gray_idx[b], r]
            for c in range(W):
                f = row[c]
                if pm.float_frames:
                    finite[c] = finite[c] & (f - f == 0)
                bit[c] ^= 1 if f > bg[c] else 0
                code[c] = (code[c] << 1) | bit[c]
        gmax = uw.gray_max
        for c in range(W):
            phi = phases[0, c]
            k = code[c] >> 1
            k2 = (code[c] + 1) >> 1
            order = k2 if phi < HALF_PI else (k if phi < 3.0 * HALF_PI else k2 - 1)
            d = k2 - k
            good = finite[c] & (code[c] <= gmax) & ((d == 0) | (d == 1))
            absolute[c] = phi + TWO_PI * order if good else np.nan


@njit(cache=True, fastmath=_FASTMATH, error_model="numpy")
def _beats(phases, work, tri, W):
    """``work[l]`` = the first beat phase of hierarchy level ``l`` (``heterodyne_unwrap``'s ``level_phases[l][0]``).

    Level ``l`` element ``j`` is ``wrap(level(l-1)[j] - level(l-1)[j+1])``; the triangle is
    computed in place in ``tri`` (the rows of level ``l`` overwrite level ``l-1``'s from the
    front), the first beat of each level is kept in ``work[l]``. Two and three levels in one loop.
    """
    n_lv = phases.shape[0]
    if n_lv == 2:
        for c in range(W):
            work[0, c] = phases[0, c]
            work[1, c] = _wrap_small(phases[0, c] - phases[1, c])
        return
    if n_lv == 3:
        for c in range(W):
            p0 = phases[0, c]
            b01 = _wrap_small(p0 - phases[1, c])
            b12 = _wrap_small(phases[1, c] - phases[2, c])
            work[0, c] = p0
            work[1, c] = b01
            work[2, c] = _wrap_small(b01 - b12)
        return
    for lvl in range(n_lv):
        for c in range(W):
            tri[lvl, c] = phases[lvl, c]
    for c in range(W):
        work[0, c] = phases[0, c]
    for lvl in range(1, n_lv):
        for j in range(n_lv - lvl):
            for c in range(W):
                tri[j, c] = _wrap_small(tri[j, c] - tri[j + 1, c])
        for c in range(W):
            work[lvl, c] = tri[0, c]


@njit(parallel=True, cache=True, fastmath=_FASTMATH, error_model="numpy")
def phase_axis_kernel(frames, lv, uw, pm, noise, nblocks, coord_out, ok_out, mod_out, sigma_out):
    """Decode one axis: ``coord_out`` (px; the wrapped phase in rad for ``spatial``), its mask, B and sigma.

    Per row: each fringe's phase, modulation and pixel mask in one loop over the columns
    (:func:`_level_row`), the unwrapping (one loop per hierarchy level), then the coordinate,
    its range, B and the uncertainty in one loop. Row buffers are allocated once per block.

    Parameters
    ----------
    frames : (T, H, W) uint8, uint16, float32 or float64
    lv, uw, pm, noise : Levels, Unwrap, PixelMasks, Noise
    nblocks : int
        Row blocks of the ``prange`` loop.
    coord_out : (H, W) float64
        Projector coordinate ``origin + pitch * Phi / 2 pi`` wherever the unwrapping gave one
        (NaN elsewhere); for ``spatial`` the finest fringe's wrapped phase (rad).
    ok_out : (H, W) bool
        Per-pixel mask: every fringe finite, modulated and unsaturated, the levels agree, the
        coordinate on the projector (not for ``spatial``).
    mod_out : (H, W) float32
        Modulation B of the finest fringe (DN).
    sigma_out : (H, W) float32
        ``pitch / 2 pi * factor(shifts, phi) * sigma_I(A) / B`` (px).
    """
    H = frames.shape[1]
    W = frames.shape[2]
    n_lv = lv.nsteps.shape[0]
    spatial = uw.method == _SPATIAL
    to_px = pm.pitch * INV_TWO_PI
    origin = pm.origin
    pitch = pm.pitch
    lo = pm.lo
    hi = pm.hi
    var0 = noise.var0
    inv_gain = noise.inv_gain
    iso_factor = math.sqrt(noise.c11)
    flat = to_px * iso_factor * math.sqrt(var0)
    for blk in prange(nblocks):
        phases = np.empty((n_lv, W), np.float64)
        mods = np.empty((n_lv, W), np.float64)
        work = np.empty((n_lv, W), np.float64)
        tri = np.empty((n_lv, W), np.float64)
        bg = np.empty(W, np.float64)
        bg2 = np.empty(W, np.float64)
        a1 = np.empty(W, np.float64)
        a2 = np.empty(W, np.float64)
        absolute = np.empty(W, np.float64)
        code = np.empty(W, np.int64)
        bit = np.empty(W, np.int64)
        finite = np.empty(W, np.bool_)
        ok = np.empty(W, np.bool_)
        for r in range(blk * H // nblocks, (blk + 1) * H // nblocks):
            ok[:] = True
            for lvl in range(n_lv):
                _level_row(
                    frames, lv, lvl, r, W, pm, lvl == 0, phases[lvl], mods[lvl], bg if lvl == 0 else bg2, a1, a2, ok
                )
            if spatial:
                for c in range(W):
                    absolute[c] = phases[0, c]
            else:
                _unwrap_row(frames, uw, pm, r, W, phases, bg, work, tri, code, bit, finite, absolute)
            crow = coord_out[r]
            okrow = ok_out[r]
            if spatial:
                for c in range(W):
                    crow[c] = absolute[c]
                    okrow[c] = ok[c]
            else:
                for c in range(W):
                    u = origin + pitch * absolute[c] * INV_TWO_PI
                    crow[c] = u
                    okrow[c] = ok[c] & (u >= lo) & (u <= hi)
            mrow = mod_out[r]
            srow = sigma_out[r]
            if noise.isotropic and inv_gain == 0.0:  # no shot noise: sigma_I is a constant
                for c in range(W):
                    m = mods[0, c]
                    mrow[c] = np.float32(m)
                    srow[c] = np.float32(flat / m)
            elif noise.isotropic:
                for c in range(W):
                    m = mods[0, c]
                    mrow[c] = np.float32(m)
                    var = var0 + max(bg[c], 0.0) * inv_gain
                    srow[c] = np.float32(to_px * (iso_factor * math.sqrt(var) / m))
            else:
                for c in range(W):
                    m = mods[0, c]
                    mrow[c] = np.float32(m)
                    p = phases[0, c]
                    s = math.sin(p)
                    co = math.cos(p)
                    factor = math.sqrt(max(co * co * noise.c22 + s * s * noise.c11 - 2.0 * s * co * noise.c12, 0.0))
                    var = var0 + max(bg[c], 0.0) * inv_gain
                    srow[c] = np.float32(to_px * (factor * math.sqrt(var) / m))


@njit(cache=True, fastmath=_FASTMATH, inline="always", error_model="numpy")
def _far(ok, a, x, limit):
    """A valid neighbour ``a`` more than ``limit`` from ``x``."""
    return ok & (abs(a - x) > limit)


@njit(cache=True, fastmath=_FASTMATH, inline="always", error_model="numpy")
def _near(ok, a, x, limit):
    """A valid neighbour ``a`` within ``limit`` of ``x`` (0 or 1)."""
    return 1 if ok & (abs(a - x) <= limit) else 0


@njit(cache=True, fastmath=_FASTMATH, inline="always", error_model="numpy")
def _jump_pixel(cr, cu, cd, okr, oku, okd, c, cl, cn, limit, support, min_support):
    """One pixel of :func:`_jump_row` (columns ``cl`` / ``cn`` left and right; the pixel itself at the border)."""
    x = cr[c]
    if support:
        n = (
            _near(okr[cl] & (cl != c), cr[cl], x, limit)
            + _near(okr[cn] & (cn != c), cr[cn], x, limit)
            + _near(oku[c], cu[c], x, limit)
            + _near(okd[c], cd[c], x, limit)
        )
        return okr[c] & (n >= min_support)
    far = _far(okr[cl], cr[cl], x, limit) | _far(okr[cn], cr[cn], x, limit)
    far = far | _far(oku[c], cu[c], x, limit) | _far(okd[c], cd[c], x, limit)
    return okr[c] & ~far


@njit(cache=True, fastmath=_FASTMATH, error_model="numpy")
def _jump_row(coord, ok, r, limit, support, min_support, none, out):
    """Row ``r`` of the jump mask (``support`` False) or of the support mask (``support`` True) into ``out``.

    At the top and bottom border the missing row's validity is ``none`` (a False row); the
    interior columns run in one branch-free loop.
    """
    H = coord.shape[0]
    W = coord.shape[1]
    ru = r - 1 if r > 0 else r
    rd = r + 1 if r < H - 1 else r
    cr = coord[r]
    cu = coord[ru]
    cd = coord[rd]
    okr = ok[r]
    oku = ok[ru] if r > 0 else none
    okd = ok[rd] if r < H - 1 else none
    for c in range(1, W - 1):
        out[c] = _jump_pixel(cr, cu, cd, okr, oku, okd, c, c - 1, c + 1, limit, support, min_support)
    out[0] = _jump_pixel(cr, cu, cd, okr, oku, okd, 0, 0, min(1, W - 1), limit, support, min_support)
    if W > 1:
        out[W - 1] = _jump_pixel(cr, cu, cd, okr, oku, okd, W - 1, W - 2, W - 1, limit, support, min_support)


@njit(cache=True, error_model="numpy")
def _window_max_row(bits, okr, h, cur, out):
    """``out[c]`` = the largest ``bits`` of valid pixels in columns ``[c - h, c + h]`` (0 if none; int32).

    ``cur (W + 2 h + 1,) int32`` is scratch: the masked row padded by ``h`` zeros on each side, then
    maxima of windows of 2, 4, ... columns by doubling, the last window put together from two.
    """
    W = bits.shape[0]
    n = 2 * h + 1
    for c in range(h):
        cur[c] = 0
    for c in range(W):
        cur[c + h] = max(bits[c] * np.int32(okr[c]), 0)
    for c in range(W + h, W + n):
        cur[c] = 0
    span = 1
    while 2 * span <= n:
        for c in range(W + n - span):
            cur[c] = max(cur[c], cur[c + span])
        span *= 2
    off = n - span
    for c in range(W):
        out[c] = max(cur[c], cur[c + off])


# Loop fusion off: numba would fuse a pass with the next (the same prange), but a row of a pass reads the
# neighbour rows of the pass before (fused, the masks depend on the thread schedule). The stubs type parallel as bool.
@njit(parallel={"fusion": False}, cache=True, error_model="numpy")  # type: ignore[call-overload]
def neighbour_masks_kernel(coord, ok, mod, nb, nblocks, ok_tmp, local_max):
    """The jump, spill and support masks, in this order, applied to ``ok`` in place.

    - jump: valid pixels with a valid 4-neighbour more than ``limit`` away are masked (``jump_mask``);
    - spill: valid pixels whose float32 B is below ``ratio`` x the largest valid B of the
      ``(2 half + 1)`` square window are masked (``spill_mask``);
    - support (with the jump check): valid pixels with fewer than ``min_support`` valid
      4-neighbours within ``limit`` are masked.

    Each pass reads ``ok`` and writes ``ok_tmp`` row by row in branch-free column loops, then
    copies it back (in the same ``prange``). ``ok_tmp (H, W) bool`` and ``local_max (H, W) float32``
    are scratch.
    """
    H = coord.shape[0]
    W = coord.shape[1]
    limit = nb.limit
    none = np.zeros(W, np.bool_)
    if nb.jump_on:
        for blk in prange(nblocks):
            for r in range(blk * H // nblocks, (blk + 1) * H // nblocks):
                _jump_row(coord, ok, r, limit, False, 0, none, ok_tmp[r])
        for blk in prange(nblocks):
            for r in range(blk * H // nblocks, (blk + 1) * H // nblocks):
                ok[r] = ok_tmp[r]
    if nb.spill_on:
        # The window maxima run on the float32 bits as int32: for B >= 0 (and +inf) the integer order is
        # the float order, and integer max vectorizes where the float select does not. Invalid pixels
        # count as 0 (their bits times False: a NaN B is dropped too); valid pixels have a finite B >= 0.
        h = nb.half
        n = 2 * h + 1
        ratio = nb.ratio
        bits = mod.view(np.int32)
        local_bits = local_max.view(np.int32)
        for blk in prange(nblocks):  # row maxima of the masked modulation
            cur = np.zeros(W + n, np.int32)
            for r in range(blk * H // nblocks, (blk + 1) * H // nblocks):
                _window_max_row(bits[r], ok[r], h, cur, local_bits[r])
        for blk in prange(nblocks):  # column maxima of those, then the mask
            m_bits = np.empty(W, np.int32)
            m = m_bits.view(np.float32)
            for r in range(blk * H // nblocks, (blk + 1) * H // nblocks):
                for c in range(W):
                    m_bits[c] = 0
                for rr in range(max(r - h, 0), min(r + h + 1, H)):
                    lm = local_bits[rr]
                    for c in range(W):
                        m_bits[c] = max(m_bits[c], lm[c])
                okr = ok[r]
                mr = mod[r]
                out = ok_tmp[r]
                for c in range(W):
                    out[c] = okr[c] & ~(mr[c] < ratio * m[c])
        for blk in prange(nblocks):
            for r in range(blk * H // nblocks, (blk + 1) * H // nblocks):
                ok[r] = ok_tmp[r]
    if nb.jump_on and nb.min_support > 0:
        for blk in prange(nblocks):
            for r in range(blk * H // nblocks, (blk + 1) * H // nblocks):
                _jump_row(coord, ok, r, limit, True, nb.min_support, none, ok_tmp[r])
        for blk in prange(nblocks):
            for r in range(blk * H // nblocks, (blk + 1) * H // nblocks):
                ok[r] = ok_tmp[r]


@njit(parallel=True, cache=True, error_model="numpy")
def invalidate_kernel(coords, valid, uncertainty, nblocks):
    """NaN into every axis's coordinate and into the uncertainty where ``valid`` is False."""
    H = valid.shape[0]
    W = valid.shape[1]
    for blk in prange(nblocks):
        for r in range(blk * H // nblocks, (blk + 1) * H // nblocks):
            for c in range(W):
                if not valid[r, c]:
                    uncertainty[r, c] = np.nan
                    for a in range(coords.shape[0]):
                        coords[a, r, c] = np.nan
