"""The one conversion of colour captures to grey levels, used wherever a grey stack is needed.

=========  ========  ==========================================================
channel    weight    why
=========  ========  ==========================================================
R          0.299     Rec. 601 luma (ITU-R BT.601), the weights of OpenCV's
G          0.587     ``cvtColor(..., COLOR_RGB2GRAY)``: what a grey-level camera
B          0.114     of the same sensor would roughly see, and what other tools
                     compute from the same RGB captures
=========  ========  ==========================================================

Channel order is RGB (the order lightscan's readers and cameras deliver; OpenCV's own
``imread`` gives BGR and must be flipped first).
"""

from __future__ import annotations

import numpy as np

from lightscan._core.errors import InputError, ShapeError

__all__ = ["LUMA_WEIGHTS_RGB", "rgb_to_grey"]

#: Rec. 601 luma weights of the R, G and B channels (sum 1).
LUMA_WEIGHTS_RGB = (0.299, 0.587, 0.114)


def rgb_to_grey(stack: np.ndarray) -> np.ndarray:
    """Grey levels ``0.299 R + 0.587 G + 0.114 B`` of RGB images, keeping the dtype.

    Parameters
    ----------
    stack : (..., 3) array, integer or floating point
        RGB images, e.g. one image ``(H, W, 3)`` or a capture stack ``(T, H, W, 3)``
        (DN; the channels in the order R, G, B).

    Returns
    -------
    (...) array of ``stack.dtype``
        The luma, in the same unit (DN), computed in float64. Integer inputs are
        rounded to the nearest integer and stay in the dtype's range (OpenCV's
        fixed-point arithmetic differs from it by at most 1 DN for uint8 and 2 DN for
        uint16); float inputs stay float (NaN and inf propagate). Pixels with
        R = G = B keep that value exactly, so a grey image stored as RGB converts back
        to itself.

    Raises
    ------
    ShapeError
        If the last axis does not have 3 channels.
    InputError
        For a boolean or non-numeric dtype.

    Examples
    --------
    >>> rgb_to_grey(np.array([[[255, 0, 0], [0, 255, 0], [0, 0, 255], [90, 90, 90]]], np.uint8)).tolist()
    [[76, 150, 29, 90]]
    """
    arr = np.asarray(stack)
    if arr.ndim < 1 or arr.shape[-1] != 3:
        raise ShapeError(f"stack: expected RGB images of shape (..., 3), got shape {arr.shape}")
    if arr.dtype == np.bool_ or not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)):
        raise InputError(f"stack: expected an integer or floating-point dtype, got {arr.dtype}")
    out = np.empty(arr.shape[:-1], arr.dtype)
    # one image at a time: the float64 temporaries stay the size of one frame
    lead = arr.shape[:-3] if arr.ndim >= 4 else ()
    for index in np.ndindex(*lead):
        out[index] = _luma(arr[index], arr.dtype)
    return out


def _luma(rgb: np.ndarray, dtype: np.dtype) -> np.ndarray:
    wr, wg, wb = LUMA_WEIGHTS_RGB
    r = rgb[..., 0].astype(np.float64)
    g = rgb[..., 1].astype(np.float64)
    b = rgb[..., 2].astype(np.float64)
    luma = wr * r + wg * g + wb * b
    luma = np.where((r == g) & (g == b), g, luma)  # grey pixels exactly (the weighted sum may round)
    if np.issubdtype(dtype, np.integer):
        info = np.iinfo(dtype)
        return np.clip(np.rint(luma), info.min, info.max)
    return luma
