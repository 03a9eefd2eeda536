"""The projector as a borderless full-screen window on a chosen display (SDL2 through pygame).

The projector is usually a second monitor. :class:`ProjectorWindow` opens a borderless
full-screen window at the display's own resolution (no mode change, so no scaling) and
writes each pattern's pixels straight into the window surface (no scaling, no colour
management, no blending: SDL does none of these on its window surface), then flips.
With ``vsync=True`` the flip goes through SDL's renderer with vertical sync where the
driver offers it (:attr:`ProjectorWindow.vsync` says whether it did); ``show`` returns
after the flip and records that moment in :attr:`ProjectorWindow.last_presented_s`. What happens after that (the monitor's
or projector's own processing) is the display lag that :mod:`lightscan.rig.latency`
measures.

``preview=True`` opens an ordinary window instead, for development on one screen.

pygame is an optional dependency (``pip install 'lightscan[hardware]'``), imported when a
window is opened. Only one window can exist at a time (pygame has one display surface).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lightscan._core.errors import DeviceError, InputError, ShapeError
from lightscan._core.types import ImageSize

__all__ = ["DisplayInfo", "ProjectorWindow", "list_displays"]


def _pygame() -> Any:
    """Import pygame (quietly), or explain how to install it."""
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    try:
        import pygame
    except ImportError:
        raise DeviceError(
            "projector window: pygame is not installed; install the hardware extra: pip install 'lightscan[hardware]'"
        ) from None
    return pygame


def _init_display(pg: Any) -> None:
    try:
        if not pg.display.get_init():
            pg.display.init()
    except pg.error as exc:
        raise DeviceError(
            f"projector window: no display available ({exc}); is a monitor connected and DISPLAY / "
            "WAYLAND_DISPLAY set? (tests use SDL_VIDEODRIVER=dummy)"
        ) from None


class _SDLRect(ctypes.Structure):
    _fields_ = [("x", ctypes.c_int), ("y", ctypes.c_int), ("w", ctypes.c_int), ("h", ctypes.c_int)]


def _display_positions(pg: Any, n: int) -> list[tuple[int, int] | None]:
    """Top-left corner of each display in the desktop, from SDL_GetDisplayBounds (best effort)."""
    lib = None
    libs = Path(pg.__file__).resolve().parent.parent / "pygame.libs"
    candidates = sorted(libs.glob("libSDL2-2*.so*")) if libs.is_dir() else []
    name = str(candidates[0]) if candidates else ctypes.util.find_library("SDL2")
    if name:
        try:
            lib = ctypes.CDLL(name)
        except OSError:
            lib = None
    out: list[tuple[int, int] | None] = []
    for i in range(n):
        if lib is None:
            out.append(None)
            continue
        rect = _SDLRect()
        try:
            ok = lib.SDL_GetDisplayBounds(ctypes.c_int(i), ctypes.byref(rect)) == 0
        except (AttributeError, OSError):
            ok = False
        out.append((int(rect.x), int(rect.y)) if ok else None)
    return out


@dataclass(frozen=True)
class DisplayInfo:
    """A display (monitor or projector) of the desktop.

    Attributes
    ----------
    index : int
        What to pass as ``display`` / ``--projector``.
    width, height : int
        Desktop resolution (px).
    x, y : int or None
        Position of its top-left corner in the desktop (None when SDL does not say).
    driver : str
        SDL video driver ("x11", "wayland", "windows", "cocoa", "dummy").
    """

    index: int
    width: int
    height: int
    x: int | None
    y: int | None
    driver: str

    @property
    def size(self) -> ImageSize:
        return ImageSize(self.width, self.height)

    def to_dict(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "width": self.width,
            "height": self.height,
            "x": self.x,
            "y": self.y,
            "driver": self.driver,
        }


def list_displays() -> list[DisplayInfo]:
    """The displays of this desktop with their geometry.

    Raises
    ------
    DeviceError
        pygame is missing or no display is available.
    """
    pg = _pygame()
    _init_display(pg)
    sizes = pg.display.get_desktop_sizes()
    driver = str(pg.display.get_driver())
    positions = _display_positions(pg, len(sizes))
    return [
        DisplayInfo(i, int(w), int(h), None if pos is None else pos[0], None if pos is None else pos[1], driver)
        for i, ((w, h), pos) in enumerate(zip(sizes, positions, strict=True))
    ]


class ProjectorWindow:
    """A projector: a borderless full-screen window showing patterns pixel-exact.

    Parameters
    ----------
    display : int
        Display index (see :func:`list_displays`); the projector is usually 1.
    preview : bool
        An ordinary window of ``size`` instead of full screen (development).
    size : ImageSize, optional
        Window size in preview mode (default 640x400); full screen always uses the
        display's resolution.
    vsync : bool
        Ask for vertical sync (see the module docstring); :attr:`vsync` says if granted.
    hide_mouse : bool
        Hide the mouse pointer over the window.

    Raises
    ------
    DeviceError
        pygame missing, no such display, another window already open, or SDL refused.
    InputError
        Bad arguments.

    Examples
    --------
    >>> import os
    >>> os.environ["SDL_VIDEODRIVER"] = "dummy"  # no screen needed
    >>> with ProjectorWindow(0) as window:
    ...     window.size
    ImageSize(width=1024, height=768)
    """

    _open_window: ProjectorWindow | None = None

    def __init__(
        self,
        display: int = 0,
        *,
        preview: bool = False,
        size: ImageSize | None = None,
        vsync: bool = True,
        hide_mouse: bool = True,
        title: str = "lightscan projector",
    ) -> None:
        if isinstance(display, bool) or not isinstance(display, int) or display < 0:
            raise InputError(f"display: expected a display index >= 0, got {display!r}")
        if size is not None and not isinstance(size, ImageSize):
            raise InputError(f"size: expected an ImageSize or None, got {type(size).__name__}")
        if ProjectorWindow._open_window is not None:
            raise DeviceError("projector window: one is already open (close it first; pygame has one window)")
        pg = _pygame()
        _init_display(pg)
        self._pg = pg
        n = pg.display.get_num_displays()
        if display >= n:
            raise DeviceError(f"display: expected an index in [0, {n - 1}] ({n} display(s) connected), got {display}")
        self.display = display
        self.preview = bool(preview)
        desktop = pg.display.get_desktop_sizes()[display]
        if self.preview:
            want = size if size is not None else ImageSize(640, 400)
            flags = 0
        else:
            want = ImageSize(int(desktop[0]), int(desktop[1]))
            flags = pg.FULLSCREEN | pg.NOFRAME
        self.vsync = False
        surface = None
        if vsync:
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")  # "no fast renderer available" comes as a warning, then an error
                    surface = pg.display.set_mode(
                        (want.width, want.height), flags | pg.SCALED, display=display, vsync=1
                    )
                exact = (want.width, want.height)
                if pg.display.get_window_size() != exact or surface.get_size() != exact:
                    surface = None  # scaled: not pixel-exact
                else:
                    self.vsync = True
            except pg.error:
                surface = None
        if surface is None:
            try:
                surface = pg.display.set_mode((want.width, want.height), flags, display=display)
            except pg.error as exc:
                raise DeviceError(
                    f"projector window: SDL could not open a window on display {display}: {exc}"
                ) from None
        got = surface.get_size()
        self._size = ImageSize(int(got[0]), int(got[1]))
        pg.display.set_caption(title)
        if hide_mouse and not self.preview:
            pg.mouse.set_visible(False)
        self._surface = surface
        self._closed = False
        self.frames_shown = 0
        #: ``time.monotonic()`` right after the last flip (None before the first frame).
        self.last_presented_s: float | None = None
        ProjectorWindow._open_window = self
        surface.fill((0, 0, 0))
        pg.display.flip()

    @property
    def size(self) -> ImageSize:
        """The window's size: what every pattern must be (the display's resolution in full screen)."""
        return self._size

    def _check_alive(self) -> None:
        pg = self._pg
        if self._closed:
            raise DeviceError("projector window: closed")
        for event in pg.event.get((pg.QUIT, pg.WINDOWCLOSE)):
            del event
            self._closed = True
            raise DeviceError("projector window: the window was closed")
        pg.event.pump()
        if pg.display.get_surface() is None:
            raise DeviceError("projector window: the display surface is gone")
        if self.display >= pg.display.get_num_displays():
            raise DeviceError(f"projector window: display {self.display} disappeared (unplugged?)")

    def show(self, image: np.ndarray) -> None:
        """Show ``image`` until the next call; returns after the flip, whose time goes to :attr:`last_presented_s`.

        Parameters
        ----------
        image : (H, W) or (H, W, 3) uint8
            Exactly the window size; grey is shown as R = G = B; colour is RGB.

        Raises
        ------
        ShapeError
            Wrong size (the projector never scales).
        InputError
            Not uint8.
        DeviceError
            The window was closed or the display disappeared.
        """
        img = np.asarray(image)
        h, w = self._size.shape
        if img.shape not in ((h, w), (h, w, 3)):
            raise ShapeError(
                f"image: expected shape ({h}, {w}) or ({h}, {w}, 3) for the {self._size} projector window, got {img.shape}"
            )
        if img.dtype != np.uint8:
            raise InputError(f"image: expected dtype uint8, got {img.dtype}")
        self._check_alive()
        rgb = np.repeat(img[:, :, None], 3, axis=2) if img.ndim == 2 else img
        pg = self._pg
        try:
            pg.surfarray.blit_array(self._surface, np.ascontiguousarray(rgb.transpose(1, 0, 2)))
            pg.display.flip()
        except pg.error as exc:
            raise DeviceError(f"projector window: SDL failed to show the frame: {exc}") from None
        self.frames_shown += 1
        self.last_presented_s = time.monotonic()

    def read_back(self) -> np.ndarray:
        """What the window surface holds now, (H, W, 3) uint8 RGB."""
        self._check_alive()
        return np.ascontiguousarray(self._pg.surfarray.array3d(self._pg.display.get_surface()).transpose(1, 0, 2))

    def close(self) -> None:
        """Close the window (idempotent)."""
        if ProjectorWindow._open_window is self:
            ProjectorWindow._open_window = None
            self._closed = True
            try:
                self._pg.mouse.set_visible(True)
                self._pg.display.quit()
            except self._pg.error:
                pass

    def __enter__(self) -> ProjectorWindow:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
