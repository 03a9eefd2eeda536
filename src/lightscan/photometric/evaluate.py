"""Accuracy in the published method's form (Table 5.3): the object's measured height against its real one.

The published method measures one object (the 5 cm block, the 2.7 cm gutter) "again", three times
per resolution, and reports the mean of the errors of the measured height. Here the
measured height of an object is the median height over its top (the block) or floor (the
gutter) minus the median over the road around it, both regions taken from the ground
truth (pixels within ``level_band_mm`` of the extreme level and of the road level); the
mean error is the mean of ``|measured - real|`` over the trials (independent noise and
road patches).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.validation import check_positive

__all__ = ["LEVEL_BAND_MM", "measured_object_height"]

#: Pixels within this of the object's extreme level (or of the road level) define the regions.
LEVEL_BAND_MM = 0.5
#: Erosion (px) of both regions: the filter blends the edges.
_ERODE_PX = 3


def measured_object_height(
    height_mm: np.ndarray, truth_mm: np.ndarray, *, level_band_mm: float = LEVEL_BAND_MM
) -> float:
    """Measured height (mm, signed: negative for a gutter) of the scene's one object.

    Parameters
    ----------
    height_mm : ndarray, (H, W)
        A measured height map.
    truth_mm : ndarray, (H, W)
        The ground truth; its extreme (largest absolute) level is the object's top or floor.
    level_band_mm : float
        Tolerance (mm) that defines the top and road regions from the truth.

    Returns
    -------
    float

    Raises
    ------
    ShapeError
        If the maps differ in shape.
    InputError
        If the truth has no object or no road.
    """
    h = np.asarray(height_mm, dtype=np.float64)
    t = np.asarray(truth_mm, dtype=np.float64)
    if h.shape != t.shape or h.ndim != 2:
        raise ShapeError(f"height_mm: expected the truth's shape {t.shape}, got {h.shape}")
    band = check_positive(level_band_mm, "level_band_mm")
    extreme = float(t.flat[np.argmax(np.abs(t))])
    if abs(extreme) <= 2 * band:
        raise InputError(f"truth_mm: expected an object higher or deeper than {2 * band} mm, got {extreme:.3g} mm")
    top = ndimage.binary_erosion(np.abs(t - extreme) < band, iterations=_ERODE_PX)
    road = ndimage.binary_erosion(np.abs(t) < band, iterations=_ERODE_PX)
    if not top.any() or not road.any():
        raise InputError("truth_mm: expected both an object's top and the road around it, got one missing")
    return float(np.median(h[top]) - np.median(h[road]))
