"""What the user sees: the level colour map and the 3-D height mesh.

The colour map paints the reference level green and the surface below it
increasingly blue (a pothole, a gutter); above it the colour goes to yellow and red
(a block, a rock). Pixels not measured (masked paint or glare) are grey.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.validation import check_positive
from lightscan.cloud.depth_image import save_depth_png
from lightscan.cloud.io import write_ply

__all__ = ["level_colour_map", "save_level_map", "height_points", "write_height_mesh"]

PathLike = str | os.PathLike[str]

#: Colour of the reference level, below it (deepest), above it (highest), unmeasured (RGB).
LEVEL_GREEN = np.array([40, 170, 60], dtype=np.float32)
BELOW_BLUE = np.array([20, 40, 220], dtype=np.float32)
ABOVE_RED = np.array([220, 60, 30], dtype=np.float32)
ABOVE_MID = np.array([230, 210, 40], dtype=np.float32)
UNMEASURED_GREY = np.array([128, 128, 128], dtype=np.uint8)


def _check_height(height_mm: np.ndarray, valid: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    h = np.asarray(height_mm, dtype=np.float32)
    if h.ndim != 2:
        raise ShapeError(f"height_mm: expected shape (H, W), got {h.shape}")
    if valid is None:
        v = np.isfinite(h)
    else:
        v = np.asarray(valid)
        if v.shape != h.shape:
            raise ShapeError(f"valid: expected shape {h.shape}, got {v.shape}")
        if v.dtype != np.bool_:
            raise InputError(f"valid: expected a boolean mask, got dtype {v.dtype}")
        v = v & np.isfinite(h)
    return h, v


def level_colour_map(height_mm: np.ndarray, valid: np.ndarray | None = None, *, range_mm: float = 30.0) -> np.ndarray:
    """RGB picture of a height map: green at 0, blue below, yellow to red above.

    Parameters
    ----------
    height_mm : ndarray, (H, W)
        Height above the reference level (mm).
    valid : ndarray of bool, (H, W), optional
        Measured pixels (default: the finite ones); the others are grey.
    range_mm : float
        Height (mm) at which the colour reaches full blue (``-range_mm``) or full red.

    Returns
    -------
    ndarray, uint8 (H, W, 3)

    Raises
    ------
    ShapeError, InputError
        Bad shapes, a non-boolean mask or a non-positive range.

    Examples
    --------
    >>> import numpy as np
    >>> rgb = level_colour_map(np.array([[0.0, -30.0, 30.0]]))
    >>> rgb[0, 0].tolist(), rgb[0, 1].tolist()
    ([40, 170, 60], [20, 40, 220])
    """
    rng_mm = check_positive(range_mm, "range_mm")
    h, v = _check_height(height_mm, valid)
    t = np.clip(np.nan_to_num(h, nan=0.0) / rng_mm, -1.0, 1.0)[..., None]
    below = LEVEL_GREEN + (BELOW_BLUE - LEVEL_GREEN) * (-np.minimum(t, 0.0))
    up = np.maximum(t, 0.0)
    above_lo = LEVEL_GREEN + (ABOVE_MID - LEVEL_GREEN) * np.minimum(2 * up, 1.0)
    above = above_lo + (ABOVE_RED - ABOVE_MID) * np.maximum(2 * up - 1.0, 0.0)
    rgb = np.where(t < 0, below, above)
    out = np.rint(rgb).astype(np.uint8)
    out[~v] = UNMEASURED_GREY
    return out


def save_level_map(
    path: PathLike,
    height_mm: np.ndarray,
    valid: np.ndarray | None = None,
    *,
    range_mm: float = 30.0,
    overwrite: bool = False,
) -> Path:
    """Write :func:`level_colour_map` as a PNG, atomically (see :func:`lightscan.cloud.save_depth_png`)."""
    return save_depth_png(path, level_colour_map(height_mm, valid, range_mm=range_mm), overwrite=overwrite)


def height_points(height_mm: np.ndarray, pixel_mm: float, valid: np.ndarray | None = None) -> np.ndarray:
    """Points (N, 3) in mm of a height map: x along the rows, y down the columns, z up.

    Raises
    ------
    ShapeError, InputError
        Bad shapes or a non-positive pixel size.
    """
    px = check_positive(pixel_mm, "pixel_mm")
    h, v = _check_height(height_mm, valid)
    rows, cols = np.nonzero(v)
    return np.column_stack([cols * px, rows * px, h[rows, cols]]).astype(np.float64)


def write_height_mesh(
    path: PathLike,
    height_mm: np.ndarray,
    pixel_mm: float,
    valid: np.ndarray | None = None,
    *,
    step_px: int = 1,
    range_mm: float = 30.0,
    overwrite: bool = False,
) -> Path:
    """Write the height map as a coloured PLY point grid (one vertex per pixel, mm).

    Parameters
    ----------
    path : path-like
        Destination ``.ply``; its folder must exist.
    height_mm, valid, range_mm
        As for :func:`level_colour_map` (the vertices carry its colours).
    pixel_mm : float
        Pixel footprint (mm/px) giving x and y.
    step_px : int
        Keep every ``step_px``-th row and column (1 = all).
    overwrite : bool
        Replace an existing file.

    Returns
    -------
    Path

    Raises
    ------
    ShapeError, InputError
        Bad shapes, sizes or steps.
    OutputExistsError, MissingFileError
        As for :func:`lightscan.cloud.write_ply`.
    """
    if isinstance(step_px, bool) or not isinstance(step_px, (int, np.integer)) or step_px < 1:
        raise InputError(f"step_px: expected an integer >= 1, got {step_px!r}")
    h, v = _check_height(height_mm, valid)
    colours = level_colour_map(h, v, range_mm=range_mm)
    sub = (slice(None, None, step_px), slice(None, None, step_px))
    hs, vs, cs = h[sub], v[sub], colours[sub]
    pts = height_points(hs, pixel_mm * step_px, vs)
    if pts.shape[0] == 0:
        raise InputError("height_mm: expected at least one measured pixel, got none")
    rows, cols = np.nonzero(vs)
    return write_ply(path, pts, colors=cs[rows, cols], frame="reference_plane", overwrite=overwrite)
