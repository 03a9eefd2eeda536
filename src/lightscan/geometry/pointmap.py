"""Point maps: one 3D point per camera pixel."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lightscan._core.errors import ShapeError

__all__ = ["PointMap"]


@dataclass(frozen=True)
class PointMap:
    """3D points per camera pixel.

    Attributes
    ----------
    points_mm : (H, W, 3) float64
        Points in the frame named by ``frame`` (mm); NaN where not valid.
    valid : (H, W) bool
    frame : str
        Name of the coordinate frame, e.g. ``"cam0"`` or ``"world"``.
    residual_mm : (H, W) float64 or None
        Ray-ray triangulation residual (distance between the two rays), where it exists.
    """

    points_mm: np.ndarray
    valid: np.ndarray
    frame: str = "cam0"
    residual_mm: np.ndarray | None = None

    def __post_init__(self) -> None:
        valid = np.asarray(self.valid)
        if valid.ndim != 2 or valid.dtype != np.bool_:
            raise ShapeError(f"PointMap.valid: expected a (H, W) bool array, got {valid.shape} {valid.dtype}")
        if np.shape(self.points_mm) != (*valid.shape, 3):
            raise ShapeError(f"PointMap.points_mm: expected shape {(*valid.shape, 3)}, got {np.shape(self.points_mm)}")
        if self.residual_mm is not None and np.shape(self.residual_mm) != valid.shape:
            raise ShapeError(f"PointMap.residual_mm: expected shape {valid.shape}, got {np.shape(self.residual_mm)}")

    @property
    def depth_mm(self) -> np.ndarray:
        """``(H, W)`` z coordinate, NaN where invalid."""
        return np.where(self.valid, self.points_mm[..., 2], np.nan)

    def points(self) -> np.ndarray:
        """The valid points as an ``(N, 3)`` array, in row-major pixel order."""
        return self.points_mm[self.valid]

    @property
    def count(self) -> int:
        return int(self.valid.sum())
