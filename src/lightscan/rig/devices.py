"""Device protocols that real drivers and the virtual rig both implement."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from lightscan._core.types import ImageSize

__all__ = ["Camera", "Projector"]


@runtime_checkable
class Projector(Protocol):
    """Something that shows one image at a time."""

    @property
    def size(self) -> ImageSize: ...

    def show(self, image: np.ndarray) -> None:
        """Show ``image`` ((H, W) or (H, W, 3), uint8, exactly the projector size) until the next call."""
        ...


@runtime_checkable
class Camera(Protocol):
    """Something that returns one image per call, taken after the call began."""

    @property
    def size(self) -> ImageSize: ...

    @property
    def bit_depth(self) -> int: ...

    def grab(self) -> np.ndarray:
        """Return the next frame, (H, W) or (H, W, 3), uint8 or uint16."""
        ...
