"""Named value types shared by every stage."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from lightscan._core.errors import InputError

__all__ = ["ImageSize"]


@dataclass(frozen=True)
class ImageSize:
    """Size of an image in pixels: ``width`` columns by ``height`` rows."""

    width: int
    height: int

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise InputError(f"ImageSize.{name}: expected a positive integer, got {value!r}")

    @property
    def shape(self) -> tuple[int, int]:
        """The NumPy shape ``(height, width)`` of an image of this size."""
        return (self.height, self.width)

    def __str__(self) -> str:
        return f"{self.width}x{self.height}"

    def to_dict(self) -> dict[str, int]:
        return {"width": self.width, "height": self.height}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ImageSize:
        try:
            return cls(width=int(data["width"]), height=int(data["height"]))
        except (KeyError, TypeError) as exc:
            raise InputError(f"ImageSize: expected a mapping with 'width' and 'height', got {data!r}") from exc
