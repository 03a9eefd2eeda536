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
    "SequenceError",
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


class SequenceError(InputError):
    """A capture stack has the right shape but its frames do not behave as the codec's frames.

    Raised by a codec's sequence check (``decode(..., check=True)``): the reference frames
    are not references (white not brighter than black), bit frames are not two-level or
    fringes are not modulated. The message names the frames that look wrong and why.
    """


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
