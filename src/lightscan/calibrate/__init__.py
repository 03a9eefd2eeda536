"""Calibration: rig calibration files (lightscan JSON, OpenCV FileStorage)."""

from lightscan.calibrate.opencv_storage import (
    OPENCV_KEY_SETS,
    OpenCVKeySet,
    load_opencv_calibration,
    save_opencv_calibration,
)
from lightscan.calibrate.rig_file import RigCalibration, load_rig_calibration, save_rig_calibration

__all__ = [
    "OPENCV_KEY_SETS",
    "OpenCVKeySet",
    "RigCalibration",
    "load_opencv_calibration",
    "load_rig_calibration",
    "save_opencv_calibration",
    "save_rig_calibration",
]
