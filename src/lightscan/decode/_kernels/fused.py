"""Numba kernel from two N-step fringe sets straight to 3D points: phase, unwrapping and triangulation in one pass.

One ``prange`` iteration per block of rows; per row: the four phase sums are accumulated
frame by frame into row buffers (as in :func:`~lightscan.decode._kernels.phase.two_level_kernel`),
then one loop over the columns computes both phases, the unwrapped projector coordinate,
its mask, and the depth along the pixel's ray from the coarse-grid triangulation table
(:mod:`lightscan.geometry.grid_triangulate`: rays and projector-distortion correction
interpolated from node rows expanded once per grid cell row), and a last loop writes the
interleaved ``(x, y, z)``. No full-size intermediate (no coordinate map) is written.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from lightscan.decode._kernels.phase import (
    _F,
    TWO_PI,
    _accumulate,
    _accumulate32,
    _unwrap_px,
    _unwrap_px32,
    unwrap_constants32,
)
from lightscan.geometry.fast_triangulate import _newton_depth
from lightscan.geometry.grid_triangulate import depth_row, expand_grid_rows, newton_row, write_points_row

__all__ = ["phase_points_kernel", "phase_points_kernel32"]

_FASTMATH = {"contract"}


@njit(parallel=True, cache=True, fastmath=_FASTMATH, error_model="numpy")
def phase_points_kernel(
    frames, coef1_f, coef2_f, coef1_c, coef2_c, pitch_f, pitch_c, heterodyne, min_mod2, max_err, extent,
    grid, col_cell, col_frac, row_cell, row_frac, corrected, consts, corr_c, corr_inv_hw, newton, rot, tr, kp, dist,
    axis, rw, tw, nblocks, points, valid_out,
):  # fmt: skip
    """Frames ``(Nf + Nc, H, W)`` -> ``points (H, W, 3)`` (world frame, NaN where invalid) and ``valid_out``.

    The unwrapping follows ``two_level_kernel`` (same coordinate up to ~1e-13 px, same mask but
    at exact ties: one division serves both phases, and the modulation test compares squared
    modulations with ``min_mod2`` = ``min_modulation_dn ** 2`` (-1 for a threshold <= 0)),
    the triangulation is ``grid_triangulate._grid_points_kernel``'s. Two 3-step sets are read
    straight from the frames in the column loop (no phase-sum row buffers).
    """
    H = frames.shape[1]
    W = frames.shape[2]
    nf = coef1_f.shape[0]
    nq = grid.shape[0]
    to_f = pitch_f / TWO_PI
    to_c = pitch_c / TWO_PI
    inv_pf = 1.0 / pitch_f
    hi = extent - 0.5
    direct3 = nf == 3 and coef1_c.shape[0] == 3
    a0, a1, a2 = coef1_f[0], coef1_f[1 % nf], coef1_f[2 % nf]
    b0, b1, b2 = coef2_f[0], coef2_f[1 % nf], coef2_f[2 % nf]
    for blk in prange(nblocks):
        f1 = np.empty(W, np.float64)
        f2 = np.empty(W, np.float64)
        c1 = np.empty(W, np.float64)
        c2 = np.empty(W, np.float64)
        top = np.empty((nq, W), np.float64)
        diff = np.empty((nq, W), np.float64)
        ur = np.empty(W, np.float64)
        zr = np.empty(W, np.float64)
        xyz = np.empty((3, W), points.dtype)
        cur = -1
        for r in range(blk * H // nblocks, (blk + 1) * H // nblocks):
            iy = row_cell[r]
            if iy != cur:
                expand_grid_rows(grid, iy, col_cell, col_frac, top, diff)
                cur = iy
            fy = row_frac[r]
            # the unwrapped coordinate of the row, NaN where the unwrapping rejects it
            if direct3:
                fr0 = frames[0, r]
                fr1 = frames[1, r]
                fr2 = frames[2, r]
                fr3 = frames[3, r]
                fr4 = frames[4, r]
                fr5 = frames[5, r]
                for c in range(W):
                    i0 = np.float64(fr0[c])
                    i1 = np.float64(fr1[c])
                    i2 = np.float64(fr2[c])
                    j0 = np.float64(fr3[c])
                    j1 = np.float64(fr4[c])
                    j2 = np.float64(fr5[c])
                    ur[c] = _unwrap_px(
                        a0 * i0 + a1 * i1 + a2 * i2, b0 * i0 + b1 * i1 + b2 * i2,
                        a0 * j0 + a1 * j1 + a2 * j2, b0 * j0 + b1 * j1 + b2 * j2,
                        to_f, to_c, pitch_f, inv_pf, heterodyne, min_mod2, max_err, hi,
                    )  # fmt: skip
            else:
                _accumulate(frames, r, 0, coef1_f, coef2_f, f1, f2, W)
                _accumulate(frames, r, nf, coef1_c, coef2_c, c1, c2, W)
                for c in range(W):
                    ur[c] = _unwrap_px(
                        f1[c], f2[c], c1[c], c2[c], to_f, to_c, pitch_f, inv_pf, heterodyne, min_mod2, max_err, hi
                    )
            vr = valid_out[r]
            depth_row(ur, fy, top, diff, corrected, consts, corr_c, corr_inv_hw, zr, vr)
            if newton:
                newton_row(ur, fy, top, diff, consts, rot, tr, kp, dist, axis, zr, vr)
            write_points_row(points, r, fy, top, diff, zr, rw, tw, xyz)


# ---------------------------------------------------------------------------------------------------------------
# float32 arithmetic (8 lanes per AVX2 vector instead of 4): the real-time path
# ---------------------------------------------------------------------------------------------------------------


@njit(parallel=True, cache=True, fastmath=_FASTMATH, error_model="numpy")
def phase_points_kernel32(
    frames, coef1_f, coef2_f, coef1_c, coef2_c, pitch_f, pitch_c, heterodyne, min_mod2, max_err, extent,
    grid, col_cell, col_frac, row_cell, row_frac, corrected, consts, corr_c, corr_inv_hw, newton, rot, tr, kp, dist,
    axis, rw, tw, nblocks, points, valid_out,
):  # fmt: skip
    """:func:`phase_points_kernel` in float32 arithmetic (float64 inputs are rounded once here).

    The phase sums, both phases, the unwrapping, the interpolation and the depth are float32:
    the coordinate within ~1e-4 px of the float64 kernel (float32 rounding of u ~ 1000 px:
    6e-5 px), the depth within ~1e-6 relative (cancellation in the denominator), so points
    within ~1e-3 mm at 1 m. ``newton`` refines in float64. ``points`` may be float32 or float64.
    """
    H = frames.shape[1]
    W = frames.shape[2]
    nf = coef1_f.shape[0]
    nc = coef1_c.shape[0]
    nq = grid.shape[0]
    to_f, to_c, pf, inv_pf, lo, hi, mm2, me = unwrap_constants32(pitch_f, pitch_c, extent, min_mod2, max_err)
    k32 = consts.astype(np.float32)
    cc32 = _F(corr_c)
    ci32 = _F(corr_inv_hw)
    rw32 = rw.astype(np.float32)
    tw32 = tw.astype(np.float32)
    cf1 = coef1_f.astype(np.float32)
    cf2 = coef2_f.astype(np.float32)
    cc1 = coef1_c.astype(np.float32)
    cc2 = coef2_c.astype(np.float32)
    direct3 = nf == 3 and nc == 3
    a0, a1, a2 = cf1[0], cf1[1 % nf], cf1[2 % nf]
    b0, b1, b2 = cf2[0], cf2[1 % nf], cf2[2 % nf]
    for blk in prange(nblocks):
        s1 = np.empty(W, np.float32)
        s2 = np.empty(W, np.float32)
        s3 = np.empty(W, np.float32)
        s4 = np.empty(W, np.float32)
        top = np.empty((nq, W), np.float32)
        diff = np.empty((nq, W), np.float32)
        ur = np.empty(W, np.float32)
        zr = np.empty(W, np.float32)
        xyz = np.empty((3, W), np.float32)
        cur = -1
        for r in range(blk * H // nblocks, (blk + 1) * H // nblocks):
            iy = row_cell[r]
            if iy != cur:
                expand_grid_rows(grid, iy, col_cell, col_frac, top, diff)
                cur = iy
            fy = _F(row_frac[r])
            if direct3:
                fr0 = frames[0, r]
                fr1 = frames[1, r]
                fr2 = frames[2, r]
                fr3 = frames[3, r]
                fr4 = frames[4, r]
                fr5 = frames[5, r]
                for c in range(W):
                    i0 = _F(fr0[c])
                    i1 = _F(fr1[c])
                    i2 = _F(fr2[c])
                    j0 = _F(fr3[c])
                    j1 = _F(fr4[c])
                    j2 = _F(fr5[c])
                    ur[c] = _unwrap_px32(
                        a0 * i0 + a1 * i1 + a2 * i2, b0 * i0 + b1 * i1 + b2 * i2,
                        a0 * j0 + a1 * j1 + a2 * j2, b0 * j0 + b1 * j1 + b2 * j2,
                        to_f, to_c, pf, inv_pf, heterodyne, mm2, me, lo, hi,
                    )  # fmt: skip
            else:
                _accumulate32(frames, r, 0, cf1, cf2, s1, s2, W)
                _accumulate32(frames, r, nf, cc1, cc2, s3, s4, W)
                for c in range(W):
                    ur[c] = _unwrap_px32(
                        s1[c], s2[c], s3[c], s4[c], to_f, to_c, pf, inv_pf, heterodyne, mm2, me, lo, hi
                    )
            vr = valid_out[r]
            depth_row(ur, fy, top, diff, corrected, k32, cc32, ci32, zr, vr)
            if newton:
                _newton_row32(
                    ur, r, row_frac, top, diff, col_cell, col_frac, grid, consts, rot, tr, kp, dist, axis, zr, vr
                )
            write_points_row(points, r, fy, top, diff, zr, rw32, tw32, xyz)


@njit(cache=True, error_model="numpy")
def _newton_row32(ur, r, row_frac, top, diff, col_cell, col_frac, grid, consts, rot, tr, kp, dist, axis, zr, valid_row):
    """Newton refinement of a float32 row, with the ray re-interpolated in float64 from the grid."""
    fy = row_frac[r]
    tz = consts[7]
    for c in range(ur.shape[0]):
        if valid_row[c]:
            x = np.float64(top[0, c]) + fy * np.float64(diff[0, c])
            y = np.float64(top[1, c]) + fy * np.float64(diff[1, c])
            az = consts[3] * x + consts[4] * y + consts[5]
            z = _newton_depth(np.float64(zr[c]), x, y, np.float64(ur[c]), axis, rot, tr, kp, dist)
            ok = (z > 0.0) & (z < np.inf) & (z * az + tz > 0.0)
            zr[c] = z if ok else np.nan
            valid_row[c] = ok
