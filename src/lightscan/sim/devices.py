"""Virtual projector and camera implementing the device protocols of :mod:`lightscan.rig.devices`.

The projector shows grey ``(Hp, Wp)`` or RGB ``(Hp, Wp, 3)`` uint8 images; its primaries,
gamma and black level are the renderer's (:class:`~lightscan.sim.renderer.RenderSettings`).
The camera is monochrome or RGB as its renderer's settings say, and renders what the
projector shows plus the light sources (:class:`~lightscan.sim.lights.VirtualLight`) that
are on when it grabs. The light devices are in :mod:`lightscan.sim.lights`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.types import ImageSize
from lightscan._core.validation import as_rng
from lightscan.sim.lights import VirtualLight
from lightscan.sim.renderer import Renderer

__all__ = ["VirtualCamera", "VirtualProjector"]


class VirtualProjector:
    """A projector that remembers the image it shows (initially all black).

    Parameters
    ----------
    size : ImageSize
        Projector resolution.
    """

    def __init__(self, size: ImageSize) -> None:
        if not isinstance(size, ImageSize):
            raise InputError(f"size: expected an ImageSize, got {type(size).__name__}")
        self._size = size
        self._current = np.zeros(size.shape, dtype=np.uint8)
        self._current.setflags(write=False)
        self.frames_shown = 0

    @property
    def size(self) -> ImageSize:
        return self._size

    @property
    def current(self) -> np.ndarray:
        """The image being shown, (H, W) or (H, W, 3) uint8, read-only."""
        return self._current

    def show(self, image: np.ndarray) -> None:
        """Show ``image`` until the next call.

        Raises
        ------
        InputError
            If ``image`` is not uint8.
        ShapeError
            If ``image`` is not (H, W) or (H, W, 3) of the projector size.
        """
        img = np.asarray(image)
        h, w = self._size.shape
        if img.shape not in ((h, w), (h, w, 3)):
            raise ShapeError(
                f"image: expected shape ({h}, {w}) or ({h}, {w}, 3) for projector {self._size}, got {img.shape}"
            )
        if img.dtype != np.uint8:
            raise InputError(f"image: expected dtype uint8, got {img.dtype}")
        shown = img.copy()
        shown.setflags(write=False)
        self._current = shown
        self.frames_shown += 1


class VirtualCamera:
    """A camera that renders what a :class:`VirtualProjector` currently shows.

    Parameters
    ----------
    renderer : Renderer
        Scene, rig and photometric model of this camera.
    projector : VirtualProjector
        The projector whose current image is rendered; same size as the renderer's projector.
    rng : numpy.random.Generator or int or None
        Noise source; successive grabs draw fresh noise from it.
    lights : sequence of VirtualLight
        The devices of the renderer's light sources, in the renderer's order (their
        state is read at every grab); empty when the renderer has no lights.

    Raises
    ------
    InputError
        Wrong argument types, the projector size differs from the renderer's, or the
        lights do not match the renderer's.
    """

    def __init__(
        self,
        renderer: Renderer,
        projector: VirtualProjector,
        rng: np.random.Generator | int | None = None,
        lights: Sequence[VirtualLight] = (),
    ) -> None:
        if not isinstance(renderer, Renderer):
            raise InputError(f"renderer: expected a Renderer, got {type(renderer).__name__}")
        if not isinstance(projector, VirtualProjector):
            raise InputError(f"projector: expected a VirtualProjector, got {type(projector).__name__}")
        if projector.size != renderer.projector_size:
            raise InputError(
                f"projector: expected size {renderer.projector_size} (the renderer's projector), got {projector.size}"
            )
        devices = tuple(lights)
        if len(devices) != len(renderer.lights) or any(
            not isinstance(d, VirtualLight) or d.spec != spec for d, spec in zip(devices, renderer.lights, strict=False)
        ):
            raise InputError(
                f"lights: expected one VirtualLight per light of the renderer ({len(renderer.lights)}, same specs), "
                f"got {len(devices)}"
            )
        self.renderer = renderer
        self.projector = projector
        self.lights = devices
        self._rng = as_rng(rng)

    @property
    def size(self) -> ImageSize:
        return self.renderer.camera_size

    @property
    def bit_depth(self) -> int:
        return self.renderer.settings.bit_depth

    @property
    def channels(self) -> int:
        """1: frames ``(H, W)``; 3: RGB frames ``(H, W, 3)``."""
        return self.renderer.channels

    def grab(self) -> np.ndarray:
        """Render the projector's current image and the lights that are on.

        Returns
        -------
        (H, W) (mono) or (H, W, 3) (RGB) uint8, or uint16 above 8 bit
        """
        light_rgb = np.array([d.rgb_power for d in self.lights]).reshape(-1, 3) if self.lights else None
        return self.renderer.render(self.projector.current, self._rng, light_rgb)
