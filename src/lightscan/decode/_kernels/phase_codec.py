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
    """``wrap_phase``: into [0, 2 pi), NaN stays NaN."""
    out = np.mod(p, TWO_PI)
    return out - TWO_PI if out >= TWO_PI else out


@njit(cache=True, fastmath=_FASTMATH, inline="always", error_model="numpy")
def _level(frames, lv, lvl, r, c):
    """``(phase, background, modulation)`` of fringe ``lvl`` at pixel ``(r, c)``, as ``wrapped_phase``."""
    formula = lv.formula[lvl]
    idx = lv.idx
    if formula == FORMULA_FOUR_STEP:
        f0 = np.float64(frames[idx[lvl, 0], r, c])
        f1 = np.float64(frames[idx[lvl, 1], r, c])
        f2 = np.float64(frames[idx[lvl, 2], r, c])
        f3 = np.float64(frames[idx[lvl, 3], r, c])
        s = f1 - f3
        co = f0 - f2
        psi = atan2_pi(s, co)
        mod = 0.5 * math.sqrt(s * s + co * co)
        bg = 0.25 * (f0 + f1 + f2 + f3)
        return _wrap(lv.start[lvl] + lv.direction[lvl] * psi), bg, mod
    if formula == FORMULA_THREE_STEP:
        f0 = np.float64(frames[idx[lvl, 0], r, c])
        f1 = np.float64(frames[idx[lvl, 1], r, c])
        f2 = np.float64(frames[idx[lvl, 2], r, c])
        s = SQRT3 * (f1 - f2)
        co = 2.0 * f0 - f1 - f2
        psi = atan2_pi(s, co)
        mod = math.sqrt(s * s + co * co) / 3.0
        bg = (f0 + f1 + f2) / 3.0
        return _wrap(lv.start[lvl] + lv.direction[lvl] * psi), bg, mod
    a0 = 0.0
    a1 = 0.0
    a2 = 0.0
    for k in range(lv.nsteps[lvl]):
        f = np.float64(frames[idx[lvl, k], r, c])
        a0 += lv.op[lvl, 0, k] * f
        a1 += lv.op[lvl, 1, k] * f
        a2 += lv.op[lvl, 2, k] * f
    return _wrap(atan2_pi(a2, a1)), a0, math.sqrt(a1 * a1 + a2 * a2)


@njit(cache=True, fastmath=_FASTMATH, inline="always", error_model="numpy")
def _with_reference(phi, reference, max_err):
    """``unwrap_with_reference`` for one pixel: ``(absolute, ok)``."""
    x = (reference - phi) / TWO_PI
    k = np.rint(x)
    ok = (x - x == 0.0) and abs(x - k) <= max_err
    return (phi + TWO_PI * k if ok else np.nan), ok


@njit(cache=True, fastmath=_FASTMATH, error_model="numpy")
def _saturated(frames, lv, lvl, r, c, sat):
    for k in range(lv.nsteps[lvl]):
        if frames[lv.idx[lvl, k], r, c] >= sat:
            return True
    return False


@njit(parallel=True, cache=True, fastmath=_FASTMATH, error_model="numpy")
def phase_axis_kernel(frames, lv, uw, pm, noise, nblocks, coord_out, ok_out, mod_out, sigma_out):
    """Decode one axis: ``coord_out`` (px; the wrapped phase in rad for ``spatial``), its mask, B and sigma.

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
    method = uw.method
    to_px = pm.pitch / TWO_PI
    for blk in prange(nblocks):
        first = np.empty(n_lv, np.float64)
        vals = np.empty(n_lv, np.float64)
        for r in range(blk * H // nblocks, (blk + 1) * H // nblocks):
            for c in range(W):
                phi, bg, mod = _level(frames, lv, 0, r, c)
                ok = (phi - phi == 0.0) and mod >= pm.min_mod
                if pm.use_sat and _saturated(frames, lv, 0, r, c, pm.sat):
                    ok = False
                vals[0] = phi
                for lvl in range(1, n_lv):
                    p2, _b2, m2 = _level(frames, lv, lvl, r, c)
                    vals[lvl] = p2
                    ok = ok and (p2 - p2 == 0.0) and m2 >= pm.min_mod
                    if pm.use_sat and _saturated(frames, lv, lvl, r, c, pm.sat):
                        ok = False
                if method == _SPATIAL:
                    out = phi
                else:
                    if method == _SINGLE:
                        absolute = _wrap(phi - uw.start) + uw.start
                    elif method == _CUE:
                        cue_abs = _wrap(vals[1] - uw.start) + uw.start
                        absolute, agree = _with_reference(phi, cue_abs * uw.ratio, uw.max_err)
                        ok = ok and agree
                    elif method == _HETERODYNE:
                        first[0] = vals[0]
                        for lvl in range(1, n_lv):
                            for j in range(n_lv - lvl):
                                vals[j] = _wrap(vals[j] - vals[j + 1])
                            first[lvl] = vals[0]
                        top_pitch = uw.beat_pitch[n_lv - 1]
                        top = first[n_lv - 1] if top_pitch > 0 else -first[n_lv - 1]
                        absolute = _wrap(top - uw.start) + uw.start
                        agree = absolute - absolute == 0.0
                        abs_pitch = abs(top_pitch)
                        for lvl in range(n_lv - 2, -1, -1):
                            pitch = uw.beat_pitch[lvl]
                            p = first[lvl] if pitch >= 0 else _wrap(-first[lvl])
                            absolute, lvl_ok = _with_reference(p, absolute * (abs_pitch / abs(pitch)), uw.max_err)
                            abs_pitch = abs(pitch)
                            agree = agree and lvl_ok
                        ok = ok and agree
                    else:  # _GRAY
                        code = 0
                        bit = 0
                        for b in range(uw.gray_idx.shape[0]):
                            f = frames[uw.gray_idx[b], r, c]
                            if pm.float_frames and not (f - f == 0):
                                ok = False
                            bit ^= 1 if f > bg else 0
                            code = (code << 1) | bit
                        ok = ok and code <= uw.gray_max
                        k = code >> 1
                        k2 = (code + 1) >> 1
                        order = k2 if phi < HALF_PI else (k if phi < 3.0 * HALF_PI else k2 - 1)
                        d = k2 - k
                        ok = ok and (d == 0 or d == 1)
                        absolute = phi + TWO_PI * order
                    out = pm.origin + pm.pitch * absolute / TWO_PI
                    ok = ok and out >= pm.lo and out <= pm.hi
                coord_out[r, c] = out
                ok_out[r, c] = ok
                mod_out[r, c] = np.float32(mod)
                if noise.isotropic:
                    factor = math.sqrt(noise.c11)
                else:
                    s = math.sin(phi)
                    co = math.cos(phi)
                    factor = math.sqrt(max(co * co * noise.c22 + s * s * noise.c11 - 2.0 * s * co * noise.c12, 0.0))
                var = noise.var0 + max(bg, 0.0) * noise.inv_gain
                sigma_out[r, c] = np.float32(to_px * (factor * math.sqrt(var) / mod))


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
