"""Procedural colour textures for scene objects: a checker and a grid of colour patches.

A texture maps 2D texture coordinates ``(s, t)`` in mm, measured in the object's own
frame (see each object for its axes), to an RGB albedo in [0, 1] per channel. The
channels are reflectances in the bands of the projector's red, green and blue
primaries (the same bands a coloured light source's colour is given in).

Both textures have hard edges (a step from one colour to the next); the camera's
defocus and the pixel footprint blur them, as they would a printed target.

Examples
--------
>>> import numpy as np
>>> tex = ColourPatches(patch_mm=10.0, colours=((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)))
>>> tex.rgb_at(np.array([[1.0, 1.0], [11.0, 1.0]])).tolist()
[[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from lightscan._core.errors import InputError
from lightscan._core.validation import check_positive, check_shape

__all__ = ["DEFAULT_PATCH_COLOURS", "Checker", "ColourPatches", "Texture", "check_rgb"]

#: A colour chart of eight moderately saturated colours (R, G, B reflectance): red, green,
#: blue, yellow, cyan, magenta, light grey, dark grey. Every channel stays in 0.15..0.9 so
#: that each patch returns enough light in each band to decode structured light on it.
DEFAULT_PATCH_COLOURS: tuple[tuple[float, float, float], ...] = (
    (0.80, 0.20, 0.15),
    (0.20, 0.70, 0.25),
    (0.20, 0.30, 0.85),
    (0.85, 0.80, 0.20),
    (0.20, 0.75, 0.80),
    (0.75, 0.25, 0.70),
    (0.85, 0.85, 0.85),
    (0.40, 0.40, 0.40),
)


def check_rgb(value: Any, name: str) -> tuple[float, float, float]:
    """``value`` as an RGB triple of floats in [0, 1].

    Raises
    ------
    InputError
        Not three finite numbers in [0, 1] (the message names ``name``).
    """
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected an RGB triple of numbers in [0, 1], got {value!r}") from None
    if arr.shape != (3,) or not np.all(np.isfinite(arr)) or np.any(arr < 0) or np.any(arr > 1):
        raise InputError(f"{name}: expected an RGB triple of numbers in [0, 1], got {value!r}")
    return (float(arr[0]), float(arr[1]), float(arr[2]))


@runtime_checkable
class Texture(Protocol):
    """Anything that gives an RGB albedo ``(M, 3)`` for texture coordinates ``(M, 2)`` in mm."""

    def rgb_at(self, st_mm: np.ndarray) -> np.ndarray: ...


def _cells(st_mm: np.ndarray, size_mm: float, origin_mm: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    st = check_shape(np.asarray(st_mm, dtype=np.float64), (None, 2), "st_mm")
    i = np.floor((st[:, 0] - origin_mm[0]) / size_mm).astype(np.int64)
    j = np.floor((st[:, 1] - origin_mm[1]) / size_mm).astype(np.int64)
    return i, j


@dataclass(frozen=True)
class Checker:
    """Squares of two colours alternating along both texture axes.

    ============== ======= ============================================================
    field          unit    meaning
    ============== ======= ============================================================
    square_mm      mm      side of one square
    colour_a       --      RGB albedo of the square at ``(s, t)`` just above ``origin_mm``
    colour_b       --      RGB albedo of its neighbours
    origin_mm      mm      a corner shared by four squares, ``(s, t)``
    ============== ======= ============================================================
    """

    square_mm: float = 20.0
    colour_a: tuple[float, float, float] = (0.85, 0.85, 0.85)
    colour_b: tuple[float, float, float] = (0.30, 0.30, 0.30)
    origin_mm: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "square_mm", check_positive(self.square_mm, "Checker.square_mm"))
        object.__setattr__(self, "colour_a", check_rgb(self.colour_a, "Checker.colour_a"))
        object.__setattr__(self, "colour_b", check_rgb(self.colour_b, "Checker.colour_b"))
        object.__setattr__(self, "origin_mm", _check_origin(self.origin_mm, "Checker.origin_mm"))

    def rgb_at(self, st_mm: np.ndarray) -> np.ndarray:
        """RGB albedo ``(M, 3)`` float64 at texture coordinates ``st_mm`` ``(M, 2)`` (mm)."""
        i, j = _cells(st_mm, self.square_mm, self.origin_mm)
        odd = ((i + j) & 1).astype(bool)
        return np.where(odd[:, None], np.asarray(self.colour_b), np.asarray(self.colour_a))


@dataclass(frozen=True)
class ColourPatches:
    """A grid of square colour patches cycling through a palette.

    Patch ``(i, j)`` (``i`` along ``s``, ``j`` along ``t``, counted from ``origin_mm``)
    has colour ``colours[(i + 3 j) mod len(colours)]``, so neighbours along either axis
    differ whenever the palette has more than three colours.

    ============== ======= ============================================================
    field          unit    meaning
    ============== ======= ============================================================
    patch_mm       mm      side of one patch
    colours        --      palette of RGB albedos, each channel in [0, 1]
    origin_mm      mm      a patch corner, ``(s, t)``
    ============== ======= ============================================================
    """

    patch_mm: float = 20.0
    colours: tuple[tuple[float, float, float], ...] = DEFAULT_PATCH_COLOURS
    origin_mm: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "patch_mm", check_positive(self.patch_mm, "ColourPatches.patch_mm"))
        colours = tuple(self.colours)
        if not colours:
            raise InputError("ColourPatches.colours: expected at least one RGB triple, got none")
        object.__setattr__(
            self, "colours", tuple(check_rgb(c, f"ColourPatches.colours[{k}]") for k, c in enumerate(colours))
        )
        object.__setattr__(self, "origin_mm", _check_origin(self.origin_mm, "ColourPatches.origin_mm"))

    def rgb_at(self, st_mm: np.ndarray) -> np.ndarray:
        """RGB albedo ``(M, 3)`` float64 at texture coordinates ``st_mm`` ``(M, 2)`` (mm)."""
        i, j = _cells(st_mm, self.patch_mm, self.origin_mm)
        palette = np.asarray(self.colours, dtype=np.float64)
        return palette[np.mod(i + 3 * j, len(self.colours))]


def _check_origin(value: Any, name: str) -> tuple[float, float]:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (2,) or not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: expected two finite numbers (s, t) in mm, got {value!r}")
    return (float(arr[0]), float(arr[1]))
