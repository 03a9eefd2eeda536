"""Projector geometric correction: light sensors on projection boards read Gray-code frames.

Each board carries light sensors at points of interest (its corners by default). The
controller shows white and black (illumination detection: each sensor's own threshold),
then X and Y Gray-code frames (coordinate detection: each sensor's projector coordinate),
optionally phase-shift frames for sub-pixel coordinates, for every board at once, and
talks to the boards through a pluggable transport (in-process for the virtual rig, a
serial port for real boards).
"""

from lightscan.correct.model import DETECTION_FILE_VERSION, BoardDetection, DetectionResult, SensorBoard

__all__ = ["DETECTION_FILE_VERSION", "BoardDetection", "DetectionResult", "SensorBoard"]
