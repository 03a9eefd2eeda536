"""The result of decoding: projector coordinates for every camera pixel."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.types import ImageSize

__all__ = ["Correspondence"]


@dataclass(frozen=True)
class Correspondence:
    """Projector coordinates decoded for each camera pixel.

    Attributes
    ----------
    u_proj : (H, W) float64 or None
        Projector column in projector pixels (pixel-centre convention), NaN where
        invalid; ``None`` when the codec does not encode columns.
    v_proj : (H, W) float64 or None
        Projector row, likewise.
    valid : (H, W) bool
        Pixels whose every decoded coordinate is trustworthy.
    projector_size : ImageSize
        Size of the projector image the coordinates refer to.
    contrast : (H, W) float32 or None
        White minus black intensity in the camera's units (DN), where the codec has it.
    uncertainty_px : (H, W) float32 or None
        Expected standard deviation of the decoded projector coordinate (px).
    """

    u_proj: np.ndarray | None
    v_proj: np.ndarray | None
    valid: np.ndarray
    projector_size: ImageSize
    contrast: np.ndarray | None = None
    uncertainty_px: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.u_proj is None and self.v_proj is None:
            raise InputError("Correspondence: at least one of u_proj and v_proj is required")
        valid = np.asarray(self.valid)
        if valid.ndim != 2 or valid.dtype != np.bool_:
            raise ShapeError(f"Correspondence.valid: expected a (H, W) bool array, got {valid.shape} {valid.dtype}")
        for name in ("u_proj", "v_proj", "contrast", "uncertainty_px"):
            arr = getattr(self, name)
            if arr is not None and np.shape(arr) != valid.shape:
                raise ShapeError(f"Correspondence.{name}: expected shape {valid.shape}, got {np.shape(arr)}")

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)`` of the camera image."""
        return tuple(self.valid.shape)  # type: ignore[return-value]

    @property
    def axes(self) -> str:
        """``"u"``, ``"v"`` or ``"uv"``: which projector coordinates are decoded."""
        return ("u" if self.u_proj is not None else "") + ("v" if self.v_proj is not None else "")

    @property
    def valid_fraction(self) -> float:
        return float(self.valid.mean())
