"""Numba kernels behind the phase codecs' default decode: phases, unwrapping and every mask, compiled.

:func:`phase_axis_kernel` decodes one axis of a phase codec per pixel: the wrapped
phase, background and modulation of each fringe (the closed 3- and 4-step forms or
least squares, exactly as :func:`lightscan.decode.phase.wrapped_phase` picks them), the
modulation / saturation / finite masks, the temporal unwrapping (single period, phase
cue, heterodyne beat hierarchy of any depth, Gray code with a complementary bit), the
projector coordinate, its range check and the noise model's ``uncertainty_px``.
:func:`neighbour_masks_kernel` then applies the jump, spill and support masks in three
row-parallel passes. The arithmetic is float64 and follows the NumPy reference
operation for operation; only ``atan2`` is the polynomial of
:mod:`lightscan.decode._kernels.phase` (within 5e-8 rad).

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

from lightscan.decode._kernels.phase import TWO_PI, atan2_pi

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
#: ``min_mod`` (DN), ``sat`` (DN) and ``use_sat``, ``float_frames`` (check Gray frames are finite),
#: ``pitch`` (px), ``origin`` (px), ``lo`` / ``hi`` the coordinate range (px).
PixelMasks = namedtuple("PixelMasks", ["min_mod", "sat", "use_sat", "float_frames", "pitch", "origin", "lo", "hi"])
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


@njit(cache=True, fastmath=_FASTMATH, error_model="numpy")
def _level_row(frames, lv, lvl, r, W, phase, mod, bg, a1, a2):
    """Row ``r`` of fringe ``lvl``: ``phase``, ``mod`` (and ``bg``) as ``wrapped_phase`` computes them.

    ``a1``, ``a2`` are scratch rows (least squares).
    """
    formula = lv.formula[lvl]
    idx = lv.idx
    start = lv.start[lvl]
    direction = lv.direction[lvl]
    if formula == FORMULA_FOUR_STEP:
        r0 = frames[idx[lvl, 0], r]
        r1 = frames[idx[lvl, 1], r]
        r2 = frames[idx[lvl, 2], r]
        r3 = frames[idx[lvl, 3], r]
        for c in range(W):
            f0 = np.float64(r0[c])
            f1 = np.float64(r1[c])
            f2 = np.float64(r2[c])
            f3 = np.float64(r3[c])
            s = f1 - f3
            co = f0 - f2
            phase[c] = _wrap_closed(start, direction, atan2_pi(s, co))
            mod[c] = 0.5 * math.sqrt(s * s + co * co)
            bg[c] = 0.25 * (f0 + f1 + f2 + f3)
    elif formula == FORMULA_THREE_STEP:
        r0 = frames[idx[lvl, 0], r]
        r1 = frames[idx[lvl, 1], r]
        r2 = frames[idx[lvl, 2], r]
        for c in range(W):
            f0 = np.float64(r0[c])
            f1 = np.float64(r1[c])
            f2 = np.float64(r2[c])
            s = SQRT3 * (f1 - f2)
            co = 2.0 * f0 - f1 - f2
            phase[c] = _wrap_closed(start, direction, atan2_pi(s, co))
            mod[c] = math.sqrt(s * s + co * co) / 3.0
            bg[c] = (f0 + f1 + f2) / 3.0
    else:
        for c in range(W):
            bg[c] = 0.0
            a1[c] = 0.0
            a2[c] = 0.0
        for k in range(lv.nsteps[lvl]):
            o0 = lv.op[lvl, 0, k]
            o1 = lv.op[lvl, 1, k]
            o2 = lv.op[lvl, 2, k]
            row = frames[idx[lvl, k], r]
            for c in range(W):
                f = np.float64(row[c])
                bg[c] += o0 * f
                a1[c] += o1 * f
                a2[c] += o2 * f
        for c in range(W):
            phase[c] = _wrap(atan2_pi(a2[c], a1[c]))
            mod[c] = math.sqrt(a1[c] * a1[c] + a2[c] * a2[c])


@njit(cache=True, fastmath=_FASTMATH, error_model="numpy")
def _level_ok_row(frames, lv, lvl, r, W, phase, mod, pm, ok):
    """``ok &=`` finite phase, ``mod >= min_mod`` and (with ``use_sat``) no frame of the fringe saturated."""
    mm = pm.min_mod
    for c in range(W):
        p = phase[c]
        ok[c] = ok[c] & (p - p == 0.0) & (mod[c] >= mm)
    if pm.use_sat:
        sat = pm.sat
        for k in range(lv.nsteps[lvl]):
            row = frames[lv.idx[lvl, k], r]
            for c in range(W):
                ok[c] = ok[c] & ~(row[c] >= sat)


INV_TWO_PI = 1.0 / TWO_PI


@njit(cache=True, fastmath=_FASTMATH, inline="always", error_model="numpy")
def _wrap_small(p):
    """``wrap_phase`` for ``|p| < 4 pi`` (every phase difference here): the exact steps of ``np.mod``."""
    r = p + TWO_PI if p < 0.0 else p
    r = r + TWO_PI if r < 0.0 else r
    r = r - TWO_PI if r >= TWO_PI else r
    return r - TWO_PI if r >= TWO_PI else r


@njit(cache=True, fastmath=_FASTMATH, inline="always", error_model="numpy")
def _reference_step(phi, reference, max_err):
    """``unwrap_with_reference`` for one pixel: ``phi + 2 pi k`` or NaN where the levels disagree.

    ``k = floor(x + 1/2)`` instead of ``rint(x)``: they differ only at ``|x - k| = 1/2``, which the
    ``max_err <= 1/2`` test rejects with either (NaN propagates: every comparison is False).
    """
    x = (reference - phi) * INV_TWO_PI
    k = math.floor(x + 0.5)
    return phi + TWO_PI * k if abs(x - k) <= max_err else np.nan


@njit(cache=True, fastmath=_FASTMATH, error_model="numpy")
def _unwrap_row(frames, lv, uw, pm, r, W, phases, bg, work, absolute):
    """Row ``r``'s absolute phase of the finest fringe (rad), NaN where the unwrapping rejects it.

    ``work (L, W)`` is scratch. Methods as ``lightscan.decode.unwrap``: single period, cue,
    heterodyne (the beat hierarchy built row by row: level ``l`` from level ``l - 1``'s neighbours,
    then unwrapped top-down), Gray code with a complementary bit.
    """
    method = uw.method
    start = uw.start
    n_lv = phases.shape[0]
    if method == _SINGLE:
        for c in range(W):
            absolute[c] = _wrap(phases[0, c] - start) + start
    elif method == _CUE:
        ratio = uw.ratio
        me = uw.max_err
        for c in range(W):
            cue = _wrap(phases[1, c] - start) + start
            absolute[c] = _reference_step(phases[0, c], cue * ratio, me)
    elif method == _HETERODYNE:
        me = uw.max_err
        _beats(phases, work, W)
        top_pitch = uw.beat_pitch[n_lv - 1]
        sign = 1.0 if top_pitch > 0 else -1.0
        for c in range(W):
            absolute[c] = _wrap(sign * work[n_lv - 1, c] - start) + start
        abs_pitch = abs(top_pitch)
        for lvl in range(n_lv - 2, -1, -1):
            pitch = uw.beat_pitch[lvl]
            scale = abs_pitch / abs(pitch)
            flip = pitch < 0
            for c in range(W):
                p = work[lvl, c]
                p = _wrap_small(-p) if flip else p
                absolute[c] = _reference_step(p, absolute[c] * scale, me)
            abs_pitch = abs(pitch)
    else:  # _GRAY
        code = np.zeros(W, np.int64)
        bit = np.zeros(W, np.int64)
        finite = np.ones(W, np.bool_)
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
def _beats(phases, work, W):
    """``work[l]`` = the first beat phase of hierarchy level ``l`` (``heterodyne_unwrap``'s ``level_phases[l][0]``).

    Level ``l`` element ``j`` is ``wrap(level(l-1)[j] - level(l-1)[j+1])``; the triangle is
    computed in place in ``work`` row by row (the rows of level ``l`` overwrite level ``l-1``'s
    from the front, the first beat of each level is kept in ``work[l]`` at the end).
    """
    n_lv = phases.shape[0]
    for c in range(W):
        work[0, c] = phases[0, c]
    if n_lv == 2:
        for c in range(W):
            work[1, c] = _wrap_small(phases[0, c] - phases[1, c])
        return
    # general depth: a (L, W) triangle in a temporary
    tri = np.empty((n_lv, W), np.float64)
    for lvl in range(n_lv):
        for c in range(W):
            tri[lvl, c] = phases[lvl, c]
    for lvl in range(1, n_lv):
        for j in range(n_lv - lvl):
            for c in range(W):
                tri[j, c] = _wrap_small(tri[j, c] - tri[j + 1, c])
        for c in range(W):
            work[lvl, c] = tri[0, c]


@njit(parallel=True, cache=True, fastmath=_FASTMATH, error_model="numpy")
def phase_axis_kernel(frames, lv, uw, pm, noise, nblocks, coord_out, ok_out, mod_out, sigma_out):
    """Decode one axis: ``coord_out`` (px; the wrapped phase in rad for ``spatial``), its mask, B and sigma.

    Per row, every stage is a contiguous loop over the columns: each fringe's phase and
    modulation into row buffers, their masks, the unwrapping, the coordinate and its range,
    the uncertainty.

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
    for blk in prange(nblocks):
        phases = np.empty((n_lv, W), np.float64)
        mods = np.empty((n_lv, W), np.float64)
        work = np.empty((n_lv, W), np.float64)
        bg = np.empty(W, np.float64)
        bg2 = np.empty(W, np.float64)
        a1 = np.empty(W, np.float64)
        a2 = np.empty(W, np.float64)
        absolute = np.empty(W, np.float64)
        ok = np.empty(W, np.bool_)
        for r in range(blk * H // nblocks, (blk + 1) * H // nblocks):
            ok[:] = True
            for lvl in range(n_lv):
                _level_row(frames, lv, lvl, r, W, phases[lvl], mods[lvl], bg if lvl == 0 else bg2, a1, a2)
                _level_ok_row(frames, lv, lvl, r, W, phases[lvl], mods[lvl], pm, ok)
            if spatial:
                for c in range(W):
                    coord_out[r, c] = phases[0, c]
                    ok_out[r, c] = ok[c]
            else:
                _unwrap_row(frames, lv, uw, pm, r, W, phases, bg, work, absolute)
                for c in range(W):
                    u = origin + pitch * absolute[c] * INV_TWO_PI
                    coord_out[r, c] = u
                    ok_out[r, c] = ok[c] & (u >= lo) & (u <= hi)
            if noise.isotropic:
                factor = math.sqrt(noise.c11)
                for c in range(W):
                    m = mods[0, c]
                    mod_out[r, c] = np.float32(m)
                    var = noise.var0 + max(bg[c], 0.0) * noise.inv_gain
                    sigma_out[r, c] = np.float32(to_px * (factor * math.sqrt(var) / m))
            else:
                for c in range(W):
                    m = mods[0, c]
                    mod_out[r, c] = np.float32(m)
                    p = phases[0, c]
                    s = math.sin(p)
                    co = math.cos(p)
                    factor = math.sqrt(max(co * co * noise.c22 + s * s * noise.c11 - 2.0 * s * co * noise.c12, 0.0))
                    var = noise.var0 + max(bg[c], 0.0) * noise.inv_gain
                    sigma_out[r, c] = np.float32(to_px * (factor * math.sqrt(var) / m))


@njit(parallel=True, cache=True, error_model="numpy")
def neighbour_masks_kernel(coord, ok, mod, nb, nblocks, ok_tmp, local_max):
    """The jump, spill and support masks, in this order, applied to ``ok`` in place.

    - jump: valid pixels with a valid 4-neighbour more than ``limit`` away are masked (``jump_mask``);
    - spill: valid pixels whose float32 B is below ``ratio`` x the largest valid B of the
      ``(2 half + 1)`` square window are masked (``spill_mask``);
    - support (with the jump check): valid pixels with fewer than ``min_support`` valid
      4-neighbours within ``limit`` are masked.

    ``ok_tmp (H, W) bool`` and ``local_max (H, W) float32`` are scratch.
    """
    H = coord.shape[0]
    W = coord.shape[1]
    limit = nb.limit
    if nb.jump_on:
        for blk in prange(nblocks):
            for r in range(blk * H // nblocks, (blk + 1) * H // nblocks):
                for c in range(W):
                    v = ok[r, c]
                    if v:
                        x = coord[r, c]
                        if c > 0 and ok[r, c - 1] and abs(coord[r, c - 1] - x) > limit:
                            v = False
                        elif c < W - 1 and ok[r, c + 1] and abs(coord[r, c + 1] - x) > limit:
                            v = False
                        elif r > 0 and ok[r - 1, c] and abs(coord[r - 1, c] - x) > limit:
                            v = False
                        elif r < H - 1 and ok[r + 1, c] and abs(coord[r + 1, c] - x) > limit:
                            v = False
                    ok_tmp[r, c] = v
        ok[:, :] = ok_tmp
    if nb.spill_on:
        h = nb.half
        zero = np.float32(0.0)
        for blk in prange(nblocks):  # row maxima of the masked modulation
            for r in range(blk * H // nblocks, (blk + 1) * H // nblocks):
                for c in range(W):
                    m = zero
                    for cc in range(max(c - h, 0), min(c + h + 1, W)):
                        x = mod[r, cc] if ok[r, cc] else zero
                        m = x if x > m else m
                    local_max[r, c] = m
        for blk in prange(nblocks):
            for r in range(blk * H // nblocks, (blk + 1) * H // nblocks):
                for c in range(W):
                    v = ok[r, c]
                    if v:
                        m = zero
                        for rr in range(max(r - h, 0), min(r + h + 1, H)):
                            x = local_max[rr, c]
                            m = x if x > m else m
                        v = not (mod[r, c] < nb.ratio * m)
                    ok_tmp[r, c] = v
        ok[:, :] = ok_tmp
    if nb.jump_on and nb.min_support > 0:
        for blk in prange(nblocks):
            for r in range(blk * H // nblocks, (blk + 1) * H // nblocks):
                for c in range(W):
                    v = ok[r, c]
                    if v:
                        x = coord[r, c]
                        n = 0
                        if c > 0 and ok[r, c - 1] and abs(coord[r, c - 1] - x) <= limit:
                            n += 1
                        if c < W - 1 and ok[r, c + 1] and abs(coord[r, c + 1] - x) <= limit:
                            n += 1
                        if r > 0 and ok[r - 1, c] and abs(coord[r - 1, c] - x) <= limit:
                            n += 1
                        if r < H - 1 and ok[r + 1, c] and abs(coord[r + 1, c] - x) <= limit:
                            n += 1
                        v = n >= nb.min_support
                    ok_tmp[r, c] = v
        ok[:, :] = ok_tmp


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
