"""Ray-plane triangulation from per-pixel coefficients precomputed from the calibration.

A :class:`TriangulationTable` is built once per rig and camera. For every camera
pixel it holds the undistorted normalized coordinates ``(x, y)`` of its ray (or, for a
camera without lens distortion, nothing: they are an affine function of the pixel,
computed on the fly). With the ray ``X = z (x, y, 1)`` (``z``: depth in the camera
frame) and ``a = R (x, y, 1)`` its direction in the projector frame
(``proj_from_cam = (R, t)``), the projector column of the point is

    u_p = (alpha z + beta) / (a_z z + t_z),    alpha = K_p[0] . a,  beta = K_p[0] . t,

so the depth follows from ``u_p`` in a few multiply-adds,

    z = (beta - u_p t_z) / (u_p a_z - alpha),

and ``P_world = R_w z (x, y, 1) + t_w``. ``alpha`` and ``a_z`` are affine in ``(x, y)``
with constants of the rig, so per pixel only ``(x, y)`` is stored (16 bytes). Rows
(``axis="v"``) use ``K_p[1]`` instead of ``K_p[0]``.

Projector lens distortion: the rays of one projector column then do not form a plane.
Along each camera pixel's ray, the distorted column ``u_d`` the projector sees and the
undistorted column ``u`` of the formula above are related by a smooth 1D function; the
table stores, per pixel, a degree-5 polynomial ``u = u_d + c(s)`` in the normalized column
``s = (u_d - c_u) / (W_p / 2)`` (float32, 24 bytes), fitted by least squares at build time to exact
samples: points along the ray projected with and without the distortion (forward
projection, no iteration), over the projector width plus a margin.

- ``projector_distortion="table"`` (default): the correction only — a few more
  multiply-adds. Its largest error over the fit range, measured at build time on
  points between the fit nodes, is :attr:`TriangulationTable.max_fit_error_px`
  (1.8e-5 px for the default rig, k1 = 0.02; multiply by the depth sensitivity,
  ~0.1-1 mm/px, for mm). Building it at 1920x1200 takes seconds (NumPy, once per rig).
- ``projector_distortion="exact"``: the corrected value then starts Newton's method on
  the depth along the camera ray against the distorted projector coordinate (2 fixed
  steps: 1e-5 px -> 1e-10 -> rounding; pixels whose residual before the last step exceeds
  1e-6 px are invalid) — the exact constraint of :func:`triangulate` with
  ``projector_distortion="exact"``.

Without projector distortion the closed form is exact and neither runs.

The per-pixel table is 40 bytes per pixel (92 MB at 1920x1200): reading it dominates
:meth:`TriangulationTable.points`. :class:`lightscan.geometry.grid_triangulate.GridTriangulationTable`
stores the same quantities on a coarse pixel grid (0.6 MB) and interpolates them, within
1e-3 camera px / 1e-4 projector px; it is the table of the fused real-time path
:func:`lightscan.decode.kernels.phase_to_points`.

Agreement with :func:`lightscan.geometry.triangulate` (same correspondence, same
rig, ``"exact"`` or no projector distortion): same valid mask, points within
:data:`TABLE_TOLERANCE_MM` (floating-point rounding of a different but exact formula). Not done: ray-ray (``"uv"``)
triangulation and ``projector_distortion="ignore"``; use :func:`triangulate` for those.
"""

from __future__ import annotations

from collections import namedtuple
from dataclasses import dataclass
from typing import Any, Literal

import numba
import numpy as np
from numba import njit, prange

from lightscan._core.errors import CalibrationError, InputError, ShapeError
from lightscan._core.types import ImageSize
from lightscan._core.validation import check_choice
from lightscan.geometry.pointmap import PointMap
from lightscan.geometry.rig_model import RigModel
from lightscan.geometry.triangulate import _matrix_to_normalized, _undistort

__all__ = [
    "CORRECTION_DEGREE",
    "TABLE_TOLERANCE_MM",
    "DepthConsts",
    "Projection",
    "RigGeometry",
    "TriangulationTable",
    "check_coord_map",
    "rig_geometry",
]

#: Largest difference to :func:`triangulate` expected at working distances below 10 m (mm).
TABLE_TOLERANCE_MM = 1e-6

#: Newton steps of ``projector_distortion="exact"``, started from the tabulated correction (~1e-5 px).
_NEWTON_STEPS = 2
#: Fit of the per-pixel distortion correction: polynomial degree, nodes, margin beyond the projector (fraction).
CORRECTION_DEGREE = 5
_FIT_NODES = 12
_FIT_MARGIN = 0.04
_NEWTON_ACCEPT_PX = 1e-6

#: The depth ``z`` along a camera ray ``z (x, y, 1)`` from the projector coordinate ``c`` of one axis:
#: ``z = (beta - c tz) / (c az - alpha)`` with ``alpha = alpha_x x + alpha_y y + alpha_0`` (``K_p[axis] . R``),
#: ``az = az_x x + az_y y + az_0`` (the third row of ``R``), ``beta = K_p[axis] . t`` (px mm) and ``tz = t_z``
#: (mm), ``(R, t)`` = ``proj_from_cam``. A numba named tuple of 8 floats (float32 or float64).
DepthConsts = namedtuple("DepthConsts", ["alpha_x", "alpha_y", "alpha_0", "az_x", "az_y", "az_0", "beta", "tz"])
#: The projector as Newton's method sees it: ``rot (3, 3)``, ``tr (3,)`` (mm) = ``proj_from_cam``, ``kp (3, 3)``
#: its matrix, ``dist (5,)`` its OpenCV distortion, ``axis`` 0 (columns) or 1 (rows); all float64.
Projection = namedtuple("Projection", ["rot", "tr", "kp", "dist", "axis"])


@njit(cache=True, error_model="numpy")
def _newton_depth(z, x, y, target, proj):
    """Depth along the camera ray ``z (x, y, 1)`` whose distorted projector coordinate ``proj.axis`` is ``target``.

    ``proj``: a :class:`Projection`. A fixed number of Newton steps (no data-dependent exit, so the pixel loop vectorizes);
    returns NaN unless the residual before the last step is within ``_NEWTON_ACCEPT_PX``.
    """
    rot = proj.rot
    tr = proj.tr
    kp = proj.kp
    dist = proj.dist
    axis = proj.axis
    ax = rot[0, 0] * x + rot[0, 1] * y + rot[0, 2]
    ay = rot[1, 0] * x + rot[1, 1] * y + rot[1, 2]
    az = rot[2, 0] * x + rot[2, 1] * y + rot[2, 2]
    k1 = dist[0]
    k2 = dist[1]
    p1 = dist[2]
    p2 = dist[3]
    k3 = dist[4]
    g = np.inf
    for _ in range(_NEWTON_STEPS):
        inv = 1.0 / (z * az + tr[2])
        xp = (z * ax + tr[0]) * inv
        yp = (z * ay + tr[1]) * inv
        dxp = (ax - xp * az) * inv
        dyp = (ay - yp * az) * inv
        r2 = xp * xp + yp * yp
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        dradial = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)
        yd = yp * radial + p1 * (r2 + 2.0 * yp * yp) + 2.0 * p2 * xp * yp
        dyd_dx = 2.0 * xp * yp * dradial + 2.0 * p1 * xp + 2.0 * p2 * yp
        dyd_dy = radial + 2.0 * yp * yp * dradial + 6.0 * p1 * yp + 2.0 * p2 * xp
        dyd = dyd_dx * dxp + dyd_dy * dyp
        if axis == 1:
            value = kp[1, 1] * yd + kp[1, 2]
            deriv = kp[1, 1] * dyd
        else:
            xd = xp * radial + 2.0 * p1 * xp * yp + p2 * (r2 + 2.0 * xp * xp)
            dxd_dx = radial + 2.0 * xp * xp * dradial + 2.0 * p1 * yp + 6.0 * p2 * xp
            dxd_dy = 2.0 * xp * yp * dradial + 2.0 * p1 * xp + 2.0 * p2 * yp
            value = kp[0, 0] * xd + kp[0, 1] * yd + kp[0, 2]
            deriv = kp[0, 0] * (dxd_dx * dxp + dxd_dy * dyp) + kp[0, 1] * dyd
        g = value - target
        z = z - g / deriv
    return z if abs(g) <= _NEWTON_ACCEPT_PX else np.nan


@njit(cache=True, error_model="numpy")
def _ray_xy(tabulated, xy, r, c, fx_c, s_c, cx_c, fy_c, cy_c):
    if tabulated:
        return xy[r, c, 0], xy[r, c, 1]
    y = (r - cy_c) / fy_c
    return (c - cx_c - s_c * y) / fx_c, y


@njit(parallel=True, cache=True, error_model="numpy")
def _points_kernel(
    coord, mask, use_mask, xy, affine, dc, corr, corr_c, corr_inv_hw, newton, proj, rw, tw, nblocks, points, valid
):
    H = coord.shape[0]
    W = coord.shape[1]
    tabulated = xy.shape[0] > 0
    corrected = corr.shape[0] > 0
    fx_c = affine[0]
    s_c = affine[1]
    cx_c = affine[2]
    fy_c = affine[3]
    cy_c = affine[4]
    al_x = dc.alpha_x
    al_y = dc.alpha_y
    al_0 = dc.alpha_0
    az_x = dc.az_x
    az_y = dc.az_y
    az_0 = dc.az_0
    beta = dc.beta
    tz = dc.tz
    for blk in prange(nblocks):
        xr = np.empty(W, np.float64)
        yr = np.empty(W, np.float64)
        zr = np.empty(W, np.float64)
        for r in range(blk * H // nblocks, (blk + 1) * H // nblocks):
            # pass 1 (contiguous, branch-free: NaN flows through invalid pixels, so it vectorizes): the depth
            for c in range(W):
                u = np.float64(coord[r, c])
                x, y = _ray_xy(tabulated, xy, r, c, fx_c, s_c, cx_c, fy_c, cy_c)
                az = az_x * x + az_y * y + az_0
                al = al_x * x + al_y * y + al_0
                uu = u
                if corrected:
                    t = (u - corr_c) * corr_inv_hw
                    acc = np.float64(corr[r, c, CORRECTION_DEGREE])
                    for p in range(CORRECTION_DEGREE - 1, -1, -1):
                        acc = acc * t + corr[r, c, p]
                    uu = u + acc
                z = (beta - uu * tz) / (uu * az - al)
                if newton:
                    z = _newton_depth(z, x, y, u, proj)
                ok = (z > 0.0) & (z < np.inf) & (z * az + tz > 0.0)
                if use_mask:
                    ok = ok & mask[r, c]
                xr[c] = x
                yr[c] = y
                zr[c] = z if ok else np.nan  # one select; NaN then flows into all three coordinates
                valid[r, c] = ok
            # pass 2: the interleaved (H, W, 3) output, unconditional stores
            for c in range(W):
                z = zr[c]
                px = z * xr[c]
                py = z * yr[c]
                points[r, c, 0] = rw[0, 0] * px + rw[0, 1] * py + rw[0, 2] * z + tw[0]
                points[r, c, 1] = rw[1, 0] * px + rw[1, 1] * py + rw[1, 2] * z + tw[1]
                points[r, c, 2] = rw[2, 0] * px + rw[2, 1] * py + rw[2, 2] * z + tw[2]


def _project_axis(points_proj: np.ndarray, projector, iaxis: int, distort: bool) -> np.ndarray:
    """Pixel coordinate ``iaxis`` of points in the projector frame (NaN behind it)."""
    z = points_proj[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        xy = points_proj[..., :2] / np.where(z > 0, z, np.nan)[..., None]
    if distort:
        xy = projector.distort_normalized(xy)
    k = projector.matrix
    if iaxis == 0:
        return k[0, 0] * xy[..., 0] + k[0, 1] * xy[..., 1] + k[0, 2]
    return k[1, 1] * xy[..., 1] + k[1, 2]


def _fit_correction(x, y, consts, rot, tr, projector, iaxis, centre, half, rows_per_chunk=1 << 15, checks=False):
    """Per-pixel least-squares polynomial of ``u - u_d`` in ``s = (u_d - centre) / half``; returns (coeffs (N, deg + 1) f32, max error px).

    With ``checks=True`` also the exact check samples ``(s_c, delta_c)`` (each (N, nodes), NaN where
    there is none) between the fit nodes, and the coefficients in float64.
    """
    n = x.size
    chk_s = np.full((n, _FIT_NODES), np.nan) if checks else None
    chk_d = np.full((n, _FIT_NODES), np.nan) if checks else None
    out64 = np.full((n, CORRECTION_DEGREE + 1), np.nan) if checks else None
    deg = CORRECTION_DEGREE
    lo, hi = -0.5 - _FIT_MARGIN * 2 * half, 2 * half - 0.5 + _FIT_MARGIN * 2 * half
    # Chebyshev nodes on [0, 1] for the fit, the midpoints between them for the check
    t = np.cos(np.pi * (np.arange(2 * _FIT_NODES) + 0.5) / (2 * _FIT_NODES))[::-1]
    t01 = (t + 1) / 2
    t_fit, t_chk = t01[0::2], t01[1::2]
    out = np.full((n, deg + 1), np.nan, np.float32)
    max_err = 0.0
    al_x, al_y, al_0, az_x, az_y, az_0, beta, tz = consts
    for start in range(0, n, rows_per_chunk):
        sl = slice(start, min(n, start + rows_per_chunk))
        xs, ys = x[sl, None], y[sl, None]
        az = az_x * xs + az_y * ys + az_0
        al = al_x * xs + al_y * ys + al_0
        # the undistorted columns a point in front of both devices can have: u(z) between its limits
        with np.errstate(divide="ignore", invalid="ignore"):
            z_lo = np.where(az > 0, np.maximum(0.0, -tz / az), 0.0) + 1e-6
            z_hi = np.where(az < 0, -tz / az - 1e-6, 1e9)
            u_a = (al * z_lo + beta) / (az * z_lo + tz)
            u_b = (al * z_hi + beta) / (az * z_hi + tz)
        u0 = np.clip(np.minimum(u_a, u_b), lo, hi)
        u1 = np.clip(np.maximum(u_a, u_b), lo, hi)
        samples = []
        for tt in (t_fit, t_chk):
            uu = u0 + (u1 - u0) * tt[None, :]
            with np.errstate(divide="ignore", invalid="ignore"):
                z = (beta - uu * tz) / (uu * az - al)  # exact undistorted-plane depth
                ok = (z > 0) & (z * az + tz > 0) & (u1 > u0)
                z = np.where(ok, z, np.nan)
            pts_cam = np.stack([z * xs, z * ys, z], axis=-1)
            pts_proj = pts_cam @ rot.T + tr
            ud = _project_axis(pts_proj, projector, iaxis, distort=True)
            samples.append((ud, uu - ud))
        (ud, delta), (ud_c, delta_c) = samples
        s = (ud - centre) / half
        good = np.isfinite(s) & np.isfinite(delta)
        s = np.where(good, s, 0.0)
        v = np.empty((*s.shape, deg + 1))
        v[..., 0] = good
        for p in range(1, deg + 1):
            v[..., p] = v[..., p - 1] * s
        d = np.where(good, delta, 0.0)
        ata = np.matmul(v.transpose(0, 2, 1), v)
        atb = np.matmul(v.transpose(0, 2, 1), d[..., None])[..., 0]
        solvable = good.sum(axis=1) > deg
        ata[~solvable] = np.eye(deg + 1)
        coef = np.linalg.solve(ata, atb[..., None])[..., 0]
        coef[~solvable] = np.nan
        out[sl] = coef
        sc = (ud_c - centre) / half
        if chk_s is not None and chk_d is not None and out64 is not None:
            chk_s[sl] = sc
            chk_d[sl] = delta_c
            out64[sl] = coef
        c32 = coef.astype(np.float32).astype(np.float64)  # as stored
        fit_c = c32[:, deg, None]
        for p in range(deg - 1, -1, -1):
            fit_c = fit_c * sc + c32[:, p, None]
        with np.errstate(invalid="ignore"):
            err = np.abs(fit_c - delta_c)
        if np.isfinite(err).any():
            max_err = max(max_err, float(np.nanmax(err)))
    if checks:
        return out, max_err, chk_s, chk_d, out64
    return out, max_err


@dataclass(frozen=True, eq=False)
class TriangulationTable:
    """Per-pixel triangulation coefficients of one camera of a rig against projector columns or rows.

    Build with :meth:`build`; then :meth:`points` turns a projector-coordinate map into
    a :class:`PointMap` in the rig's world frame in a few multiply-adds per pixel.

    Attributes
    ----------
    axis : {"u", "v"}
        Projector columns (``u_proj``) or rows (``v_proj``).
    camera_size : ImageSize
    projector_size : ImageSize
    rays_xy : (H, W, 2) float64 or (0, 0, 2)
        Undistorted normalized coordinates of each pixel's ray (NaN where the
        undistortion did not converge); empty for a camera without distortion.
    correction : (H, W, 6) float32 or (0, 0, 6)
        Per-pixel degree-5 polynomial ``u - u_d`` in ``s = (u_d - c_u) / (W_p / 2)`` (px); empty without
        projector distortion (see the module notes).
    projector_distortion : {"table", "exact"}
    max_fit_error_px : float
        Largest error of the correction found at build time (0 without projector distortion).
    """

    axis: str
    camera_size: ImageSize
    projector_size: ImageSize
    rays_xy: np.ndarray
    correction: np.ndarray
    projector_distortion: str
    max_fit_error_px: float
    _corr_c: float
    _corr_inv_hw: float
    _affine: np.ndarray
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
        projector_distortion: Literal["table", "exact"] = "table",
    ) -> TriangulationTable:
        """Precompute the coefficients of camera ``camera_index`` of ``rig``.

        Parameters
        ----------
        rig : RigModel
        camera_index : int
        axis : {"u", "v"}
            Triangulate against projector columns or rows.
        projector_distortion : {"table", "exact"}
            How the projector's lens distortion is honoured (see the module notes).

        Returns
        -------
        TriangulationTable

        Raises
        ------
        InputError
            For a bad ``axis``, ``projector_distortion``, ``camera_index`` or a non-RigModel.
        """
        if not isinstance(rig, RigModel):
            raise InputError(f"rig: expected a RigModel, got {type(rig).__name__}")
        check_choice(axis, ("u", "v"), "axis")
        check_choice(projector_distortion, ("table", "exact"), "projector_distortion")
        g = rig_geometry(rig, camera_index, axis)
        camera = rig.cameras[camera_index]
        projector = rig.projector
        k = camera.matrix
        h, w = camera.size.shape
        grid = camera.pixel_grid().reshape(-1, 2)
        x, y = _matrix_to_normalized(camera, grid)
        if camera.has_distortion:
            x, y = _undistort(camera, x, y)
            rays_xy = np.ascontiguousarray(np.stack([x, y], axis=-1).reshape(h, w, 2))
        else:
            rays_xy = np.zeros((0, 0, 2))
        affine = np.array([k[0, 0], k[0, 1], k[0, 2], k[1, 1], k[1, 2]])
        if projector.has_distortion:
            correction, max_err = _fit_correction(x, y, g.consts, g.rot, g.tr, projector, g.iaxis, g.corr_c, g.half)
            correction = correction.reshape(h, w, CORRECTION_DEGREE + 1)
        else:
            correction, max_err = np.zeros((0, 0, CORRECTION_DEGREE + 1), np.float32), 0.0
        rays_xy.setflags(write=False)
        correction.setflags(write=False)
        return cls(
            axis=axis,
            camera_size=camera.size,
            projector_size=projector.size,
            rays_xy=rays_xy,
            correction=correction,
            projector_distortion=projector_distortion,
            max_fit_error_px=float(max_err),
            _affine=affine,
            **g.fields(),
        )

    @property
    def nbytes(self) -> int:
        """Memory held by the per-pixel table (bytes)."""
        return int(self.rays_xy.nbytes + self.correction.nbytes)

    def points(
        self, coord_proj: np.ndarray, valid: np.ndarray | None = None, *, out: PointMap | None = None
    ) -> PointMap:
        """Triangulate a projector-coordinate map.

        Parameters
        ----------
        coord_proj : (H, W) float32 or float64
            ``u_proj`` (``axis="u"``) or ``v_proj`` in projector px; NaN where unknown.
        valid : (H, W) bool or None
            Pixels to triangulate (besides a finite coordinate); ``None``: every finite one.
        out : PointMap or None
            A point map of this camera's size (float64 C-contiguous points, bool valid)
            to overwrite instead of allocating (real-time loops).

        Returns
        -------
        PointMap
            ``points_mm (H, W, 3)`` float64 in the world frame (``frame="world"``), NaN
            where invalid; invalid where ``valid`` is False, the coordinate is not finite,
            the point lies behind the camera or the projector, or (projector distortion)
            Newton's method does not reach 1e-6 px.

        Raises
        ------
        CalibrationError
            When the map is not the size of the camera.
        ShapeError, InputError
            For a bad ``valid``, ``out`` or dtype.
        """
        coord, mask, use_mask = check_coord_map(coord_proj, valid, self.camera_size)
        h, w = self.camera_size.shape
        if out is None:
            points = np.empty((h, w, 3), np.float64)
            valid_out = np.empty((h, w), bool)
        else:
            if not isinstance(out, PointMap):
                raise InputError(f"out: expected a PointMap or None, got {type(out).__name__}")
            points, valid_out = out.points_mm, out.valid
            if (
                points.shape != (h, w, 3)
                or points.dtype != np.float64
                or not points.flags.c_contiguous
                or valid_out.shape != (h, w)
            ):
                raise ShapeError(f"out: expected a PointMap of {w}x{h} with C-contiguous float64 points")
        _points_kernel(
            coord, mask, use_mask, self.rays_xy, self._affine, self._consts, self.correction, self._corr_c,
            self._corr_inv_hw, self._distorted and self.projector_distortion == "exact",
            Projection(self._rot, self._tr, self._kp, self._dist, 0 if self.axis == "u" else 1), self._rw, self._tw,
            max(1, min(4 * numba.get_num_threads(), h // 16)), points, valid_out,
        )  # fmt: skip
        if out is not None:
            return out
        return PointMap(points, valid_out, "world", None)


def _warm_up() -> None:
    """Compile the kernel for float32 and float64 maps, with and without distortion (see ``kernels.warm_up``)."""
    from lightscan.geometry.camera import CameraModel
    from lightscan.geometry.pose import Pose

    cam = CameraModel.from_fov(ImageSize(8, 4), 0.8, distortion=[-0.05, 0, 0, 0, 0])
    proj = CameraModel.from_fov(ImageSize(8, 4), 0.7, distortion=[0.02, 0, 0, 0, 0])
    rig = RigModel.single(cam, proj, Pose.from_rvec_tvec([0, -0.2, 0], [-100, 0, 0]))
    for mode in ("table", "exact"):
        table = TriangulationTable.build(rig, projector_distortion=mode)
        for dt in (np.float32, np.float64):
            coord = np.full((4, 8), 3.0, dt)
            table.points(coord)
            table.points(coord, np.ones((4, 8), bool))


def check_coord_map(
    coord_proj: np.ndarray, valid: np.ndarray | None, camera_size: Any
) -> tuple[np.ndarray, np.ndarray, bool]:
    """Validate a decoded coordinate map (and optional mask) for a table of ``camera_size``.

    Returns the contiguous map, the contiguous mask (a 1x1 placeholder when ``valid`` is
    None) and whether the mask is used.

    Raises
    ------
    CalibrationError
        When the map is not the size of the camera.
    ShapeError, InputError
        For a map that is not 2-D float32/float64, or a bad ``valid``.
    """
    coord = np.asarray(coord_proj)
    h, w = camera_size.shape
    if coord.ndim != 2:
        raise ShapeError(f"coord_proj: expected an (H, W) map, got shape {coord.shape}")
    if coord.shape != (h, w):
        raise CalibrationError(
            f"coord_proj: the table is for {w}x{h} images, the map is {coord.shape[1]}x{coord.shape[0]}"
        )
    if coord.dtype not in (np.float32, np.float64):
        raise InputError(f"coord_proj: expected float32 or float64, got {coord.dtype}")
    if valid is None:
        return np.ascontiguousarray(coord), np.zeros((1, 1), bool), False
    mask = np.asarray(valid)
    if mask.shape != (h, w) or mask.dtype != np.bool_:
        raise ShapeError(f"valid: expected a bool array of shape {(h, w)}, got {mask.shape} {mask.dtype}")
    return np.ascontiguousarray(coord), np.ascontiguousarray(mask), True


@dataclass(frozen=True)
class RigGeometry:
    """The projector-side constants every triangulation table precomputes for one camera.

    ``consts`` (:class:`DepthConsts`, float64) holds, for the projector coordinate ``c`` of
    ``axis`` and a camera ray ``(x, y, 1)``: ``alpha = K_p[axis] · R`` (3 values), the third row
    of ``R`` (3 values), ``K_p[axis] · t`` and ``t_z``, with ``R, t`` = ``proj_from_cam``.
    """

    iaxis: int
    rot: np.ndarray
    tr: np.ndarray
    kp: np.ndarray
    consts: DepthConsts
    corr_c: float
    half: float
    dist: np.ndarray
    distorted: bool
    rw: np.ndarray
    tw: np.ndarray

    def fields(self) -> dict[str, Any]:
        """The private dataclass fields of the tables (``_rot``, ``_consts``, ...)."""
        return {
            "_corr_c": float(self.corr_c),
            "_corr_inv_hw": float(1.0 / self.half),
            "_consts": self.consts,
            "_rot": self.rot,
            "_tr": self.tr,
            "_kp": self.kp,
            "_dist": self.dist,
            "_distorted": self.distorted,
            "_rw": self.rw,
            "_tw": self.tw,
        }


def rig_geometry(rig: RigModel, camera_index: int, axis: str) -> RigGeometry:
    """Precompute :class:`RigGeometry` for camera ``camera_index`` against projector ``axis``."""
    proj_from_cam = rig.proj_from_cam(camera_index)
    world_from_cam = rig.cams_from_world[camera_index].inverse()
    projector = rig.projector
    rot = np.ascontiguousarray(proj_from_cam.rotation, dtype=np.float64)
    tr = np.ascontiguousarray(proj_from_cam.translation_mm, dtype=np.float64)
    kp = np.ascontiguousarray(projector.matrix, dtype=np.float64)
    iaxis = 0 if axis == "u" else 1
    row = kp[iaxis]
    alpha = row @ rot  # alpha = row . (R (x, y, 1)) = alpha[0] x + alpha[1] y + alpha[2]
    consts = DepthConsts(
        *(float(v) for v in (alpha[0], alpha[1], alpha[2], rot[2, 0], rot[2, 1], rot[2, 2], row @ tr, tr[2]))
    )
    extent = projector.size.width if axis == "u" else projector.size.height
    return RigGeometry(
        iaxis=iaxis,
        rot=rot,
        tr=tr,
        kp=kp,
        consts=consts,
        corr_c=(extent - 1) / 2.0,
        half=extent / 2.0,
        dist=np.ascontiguousarray(projector.distortion, dtype=np.float64),
        distorted=projector.has_distortion,
        rw=np.ascontiguousarray(world_from_cam.rotation, dtype=np.float64),
        tw=np.ascontiguousarray(world_from_cam.translation_mm, dtype=np.float64),
    )
