"""The one exception tree of lightscan.

Every error the library raises on purpose derives from :class:`LightscanError`.
Each subclass also derives from the matching builtin, so callers that catch
``ValueError`` or ``FileNotFoundError`` keep working.
"""

from __future__ import annotations

__all__ = [
    "LightscanError",
    "InputError",
    "ShapeError",
    "FileFormatError",
    "MissingFileError",
    "OutputExistsError",
    "CalibrationError",
    "DeviceError",
    "StoreError",
]


class LightscanError(Exception):
    """Base class of every error raised by lightscan."""


class InputError(LightscanError, ValueError):
    """A parameter has a value outside its domain (names it, says what was expected)."""


class ShapeError(InputError):
    """An array has the wrong shape; the message carries expected and actual shape."""


class FileFormatError(LightscanError, ValueError):
    """A file exists but cannot be read as the format it should have."""


class MissingFileError(LightscanError, FileNotFoundError):
    """A file or folder that was asked for does not exist."""


class OutputExistsError(LightscanError, FileExistsError):
    """Writing would overwrite something that already exists and overwrite was not asked."""


class CalibrationError(LightscanError, ValueError):
    """A calibration does not fit the data it is used with (size, model, frame)."""


class DeviceError(LightscanError, RuntimeError):
    """A camera, projector or light source failed or is missing."""


class StoreError(LightscanError, RuntimeError):
    """The results database cannot be opened, reached or used (bad file, server down, newer schema)."""
