"""Pinhole camera with OpenCV's distortion model; the projector is the same model.

Conventions: camera frame +x right, +y down, +z forward (OpenCV); pixel
coordinates ``(u, v)`` = (column, row) with integer values at pixel centres.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lightscan._core.errors import InputError
from lightscan._core.types import ImageSize
from lightscan._core.validation import check_shape

__all__ = ["CameraModel"]

_UNDISTORT_ITERATIONS = 50
#: Stop when the largest fixed-point step is below this (normalized units, ~1e-10 px).
_UNDISTORT_STEP_TOL = 1e-13


@dataclass(frozen=True, eq=False)
class CameraModel:
    """Intrinsics of a camera (or a projector used as an inverse camera).

    Parameters
    ----------
    size : ImageSize
        Image size in pixels.
    matrix : (3, 3) array_like
        Camera matrix ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]`` in pixels.
    distortion : (5,) array_like
        OpenCV distortion coefficients ``(k1, k2, p1, p2, k3)`` (dimensionless).

    Examples
    --------
    >>> cam = CameraModel.from_fov(ImageSize(640, 480), fov_x_rad=0.8)
    >>> uv = cam.project(np.array([[0.0, 0.0, 500.0]]))
    >>> uv.round(6).tolist()
    [[319.5, 239.5]]
    """

    size: ImageSize
    matrix: np.ndarray
    distortion: np.ndarray = field(default_factory=lambda: np.zeros(5))

    def __post_init__(self) -> None:
        if not isinstance(self.size, ImageSize):
            raise InputError(f"CameraModel.size: expected an ImageSize, got {type(self.size).__name__}")
        k = check_shape(np.asarray(self.matrix, dtype=np.float64), (3, 3), "CameraModel.matrix").copy()
        d = np.asarray(self.distortion, dtype=np.float64).reshape(-1).copy()
        if d.size < 5:
            d = np.concatenate([d, np.zeros(5 - d.size)])
        if d.size != 5:
            raise InputError(f"CameraModel.distortion: expected 5 coefficients (k1, k2, p1, p2, k3), got {d.size}")
        if not (np.all(np.isfinite(k)) and np.all(np.isfinite(d))):
            raise InputError("CameraModel: matrix and distortion must be finite")
        if k[0, 0] <= 0 or k[1, 1] <= 0 or not np.allclose(k[2], [0, 0, 1]) or k[1, 0] != 0:
            raise InputError(
                f"CameraModel.matrix: expected [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0, got\n{k}"
            )
        k.setflags(write=False)
        d.setflags(write=False)
        object.__setattr__(self, "matrix", k)
        object.__setattr__(self, "distortion", d)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, CameraModel):
            return NotImplemented
        return (
            self.size == other.size
            and np.array_equal(self.matrix, other.matrix)
            and np.array_equal(self.distortion, other.distortion)
        )

    __hash__ = None  # type: ignore[assignment]

    # -- construction -------------------------------------------------------------
    @classmethod
    def from_fov(cls, size: ImageSize, fov_x_rad: float, distortion: Any = None) -> CameraModel:
        """A camera with square pixels, principal point at the image centre."""
        if not 0 < fov_x_rad < np.pi:
            raise InputError(f"fov_x_rad: expected a value in (0, pi), got {fov_x_rad!r}")
        f = 0.5 * size.width / np.tan(0.5 * fov_x_rad)
        k = np.array([[f, 0, (size.width - 1) / 2], [0, f, (size.height - 1) / 2], [0, 0, 1.0]])
        return cls(size, k, np.zeros(5) if distortion is None else distortion)

    # -- properties ---------------------------------------------------------------
    @property
    def fx(self) -> float:
        return float(self.matrix[0, 0])

    @property
    def fy(self) -> float:
        return float(self.matrix[1, 1])

    @property
    def cx(self) -> float:
        return float(self.matrix[0, 2])

    @property
    def cy(self) -> float:
        return float(self.matrix[1, 2])

    @property
    def has_distortion(self) -> bool:
        return bool(np.any(self.distortion != 0))

    # -- mapping ------------------------------------------------------------------
    def distort_normalized(self, xy: np.ndarray) -> np.ndarray:
        """Apply the distortion to normalized coordinates ``(*, 2)``."""
        k1, k2, p1, p2, k3 = self.distortion
        x, y = xy[..., 0], xy[..., 1]
        r2 = x * x + y * y
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        return np.stack([xd, yd], axis=-1)

    def undistort_normalized(self, xy_distorted: np.ndarray) -> np.ndarray:
        """Invert :meth:`distort_normalized` by fixed-point iteration, ``(*, 2)``."""
        xy_d = np.asarray(xy_distorted, dtype=np.float64)
        if not self.has_distortion:
            return xy_d.copy()
        k1, k2, p1, p2, k3 = self.distortion
        x, y = xy_d[..., 0].copy(), xy_d[..., 1].copy()
        xd, yd = xy_d[..., 0], xy_d[..., 1]
        for _ in range(_UNDISTORT_ITERATIONS):
            r2 = x * x + y * y
            radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
            dx = 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
            dy = p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
            x_new = (xd - dx) / radial
            y_new = (yd - dy) / radial
            step_sq = np.nanmax((x_new - x) ** 2 + (y_new - y) ** 2, initial=0.0)
            x, y = x_new, y_new
            if step_sq < _UNDISTORT_STEP_TOL**2:
                break
        return np.stack([x, y], axis=-1)

    def pixel_to_normalized(self, uv: np.ndarray) -> np.ndarray:
        """Pixel coordinates ``(*, 2)`` to undistorted normalized coordinates ``(*, 2)``."""
        uv = np.asarray(uv, dtype=np.float64)
        if uv.shape[-1] != 2:
            raise InputError(f"uv: expected shape (*, 2), got {uv.shape}")
        k = self.matrix
        y = (uv[..., 1] - k[1, 2]) / k[1, 1]
        x = (uv[..., 0] - k[0, 2] - k[0, 1] * y) / k[0, 0]
        return self.undistort_normalized(np.stack([x, y], axis=-1))

    def normalized_to_pixel(self, xy: np.ndarray) -> np.ndarray:
        """Undistorted normalized coordinates ``(*, 2)`` to pixels ``(*, 2)`` (distortion applied)."""
        xy_d = self.distort_normalized(np.asarray(xy, dtype=np.float64))
        k = self.matrix
        u = k[0, 0] * xy_d[..., 0] + k[0, 1] * xy_d[..., 1] + k[0, 2]
        v = k[1, 1] * xy_d[..., 1] + k[1, 2]
        return np.stack([u, v], axis=-1)

    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """Project points ``(*, 3)`` in this camera's frame (mm) to pixels ``(*, 2)``.

        Points at or behind the camera centre (z <= 0) give NaN.
        """
        p = np.asarray(points_cam, dtype=np.float64)
        if p.shape[-1] != 3:
            raise InputError(f"points_cam: expected shape (*, 3), got {p.shape}")
        z = p[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            z_safe = np.where(z > 0, z, np.nan)
            xy = p[..., :2] / z_safe[..., None]
        return self.normalized_to_pixel(xy)

    def pixel_grid(self) -> np.ndarray:
        """``(H, W, 2)`` array of the ``(u, v)`` coordinates of every pixel centre."""
        v, u = np.mgrid[0 : self.size.height, 0 : self.size.width]
        return np.stack([u, v], axis=-1).astype(np.float64)

    def pixel_rays(self, uv: np.ndarray | None = None) -> np.ndarray:
        """Unit ray directions in the camera frame for pixels ``(*, 2)``.

        With ``uv=None`` the rays of every pixel are returned as ``(H, W, 3)``.
        """
        if uv is None:
            uv = self.pixel_grid()
        xy = self.pixel_to_normalized(uv)
        rays = np.concatenate([xy, np.ones((*xy.shape[:-1], 1))], axis=-1)
        return rays / np.linalg.norm(rays, axis=-1, keepdims=True)

    def unproject(self, uv: np.ndarray, depth_mm: np.ndarray) -> np.ndarray:
        """Points ``(*, 3)`` in the camera frame at depth ``z = depth_mm`` behind pixels ``uv``."""
        xy = self.pixel_to_normalized(uv)
        z = np.asarray(depth_mm, dtype=np.float64)
        return np.concatenate([xy * z[..., None], z[..., None]], axis=-1)

    def undistort_image_points(self, uv: np.ndarray) -> np.ndarray:
        """Pixel coordinates with the distortion removed (same camera matrix)."""
        xy = self.pixel_to_normalized(uv)
        k = self.matrix
        return np.stack(
            [k[0, 0] * xy[..., 0] + k[0, 1] * xy[..., 1] + k[0, 2], k[1, 1] * xy[..., 1] + k[1, 2]], axis=-1
        )

    def contains(self, uv: np.ndarray) -> np.ndarray:
        """Boolean mask of pixel coordinates that fall on the sensor."""
        uv = np.asarray(uv, dtype=np.float64)
        u, v = uv[..., 0], uv[..., 1]
        with np.errstate(invalid="ignore"):
            return (u >= -0.5) & (u <= self.size.width - 0.5) & (v >= -0.5) & (v <= self.size.height - 0.5)

    # -- files --------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return {
            "size": self.size.to_dict(),
            "matrix": self.matrix.tolist(),
            "distortion": self.distortion.tolist(),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> CameraModel:
        if not isinstance(data, dict):
            raise InputError(
                f"CameraModel: expected a mapping with 'size', 'matrix', 'distortion', got {type(data).__name__}"
            )
        try:
            return cls(
                ImageSize.from_dict(data["size"]),
                np.asarray(data["matrix"], dtype=np.float64),
                np.asarray(data.get("distortion", np.zeros(5)), dtype=np.float64),
            )
        except KeyError as exc:
            raise InputError(
                f"CameraModel: missing key {exc.args[0]!r} (expected 'size', 'matrix', 'distortion')"
            ) from None
