"""Numba kernel from two N-step fringe sets straight to 3D points: phase, unwrapping and triangulation in one pass.

One ``prange`` iteration per block of rows; per row: the four phase sums are accumulated
frame by frame into row buffers (as in :func:`~lightscan.decode._kernels.phase.two_level_kernel`),
then one loop over the columns computes both phases, the unwrapped projector coordinate,
its mask, and the depth along the pixel's ray from the coarse-grid triangulation table
(:mod:`lightscan.geometry.grid_triangulate`: rays and projector-distortion correction
interpolated from node rows expanded once per grid cell row), and a last loop writes the
interleaved ``(x, y, z)``. No full-size intermediate (no coordinate map) is written.

One source for both arithmetics: the float type of the fringe rows (:class:`~lightscan.decode._kernels.phase.Fringes`)
is the kernel's, the unwrapping constants and the table's constants come in that type
(:func:`~lightscan.decode._kernels.phase.unwrap_constants`,
:meth:`~lightscan.geometry.grid_triangulate.GridTriangulationTable.kernel_table`).
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np
from numba import njit, prange

from lightscan.decode._kernels.phase import _accumulate, _unwrap_px, as_float
from lightscan.geometry.grid_triangulate import depth_row, expand_grid_rows, newton_row, write_points_row

__all__ = ["PointsOutputs", "phase_points_kernel"]

_FASTMATH = {"contract"}

#: Outputs of :func:`phase_points_kernel`: ``points (H, W, 3)`` float32 or float64 (mm, world frame, NaN where
#: invalid) and ``valid (H, W) bool``.
PointsOutputs = namedtuple("PointsOutputs", ["points", "valid"])


@njit(parallel=True, cache=True, fastmath=_FASTMATH, error_model="numpy")
def phase_points_kernel(frames, fr, k, g, depth, corr, world, newton, proj, nblocks, out):
    """Frames ``(Nf + Nc, H, W)`` -> ``out.points (H, W, 3)`` (world frame, NaN where invalid) and ``out.valid``.

    ``fr``: :class:`~lightscan.decode._kernels.phase.Fringes` (their dtype is the arithmetic),
    ``k``: :class:`~lightscan.decode._kernels.phase.UnwrapConsts`, ``g, depth, corr, world, newton,
    proj``: the members of a :class:`~lightscan.geometry.grid_triangulate.GridKernelTable` of that
    type (given one by one: numba's parfor lowering rebuilds only named tuples that are arguments);
    ``out``: :class:`PointsOutputs`. The unwrapping is :func:`~lightscan.decode._kernels.phase._unwrap_px`
    (one division for both phases, squared modulations: ``two_level_kernel``'s mask but at exact
    ties), the triangulation ``grid_triangulate._grid_points_kernel``'s. Two 3-step sets are read
    straight from the frames in the column loop (no phase-sum row buffers).

    float32 arithmetic: the phase sums, both phases, the unwrapping, the interpolation and the
    depth are float32 — the coordinate within ~1e-4 px of float64 (float32 rounding of u ~ 1000 px:
    6e-5 px), the depth within ~1e-6 relative (cancellation in the denominator), so points within
    ~1e-3 mm at 1 m; Newton (``newton``) refines in float64.
    """
    H = frames.shape[1]
    W = frames.shape[2]
    dt = fr.cos_f.dtype
    nf = fr.cos_f.shape[0]
    nq = g.nodes.shape[0]
    direct3 = nf == 3 and fr.cos_c.shape[0] == 3
    a0, a1, a2 = fr.cos_f[0], fr.cos_f[1 % nf], fr.cos_f[2 % nf]
    b0, b1, b2 = fr.sin_f[0], fr.sin_f[1 % nf], fr.sin_f[2 % nf]
    points = out.points  # output members as locals: stores through a named tuple inside prange are lost
    valid = out.valid
    ff = fr.first_f
    fc = fr.first_c
    for blk in prange(nblocks):
        f1 = np.empty(W, dt)
        f2 = np.empty(W, dt)
        c1 = np.empty(W, dt)
        c2 = np.empty(W, dt)
        top = np.empty((nq, W), dt)
        diff = np.empty((nq, W), dt)
        ur = np.empty(W, dt)
        zr = np.empty(W, dt)
        xyz = np.empty((3, W), dt)
        cur = -1
        for r in range(blk * H // nblocks, (blk + 1) * H // nblocks):
            iy = g.row_cell[r]
            if iy != cur:
                expand_grid_rows(g.nodes, iy, g.col_cell, g.col_frac, top, diff)
                cur = iy
            fy = as_float(a0, g.row_frac[r])
            # the unwrapped coordinate of the row, NaN where the unwrapping rejects it
            if direct3:
                fr0 = frames[ff, r]
                fr1 = frames[ff + 1, r]
                fr2 = frames[ff + 2, r]
                fr3 = frames[fc, r]
                fr4 = frames[fc + 1, r]
                fr5 = frames[fc + 2, r]
                for c in range(W):
                    i0 = as_float(a0, fr0[c])
                    i1 = as_float(a0, fr1[c])
                    i2 = as_float(a0, fr2[c])
                    j0 = as_float(a0, fr3[c])
                    j1 = as_float(a0, fr4[c])
                    j2 = as_float(a0, fr5[c])
                    ur[c] = _unwrap_px(
                        a0 * i0 + a1 * i1 + a2 * i2, b0 * i0 + b1 * i1 + b2 * i2,
                        a0 * j0 + a1 * j1 + a2 * j2, b0 * j0 + b1 * j1 + b2 * j2, k,
                    )  # fmt: skip
            else:
                _accumulate(frames, r, ff, fr.cos_f, fr.sin_f, f1, f2, W)
                _accumulate(frames, r, fc, fr.cos_c, fr.sin_c, c1, c2, W)
                for c in range(W):
                    ur[c] = _unwrap_px(f1[c], f2[c], c1[c], c2[c], k)
            vr = valid[r]
            depth_row(ur, fy, top, diff, depth, corr, zr, vr)
            if newton:
                newton_row(ur, g.row_frac[r], top, diff, proj, zr, vr)
            write_points_row(points, r, fy, top, diff, zr, world, xyz)
