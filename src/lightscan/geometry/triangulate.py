"""Triangulation: camera rays against projector planes or projector rays.

Three primitives, all vectorized over leading batch dimensions ``(*, 3)``:

- :func:`closest_point_rays`: the midpoint of the common perpendicular of two lines
  and their distance (the ray-ray residual);
- :func:`intersect_ray_plane`: rays against planes ``n . x = d``;
- :func:`triangulate`: a :class:`~lightscan.decode.Correspondence` and a
  :class:`~lightscan.geometry.RigModel` to a :class:`~lightscan.geometry.PointMap`.

How :func:`triangulate` treats the projector's lens distortion
-------------------------------------------------------------
With distortion, the projector rays of one projector column do not form a plane.
``projector_distortion="exact"`` solves the column (or row) constraint exactly:
the camera ray projects into the projector as a straight epipolar line in
undistorted normalized projector coordinates; along that line, Newton's method
finds the point whose *distorted* pixel column equals ``u_proj`` (to 1e-10 px,
pixels that do not converge to 1e-6 px are invalid). It starts on the plane
through the projector centre and the pixel column ``u_proj`` taken as undistorted.
Without projector distortion that plane is exact and no iteration runs.
``projector_distortion="ignore"`` uses the plane through the projector centre and
the *undistorted* column at the principal row (the projector ray of
``(u_proj, cy)``), as simple systems do; it is exact only on the principal row.
Rows (``"v"``) are handled the same way with the roles of u and v swapped.

Camera rays (and, for ``"uv"``, projector rays) are undistorted with Newton's
method to float64 precision, in blocks of 32768 pixels so that a 2-megapixel
correspondence triangulates in about a second.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from lightscan._core.correspondence import Correspondence
from lightscan._core.errors import CalibrationError, InputError, ShapeError
from lightscan._core.validation import check_choice, check_positive
from lightscan.geometry.camera import CameraModel
from lightscan.geometry.pointmap import PointMap
from lightscan.geometry.pose import Pose
from lightscan.geometry.rig_model import RigModel

__all__ = ["closest_point_rays", "intersect_ray_plane", "triangulate"]

Method = Literal["auto", "u", "v", "uv"]
ProjectorDistortion = Literal["exact", "ignore"]

_METHODS = ("auto", "u", "v", "uv")
_PROJECTOR_DISTORTION = ("exact", "ignore")

# Two directions count as parallel when sin^2 of their angle is below this (angle < 1e-7 rad).
_PARALLEL_SIN2 = 1e-14
# A ray counts as parallel to a plane when |cos| of the angle between ray and normal is below this.
_PARALLEL_COS = 1e-12
# Newton iterations along the epipolar line, and their stopping and acceptance thresholds (px).
_NEWTON_MAX_ITER = 10
_NEWTON_STOP_PX = 1e-10
_NEWTON_ACCEPT_PX = 1e-6
# Newton undistortion: stop when the step (normalized units) is below _UNDISTORT_STOP, accept below _ACCEPT.
_UNDISTORT_MAX_ITER = 20
_UNDISTORT_STOP = 1e-15
_UNDISTORT_ACCEPT = 1e-12
# Pixels processed per block: keeps the temporaries in cache (about 5x faster than whole images).
_CHUNK = 1 << 15


def _check_vectors(array: np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(array, dtype=np.float64)
    if arr.ndim == 0 or arr.shape[-1] != 3:
        raise ShapeError(f"{name}: expected shape (*, 3), got {arr.shape}")
    return arr


def _closest_params(
    origins_a: np.ndarray, dirs_a: np.ndarray, origins_b: np.ndarray, dirs_b: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Line parameters ``(s, t)`` of the closest points ``oa + s da`` and ``ob + t db``; NaN when parallel."""
    w0 = origins_a - origins_b
    a = np.einsum("...i,...i->...", dirs_a, dirs_a)
    b = np.einsum("...i,...i->...", dirs_a, dirs_b)
    c = np.einsum("...i,...i->...", dirs_b, dirs_b)
    d = np.einsum("...i,...i->...", dirs_a, w0)
    e = np.einsum("...i,...i->...", dirs_b, w0)
    denom = a * c - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        parallel = ~(denom > _PARALLEL_SIN2 * a * c)
        denom = np.where(parallel, np.nan, denom)
        s = (b * e - c * d) / denom
        t = (a * e - b * d) / denom
    return s, t


def closest_point_rays(
    origins_a: np.ndarray, dirs_a: np.ndarray, origins_b: np.ndarray, dirs_b: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Midpoint of the common perpendicular of two sets of rays, and their distance.

    Each ray is treated as its full line: the closest points are not restricted to
    positive ray parameters (:func:`triangulate` checks which side of each device a
    point lies on).

    Parameters
    ----------
    origins_a, dirs_a : (*, 3) array_like
        Origins (mm) and directions (any non-zero length) of the first rays.
    origins_b, dirs_b : (*, 3) array_like
        The same for the second rays; all four broadcast against each other.

    Returns
    -------
    points : (*, 3) float64
        Midpoints of the closest points of each pair (mm); NaN for (near-)parallel
        rays (angle below 1e-7 rad) and zero-length directions.
    residual_mm : (*,) float64
        Distance between the two lines (mm); NaN where ``points`` is NaN.

    Raises
    ------
    ShapeError
        When an input does not have a last dimension of 3.

    Examples
    --------
    >>> p, r = closest_point_rays([0, 0, 0], [1, 0, 0], [0, 1, 2], [0, 0, 1])
    >>> p.tolist(), float(r)
    ([0.0, 0.5, 0.0], 1.0)
    """
    oa = _check_vectors(origins_a, "origins_a")
    da = _check_vectors(dirs_a, "dirs_a")
    ob = _check_vectors(origins_b, "origins_b")
    db = _check_vectors(dirs_b, "dirs_b")
    oa, da, ob, db = np.broadcast_arrays(oa, da, ob, db)
    s, t = _closest_params(oa, da, ob, db)
    pa = oa + s[..., None] * da
    pb = ob + t[..., None] * db
    return 0.5 * (pa + pb), np.linalg.norm(pa - pb, axis=-1)


def _ray_plane_param(
    origins: np.ndarray | None, dirs: np.ndarray, normals: np.ndarray, offsets: np.ndarray
) -> np.ndarray:
    """Ray parameter ``s`` with ``n . (o + s d) = offset``; NaN when parallel or ``s < 0``."""
    nd = np.einsum("...i,...i->...", normals, dirs)
    no = 0.0 if origins is None else np.einsum("...i,...i->...", normals, origins)
    scale = np.linalg.norm(normals, axis=-1) * np.linalg.norm(dirs, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        nd = np.where(np.abs(nd) > _PARALLEL_COS * scale, nd, np.nan)
        s = (offsets - no) / nd
        return np.where(s >= 0, s, np.nan)


def intersect_ray_plane(
    origins: np.ndarray, dirs: np.ndarray, plane_normals: np.ndarray, plane_offsets: np.ndarray
) -> np.ndarray:
    """Intersect rays ``o + s d`` (``s >= 0``) with planes ``n . x = d``.

    Parameters
    ----------
    origins, dirs : (*, 3) array_like
        Ray origins (mm) and directions (any non-zero length).
    plane_normals : (*, 3) array_like
        Plane normals (any non-zero length).
    plane_offsets : (*,) array_like
        Plane offsets ``d`` in ``n . x = d`` (mm times the length of ``n``).
        All inputs broadcast against each other.

    Returns
    -------
    (*, 3) float64
        Intersection points (mm); NaN where a ray is parallel to its plane or the
        plane lies behind the ray origin.

    Raises
    ------
    ShapeError
        When a vector input does not have a last dimension of 3.

    Examples
    --------
    >>> intersect_ray_plane([0, 0, 0], [0, 0, 2], [0, 0, 1], 500.0).tolist()
    [0.0, 0.0, 500.0]
    """
    o = _check_vectors(origins, "origins")
    d = _check_vectors(dirs, "dirs")
    n = _check_vectors(plane_normals, "plane_normals")
    off = np.asarray(plane_offsets, dtype=np.float64)
    s = _ray_plane_param(o, d, n, off)
    return o + s[..., None] * d


# -- lens helpers ---------------------------------------------------------------------------


def _matrix_to_normalized(model: CameraModel, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels ``(N, 2)`` to (distorted) normalized coordinates with the camera matrix only."""
    k = model.matrix
    y = (uv[:, 1] - k[1, 2]) / k[1, 1]
    x = (uv[:, 0] - k[0, 2] - k[0, 1] * y) / k[0, 0]
    return x, y


def _undistort(model: CameraModel, xd: np.ndarray, yd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Invert the distortion of normalized coordinates by Newton's method; NaN where it fails.

    Replaces the fixed-point iteration of :meth:`CameraModel.undistort_normalized`,
    whose stopping rule leaves up to ~1e-5 px of round-trip error with strong
    distortion; this converges quadratically to ~1e-13 px.
    """
    if not model.has_distortion:
        return xd, yd
    k1, k2, p1, p2, k3 = model.distortion
    x, y = xd.copy(), yd.copy()
    step = np.full(x.shape, np.inf)
    for _ in range(_UNDISTORT_MAX_ITER):
        r2 = x * x + y * y
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        dradial2 = 2 * (k1 + r2 * (2 * k2 + 3 * k3 * r2))  # 2 d radial / d r2
        fx = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x) - xd
        fy = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y - yd
        a = radial + x * x * dradial2 + 2 * p1 * y + 6 * p2 * x
        b = x * y * dradial2 + 2 * p1 * x + 2 * p2 * y
        d = radial + y * y * dradial2 + 6 * p1 * y + 2 * p2 * x
        with np.errstate(divide="ignore", invalid="ignore"):
            det = a * d - b * b
            dx = (d * fx - b * fy) / det
            dy = (a * fy - b * fx) / det
        x -= dx
        y -= dy
        step = np.abs(dx) + np.abs(dy)
        if not np.nanmax(step, initial=0.0) > _UNDISTORT_STOP:
            break
    with np.errstate(invalid="ignore"):
        bad = ~(step <= _UNDISTORT_ACCEPT)
    x[bad] = np.nan
    y[bad] = np.nan
    return x, y


def _pixel_rays(model: CameraModel, uv: np.ndarray, *, undistort: bool = True) -> np.ndarray:
    """Unit ray directions ``(N, 3)`` in the device frame for pixels ``uv (N, 2)``."""
    x, y = _matrix_to_normalized(model, uv)
    if undistort:
        x, y = _undistort(model, x, y)
    rays = np.stack([x, y, np.ones_like(x)], axis=-1)
    rays /= np.sqrt(x * x + y * y + 1)[:, None]
    return rays


def _pixel_coord_and_slope(
    model: CameraModel, x: np.ndarray, y: np.ndarray, axis: int, slope: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Distorted pixel coordinate ``axis`` at normalized ``(x, y)`` and its derivative.

    The derivative is taken along the line ``d(other)/d(this) = slope`` in normalized
    coordinates (this = x for ``axis=0``, y for ``axis=1``).
    """
    k1, k2, p1, p2, k3 = model.distortion
    k = model.matrix
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    dradial = k1 + r2 * (2 * k2 + 3 * k3 * r2)  # d radial / d r2
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    dyd_dx = 2 * x * y * dradial + 2 * p1 * x + 2 * p2 * y
    dyd_dy = radial + 2 * y * y * dradial + 6 * p1 * y + 2 * p2 * x
    if axis == 1:
        value = k[1, 1] * yd + k[1, 2]
        deriv = k[1, 1] * (dyd_dy + dyd_dx * slope)
        return value, deriv
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    dxd_dx = radial + 2 * x * x * dradial + 2 * p1 * y + 6 * p2 * x
    dxd_dy = 2 * x * y * dradial + 2 * p1 * x + 2 * p2 * y
    value = k[0, 0] * xd + k[0, 1] * yd + k[0, 2]
    du_dx = k[0, 0] * dxd_dx + k[0, 1] * dyd_dx
    du_dy = k[0, 0] * dxd_dy + k[0, 1] * dyd_dy
    return value, du_dx + du_dy * slope


def _solve_plane_axis(
    rays_cam: np.ndarray,
    target_px: np.ndarray,
    projector: CameraModel,
    rotation: np.ndarray,
    translation: np.ndarray,
    axis: int,
    exact: bool,
) -> tuple[np.ndarray, np.ndarray]:
    """Depths ``lam`` along camera rays (origin 0) whose point projects to ``target_px`` on ``axis``.

    Returns ``(lam, z_proj)``: ray parameters (mm, NaN where unsolved) and the depth of
    the point in the projector frame.
    """
    k = projector.matrix
    # Start ("ignore"): the plane through the projector centre and the undistorted column (row) at the
    # principal row (column). The exact solve starts from the plane of the distorted coordinate itself, which
    # is as close for Newton's method and saves an undistortion.
    if projector.has_distortion and not exact:
        other = np.full_like(target_px, k[1, 2] if axis == 0 else k[0, 2])
        uv = np.stack([target_px, other] if axis == 0 else [other, target_px], axis=-1)
        x, y = _undistort(projector, *_matrix_to_normalized(projector, uv))
        target_undist = k[0, 0] * x + k[0, 1] * y + k[0, 2] if axis == 0 else k[1, 1] * y + k[1, 2]
    else:
        target_undist = target_px
    # n_p . Y = 0 with n_p = K[axis] - target * K[2]; in camera coordinates n_c = R^T n_p, offset -n_p . t.
    normals_proj = k[axis][None, :] - target_undist[:, None] * k[2][None, :]
    normals_cam = normals_proj @ rotation
    offsets = -(normals_proj @ translation)
    lam = _ray_plane_param(None, rays_cam, normals_cam, offsets)

    a = rays_cam @ rotation.T  # camera ray directions in the projector frame
    if exact and projector.has_distortion:
        o = 1 - axis
        tz, tk, to = translation[2], translation[axis], translation[o]
        az, ak, ao = a[:, 2], a[:, axis], a[:, o]
        with np.errstate(divide="ignore", invalid="ignore"):
            # The camera ray is a straight (epipolar) line in normalized projector coordinates,
            # with a constant slope d(c_other)/d(c_axis); Newton's method runs along it.
            slope = (ao * tz - to * az) / (ak * tz - tk * az)
            y_proj = lam[:, None] * a + translation
            c_k = y_proj[:, axis] / y_proj[:, 2]
            c_o = y_proj[:, o] / y_proj[:, 2]
            for _it in range(_NEWTON_MAX_ITER):
                x, y = (c_k, c_o) if axis == 0 else (c_o, c_k)
                value, deriv = _pixel_coord_and_slope(projector, x, y, axis, slope)
                g = value - target_px
                if not np.nanmax(np.abs(g), initial=0.0) > _NEWTON_STOP_PX:
                    break
                step = g / deriv
                c_k = c_k - step
                c_o = c_o - slope * step
            x, y = (c_k, c_o) if axis == 0 else (c_o, c_k)
            value, _ = _pixel_coord_and_slope(projector, x, y, axis, slope)
            converged = np.abs(value - target_px) <= _NEWTON_ACCEPT_PX
            lam = (c_k * tz - tk) / (ak - c_k * az)
            lam = np.where(converged & (lam > 0), lam, np.nan)
    z_proj = lam * a[:, 2] + translation[2]
    return lam, z_proj


def _solve_ray_ray(
    rays_cam: np.ndarray, uv_proj: np.ndarray, projector: CameraModel, proj_from_cam: Pose, exact: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closest points of camera rays (origin 0) and projector rays, in the camera frame.

    Returns ``(points_cam (N, 3), in_front (N,), residual_mm (N,))``; the residual is NaN
    unless the point lies in front of both devices.
    """
    rotation, translation = proj_from_cam.rotation, proj_from_cam.translation_mm
    dirs_proj = _pixel_rays(projector, uv_proj, undistort=exact)
    dirs_b = dirs_proj @ rotation  # R^T d: projector directions in the camera frame
    origin_b = -(rotation.T @ translation)
    s, t = _closest_params(np.zeros(3), rays_cam, origin_b, dirs_b)
    with np.errstate(invalid="ignore"):
        in_front = (s > 0) & (t > 0)
    pa = s[:, None] * rays_cam
    pb = origin_b + t[:, None] * dirs_b
    residual = np.where(in_front, np.linalg.norm(pa - pb, axis=-1), np.nan)
    return 0.5 * (pa + pb), in_front, residual


def check_triangulation_inputs(
    corr: Correspondence, rig: RigModel, camera_index: int, method: str, max_residual_mm: float | None
) -> tuple[str, float | None]:
    """The checks every triangulation makes before it runs; returns the resolved method and residual limit.

    Raises
    ------
    InputError
        ``corr`` / ``rig`` of the wrong type, an unknown method or one the correspondence lacks,
        ``max_residual_mm`` not > 0 or given for a one-coordinate method.
    CalibrationError
        The correspondence's camera or projector size differs from the calibration's.
    """
    if not isinstance(corr, Correspondence):
        raise InputError(f"corr: expected a Correspondence, got {type(corr).__name__}")
    if not isinstance(rig, RigModel):
        raise InputError(f"rig: expected a RigModel, got {type(rig).__name__}")
    check_choice(method, _METHODS, "method")
    resolved = _resolve_method(method, corr.axes)
    if max_residual_mm is not None:
        if resolved != "uv":
            raise InputError(f"max_residual_mm: only method 'uv' has a residual, the method is {resolved!r}; give None")
        max_residual_mm = check_positive(max_residual_mm, "max_residual_mm")
    height, width = corr.shape
    rig.check_capture_size(camera_index, height, width)
    if corr.projector_size != rig.projector.size:
        raise CalibrationError(
            f"corr.projector_size: the calibration's projector is {rig.projector.size}, "
            f"the correspondence refers to {corr.projector_size}"
        )
    return resolved, max_residual_mm


def _resolve_method(method: str, axes: str) -> str:
    available = {"uv": ("u", "v", "uv"), "u": ("u",), "v": ("v",)}[axes]
    if method == "auto":
        return axes
    if method not in available:
        listed = ", ".join(repr(m) for m in ("auto", *available))
        raise InputError(f"method: the correspondence decodes {axes!r} only; expected one of {listed}, got {method!r}")
    return method


def triangulate(
    corr: Correspondence,
    rig: RigModel,
    camera_index: int = 0,
    *,
    method: Method = "auto",
    max_residual_mm: float | None = None,
    projector_distortion: ProjectorDistortion = "exact",
) -> PointMap:
    """Triangulate a decoded correspondence into a point map in the rig's world frame.

    Parameters
    ----------
    corr : Correspondence
        Projector coordinates per pixel of camera ``camera_index`` (projector px).
    rig : RigModel
        The calibrated rig. For :meth:`RigModel.single` the world frame is the camera frame.
    camera_index : int, default 0
        Which camera of the rig saw ``corr``.
    method : {"auto", "u", "v", "uv"}, default "auto"
        ``"u"``: camera ray against the surface of projector column ``u_proj``;
        ``"v"``: against projector row ``v_proj``; ``"uv"``: closest point of the
        camera ray and the projector ray of ``(u_proj, v_proj)``, with a residual.
        ``"auto"`` takes ``"uv"`` when both coordinates are decoded, else the one there is.
    max_residual_mm : float or None, default None
        With ``"uv"``: pixels whose ray-ray distance exceeds this (mm) are invalid.
        It has no meaning for one-coordinate methods, and giving it there raises.
    projector_distortion : {"exact", "ignore"}, default "exact"
        ``"exact"`` honours the projector's lens distortion exactly (see the module
        notes); ``"ignore"`` uses the plane through the undistorted column (row) at
        the principal row (column), and for ``"uv"`` the projector ray without
        undistortion.

    Returns
    -------
    PointMap
        ``points_mm (H, W, 3)`` in the world frame (``frame="world"``), NaN where
        invalid; ``valid (H, W)``; ``residual_mm (H, W)`` for ``"uv"`` (NaN where the
        rays could not be intersected in front of both devices), else ``None``.
        A pixel is invalid where ``corr.valid`` is False, a needed coordinate is
        not finite, the rays are parallel, the point lies behind the camera or the
        projector, or (``"uv"``) the residual exceeds ``max_residual_mm``.

    Raises
    ------
    CalibrationError
        When ``corr`` does not match the size of camera ``camera_index`` or of the projector.
    InputError
        For an unknown ``method`` or one the correspondence lacks (the message lists
        the valid choices), a bad ``projector_distortion`` or ``camera_index``, or
        ``max_residual_mm`` not > 0 or given for a one-coordinate method.

    Examples
    --------
    >>> from lightscan.geometry import CameraModel, Pose
    >>> from lightscan._core.types import ImageSize
    >>> cam = CameraModel.from_fov(ImageSize(64, 48), 0.8)
    >>> proj = CameraModel.from_fov(ImageSize(80, 60), 0.7)
    >>> rig = RigModel.single(cam, proj, Pose.from_rvec_tvec([0, -0.2, 0], [-100, 0, 0]))
    >>> points = cam.unproject(cam.pixel_grid(), np.full((48, 64), 500.0))
    >>> uv = proj.project(rig.proj_from_cam().apply(points))
    >>> corr = Correspondence(uv[..., 0], None, np.isfinite(uv[..., 0]), proj.size)
    >>> pm = triangulate(corr, rig)
    >>> bool(np.allclose(pm.points_mm[pm.valid], points[pm.valid]))
    True
    """
    check_choice(projector_distortion, _PROJECTOR_DISTORTION, "projector_distortion")
    resolved, max_residual_mm = check_triangulation_inputs(corr, rig, camera_index, method, max_residual_mm)
    height, width = corr.shape

    camera = rig.cameras[camera_index]
    projector = rig.projector
    proj_from_cam = rig.proj_from_cam(camera_index)
    world_from_cam = rig.cams_from_world[camera_index].inverse()
    exact = projector_distortion == "exact"

    mask = np.asarray(corr.valid).copy()
    # A coordinate the correspondence lacks is never read (the resolved method needs only what is there).
    u_flat = np.empty(0) if corr.u_proj is None else np.asarray(corr.u_proj, dtype=np.float64).reshape(-1)
    v_flat = np.empty(0) if corr.v_proj is None else np.asarray(corr.v_proj, dtype=np.float64).reshape(-1)
    if "u" in resolved:
        mask &= np.isfinite(u_flat.reshape(height, width))
    if "v" in resolved:
        mask &= np.isfinite(v_flat.reshape(height, width))
    idx_all = np.flatnonzero(mask)

    points = np.full((height * width, 3), np.nan)
    valid = np.zeros(height * width, dtype=bool)
    residual = np.full(height * width if resolved == "uv" else 0, np.nan)
    for start in range(0, idx_all.size, _CHUNK):
        idx = idx_all[start : start + _CHUNK]
        rows, cols = np.divmod(idx, width)
        rays = _pixel_rays(camera, np.stack([cols, rows], axis=-1).astype(np.float64))
        if resolved == "uv":
            uv_proj = np.stack([u_flat[idx], v_flat[idx]], axis=-1)
            points_cam, ok, res = _solve_ray_ray(rays, uv_proj, projector, proj_from_cam, exact)
            residual[idx] = res
            if max_residual_mm is not None:
                with np.errstate(invalid="ignore"):
                    ok &= res <= max_residual_mm
        else:
            axis = 0 if resolved == "u" else 1
            target = (u_flat if axis == 0 else v_flat)[idx]
            rotation, translation = proj_from_cam.rotation, proj_from_cam.translation_mm
            lam, z_proj = _solve_plane_axis(rays, target, projector, rotation, translation, axis, exact)
            with np.errstate(invalid="ignore"):
                ok = (lam > 0) & (z_proj > 0)
            points_cam = lam[:, None] * rays
        points[idx[ok]] = world_from_cam.apply(points_cam[ok])
        valid[idx[ok]] = True
    return PointMap(
        points.reshape(height, width, 3),
        valid.reshape(height, width),
        "world",
        residual.reshape(height, width) if resolved == "uv" else None,
    )
