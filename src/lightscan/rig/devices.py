"""Device protocols that real drivers and the virtual rig both implement."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from lightscan._core.types import ImageSize

__all__ = ["Camera", "LightSource", "Projector"]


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
        """Return the next frame, (H, W) grey or (H, W, 3) RGB (red first), uint8 or uint16."""
        ...


@runtime_checkable
class LightSource(Protocol):
    """A light that can be switched on and off, of a given colour and intensity (an LED array).

    ``colour_rgb`` is the relative power in the red, green and blue bands (each in
    [0, 1]); ``intensity`` is the light's output on the device's own scale (for the
    virtual lights: irradiance as a fraction of a white projector frame's).
    """

    @property
    def is_on(self) -> bool: ...

    @property
    def colour_rgb(self) -> tuple[float, float, float]: ...

    @property
    def intensity(self) -> float: ...

    def on(self) -> None:
        """Switch the light on (it stays on until :meth:`off`)."""
        ...

    def off(self) -> None:
        """Switch the light off."""
        ...
