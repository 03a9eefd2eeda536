"""Calibration: boards, camera and projector calibration, multi-camera rigs, reference-plane mode,
reports and workflows; rig calibration files (lightscan JSON, OpenCV FileStorage)."""

from lightscan.calibrate.boards import BOARD_KINDS, Board, BoardDetection, detect_board
from lightscan.calibrate.camera import BoardView, CameraCalibration, LensModel, calibrate_camera
from lightscan.calibrate.multi import MultiCameraCalibration, MultiView, calibrate_multi_camera
from lightscan.calibrate.multi_workflow import (
    DeviceTruthErrors,
    MultiCalibrationRun,
    calibrate_multi_rig_folder,
    calibrate_multi_sequences,
    calibrate_virtual_multi,
    collect_multi_views,
    find_camera_folders,
    multi_truth_comparison,
)
from lightscan.calibrate.opencv_storage import (
    OPENCV_KEY_SETS,
    OpenCVKeySet,
    load_opencv_calibration,
    save_opencv_calibration,
)
from lightscan.calibrate.projector import (
    ProjectorCorners,
    ProjectorView,
    StereoCalibration,
    ViewErrors,
    calibrate_projector_camera,
    joint_refine,
    projector_corners,
)
from lightscan.calibrate.reference_plane import (
    HeightMap,
    HeightSample,
    ReferencePlaneCalibration,
    fit_reference_plane,
    heights_from_reference,
)
from lightscan.calibrate.report import ReportTable, write_calibration_report
from lightscan.calibrate.rig_file import RigCalibration, load_rig_calibration, save_rig_calibration
from lightscan.calibrate.workflow import (
    CalibrationOptions,
    CalibrationRun,
    calibrate_camera_folder,
    calibrate_rig_folder,
    calibrate_virtual,
)

__all__ = [
    "BOARD_KINDS",
    "OPENCV_KEY_SETS",
    "Board",
    "BoardDetection",
    "BoardView",
    "CalibrationOptions",
    "CalibrationRun",
    "CameraCalibration",
    "DeviceTruthErrors",
    "HeightMap",
    "HeightSample",
    "LensModel",
    "MultiCalibrationRun",
    "MultiCameraCalibration",
    "MultiView",
    "OpenCVKeySet",
    "ProjectorCorners",
    "ProjectorView",
    "ReferencePlaneCalibration",
    "ReportTable",
    "RigCalibration",
    "StereoCalibration",
    "ViewErrors",
    "calibrate_camera",
    "calibrate_camera_folder",
    "calibrate_multi_camera",
    "calibrate_multi_rig_folder",
    "calibrate_multi_sequences",
    "calibrate_projector_camera",
    "calibrate_rig_folder",
    "calibrate_virtual",
    "calibrate_virtual_multi",
    "collect_multi_views",
    "detect_board",
    "find_camera_folders",
    "fit_reference_plane",
    "heights_from_reference",
    "joint_refine",
    "load_opencv_calibration",
    "load_rig_calibration",
    "multi_truth_comparison",
    "projector_corners",
    "save_opencv_calibration",
    "save_rig_calibration",
    "write_calibration_report",
]
