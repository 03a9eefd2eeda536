"""Masks for the pixels whose red/blue ratio is not a slope: paint and specular spots.

A red or blue paint mark changes the ratio without any slope, and a wet or glossy
spot mirrors one array into the camera. Both would be integrated as false slopes; masks
find them so that the integration treats them as flat (the height is carried across).

The measurement (:mod:`lightscan.photometric.depth`) uses :func:`specular_mask` for glare
and, for paint, a brightness test against the calibration plates (a mark is brighter in
its own colour than any slope with its ratio). The green-share test below is the plain
chromaticity test; with two narrow-band arrays the camera's green channel sees mostly
cross-talk of the red and blue light, so a red mark moves it little (about -0.06 in ln
on the virtual rig) and it is kept for broadband or three-colour lighting.

================  ==========================================================
test              rule
================  ==========================================================
paint             chromaticity: the green share ``G / (R + B)`` of the pixel
                  differs from the empty surface's by more than
                  ``paint_log_tolerance`` in natural log (the arrays are red
                  and blue, so a slope moves the ratio of red to blue but keeps
                  the green share; a coloured surface changes it)
specular          saturation: any channel at or above ``saturation_dn``, grown
                  by ``grow_px`` to cover the halo around the clipped core
================  ==========================================================
"""

from __future__ import annotations

import cv2
import numpy as np

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.validation import check_positive

__all__ = ["green_share", "paint_mask", "specular_mask"]

#: Smallest denominator (DN) of the green share.
_MIN_DN = 1.0


def _frame(frame: np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(frame)
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise ShapeError(f"{name}: expected an RGB frame of shape (H, W, 3), got {arr.shape}")
    return arr


def green_share(frame: np.ndarray) -> np.ndarray:
    """``G / (R + B)`` per pixel (float32 (H, W)) of an RGB frame.

    Raises
    ------
    ShapeError
        If the frame is not (H, W, 3).
    """
    arr = _frame(frame, "frame").astype(np.float32)
    return arr[..., 1] / np.maximum(arr[..., 0] + arr[..., 2], _MIN_DN)


def paint_mask(frame: np.ndarray, reference_share: np.ndarray, paint_log_tolerance: float) -> np.ndarray:
    """Pixels whose chromaticity says coloured paint rather than a slope.

    Parameters
    ----------
    frame : ndarray, (H, W, 3)
        RGB measurement frame.
    reference_share : ndarray, (H, W) or scalar
        Green share of the empty surface (:func:`green_share` of the normalization frame).
    paint_log_tolerance : float
        Largest ``|ln(share / reference_share)|`` a slope produces (from calibration).

    Returns
    -------
    ndarray of bool, (H, W)

    Raises
    ------
    ShapeError
        If the frame is not (H, W, 3) or ``reference_share`` does not match it.
    InputError
        If the tolerance is not positive.
    """
    tol = check_positive(paint_log_tolerance, "paint_log_tolerance")
    share = green_share(frame)
    ref = np.asarray(reference_share, dtype=np.float32)
    if ref.ndim != 0 and ref.shape != share.shape:
        raise ShapeError(f"reference_share: expected a scalar or shape {share.shape}, got {ref.shape}")
    ratio = np.maximum(share, 1e-6) / np.maximum(ref, 1e-6)
    return np.abs(np.log(ratio)) > tol


def specular_mask(frame: np.ndarray, saturation_dn: float = 250.0, grow_px: int = 2) -> np.ndarray:
    """Pixels at or near saturation in any channel (wet or glossy highlights).

    Parameters
    ----------
    frame : ndarray, (H, W, 3)
        RGB measurement frame.
    saturation_dn : float
        Level (DN) from which a channel counts as clipped (250 of 255 for 8 bits).
    grow_px : int
        Dilation radius (px) around the clipped pixels; 0 keeps them only.

    Returns
    -------
    ndarray of bool, (H, W)

    Raises
    ------
    ShapeError
        If the frame is not (H, W, 3).
    InputError
        If ``saturation_dn`` is not positive or ``grow_px`` is negative.
    """
    arr = _frame(frame, "frame")
    level = check_positive(saturation_dn, "saturation_dn")
    if isinstance(grow_px, bool) or not isinstance(grow_px, (int, np.integer)) or grow_px < 0:
        raise InputError(f"grow_px: expected an integer >= 0, got {grow_px!r}")
    clipped = (arr.max(axis=2) >= level).astype(np.uint8)
    if grow_px > 0 and clipped.any():
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * grow_px + 1, 2 * grow_px + 1))
        clipped = cv2.dilate(clipped, k)
    return clipped.astype(bool)
