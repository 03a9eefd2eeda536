"""Rigid poses named ``target_from_source``."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.validation import check_shape

__all__ = ["Pose"]

_ORTHO_TOL = 1e-6


@dataclass(frozen=True, eq=False)
class Pose:
    """A rigid transform ``target_from_source``: ``x_target = R @ x_source + t``.

    Parameters
    ----------
    rotation : (3, 3) array_like
        Rotation matrix ``R`` (orthonormal, det +1).
    translation_mm : (3,) array_like
        Translation ``t`` in millimetres.

    Examples
    --------
    >>> proj_from_cam = Pose.from_rvec_tvec([0, 0.1, 0], [-150, 0, 0])
    >>> cam_from_proj = proj_from_cam.inverse()
    >>> (cam_from_proj @ proj_from_cam).translation_mm.round(9).tolist()
    [0.0, 0.0, 0.0]
    """

    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    translation_mm: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        r = check_shape(np.asarray(self.rotation, dtype=np.float64), (3, 3), "Pose.rotation").copy()
        t = check_shape(np.asarray(self.translation_mm, dtype=np.float64).reshape(-1), (3,), "Pose.translation_mm")
        t = t.copy()
        if not (np.all(np.isfinite(r)) and np.all(np.isfinite(t))):
            raise InputError("Pose: rotation and translation_mm must be finite")
        if np.abs(r @ r.T - np.eye(3)).max() > _ORTHO_TOL or np.linalg.det(r) < 0:
            raise InputError(f"Pose.rotation: expected an orthonormal matrix with det +1, got\n{r}")
        r.setflags(write=False)
        t.setflags(write=False)
        object.__setattr__(self, "rotation", r)
        object.__setattr__(self, "translation_mm", t)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Pose):
            return NotImplemented
        return np.array_equal(self.rotation, other.rotation) and np.array_equal(
            self.translation_mm, other.translation_mm
        )

    __hash__ = None  # type: ignore[assignment]

    @classmethod
    def identity(cls) -> Pose:
        return cls()

    @classmethod
    def from_rvec_tvec(cls, rvec: Any, tvec_mm: Any) -> Pose:
        """Build from an OpenCV Rodrigues rotation vector (rad) and translation (mm)."""
        import cv2

        r = np.asarray(rvec, dtype=np.float64)
        t = np.asarray(tvec_mm, dtype=np.float64)
        if r.size != 3:
            raise ShapeError(f"rvec: expected 3 values (Rodrigues vector, rad), got shape {r.shape}")
        if t.size != 3:
            raise ShapeError(f"tvec_mm: expected 3 values (mm), got shape {t.shape}")
        rot, _ = cv2.Rodrigues(r.reshape(3, 1))
        return cls(rot, t.reshape(3))

    @classmethod
    def look_at(cls, eye_mm: Any, target_mm: Any, up: Any = (0.0, -1.0, 0.0)) -> Pose:
        """``world_from_cam`` of a camera at ``eye_mm`` looking at ``target_mm``.

        Camera axes follow OpenCV: +z forward, +x right, +y down (``up`` gives the
        world direction that appears at the top of the image).
        """
        eye = np.asarray(eye_mm, dtype=np.float64)
        z = np.asarray(target_mm, dtype=np.float64) - eye
        norm = np.linalg.norm(z)
        if norm == 0:
            raise InputError("Pose.look_at: eye_mm and target_mm must differ")
        z /= norm
        down = -np.asarray(up, dtype=np.float64)
        x = np.cross(down, z)
        if np.linalg.norm(x) < 1e-9:
            raise InputError("Pose.look_at: up must not be parallel to the viewing direction")
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        return cls(np.column_stack([x, y, z]), eye)

    @property
    def rvec(self) -> np.ndarray:
        """Rodrigues rotation vector (rad), shape (3,)."""
        import cv2

        rvec, _ = cv2.Rodrigues(np.ascontiguousarray(self.rotation))
        return rvec.reshape(3)

    @property
    def matrix(self) -> np.ndarray:
        """The homogeneous 4x4 matrix."""
        m = np.eye(4)
        m[:3, :3] = self.rotation
        m[:3, 3] = self.translation_mm
        return m

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Map points ``(*, 3)`` from the source frame to the target frame."""
        p = np.asarray(points, dtype=np.float64)
        if p.shape[-1] != 3:
            raise InputError(f"points: expected shape (*, 3), got {p.shape}")
        return p @ self.rotation.T + self.translation_mm

    def apply_direction(self, directions: np.ndarray) -> np.ndarray:
        """Rotate direction vectors ``(*, 3)`` (no translation)."""
        d = np.asarray(directions, dtype=np.float64)
        if d.shape[-1] != 3:
            raise InputError(f"directions: expected shape (*, 3), got {d.shape}")
        return d @ self.rotation.T

    def inverse(self) -> Pose:
        """``source_from_target``."""
        rt = self.rotation.T
        return Pose(rt, -rt @ self.translation_mm)

    def __matmul__(self, other: Pose) -> Pose:
        """Compose: ``(a_from_b @ b_from_c)`` is ``a_from_c``."""
        if not isinstance(other, Pose):
            return NotImplemented
        return Pose(self.rotation @ other.rotation, self.rotation @ other.translation_mm + self.translation_mm)

    @property
    def center_mm(self) -> np.ndarray:
        """Origin of the source frame expressed in the target frame (= translation)."""
        return self.translation_mm.copy()

    def to_dict(self) -> dict[str, Any]:
        return {"rotation": self.rotation.tolist(), "translation_mm": self.translation_mm.tolist()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Pose:
        try:
            return cls(
                np.asarray(data["rotation"], dtype=np.float64), np.asarray(data["translation_mm"], dtype=np.float64)
            )
        except KeyError as exc:
            raise InputError(f"Pose: missing key {exc.args[0]!r} (expected 'rotation' and 'translation_mm')") from None
