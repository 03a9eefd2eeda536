"""Filters on decoded projector-coordinate maps."""

from __future__ import annotations

import cv2
import numpy as np

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.validation import check_positive

__all__ = ["SPILL_WINDOW_PX", "jump_mask", "spill_mask"]

#: Side (px) of the square window over which a pixel's contrast is compared with its neighbours'
#: (:func:`spill_mask`): the lens blur of a lit neighbour reaches about 2 px.
SPILL_WINDOW_PX = 5


def jump_mask(coord: np.ndarray, valid: np.ndarray, max_jump_px: float) -> np.ndarray:
    """Pixels next to a jump of the decoded coordinate larger than ``max_jump_px``.

    At a depth edge a camera pixel sees light from two surfaces (the lens blur
    mixes them) and decodes to the code of whichever is brighter: a legitimate
    code, so no per-pixel test can catch it, but placed on the wrong surface.
    Such pixels sit where the decoded coordinate jumps between 4-neighbours;
    both pixels of every such pair are flagged.

    Parameters
    ----------
    coord : (H, W) array
        Decoded projector coordinate (px); ignored where ``valid`` is False.
    valid : (H, W) bool
    max_jump_px : float
        Largest change of the projector coordinate between neighbouring camera
        pixels on one smooth surface (projector px, > 0).

    Returns
    -------
    (H, W) bool
        True for valid pixels that have a valid 4-neighbour more than
        ``max_jump_px`` away.

    Examples
    --------
    >>> u = np.array([[1.0, 2.0, 40.0, 41.0]])
    >>> jump_mask(u, np.ones((1, 4), bool), 3.0).tolist()
    [[False, True, True, False]]
    """
    limit = check_positive(max_jump_px, "max_jump_px")
    c = np.asarray(coord)
    v = np.asarray(valid, dtype=bool)
    if c.shape != v.shape or c.ndim != 2:
        raise ShapeError(f"coord and valid: expected two (H, W) arrays of one shape, got {c.shape} and {v.shape}")
    out = np.zeros(v.shape, dtype=bool)
    with np.errstate(invalid="ignore"):
        jump_x = v[:, 1:] & v[:, :-1] & (np.abs(c[:, 1:] - c[:, :-1]) > limit)
        jump_y = v[1:, :] & v[:-1, :] & (np.abs(c[1:, :] - c[:-1, :]) > limit)
    out[:, 1:] |= jump_x
    out[:, :-1] |= jump_x
    out[1:, :] |= jump_y
    out[:-1, :] |= jump_y
    return out


def spill_mask(
    contrast: np.ndarray, valid: np.ndarray, min_ratio: float, window_px: int = SPILL_WINDOW_PX
) -> np.ndarray:
    """Pixels whose contrast is a small fraction of the brightest contrast nearby.

    A pixel in a shadow, or just outside a lit object, still receives some of the
    pattern through the lens blur of its lit neighbours (and through
    inter-reflections). Its contrast can pass an absolute threshold while its code
    belongs to the neighbour, often on another surface. Directly lit pixels have
    a contrast of the same order as their neighbours'; spill-lit ones a fraction.

    Parameters
    ----------
    contrast : (H, W) array
        White minus black (DN).
    valid : (H, W) bool
        Pixels taken into account (the maximum is taken over valid pixels only).
    min_ratio : float in (0, 1)
        Smallest accepted ``contrast / max(contrast in the window)``.
    window_px : int
        Side of the square window (odd, >= 3; default :data:`SPILL_WINDOW_PX`).

    Returns
    -------
    (H, W) bool
        True for valid pixels below the ratio.

    Examples
    --------
    >>> c = np.array([[100.0, 100.0, 12.0, 0.0]])
    >>> spill_mask(c, c > 5, 0.25, window_px=3).tolist()
    [[False, False, True, False]]
    """
    ratio = check_positive(min_ratio, "min_ratio")
    if ratio >= 1:
        raise InputError(f"min_ratio: expected a number in (0, 1), got {min_ratio!r}")
    if isinstance(window_px, bool) or not isinstance(window_px, int) or window_px < 3 or window_px % 2 == 0:
        raise InputError(f"window_px: expected an odd integer >= 3, got {window_px!r}")
    c = np.asarray(contrast, dtype=np.float32)
    v = np.asarray(valid, dtype=bool)
    if c.shape != v.shape or c.ndim != 2:
        raise ShapeError(f"contrast and valid: expected two (H, W) arrays of one shape, got {c.shape} and {v.shape}")
    masked = np.where(v, c, np.float32(0))
    local_max = cv2.dilate(masked, np.ones((window_px, window_px), np.uint8))
    return v & (masked < np.float32(ratio) * local_max)
