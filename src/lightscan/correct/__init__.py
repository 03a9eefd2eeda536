"""Projector geometric correction: light sensors on projection boards read Gray-code frames.

Each board carries light sensors at points of interest (its corners by default). The
controller shows white and black (illumination detection: each sensor's own threshold),
then X and Y Gray-code frames (coordinate detection: each sensor's projector coordinate),
optionally phase-shift frames for sub-pixel coordinates, once for every board at once, and
talks to the boards through a pluggable transport (in-process for the virtual rig, a
serial port for real boards).

Examples
--------
>>> import math
>>> from lightscan._core.types import ImageSize
>>> from lightscan.sim import VirtualProjector, default_rig_model
>>> from lightscan.sim.sensor_boards import VirtualSensorBoards, random_board_placements
>>> rig = default_rig_model(projector_size=ImageSize(1024, 768))
>>> boards = [SensorBoard(1, 120.0, 90.0), SensorBoard(2, 80.0, 60.0)]
>>> placed = random_board_placements(rig, boards, max_tilt_rad=math.radians(60), distance_mm=500, rng=1)
>>> projector = VirtualProjector(rig.projector.size)
>>> virtual = VirtualSensorBoards(rig, projector, placed, rng=2)
>>> result = detect_boards(boards, InProcessTransport.for_virtual_boards(virtual), projector, refine=True)
>>> [b.status for b in result.boards], result.n_frames
(['ok', 'ok'], 34)
"""

from lightscan.correct.camera_detect import MarkerBoardObject, MarkerLayout, detect_boards_camera
from lightscan.correct.detect import DetectionSettings, detect_boards
from lightscan.correct.homography import BoardHomography, fit_homography, homographies_from_detection
from lightscan.correct.live import LiveCorrector, VirtualDetector, default_virtual_boards, warp_file
from lightscan.correct.model import DETECTION_FILE_VERSION, BoardDetection, DetectionResult, SensorBoard
from lightscan.correct.patterns import CorrectionPatterns, PatternParams
from lightscan.correct.protocol import PROTOCOL_VERSION, LinkTiming
from lightscan.correct.transport import InProcessTransport, LinkFaults, SerialTransport, Transport
from lightscan.correct.warp import FrameWarper, corner_misplacement_mm, prewarp

__all__ = [
    "DETECTION_FILE_VERSION",
    "PROTOCOL_VERSION",
    "BoardDetection",
    "BoardHomography",
    "CorrectionPatterns",
    "DetectionResult",
    "DetectionSettings",
    "FrameWarper",
    "InProcessTransport",
    "LinkFaults",
    "LinkTiming",
    "LiveCorrector",
    "MarkerBoardObject",
    "MarkerLayout",
    "PatternParams",
    "SensorBoard",
    "SerialTransport",
    "Transport",
    "VirtualDetector",
    "corner_misplacement_mm",
    "default_virtual_boards",
    "detect_boards",
    "detect_boards_camera",
    "fit_homography",
    "homographies_from_detection",
    "prewarp",
    "warp_file",
]
