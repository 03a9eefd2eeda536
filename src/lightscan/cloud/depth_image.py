"""Depth pictures: a depth map drawn with a colour map.

:func:`depth_to_rgb` turns a depth map into an RGB image (invalid pixels black),
:func:`save_depth_png` writes such an image losslessly, and :func:`save_depth_figure`
writes a matplotlib figure of it with a colour bar in mm and the valid-pixel count.
matplotlib is used through :class:`matplotlib.figure.Figure` and the Agg canvas only
(never ``pyplot``), so these functions work headless and in threads.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from lightscan._core.errors import FileFormatError, InputError, ShapeError
from lightscan._core.files import atomic_path, atomic_write_bytes
from lightscan._core.validation import check_positive, check_shape

if TYPE_CHECKING:
    from matplotlib.colors import Colormap

__all__ = ["depth_range", "depth_to_rgb", "save_depth_figure", "save_depth_png"]

PathLike = str | os.PathLike[str]

#: Percentiles of the valid depths that span the colour map by default.
DEFAULT_PERCENTILES = (1.0, 99.0)
#: Width (mm) of the colour range used when the depths span no range at all.
_EMPTY_RANGE_MM = 1.0


def _check_depth(depth_mm: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    depth = np.asarray(depth_mm)
    if depth.ndim != 2:
        raise ShapeError(f"depth_mm: expected shape (H, W), got {depth.shape}")
    if depth.dtype.kind not in "iuf":
        raise InputError(f"depth_mm: expected a real numeric array, got dtype {depth.dtype}")
    mask = np.asarray(valid)
    check_shape(mask, depth.shape, "valid")
    if mask.dtype != np.bool_:
        raise InputError(f"valid: expected a bool array, got dtype {mask.dtype}")
    return depth, mask & np.isfinite(depth)


def _check_limit(value: float | None, name: str) -> float | None:
    if value is None:
        return None
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a number or None, got {value!r}") from None
    if not np.isfinite(v):
        raise InputError(f"{name}: expected a finite number or None, got {value!r}")
    return v


def depth_range(
    depth_mm: np.ndarray, valid: np.ndarray, *, vmin_mm: float | None = None, vmax_mm: float | None = None
) -> tuple[float, float]:
    """The depth range ``(lo, hi)`` in mm that a colour map spans.

    Limits not given default to the 1st and 99th percentile of the valid, finite
    depths (robust to a few outliers). When the range is empty (a constant depth,
    or no valid pixel) a range 1 mm wide centred on it is used (``(0, 1)`` with no
    valid pixel).

    Raises
    ------
    ShapeError, InputError
        Bad shapes or dtypes; non-finite limits; ``vmin_mm >= vmax_mm`` when both are given.
    """
    depth, mask = _check_depth(depth_mm, valid)
    lo = _check_limit(vmin_mm, "vmin_mm")
    hi = _check_limit(vmax_mm, "vmax_mm")
    if lo is not None and hi is not None and not lo < hi:
        raise InputError(f"vmin_mm, vmax_mm: expected vmin_mm < vmax_mm, got {lo} and {hi}")
    if lo is None or hi is None:
        if mask.any():
            p_lo, p_hi = np.percentile(depth[mask].astype(np.float64), DEFAULT_PERCENTILES)
        else:
            p_lo, p_hi = 0.0, _EMPTY_RANGE_MM
        lo = float(p_lo) if lo is None else lo
        hi = float(p_hi) if hi is None else hi
    if not hi > lo:
        centre = 0.5 * (lo + hi)
        lo, hi = centre - 0.5 * _EMPTY_RANGE_MM, centre + 0.5 * _EMPTY_RANGE_MM
    return lo, hi


def _colormap(cmap: str) -> Colormap:
    import matplotlib

    if not isinstance(cmap, str):
        raise InputError(f"cmap: expected the name of a matplotlib colour map, got {type(cmap).__name__}")
    try:
        return matplotlib.colormaps[cmap]
    except KeyError:
        raise InputError(
            f"cmap: expected the name of a matplotlib colour map (e.g. 'turbo', 'viridis', 'gray'), got {cmap!r}"
        ) from None


def depth_to_rgb(
    depth_mm: np.ndarray,
    valid: np.ndarray,
    *,
    vmin_mm: float | None = None,
    vmax_mm: float | None = None,
    cmap: str = "turbo",
) -> np.ndarray:
    """Colour-map a depth map into an RGB image.

    Parameters
    ----------
    depth_mm : (H, W) array_like of float
        Depth in mm (any value where not valid, e.g. NaN).
    valid : (H, W) bool
        Pixels to draw; pixels that are not valid or whose depth is not finite are black.
    vmin_mm, vmax_mm : float, optional
        Depths drawn with the first and last colour of ``cmap``; depths beyond them
        take the end colours. Default: see :func:`depth_range` (1st / 99th percentile).
    cmap : str
        A matplotlib colour map name.

    Returns
    -------
    (H, W, 3) uint8
        RGB image (red first; use ``rgb[..., ::-1]`` for OpenCV's BGR).

    Raises
    ------
    ShapeError
        ``depth_mm`` is not 2-D or ``valid`` has another shape.
    InputError
        ``valid`` not bool, bad limits (see :func:`depth_range`), unknown ``cmap``.

    Examples
    --------
    >>> import numpy as np
    >>> depth = np.array([[500.0, 600.0], [np.nan, 700.0]])
    >>> rgb = depth_to_rgb(depth, np.isfinite(depth))
    >>> rgb.shape, rgb[1, 0].tolist()
    ((2, 2, 3), [0, 0, 0])
    """
    depth, mask = _check_depth(depth_mm, valid)
    colormap = _colormap(cmap)
    out = np.zeros((*depth.shape, 3), dtype=np.uint8)
    if not mask.any():
        return out
    lo, hi = depth_range(depth, mask, vmin_mm=vmin_mm, vmax_mm=vmax_mm)
    lut = np.rint(colormap(np.linspace(0.0, 1.0, 256))[:, :3] * 255.0).astype(np.uint8)
    t = np.clip((depth[mask].astype(np.float64) - lo) / (hi - lo), 0.0, 1.0)
    out[mask] = lut[np.rint(t * 255.0).astype(np.intp)]
    return out


def save_depth_png(path: PathLike, rgb: np.ndarray, *, overwrite: bool = False) -> Path:
    """Write an RGB image (e.g. from :func:`depth_to_rgb`) as a lossless PNG, atomically.

    Parameters
    ----------
    path : path-like
        Destination ``.png`` file; its folder must exist.
    rgb : (H, W, 3) uint8
        Red, green, blue.
    overwrite : bool
        Replace an existing file.

    Raises
    ------
    ShapeError, InputError
        ``rgb`` not ``(H, W, 3)`` uint8.
    FileFormatError
        OpenCV cannot encode the image.
    OutputExistsError, MissingFileError
        As for :func:`lightscan._core.files.atomic_path`.
    """
    image = check_shape(np.asarray(rgb), (None, None, 3), "rgb")
    if image.dtype != np.uint8:
        raise InputError(f"rgb: expected dtype uint8, got {image.dtype}")
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(image[..., ::-1]))
    if not ok:
        raise FileFormatError(f"rgb: OpenCV could not encode a {image.shape} image as PNG")
    return atomic_write_bytes(path, buf.tobytes(), overwrite=overwrite)


def save_depth_figure(
    path: PathLike,
    depth_mm: np.ndarray,
    valid: np.ndarray,
    *,
    title: str = "",
    vmin_mm: float | None = None,
    vmax_mm: float | None = None,
    cmap: str = "turbo",
    figsize_in: tuple[float, float] = (8.0, 6.0),
    dpi: int = 100,
    overwrite: bool = False,
) -> Path:
    """Write a PNG figure of a depth map with a colour bar, and the valid-pixel count.

    The picture is :func:`depth_to_rgb` (invalid pixels black) on axes in camera
    pixels (u right, v down), with a colour bar labelled ``depth (mm)`` and the
    number of valid pixels under the title.

    Parameters
    ----------
    path : path-like
        Destination ``.png`` file; its folder must exist.
    depth_mm, valid, vmin_mm, vmax_mm, cmap
        As for :func:`depth_to_rgb`.
    title : str
        Figure title (default ``"depth"``).
    figsize_in : (float, float)
        Figure width and height in inches; the PNG is ``figsize_in * dpi`` pixels.
    dpi : int
        Pixels per inch of the PNG.
    overwrite : bool
        Replace an existing file.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    ShapeError, InputError
        As for :func:`depth_to_rgb`; non-positive ``figsize_in`` or ``dpi``.
    OutputExistsError, MissingFileError
        As for :func:`lightscan._core.files.atomic_path`.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure

    if len(figsize_in) != 2:
        raise InputError(f"figsize_in: expected (width, height) in inches, got {figsize_in!r}")
    width_in = check_positive(figsize_in[0], "figsize_in[0]")
    height_in = check_positive(figsize_in[1], "figsize_in[1]")
    check_positive(dpi, "dpi")
    depth, mask = _check_depth(depth_mm, valid)
    rgb = depth_to_rgb(depth, mask, vmin_mm=vmin_mm, vmax_mm=vmax_mm, cmap=cmap)
    lo, hi = depth_range(depth, mask, vmin_mm=vmin_mm, vmax_mm=vmax_mm)
    n_valid = int(np.count_nonzero(mask))
    n_total = int(mask.size)

    fig = Figure(figsize=(width_in, height_in), dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.imshow(rgb, interpolation="nearest" if max(depth.shape) <= 800 else "antialiased")
    ax.set_xlabel("u (px)")
    ax.set_ylabel("v (px)")
    if n_valid:
        count = f"valid pixels: {n_valid:,} of {n_total:,} ({100.0 * n_valid / n_total:.1f} %)"
    else:
        count = f"no valid pixels (of {n_total:,})"
    ax.set_title(f"{title or 'depth'}\n{count}")
    mappable = ScalarMappable(norm=Normalize(vmin=lo, vmax=hi), cmap=_colormap(cmap))
    fig.colorbar(mappable, ax=ax, label="depth (mm)")
    with atomic_path(path, overwrite=overwrite) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi)
    return Path(path)
