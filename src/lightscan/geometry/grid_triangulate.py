"""A compact triangulation table: the per-pixel coefficients on a coarse grid of camera pixels, interpolated.

:class:`~lightscan.geometry.fast_triangulate.TriangulationTable` stores, per camera
pixel, the undistorted ray ``(x, y)`` (float64) and the degree-5 projector-distortion
correction (6 float32): 40 bytes per pixel, 92 MB at 1920x1200 — reading it costs more
than the triangulation itself. Both quantities are smooth functions of the camera
pixel (lens distortions are low-order polynomials), so :class:`GridTriangulationTable`
stores them only at the nodes of a grid every ``step_px`` pixels (columns
``0, s, 2 s, ..., W - 1`` and the same for rows; default ``s`` = :data:`GRID_STEP_PX`)
and interpolates bilinearly: the rays' coordinates and the correction's coefficients
(so the correction at a fixed projector coordinate is interpolated bilinearly too).
At 1920x1200 and ``s = 16`` the table holds 121 x 76 nodes x 8 float64 = 0.6 MB (``s = 8``: 2.4 MB).

Error (measured at build time, at the centre of every grid cell — where bilinear
interpolation is worst — against the exact per-pixel values):

- :attr:`GridTriangulationTable.max_ray_error_px`: the ray, in camera px
  (``f |d(x, y)|``). Default rig (k1 = -0.05) at 1920x1200, ``s = 16``: 1.1e-3 px
  (``s = 8``: 2.7e-4); at 1280x1024: 1.7e-3 px. It moves a point by about
  ``z^2 / (f b)`` mm per px along the depth: ~1e-3 mm at 500 mm.
- :attr:`GridTriangulationTable.max_correction_error_px`: the projector-distortion
  correction (fit + interpolation) in projector px against exact forward projections
  along the rays. Default rig (k1 = 0.02): 5.6e-5 px at 1920x1200 (1.6e-4 at 1280x1024);
  k1 = 0.1, k2 = 0.05, p1 = -p2 = 1e-3: 2.6e-3 px (mostly the degree-5 fit). Both far below
  :data:`GRID_CORRECTION_TOLERANCE_PX` (0.01 px), itself ~10x below the phase noise of a
  3-step decode (~0.1 px at a 32 px pitch). Multiply by the depth sensitivity (~0.2-1 mm
  per projector px) for mm.

Measured against :func:`~lightscan.geometry.triangulate` (``projector_distortion="exact"``)
on the benchmark's view (default rig at 1920x1200, 600 mm): points within 7e-4 mm
(``s = 16``) and 1.8e-4 mm (``s = 8``), vs a 3-step phase noise of ~0.04 mm.

:meth:`GridTriangulationTable.points` triangulates a projector-coordinate map
(float32 or float64 points); :func:`lightscan.decode.kernels.phase_to_points` runs the
same arithmetic fused with the phase decoding (captures straight to points).
``projector_distortion="exact"`` adds the 2 Newton steps of
:class:`~lightscan.geometry.fast_triangulate.TriangulationTable` (the exact constraint;
the remaining error is then the ray interpolation only).
"""

from __future__ import annotations

import functools
import json
from collections import namedtuple
from dataclasses import dataclass
from typing import Literal

import numba
import numpy as np
from numba import njit, prange

from lightscan._core.correspondence import Correspondence
from lightscan._core.errors import InputError, ShapeError
from lightscan._core.types import ImageSize
from lightscan._core.validation import check_choice
from lightscan.geometry.fast_triangulate import (
    CORRECTION_DEGREE,
    DepthConsts,
    Projection,
    _fit_correction,
    _newton_depth,
    check_coord_map,
    rig_geometry,
)
from lightscan.geometry.pointmap import PointMap
from lightscan.geometry.rig_model import RigModel
from lightscan.geometry.triangulate import Method, _matrix_to_normalized, _undistort, check_triangulation_inputs

__all__ = [
    "DEGENERATE_SENSITIVITY_RATIO",
    "FAST_TRIANGULATION_TOLERANCE_MM",
    "GRID_CORRECTION_TOLERANCE_PX",
    "GRID_RAY_TOLERANCE_PX",
    "GRID_STEP_PX",
    "Correction",
    "GridKernelTable",
    "GridNodes",
    "GridTriangulationTable",
    "WorldPose",
    "cached_table",
    "triangulate_fast",
]

#: Default grid step (camera px).
GRID_STEP_PX = 16
#: Bound promised (and checked by the tests) for the interpolated projector-distortion correction (projector px).
GRID_CORRECTION_TOLERANCE_PX = 0.01
#: Bound promised for the interpolated camera rays (camera px).
GRID_RAY_TOLERANCE_PX = 0.01
#: Quantities per grid node: ray x, ray y, then the correction's coefficients (constant term first).
_NQ = 2 + CORRECTION_DEGREE + 1


def _nodes(n: int, step: int) -> np.ndarray:
    """Grid node positions (px): ``0, step, 2 step, ...`` and always the last pixel ``n - 1`` (at least 2 nodes)."""
    nodes = np.unique(np.r_[np.arange(0, max(n - 1, 1), step), max(n - 1, 1)])
    return nodes.astype(np.int64)


def _cells(n: int, nodes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel ``0..n-1``: the cell index ``j`` (nodes ``j``, ``j + 1``) and the fraction in it."""
    pix = np.arange(n)
    j = np.clip(np.searchsorted(nodes, pix, side="right") - 1, 0, nodes.size - 2)
    frac = (pix - nodes[j]) / (nodes[j + 1] - nodes[j])
    return j.astype(np.int64), frac.astype(np.float64)


@njit(cache=True, error_model="numpy")
def expand_grid_rows(grid, iy, col_cell, col_frac, top, diff):
    """Interpolate node rows ``iy`` and ``iy + 1`` of ``grid (Q, Gy, Gx)`` along x to every column.

    Writes ``top[q, c]`` (row ``iy``) and ``diff[q, c]`` (row ``iy + 1`` minus row ``iy``), so the
    value at a row with fraction ``fy`` is ``top + fy * diff``.
    """
    nq = top.shape[0]
    W = col_cell.shape[0]
    for q in range(nq):
        g0 = grid[q, iy]
        g1 = grid[q, iy + 1]
        for c in range(W):
            j = col_cell[c]
            f = col_frac[c]
            a = g0[j] + f * (g0[j + 1] - g0[j])
            b = g1[j] + f * (g1[j + 1] - g1[j])
            top[q, c] = a
            diff[q, c] = b - a


#: The coarse grid of a table: ``nodes (Q, Gy, Gx)`` float64 (ray x, ray y, then the correction's coefficients,
#: constant term first), per camera column ``col_cell`` (int64) / ``col_frac`` (float64) and per row
#: ``row_cell`` / ``row_frac``: the grid cell and the fraction in it.
GridNodes = namedtuple("GridNodes", ["nodes", "col_cell", "col_frac", "row_cell", "row_frac"])
#: The tabulated projector-distortion correction ``u = u_d + c(s)``, ``s = (u_d - centre) * inv_half``: ``on``
#: (the projector is distorted), ``centre`` (px), ``inv_half`` (1 / px), in the arithmetic's float type.
Correction = namedtuple("Correction", ["on", "centre", "inv_half"])
#: ``world_from_cam``: ``rot (3, 3)``, ``tr (3,)`` (mm), in the arithmetic's float type.
WorldPose = namedtuple("WorldPose", ["rot", "tr"])
#: Everything the grid kernels take from a table (:meth:`GridTriangulationTable.kernel_table`): ``grid``
#: (:class:`GridNodes`), ``depth`` (:class:`~lightscan.geometry.fast_triangulate.DepthConsts`), ``correction``
#: (:class:`Correction`), ``world`` (:class:`WorldPose`) in the arithmetic's float type (float32 or float64),
#: ``newton`` (refine by Newton's method: ``projector_distortion="exact"`` and a distorted projector) and
#: ``projection`` (:class:`~lightscan.geometry.fast_triangulate.Projection`, float64, for Newton). The kernels take
#: its members one by one (``*table.kernel_table(dtype)``).
GridKernelTable = namedtuple("GridKernelTable", ["grid", "depth", "correction", "world", "newton", "projection"])


@njit(cache=True, error_model="numpy", inline="always")
def depth_row(ur, fy, top, diff, depth, corr, zr, valid_row):
    """Depth ``zr[c]`` (camera frame, NaN where invalid) of the projector coordinates ``ur`` of one row.

    ``depth``: :class:`~lightscan.geometry.fast_triangulate.DepthConsts`, ``corr``: :class:`Correction`.
    ``valid_row[c]``: the point lies in front of the camera and the projector (a NaN
    coordinate gives a NaN depth: invalid). Branch-free, so the loop vectorizes; it
    touches few arrays (each extra one costs the vectorizer a runtime alias check).
    """
    W = ur.shape[0]
    tz = depth.tz
    for c in range(W):
        u = ur[c]
        x = top[0, c] + fy * diff[0, c]
        y = top[1, c] + fy * diff[1, c]
        az = depth.az_x * x + depth.az_y * y + depth.az_0
        al = depth.alpha_x * x + depth.alpha_y * y + depth.alpha_0
        uu = u
        if corr.on:
            t = (u - corr.centre) * corr.inv_half
            acc = top[2 + CORRECTION_DEGREE, c] + fy * diff[2 + CORRECTION_DEGREE, c]
            for p in range(CORRECTION_DEGREE - 1, -1, -1):
                acc = acc * t + (top[2 + p, c] + fy * diff[2 + p, c])
            uu = u + acc
        z = (depth.beta - uu * tz) / (uu * az - al)
        ok = (z > 0.0) & (z < np.inf) & (z * az + tz > 0.0)
        zr[c] = z if ok else np.nan
        valid_row[c] = ok


@njit(cache=True, error_model="numpy")
def newton_row(ur, fy, top, diff, proj, zr, valid_row):
    """``projector_distortion="exact"``: refine the valid depths of a row by Newton's method (see fast_triangulate).

    In float64 whatever the row buffers' type: the ray is re-interpolated in float64 from
    ``top``, ``diff`` and the row fraction ``fy`` (float64); ``proj``: a
    :class:`~lightscan.geometry.fast_triangulate.Projection`.
    """
    rot = proj.rot
    tz = proj.tr[2]
    for c in range(ur.shape[0]):
        if valid_row[c]:
            x = np.float64(top[0, c]) + fy * np.float64(diff[0, c])
            y = np.float64(top[1, c]) + fy * np.float64(diff[1, c])
            az = rot[2, 0] * x + rot[2, 1] * y + rot[2, 2]
            z = _newton_depth(np.float64(zr[c]), x, y, np.float64(ur[c]), proj)
            ok = (z > 0.0) & (z < np.inf) & (z * az + tz > 0.0)
            zr[c] = z if ok else np.nan
            valid_row[c] = ok


@njit(cache=True, error_model="numpy", inline="always")
def write_points_row(points, r, fy, top, diff, zr, world, xyz):
    """``points[r, c] = R_w z (x, y, 1) + t_w`` (the interleaved output, unconditional stores; ``world``: :class:`WorldPose`).

    Computed into the planar row buffer ``xyz (3, W)`` (a vectorized loop), then interleaved by
    three strided copies (the stride-3 stores do not vectorize).
    """
    W = zr.shape[0]
    rw = world.rot
    tw = world.tr
    for c in range(W):
        z = zr[c]
        px = z * (top[0, c] + fy * diff[0, c])
        py = z * (top[1, c] + fy * diff[1, c])
        xyz[0, c] = rw[0, 0] * px + rw[0, 1] * py + rw[0, 2] * z + tw[0]
        xyz[1, c] = rw[1, 0] * px + rw[1, 1] * py + rw[1, 2] * z + tw[1]
        xyz[2, c] = rw[2, 0] * px + rw[2, 1] * py + rw[2, 2] * z + tw[2]
    for c in range(W):
        points[r, c, 0] = xyz[0, c]
        points[r, c, 1] = xyz[1, c]
        points[r, c, 2] = xyz[2, c]


@njit(parallel=True, cache=True, error_model="numpy")
def _grid_points_kernel(coord, mask, use_mask, g, depth, corr, world, newton, proj, nblocks, points, valid):
    """A coordinate map (``mask`` where ``use_mask``) -> ``points``, ``valid``.

    ``g, depth, corr, world, newton, proj``: the members of a float64 :class:`GridKernelTable`,
    given one by one (numba's parfor lowering rebuilds only named tuples that are arguments).
    """
    H = coord.shape[0]
    W = coord.shape[1]
    nq = g.nodes.shape[0]
    for blk in prange(nblocks):
        top = np.empty((nq, W), np.float64)
        diff = np.empty((nq, W), np.float64)
        ur = np.empty(W, np.float64)
        zr = np.empty(W, np.float64)
        xyz = np.empty((3, W), points.dtype)
        cur = -1
        for r in range(blk * H // nblocks, (blk + 1) * H // nblocks):
            iy = g.row_cell[r]
            if iy != cur:
                expand_grid_rows(g.nodes, iy, g.col_cell, g.col_frac, top, diff)
                cur = iy
            fy = g.row_frac[r]
            if use_mask:
                for c in range(W):
                    ur[c] = np.float64(coord[r, c]) if mask[r, c] else np.nan
            else:
                for c in range(W):
                    ur[c] = np.float64(coord[r, c])
            vr = valid[r]
            depth_row(ur, fy, top, diff, depth, corr, zr, vr)
            if newton:
                newton_row(ur, fy, top, diff, proj, zr, vr)
            write_points_row(points, r, fy, top, diff, zr, world, xyz)


def _bilinear(grid_q: np.ndarray, rows: np.ndarray, cols: np.ndarray, row_nodes, col_nodes) -> np.ndarray:
    """NumPy bilinear interpolation of ``grid_q (Q, Gy, Gx)`` at integer pixels -> (Q, N) (the kernel's formula)."""
    iy, fy = _cells(int(row_nodes[-1]) + 1, row_nodes)
    ix, fx = _cells(int(col_nodes[-1]) + 1, col_nodes)
    iy, fy, ix, fx = iy[rows], fy[rows], ix[cols], fx[cols]
    g = grid_q
    top = g[:, iy, ix] + fx * (g[:, iy, ix + 1] - g[:, iy, ix])
    bot = g[:, iy + 1, ix] + fx * (g[:, iy + 1, ix + 1] - g[:, iy + 1, ix])
    return top + fy * (bot - top)


@dataclass(frozen=True, eq=False)
class GridTriangulationTable:
    """Triangulation coefficients of one camera against projector columns or rows, on a coarse pixel grid.

    Build with :meth:`build`; :meth:`points` turns a projector-coordinate map into a
    :class:`PointMap`; :func:`lightscan.decode.kernels.phase_to_points` goes from the
    fringe captures straight to points with it. See the module notes for the errors.

    Attributes
    ----------
    axis : {"u", "v"}
    camera_size, projector_size : ImageSize
    step_px : int
        Grid step (camera px).
    node_cols, node_rows : (Gx,), (Gy,) int64
        Pixel columns and rows of the grid nodes (the last is always ``W - 1`` / ``H - 1``).
    rays_grid : (Gy, Gx, 2) float64
        Undistorted normalized ray coordinates ``(x, y)`` at the nodes.
    correction_grid : (Gy, Gx, 6) float64 or (0, 0, 6)
        The degree-5 correction ``u - u_d`` in ``s = (u_d - c_u) / (W_p / 2)`` (px) at the
        nodes; empty without projector distortion.
    projector_distortion : {"table", "exact"}
    max_ray_error_px : float
        Largest ray interpolation error found at the cell centres (camera px).
    max_correction_error_px : float
        Largest error of the interpolated correction (fit + interpolation) found at the
        cell centres (projector px); 0 without projector distortion.
    """

    axis: str
    camera_size: ImageSize
    projector_size: ImageSize
    step_px: int
    node_cols: np.ndarray
    node_rows: np.ndarray
    rays_grid: np.ndarray
    correction_grid: np.ndarray
    projector_distortion: str
    max_ray_error_px: float
    max_correction_error_px: float
    _grid: np.ndarray  # (Q, Gy, Gx) float64, the kernels' layout
    _col_cell: np.ndarray
    _col_frac: np.ndarray
    _row_cell: np.ndarray
    _row_frac: np.ndarray
    _corr_c: float
    _corr_inv_hw: float
    _consts: DepthConsts
    _rot: np.ndarray
    _tr: np.ndarray
    _kp: np.ndarray
    _dist: np.ndarray
    _distorted: bool
    _rw: np.ndarray
    _tw: np.ndarray

    @classmethod
    def build(
        cls,
        rig: RigModel,
        camera_index: int = 0,
        axis: Literal["u", "v"] = "u",
        *,
        step_px: int = GRID_STEP_PX,
        projector_distortion: Literal["table", "exact"] = "table",
    ) -> GridTriangulationTable:
        """Precompute the grid of camera ``camera_index`` of ``rig`` and measure its interpolation errors.

        Parameters
        ----------
        rig : RigModel
        camera_index : int
        axis : {"u", "v"}
            Triangulate against projector columns or rows.
        step_px : int
            Grid step in camera px (>= 1; 1 is exact per-pixel storage).
        projector_distortion : {"table", "exact"}
            ``"table"``: the interpolated correction only; ``"exact"``: plus 2 Newton steps.

        Returns
        -------
        GridTriangulationTable

        Raises
        ------
        InputError
            For a bad ``axis``, ``projector_distortion``, ``step_px``, ``camera_index`` or a non-RigModel.
        """
        if not isinstance(rig, RigModel):
            raise InputError(f"rig: expected a RigModel, got {type(rig).__name__}")
        check_choice(axis, ("u", "v"), "axis")
        check_choice(projector_distortion, ("table", "exact"), "projector_distortion")
        if isinstance(step_px, bool) or not isinstance(step_px, (int, np.integer)) or step_px < 1:
            raise InputError(f"step_px: expected an integer >= 1 (camera px), got {step_px!r}")
        g = rig_geometry(rig, camera_index, axis)
        consts, rot, tr, iaxis, corr_c, half = g.consts, g.rot, g.tr, g.iaxis, g.corr_c, g.half
        camera = rig.cameras[camera_index]
        projector = rig.projector
        h, w = camera.size.shape
        node_cols, node_rows = _nodes(w, int(step_px)), _nodes(h, int(step_px))

        def rays(cols, rows):
            uv = np.stack([cols.astype(np.float64), rows.astype(np.float64)], axis=-1)
            x, y = _matrix_to_normalized(camera, uv)
            return _undistort(camera, x, y) if camera.has_distortion else (x, y)

        gc, gr = np.meshgrid(node_cols, node_rows)
        x, y = rays(gc.ravel(), gr.ravel())
        gy, gx = node_rows.size, node_cols.size
        nq = _NQ if projector.has_distortion else 2
        grid = np.empty((nq, gy, gx))
        grid[0] = x.reshape(gy, gx)
        grid[1] = y.reshape(gy, gx)
        # check points: the centre of every cell, where bilinear interpolation is worst
        ci = (node_cols[:-1] + node_cols[1:]) // 2
        ri = (node_rows[:-1] + node_rows[1:]) // 2
        cc, rr = (a.ravel() for a in np.meshgrid(ci, ri))
        xc, yc = rays(cc, rr)
        interp = _bilinear(grid[:2], rr, cc, node_rows, node_cols)
        with np.errstate(invalid="ignore"):
            ray_err = np.hypot((interp[0] - xc) * camera.matrix[0, 0], (interp[1] - yc) * camera.matrix[1, 1])
        max_ray_err = float(np.nanmax(ray_err)) if np.isfinite(ray_err).any() else 0.0
        max_corr_err = 0.0
        if projector.has_distortion:
            _, _, _, _, coef = _fit_correction(x, y, consts, rot, tr, projector, iaxis, corr_c, half, checks=True)
            grid[2:] = coef.T.reshape(CORRECTION_DEGREE + 1, gy, gx)
            _, _, s_chk, d_chk, _ = _fit_correction(
                xc, yc, consts, rot, tr, projector, iaxis, corr_c, half, checks=True
            )
            ci_coef = _bilinear(grid[2:], rr, cc, node_rows, node_cols)  # (deg + 1, N)
            fit = ci_coef[CORRECTION_DEGREE][:, None]
            for p in range(CORRECTION_DEGREE - 1, -1, -1):
                fit = fit * s_chk + ci_coef[p][:, None]
            with np.errstate(invalid="ignore"):
                err = np.abs(fit - d_chk)
            max_corr_err = float(np.nanmax(err)) if np.isfinite(err).any() else 0.0
        grid = np.ascontiguousarray(grid)
        col_cell, col_frac = _cells(w, node_cols)
        row_cell, row_frac = _cells(h, node_rows)
        rays_grid = np.ascontiguousarray(np.moveaxis(grid[:2], 0, -1))
        correction_grid = (
            np.ascontiguousarray(np.moveaxis(grid[2:], 0, -1))
            if projector.has_distortion
            else np.zeros((0, 0, CORRECTION_DEGREE + 1))
        )
        for a in (grid, rays_grid, correction_grid, node_cols, node_rows):
            a.setflags(write=False)
        return cls(
            axis=axis,
            camera_size=camera.size,
            projector_size=projector.size,
            step_px=int(step_px),
            node_cols=node_cols,
            node_rows=node_rows,
            rays_grid=rays_grid,
            correction_grid=correction_grid,
            projector_distortion=projector_distortion,
            max_ray_error_px=max_ray_err,
            max_correction_error_px=max_corr_err,
            _grid=grid,
            _col_cell=col_cell,
            _col_frac=col_frac,
            _row_cell=row_cell,
            _row_frac=row_frac,
            **g.fields(),
        )

    @property
    def nbytes(self) -> int:
        """Memory held by the table (bytes): the grid and the per-column / per-row cell indices."""
        return int(
            self._grid.nbytes
            + self._col_cell.nbytes
            + self._col_frac.nbytes
            + self._row_cell.nbytes
            + self._row_frac.nbytes
        )

    @property
    def extent_px(self) -> int:
        """Projector width (``axis="u"``) or height (``"v"``) in px."""
        return self.projector_size.width if self.axis == "u" else self.projector_size.height

    def kernel_table(self, dtype: type | np.dtype = np.float64) -> GridKernelTable:
        """The table as the compiled kernels take it, its constants in ``dtype``'s arithmetic (internal).

        float32 rounds the depth constants, the correction's centre and scale and the world pose
        once; the grid nodes and Newton's projection stay float64.
        """
        f = np.float32 if np.dtype(dtype) == np.float32 else float
        return GridKernelTable(
            GridNodes(self._grid, self._col_cell, self._col_frac, self._row_cell, self._row_frac),
            DepthConsts(*(f(v) for v in self._consts)),
            Correction(self._distorted, f(self._corr_c), f(self._corr_inv_hw)),
            WorldPose(self._rw.astype(dtype), self._tw.astype(dtype)),
            self._distorted and self.projector_distortion == "exact",
            Projection(self._rot, self._tr, self._kp, self._dist, 0 if self.axis == "u" else 1),
        )

    def check_out(self, out: PointMap | None, dtype) -> tuple[np.ndarray, np.ndarray]:
        """Points and valid arrays to write: ``out``'s (checked) or new ones of ``dtype`` (internal)."""
        h, w = self.camera_size.shape
        if out is None:
            dt = np.dtype(dtype)
            if dt not in (np.float32, np.float64):
                raise InputError(f"dtype: expected float32 or float64, got {dt}")
            return np.empty((h, w, 3), dt), np.empty((h, w), bool)
        if not isinstance(out, PointMap):
            raise InputError(f"out: expected a PointMap or None, got {type(out).__name__}")
        points, valid = out.points_mm, out.valid
        if (
            points.shape != (h, w, 3)
            or points.dtype not in (np.float32, np.float64)
            or not points.flags.c_contiguous
            or not points.flags.writeable
            or valid.shape != (h, w)
        ):
            raise ShapeError(f"out: expected a PointMap of {w}x{h} with writeable C-contiguous float32/float64 points")
        return points, valid

    def points(
        self,
        coord_proj: np.ndarray,
        valid: np.ndarray | None = None,
        *,
        dtype: type = np.float32,
        out: PointMap | None = None,
    ) -> PointMap:
        """Triangulate a projector-coordinate map (like :meth:`TriangulationTable.points`).

        Parameters
        ----------
        coord_proj : (H, W) float32 or float64
            ``u_proj`` (``axis="u"``) or ``v_proj`` (projector px); NaN where unknown.
        valid : (H, W) bool or None
            Pixels to triangulate (besides a finite coordinate).
        dtype : float32 or float64
            Dtype of the new point map when ``out`` is None. float32 (the default, 27.6 MB at
            1920x1200 instead of 55 MB) rounds coordinates to ~6e-8 relative: 3e-5 mm at 500 mm.
        out : PointMap or None
            Point map of this camera's size (C-contiguous float32 or float64 points) to overwrite.

        Returns
        -------
        PointMap
            ``points_mm (H, W, 3)`` in the world frame, NaN where invalid (``valid`` False,
            coordinate not finite, point behind the camera or the projector, or Newton not converged).

        Raises
        ------
        CalibrationError
            When the map is not the size of the camera.
        ShapeError, InputError
            For a bad ``valid``, ``out``, ``dtype`` or coordinate dtype.
        """
        coord, mask, use_mask = check_coord_map(coord_proj, valid, self.camera_size)
        h = self.camera_size.height
        points, valid_out = self.check_out(out, dtype)
        _grid_points_kernel(coord, mask, use_mask, *self.kernel_table(), n_blocks(h), points, valid_out)
        return out if out is not None else PointMap(points, valid_out, "world", None)


# ---------------------------------------------------------------------------------------------------------------
# u + v: the two single-coordinate depths along the camera ray, combined by inverse-variance weights
# ---------------------------------------------------------------------------------------------------------------

#: A coordinate whose depth sensitivity ``|dz/dcoord|`` exceeds this multiple of the other's is degenerate (its
#: plane nearly contains the camera ray): its weight would be below ``1 / ratio**2`` (1e-4) of the other's, and its
#: depth, coordinate noise times the sensitivity, would only inflate the residual; the other is used alone.
DEGENERATE_SENSITIVITY_RATIO = 100.0
#: The row's depth takes 2 Newton steps on the distorted row along the camera ray, from the column's depth; a
#: row-only depth counts as a solution when the row error before the last step is within this (projector px;
#: the last step then leaves ~1e-6 px or less, Newton's method converging quadratically).
_UV_ACCEPT_PX = 1e-3


@njit(cache=True, error_model="numpy", inline="always")
def project_along_ray(z, ax, ay, az, proj):
    """Distorted projector ``(u_d, v_d)`` (px) of the point at depth ``z`` on a camera ray, and ``d(u_d, v_d)/dz`` (px/mm).

    ``(ax, ay, az)``: the ray ``(x, y, 1)`` rotated into the projector frame; ``proj``: a
    :class:`~lightscan.geometry.fast_triangulate.Projection` (its ``axis`` is not used).
    """
    tr = proj.tr
    kp = proj.kp
    dist = proj.dist
    k1 = dist[0]
    k2 = dist[1]
    p1 = dist[2]
    p2 = dist[3]
    k3 = dist[4]
    inv = 1.0 / (z * az + tr[2])
    xp = (z * ax + tr[0]) * inv
    yp = (z * ay + tr[1]) * inv
    dxp = (ax - xp * az) * inv
    dyp = (ay - yp * az) * inv
    r2 = xp * xp + yp * yp
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    dradial = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)
    xd = xp * radial + 2.0 * p1 * xp * yp + p2 * (r2 + 2.0 * xp * xp)
    yd = yp * radial + p1 * (r2 + 2.0 * yp * yp) + 2.0 * p2 * xp * yp
    dxd = (radial + 2.0 * xp * xp * dradial + 2.0 * p1 * yp + 6.0 * p2 * xp) * dxp + (
        2.0 * xp * yp * dradial + 2.0 * p1 * xp + 2.0 * p2 * yp
    ) * dyp
    dyd = (2.0 * xp * yp * dradial + 2.0 * p1 * xp + 2.0 * p2 * yp) * dxp + (
        radial + 2.0 * yp * yp * dradial + 6.0 * p1 * yp + 2.0 * p2 * xp
    ) * dyp
    u = kp[0, 0] * xd + kp[0, 1] * yd + kp[0, 2]
    v = kp[1, 1] * yd + kp[1, 2]
    return u, v, kp[0, 0] * dxd + kp[0, 1] * dyd, kp[1, 1] * dyd


@njit(parallel=True, cache=True, error_model="numpy")
def _grid_uv_kernel(
    u, v, mask, use_mask, g, depth_u, corr_u, depth_v, corr_off, world, proj, max_res, nblocks, points, valid, residual
):
    """Maps ``u``, ``v`` (``mask`` where ``use_mask``) -> the combined ``points``, ``valid``, ``residual`` (mm).

    ``g``/``depth_u``/``corr_u``/``world``/``proj``: members of the column table's float64
    :class:`GridKernelTable`; ``depth_v``: the row table's depth constants, ``corr_off`` a
    :class:`Correction` that is off (the undistorted-row depth, Newton's start where the column
    has none). Given one by one like :func:`_grid_points_kernel`; the outputs are plain arrays
    (writes through a named tuple's field inside ``prange`` are lost). ``max_res``: mm, ``inf`` for none.
    """
    H = u.shape[0]
    W = u.shape[1]
    nq = g.nodes.shape[0]
    ratio = DEGENERATE_SENSITIVITY_RATIO
    rot = proj.rot
    tz = proj.tr[2]
    for blk in prange(nblocks):
        top = np.empty((nq, W), np.float64)
        diff = np.empty((nq, W), np.float64)
        ur = np.empty(W, np.float64)
        vr = np.empty(W, np.float64)
        zu = np.empty(W, np.float64)
        z0 = np.empty(W, np.float64)
        ok_row = np.empty(W, np.bool_)
        xyz = np.empty((3, W), points.dtype)
        cur = -1
        for r in range(blk * H // nblocks, (blk + 1) * H // nblocks):
            iy = g.row_cell[r]
            if iy != cur:
                expand_grid_rows(g.nodes, iy, g.col_cell, g.col_frac, top, diff)
                cur = iy
            fy = g.row_frac[r]
            if use_mask:
                for c in range(W):
                    m = mask[r, c]
                    ur[c] = np.float64(u[r, c]) if m else np.nan
                    vr[c] = np.float64(v[r, c]) if m else np.nan
            else:
                for c in range(W):
                    ur[c] = np.float64(u[r, c])
                    vr[c] = np.float64(v[r, c])
            depth_row(ur, fy, top, diff, depth_u, corr_u, zu, ok_row)
            depth_row(vr, fy, top, diff, depth_v, corr_off, z0, ok_row)
            valid_row = valid[r]
            res_row = residual[r]
            for c in range(W):
                x = top[0, c] + fy * diff[0, c]
                y = top[1, c] + fy * diff[1, c]
                ax = rot[0, 0] * x + rot[0, 1] * y + rot[0, 2]
                ay = rot[1, 0] * x + rot[1, 1] * y + rot[1, 2]
                az = rot[2, 0] * x + rot[2, 1] * y + rot[2, 2]
                a = zu[c]
                has_u = a == a
                target = vr[c]
                # the row's depth: Newton on the distorted row along the ray, from the column's depth (the
                # undistorted row's where the column has none); two steps, unrolled and branch-free
                b = a if has_u else z0[c]
                _, pv, du, dv = project_along_ray(b, ax, ay, az, proj)  # d(u_d, v_d)/dz: the weights
                b = b - (pv - target) / dv
                _, pv, _, dpv = project_along_ray(b, ax, ay, az, proj)
                g_px = pv - target
                b = b - g_px / dpv
                # alone, the row needs a converged depth in front of both devices; next to a column, any finite
                # one (an inconsistent row then shows as a large residual: ``max_res`` masks it)
                solved = (np.abs(g_px) <= _UV_ACCEPT_PX) & (b > 0.0) & (b * az + tz > 0.0)
                has_v = (b == b) & (b < np.inf) & (b > -np.inf) & (solved | has_u)
                # |dz/du| > ratio |dz/dv|  <=>  |dv/dz| > ratio |du/dz|
                use_u = has_u & ~(has_v & (np.abs(dv) > ratio * np.abs(du)))
                use_v = has_v & ~(has_u & (np.abs(du) > ratio * np.abs(dv)))
                both = use_u & use_v
                q = dv * dv / (du * du + dv * dv)  # weight of z_v: (dz/du)^2 / ((dz/du)^2 + (dz/dv)^2)
                z = a + q * (b - a) if both else (a if use_u else b)
                res = np.abs(a - b) * np.sqrt(x * x + y * y + 1.0) if both else np.nan
                ok = (use_u | use_v) & ~(res > max_res) & (z > 0.0) & (z * az + tz > 0.0)
                zu[c] = z if ok else np.nan
                res_row[c] = res if ok | (res > max_res) else np.nan
                valid_row[c] = ok
            write_points_row(points, r, fy, top, diff, zu, world, xyz)


def n_blocks(height: int) -> int:
    """Row blocks for the ``prange`` loops: 4 per thread, at least 16 rows each."""
    return max(1, min(4 * numba.get_num_threads(), height // 16))


def _warm_up(*, product_only: bool = False) -> None:
    """Compile the grid kernels (one axis and u + v) for float32/float64 maps and points, with and without distortion.

    ``product_only``: only what :func:`triangulate_fast` runs (float64 coordinates and points,
    with a mask; one axis and u + v), for the set-up of the default scan.
    """
    from lightscan.geometry.camera import CameraModel
    from lightscan.geometry.pose import Pose

    cam = CameraModel.from_fov(ImageSize(8, 4), 0.8, distortion=[-0.05, 0, 0, 0, 0])
    for pd in ([0.02, 0, 0, 0, 0], [0, 0, 0, 0, 0]):
        proj = CameraModel.from_fov(ImageSize(8, 4), 0.7, distortion=pd)
        rig = RigModel.single(cam, proj, Pose.from_rvec_tvec([0, -0.2, 0], [-100, 0, 0]))
        table = GridTriangulationTable.build(rig, step_px=2)
        for dt in (np.float64,) if product_only else (np.float32, np.float64):
            coord = np.full((4, 8), 3.0, dt)
            table.points(coord, np.ones((4, 8), bool), dtype=dt)
            if not product_only:
                table.points(coord, dtype=dt)
        table_v = GridTriangulationTable.build(rig, axis="v", step_px=2)
        corr = Correspondence(np.full((4, 8), 3.0), np.full((4, 8), 2.0), np.ones((4, 8), bool), proj.size)
        for dt in (np.float64,) if product_only else (np.float32, np.float64):
            _uv_points(table, table_v, corr, dt, None)


# ---------------------------------------------------------------------------------------------------------------
# The product path: cached tables per calibration
# ---------------------------------------------------------------------------------------------------------------

#: Largest distance (mm) between :func:`triangulate_fast` and ``triangulate(..., projector_distortion="exact")``
#: promised for rigs like the default virtual rig (resolution scale >= 0.5) at working distances up to 1 m: the
#: ray interpolation of the grid (``max_ray_error_px``, ~1e-3 camera px at full size, more when the cells span a
#: larger angle) times the depth sensitivity ``z**2 / (f b)``, plus the tabulated projector-distortion correction
#: (``max_correction_error_px``, ~1e-4 projector px: ~2e-5 mm) and float64 rounding. Measured: 1.1e-3 mm on the
#: default rig (1280x1024), 5.4e-3 mm at scale 0.5, 7e-4 mm on the benchmark view; 4x below a 3-step phase noise
#: of ~0.04 mm. Asserted by the tests of the product path.
FAST_TRIANGULATION_TOLERANCE_MM = 1e-2
#: Tables kept by :func:`cached_table` (each ~0.6 MB at 1920x1200).
TABLE_CACHE_SIZE = 8


def _rig_key(rig: RigModel) -> str:
    return json.dumps(rig.to_dict(), sort_keys=True)


@functools.lru_cache(maxsize=TABLE_CACHE_SIZE)
def _cached_table(key: str, camera_index: int, axis: str) -> GridTriangulationTable:
    return GridTriangulationTable.build(
        RigModel.from_dict(json.loads(key)),
        camera_index,
        "u" if axis == "u" else "v",
        projector_distortion="table",
    )


def cached_table(rig: RigModel, camera_index: int = 0, axis: Literal["u", "v"] = "u") -> GridTriangulationTable:
    """The :class:`GridTriangulationTable` (``projector_distortion="table"``, default step) of a calibration, cached.

    The tabulated projector-distortion correction (within ``max_correction_error_px``, 6e-5 px on the
    default rig) rather than the 2 Newton steps of ``"exact"``, which cost 12x the triangulation
    (243 ms against 20 ms at 1920x1200) for a difference far below the tolerance.

    Tables are immutable; the cache is keyed by the rig's parameters (its ``to_dict``), the
    camera index and the axis, and keeps the last :data:`TABLE_CACHE_SIZE` tables, so a scan,
    a reconstruction or a real-time loop builds each table once per calibration.

    Raises
    ------
    InputError
        For a non-RigModel, a bad camera index or axis.
    """
    if not isinstance(rig, RigModel):
        raise InputError(f"rig: expected a RigModel, got {type(rig).__name__}")
    check_choice(axis, ("u", "v"), "axis")
    rig._check_index(camera_index)
    return _cached_table(_rig_key(rig), int(camera_index), axis)


def _uv_points(
    table_u: GridTriangulationTable,
    table_v: GridTriangulationTable,
    corr: Correspondence,
    dtype: type,
    max_residual_mm: float | None,
) -> PointMap:
    """Run :func:`_grid_uv_kernel` on the two ``"table"`` tables of one camera (internal)."""
    assert corr.u_proj is not None and corr.v_proj is not None  # the caller resolved "uv"
    u, mask, use_mask = check_coord_map(corr.u_proj, corr.valid, table_u.camera_size)
    v, _, _ = check_coord_map(corr.v_proj, None, table_v.camera_size)
    points, valid = table_u.check_out(None, dtype)
    h, w = table_u.camera_size.shape
    residual = np.empty((h, w), np.float64)
    ku = table_u.kernel_table()
    kv = table_v.kernel_table()
    assert not ku.newton  # the cached tables use the tabulated correction
    corr_off = Correction(False, ku.correction.centre, ku.correction.inv_half)
    max_res = np.inf if max_residual_mm is None else float(max_residual_mm)
    _grid_uv_kernel(
        u, v, mask, use_mask, ku.grid, ku.depth, ku.correction, kv.depth, corr_off, ku.world, ku.projection,
        max_res, n_blocks(h), points, valid, residual,
    )  # fmt: skip
    return PointMap(points, valid, "world", residual)


def triangulate_fast(
    corr: Correspondence,
    rig: RigModel,
    camera_index: int = 0,
    *,
    dtype: type = np.float64,
    method: Method = "auto",
    max_residual_mm: float | None = None,
) -> PointMap:
    """Triangulate a correspondence through the cached grid tables: the product path's triangulation.

    ``"u"`` (``"v"``): the camera ray against the projector column ``u_proj`` (row ``v_proj``),
    with the projector's lens distortion from the table's fitted correction — the constraint of
    ``triangulate(..., method="u")`` (``"v"``).

    ``"uv"``: the depth ``z`` (camera frame, mm) along the camera ray from each coordinate, ``z_u``
    from the column table and ``z_v`` by 2 Newton steps on the *distorted* row along the ray
    started at ``z_u`` (the row table's coefficients are not used: on a horizontal baseline the rows
    carry little depth, and the row table's fitted distortion correction is ill-conditioned — errors
    of millimetres — while the forward projection is exact), combined by inverse-variance weights.
    The camera pixel is taken as exact and the projector coordinates as the noisy measurements: the
    variance of ``z_a`` is ``sigma_a**2 (dz/da)**2`` with ``dz/da = 1 / (da_d/dz)`` (mm per
    projector px) from the forward projection at ``z_u``, ``sigma_a`` the coordinate's standard
    deviation. A :class:`~lightscan.decode.Correspondence` has one ``uncertainty_px`` per pixel for
    both coordinates, so ``sigma`` cancels and the weights are ``1 / (dz/da)**2``:
    ``z = z_u + (z_v - z_u) (dz/du)**2 / ((dz/du)**2 + (dz/dv)**2)`` (one Gauss-Newton step of the
    maximum-likelihood depth). Where one coordinate has no solution (not decoded, not in front of
    both devices; a row alone must also converge) or is degenerate (its plane nearly contains the
    camera ray: ``|dz/da|`` more than :data:`DEGENERATE_SENSITIVITY_RATIO` times the other's), the
    other is used alone. An inconsistent row next to a valid column gives a large residual, not a
    dropped row: use ``max_residual_mm`` to mask such pixels.

    This differs from ``triangulate(..., method="uv")``, the midpoint of the common perpendicular
    of the camera ray and the projector ray of ``(u_proj, v_proj)``: that estimator treats both rays
    alike, so a noisy ``v_proj`` (weak depth information on a horizontal baseline) moves the
    point across the camera ray by about half its error; here the point stays on the camera ray and
    each coordinate counts by how well it determines depth. Both are principled; this one matches
    the measurement (projector coordinates decoded with noise at an exact camera pixel).

    Parameters
    ----------
    corr : Correspondence
        Projector coordinates per pixel of camera ``camera_index`` (projector px).
    rig : RigModel
    camera_index : int
    dtype : float32 or float64
        Dtype of the points (float64 by default, like :func:`triangulate`); the arithmetic is float64.
    method : {"auto", "u", "v", "uv"}, default "auto"
        ``"auto"``: ``"uv"`` when both coordinates are decoded, else the one there is.
    max_residual_mm : float or None, default None
        With ``"uv"``: pixels whose residual exceeds this (mm) are invalid; pixels where one
        coordinate was used alone (residual NaN) are kept. Giving it for ``"u"`` or ``"v"`` raises.

    Returns
    -------
    PointMap
        World frame, NaN where invalid. ``"u"``/``"v"``: ``residual_mm`` None; within
        :data:`FAST_TRIANGULATION_TOLERANCE_MM` of ``triangulate(corr, rig, camera_index,
        method=method, projector_distortion="exact")`` with the same valid mask but at pixels
        where Newton's method or the in-front tests sit on a threshold. ``"uv"``: ``residual_mm
        (H, W)`` float64, ``|z_u - z_v| |(x, y, 1)|`` (mm) — the distance along the camera ray
        between the two single-coordinate points — NaN where only one coordinate was used or the
        pixel is invalid; with exact correspondences the points are within the same tolerance
        of the truth and the residual is ~0.

    Raises
    ------
    CalibrationError
        When ``corr`` does not match the camera or the projector of ``rig``.
    InputError
        For a non-Correspondence, a bad camera index, an unknown ``method`` or one the
        correspondence lacks (the message lists the valid choices), or ``max_residual_mm``
        not > 0 or given for a one-coordinate method.

    Examples
    --------
    >>> from lightscan.sim.default_rig import scaled_rig_model
    >>> rig = scaled_rig_model(0.125)
    >>> h, w = rig.cameras[0].size.shape
    >>> u = np.full((h, w), rig.projector.size.width / 2)
    >>> pm = triangulate_fast(Correspondence(u, None, np.ones((h, w), bool), rig.projector.size), rig)
    >>> pm.points_mm.shape == (h, w, 3), bool(pm.valid.any()), pm.residual_mm is None
    (True, True, True)
    """
    resolved, max_residual_mm = check_triangulation_inputs(corr, rig, camera_index, method, max_residual_mm)
    if resolved == "uv":
        table_u, table_v = cached_table(rig, camera_index, "u"), cached_table(rig, camera_index, "v")
        return _uv_points(table_u, table_v, corr, dtype, max_residual_mm)
    axis: Literal["u", "v"] = "u" if resolved == "u" else "v"
    coord = corr.u_proj if axis == "u" else corr.v_proj
    assert coord is not None  # _resolve_method checked it is decoded
    return cached_table(rig, camera_index, axis).points(coord, corr.valid, dtype=dtype)
