"""Pieces shared by codecs: the Correspondence result, binarization, masks."""

from lightscan.decode.binarize import (
    CLASSIFY_METHODS,
    classify,
    classify_bounds,
    classify_global,
    classify_inverse,
    classify_per_pixel,
    contrast_mask,
    default_min_contrast,
)
from lightscan.decode.correspondence import Correspondence
from lightscan.decode.reorder import frame_brightness, reorder_free_running

__all__ = [
    "CLASSIFY_METHODS",
    "Correspondence",
    "classify",
    "classify_bounds",
    "classify_global",
    "classify_inverse",
    "classify_per_pixel",
    "contrast_mask",
    "default_min_contrast",
    "frame_brightness",
    "reorder_free_running",
]
