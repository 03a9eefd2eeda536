"""Light spot and light stripe triangulation, and planes fitted to points.

Light spot (one projected ray, one camera ray, both in the plane that contains the
baseline). The camera centre is the origin, the light source sits on the baseline at
``(b, 0, 0)`` (mm), the camera ray leaves the camera at the angle ``alpha`` to the
baseline and the light ray leaves the source at the angle ``beta`` to the baseline (both
in the x-z plane, towards ``+z``). The law of sines in the triangle camera - source -
spot gives the distance of the spot from the baseline and the point::

    z = b sin(alpha) sin(beta) / sin(alpha + beta)
    x = z / tan(alpha) = b cos(alpha) sin(beta) / sin(alpha + beta)

Light stripe (a plane of light ``pi``: ``n . X = d``). Every lit camera pixel's ray
``X = s r`` (camera centre at the origin) meets the plane at ``s = d / (n . r)``.

Examples
--------
>>> import math
>>> p = spot_point(100.0, math.radians(60), math.radians(60))
>>> [round(float(c), 6) for c in p]  # equilateral triangle: the spot above the baseline's middle
[50.0, 0.0, 86.60254]
>>> plane = Plane((0.0, 0.0, 1.0), 500.0)
>>> ray_plane_points(np.array([[0.0, 0.0, 1.0]]), plane).tolist()
[[0.0, 0.0, 500.0]]
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from lightscan._core.errors import InputError, ShapeError
from lightscan.geometry.camera import CameraModel
from lightscan.geometry.pose import Pose

__all__ = [
    "PLANE_FILE_VERSION",
    "Plane",
    "PlaneFit",
    "fit_plane",
    "projector_column_plane",
    "ray_plane_points",
    "spot_depth",
    "spot_point",
    "stripe_points",
]

#: Version of the JSON form of :class:`Plane` / :class:`PlaneFit`.
PLANE_FILE_VERSION = 1
#: Rays closer than this to parallel with the plane (|cos| of the angle to it) give NaN.
MIN_RAY_PLANE_COS = 1e-9


def _finite(value: Any, name: str) -> float:
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float, np.integer, np.floating))
        or not math.isfinite(value)
    ):
        raise InputError(f"{name}: expected a finite number, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class Plane:
    """A plane ``normal . X = offset_mm`` (unit normal; the constructor normalizes it).

    Attributes
    ----------
    normal : (3,) array_like
        Normal direction (any non-zero length; stored as a unit tuple).
    offset_mm : float
        Signed distance of the plane from the origin along ``normal`` (mm).

    Raises
    ------
    InputError
        For a normal that is not 3 finite numbers of non-zero length, or a non-finite offset.
    """

    normal: tuple[float, float, float]
    offset_mm: float

    def __post_init__(self) -> None:
        n = np.asarray(self.normal, dtype=np.float64).reshape(-1) if np.size(self.normal) == 3 else None
        if n is None or not np.all(np.isfinite(n)) or np.linalg.norm(n) == 0:
            raise InputError(f"normal: expected 3 finite numbers of non-zero length, got {self.normal!r}")
        length = float(np.linalg.norm(n))
        object.__setattr__(self, "normal", tuple(float(x) for x in n / length))
        object.__setattr__(self, "offset_mm", _finite(self.offset_mm, "offset_mm") / length)

    @classmethod
    def from_point_normal(cls, point_mm: Any, normal: Any) -> Plane:
        """The plane through ``point_mm`` (3,) with ``normal`` (3,)."""
        p = np.asarray(point_mm, dtype=np.float64).reshape(3)
        n = np.asarray(normal, dtype=np.float64).reshape(3)
        return cls(tuple(n), float(n @ p))  # type: ignore[arg-type]

    def distance_mm(self, points_mm: np.ndarray) -> np.ndarray:
        """Signed distances ``(N,)`` of points ``(N, 3)`` (mm) from the plane."""
        p = np.asarray(points_mm, dtype=np.float64)
        if p.shape[-1] != 3:
            raise ShapeError(f"points_mm: expected shape (N, 3), got {p.shape}")
        return p @ np.asarray(self.normal) - self.offset_mm

    def transformed(self, pose: Pose) -> Plane:
        """The same plane in the frame ``pose`` maps to (``pose`` is ``target_from_source``)."""
        n = pose.rotation @ np.asarray(self.normal)
        return Plane(tuple(n), self.offset_mm + float(n @ pose.translation_mm))  # type: ignore[arg-type]

    def to_dict(self) -> dict[str, Any]:
        return {"version": PLANE_FILE_VERSION, "normal": list(self.normal), "offset_mm": self.offset_mm}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Plane:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        InputError
            For a mapping without ``normal`` and ``offset_mm`` or another version.
        """
        if not isinstance(data, dict) or "normal" not in data or "offset_mm" not in data:
            raise InputError(f"data: expected a mapping with 'normal' and 'offset_mm', got {data!r}")
        if data.get("version", PLANE_FILE_VERSION) != PLANE_FILE_VERSION:
            raise InputError(f"version: expected {PLANE_FILE_VERSION}, got {data.get('version')!r}")
        return cls(tuple(data["normal"]), data["offset_mm"])


@dataclass(frozen=True)
class PlaneFit:
    """A least-squares plane and its residuals.

    Attributes
    ----------
    plane : Plane
    rms_mm : float
        RMS of the orthogonal distances of the points from the plane (mm).
    max_abs_mm : float
        Largest orthogonal distance (mm).
    n_points : int
    """

    plane: Plane
    rms_mm: float
    max_abs_mm: float
    n_points: int

    def to_dict(self) -> dict[str, Any]:
        return {
            "version": PLANE_FILE_VERSION,
            "plane": self.plane.to_dict(),
            "rms_mm": self.rms_mm,
            "max_abs_mm": self.max_abs_mm,
            "n_points": self.n_points,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PlaneFit:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        InputError
            For a mapping without the fields.
        """
        try:
            return cls(
                Plane.from_dict(data["plane"]), float(data["rms_mm"]), float(data["max_abs_mm"]), int(data["n_points"])
            )
        except (KeyError, TypeError) as exc:
            raise InputError(f"data: expected a PlaneFit mapping, got {data!r}") from exc


def fit_plane(points_mm: np.ndarray) -> PlaneFit:
    """Total-least-squares plane through points (SVD of the centred points).

    Parameters
    ----------
    points_mm : (N, 3) array
        Points (mm), N >= 3, not all on one line. Non-finite rows are ignored.

    Returns
    -------
    PlaneFit
        The plane (normal with ``normal[2] >= 0``), the RMS and
        largest orthogonal residual.

    Raises
    ------
    ShapeError
        For an array that is not (N, 3).
    InputError
        For fewer than 3 finite points or collinear points.
    """
    p = np.asarray(points_mm, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ShapeError(f"points_mm: expected shape (N, 3), got {p.shape}")
    p = p[np.isfinite(p).all(axis=1)]
    if len(p) < 3:
        raise InputError(f"points_mm: expected at least 3 finite points, got {len(p)}")
    centre = p.mean(axis=0)
    _, s, vt = np.linalg.svd(p - centre, full_matrices=False)
    if s[1] <= 1e-9 * max(s[0], 1e-300):
        raise InputError("points_mm: expected points spanning a plane, got collinear points")
    normal = vt[2] if vt[2, 2] >= 0 else -vt[2]
    plane = Plane.from_point_normal(centre, normal)
    d = plane.distance_mm(p)
    return PlaneFit(plane, float(np.sqrt(np.mean(d**2))), float(np.max(np.abs(d))), len(p))


def ray_plane_points(rays: np.ndarray, plane: Plane, origin_mm: Any = (0.0, 0.0, 0.0)) -> np.ndarray:
    """Points where rays ``X = origin + s r`` (``s > 0``) meet a plane.

    Parameters
    ----------
    rays : (..., 3) array
        Ray directions (any length).
    plane : Plane
        In the rays' frame.
    origin_mm : (3,) array_like
        Common origin of the rays (mm); the camera centre by default.

    Returns
    -------
    (..., 3) float64
        Points (mm); NaN for rays parallel to the plane or meeting it behind the origin.

    Raises
    ------
    ShapeError
        If ``rays`` is not ``(..., 3)``.
    """
    r = np.asarray(rays, dtype=np.float64)
    if r.shape[-1] != 3:
        raise ShapeError(f"rays: expected shape (..., 3), got {r.shape}")
    o = np.asarray(origin_mm, dtype=np.float64).reshape(3)
    n = np.asarray(plane.normal)
    denom = r @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (plane.offset_mm - o @ n) / denom
    bad = ~(np.abs(denom) > MIN_RAY_PLANE_COS * np.linalg.norm(r, axis=-1)) | ~(s > 0)
    s = np.where(bad, np.nan, s)
    return o + s[..., None] * r


def stripe_points(camera: CameraModel, uv: np.ndarray, plane: Plane) -> np.ndarray:
    """Light-stripe triangulation: the camera rays of pixels ``uv`` (``(N, 2)``, px) against the light plane.

    ``plane`` is in the camera frame. Returns ``(N, 3)`` points in the camera frame (mm),
    NaN where a ray misses the plane.

    Raises
    ------
    InputError, ShapeError
        For ``uv`` that is not ``(N, 2)``.
    """
    if not isinstance(camera, CameraModel):
        raise InputError(f"camera: expected a CameraModel, got {type(camera).__name__}")
    return ray_plane_points(camera.pixel_rays(np.asarray(uv, dtype=np.float64)), plane)


def spot_depth(baseline_mm: Any, alpha_rad: Any, beta_rad: Any) -> np.ndarray:
    """Distance of a light spot from the baseline: ``z = b sin(alpha) sin(beta) / sin(alpha + beta)`` (mm).

    Parameters
    ----------
    baseline_mm : float or array
        Base distance ``b`` between camera centre and light source (mm, > 0).
    alpha_rad, beta_rad : float or array
        Angles of the camera ray and of the light ray to the baseline (rad, in (0, pi),
        ``alpha + beta < pi``); broadcast together.

    Returns
    -------
    float64 array
        ``z`` (mm); NaN where the rays do not meet in front (``alpha + beta >= pi``).

    Raises
    ------
    InputError
        For a non-positive baseline or angles outside (0, pi).
    """
    b, a, c = (np.asarray(x, dtype=np.float64) for x in (baseline_mm, alpha_rad, beta_rad))
    if not (np.all(np.isfinite(b)) and np.all(b > 0)):
        raise InputError(f"baseline_mm: expected finite numbers > 0, got {baseline_mm!r}")
    for value, name, raw in ((a, "alpha_rad", alpha_rad), (c, "beta_rad", beta_rad)):
        if not (np.all(np.isfinite(value)) and np.all(value > 0) and np.all(value < math.pi)):
            raise InputError(f"{name}: expected angles in (0, pi) rad, got {raw!r}")
    with np.errstate(divide="ignore", invalid="ignore"):
        z = b * np.sin(a) * np.sin(c) / np.sin(a + c)
    return np.where(a + c < math.pi, z, np.nan)


def spot_point(baseline_mm: Any, alpha_rad: Any, beta_rad: Any) -> np.ndarray:
    """The light spot ``(..., 3)`` (mm): ``(z / tan(alpha), 0, z)`` with ``z`` of :func:`spot_depth`.

    Camera centre at the origin, light source at ``(b, 0, 0)``; see the module docstring.

    Raises
    ------
    InputError
        As :func:`spot_depth`.
    """
    z = spot_depth(baseline_mm, alpha_rad, beta_rad)
    a = np.broadcast_to(np.asarray(alpha_rad, dtype=np.float64), z.shape)
    x = z * np.cos(a) / np.sin(a)
    return np.stack([x, np.zeros_like(z), z], axis=-1)


def projector_column_plane(projector: CameraModel, cam_from_proj: Pose, u_px: float) -> Plane:
    """The plane of light of projector column ``u_px``, in the camera frame.

    The plane holds the projector centre and the rays of the column's top and bottom
    pixels (undistorted: exact for a projector without lens distortion).

    Raises
    ------
    InputError
        For a non-finite column.
    """
    u = _finite(u_px, "u_px")
    h = projector.size.height
    rays = projector.pixel_rays(np.array([[u, 0.0], [u, h - 1.0]]))
    normal = np.cross(rays[0], rays[1])
    plane = Plane(tuple(normal), 0.0)  # type: ignore[arg-type]
    return plane.transformed(cam_from_proj)
