"""Core pieces shared by every stage: errors, validation, named types."""

from lightscan._core.errors import (
    CalibrationError,
    DeviceError,
    FileFormatError,
    InputError,
    LightscanError,
    MissingFileError,
    OutputExistsError,
    ShapeError,
)
from lightscan._core.types import ImageSize

__all__ = [
    "CalibrationError",
    "DeviceError",
    "FileFormatError",
    "ImageSize",
    "InputError",
    "LightscanError",
    "MissingFileError",
    "OutputExistsError",
    "ShapeError",
]
