"""Per-point colour of a cloud from a camera frame (the white frame of a scan).

A colour frame gives each point its RGB value; a grey frame gives R = G = B. The frame
is the camera's own picture of the surface (its white balance included): nothing is
corrected here. PLY stores colours as 8-bit ``uchar``, so a frame of another dtype is
mapped to 0..255 by the one documented rule below.

============== ===============================================================
frame dtype    8-bit colour
============== ===============================================================
uint8          the value itself
other integer  ``floor(value * 255 / max)``, ``max`` the dtype's largest value
float          ``floor(clip(value, 0, 1) * 255)`` (values on a 0..1 scale)
============== ===============================================================
"""

from __future__ import annotations

import numpy as np

from lightscan._core.errors import InputError, ShapeError

__all__ = ["point_colours"]


def point_colours(frame: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """``(N, 3)`` uint8 RGB colours of the ``valid`` pixels of ``frame``, in row-major order.

    Parameters
    ----------
    frame : (H, W) or (H, W, 3) array
        Grey or RGB camera frame (e.g. the white frame of a capture), any real dtype.
    valid : (H, W) bool
        The pixels that have a point (``PointMap.valid``).

    Returns
    -------
    (N, 3) uint8
        ``N = valid.sum()``; grey frames give three equal channels.

    Raises
    ------
    ShapeError
        ``frame`` is not ``(H, W)`` or ``(H, W, 3)`` of ``valid``'s shape.
    InputError
        A non-numeric dtype.

    Examples
    --------
    >>> frame = np.array([[[255, 0, 0], [10, 20, 30]]], np.uint8)
    >>> point_colours(frame, np.array([[False, True]])).tolist()
    [[10, 20, 30]]
    """
    arr = np.asarray(frame)
    mask = np.asarray(valid, dtype=bool)
    if arr.shape[:2] != mask.shape or arr.ndim not in (2, 3) or (arr.ndim == 3 and arr.shape[2] != 3):
        raise ShapeError(f"frame: expected shape {mask.shape} or {(*mask.shape, 3)} (valid's), got {arr.shape}")
    if arr.dtype.kind not in "uif":
        raise InputError(f"frame: expected a numeric dtype, got {arr.dtype}")
    values = arr[mask]
    if arr.dtype == np.uint8:
        out = values
    elif arr.dtype.kind in "ui":
        scale = 255.0 / float(np.iinfo(arr.dtype).max)
        out = np.clip(values.astype(np.float64) * scale, 0, 255).astype(np.uint8)
    else:
        out = (np.clip(np.nan_to_num(values.astype(np.float64)), 0.0, 1.0) * 255.0).astype(np.uint8)
    if out.ndim == 1:
        out = np.repeat(out[:, None], 3, axis=1)
    return np.ascontiguousarray(out, dtype=np.uint8)
