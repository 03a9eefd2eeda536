"""Two-colour LED depth: height maps from the red/blue ratio of one RGB camera.

The published algorithm step by step (:mod:`~lightscan.photometric.rowwise`), the
improved one (:mod:`~lightscan.photometric.depth`: calibrated slopes, masks, anchored
least squares), calibration (:mod:`~lightscan.photometric.calibrate`), video
(:mod:`~lightscan.photometric.video`) and the user's output
(:mod:`~lightscan.photometric.output`).
"""

from lightscan.photometric.calibrate import (
    LedBalance,
    LedCalibration,
    SlopeCurve,
    auto_balance,
    fit_slope_curve,
    fit_slope_gain,
    led_balance,
    load_calibration,
    save_calibration,
)
from lightscan.photometric.depth import HeightResult, measure_height, measure_height_numpy
from lightscan.photometric.integrate import border_anchors, frankot_chellappa, integrate_rows, integrate_rows_numpy
from lightscan.photometric.masks import green_share, paint_mask, specular_mask
from lightscan.photometric.output import height_points, level_colour_map, save_level_map, write_height_mesh
from lightscan.photometric.rowwise import (
    Normalization,
    RowwiseParams,
    RowwiseResult,
    flat_level,
    normalization_from_frame,
    pixel_size_mm,
    rowwise_height,
)

__all__ = [
    "HeightResult",
    "LedBalance",
    "LedCalibration",
    "Normalization",
    "SlopeCurve",
    "RowwiseParams",
    "RowwiseResult",
    "auto_balance",
    "border_anchors",
    "fit_slope_curve",
    "fit_slope_gain",
    "flat_level",
    "frankot_chellappa",
    "green_share",
    "height_points",
    "integrate_rows",
    "integrate_rows_numpy",
    "led_balance",
    "level_colour_map",
    "load_calibration",
    "measure_height",
    "measure_height_numpy",
    "normalization_from_frame",
    "paint_mask",
    "pixel_size_mm",
    "save_calibration",
    "save_level_map",
    "specular_mask",
    "rowwise_height",
    "write_height_mesh",
]
