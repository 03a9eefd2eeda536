"""lightscan's rig calibration file: a JSON document with a format name and a version.

A rig calibration file holds the :class:`~lightscan.geometry.RigModel` of a rig (the
intrinsics of every camera and of the projector, and their poses in one world
frame), the RMS reprojection errors the calibration reached, and a free-text note
on where it came from. It is plain JSON and can be written by hand::

    {
      "format": "lightscan-rig",
      "version": 1,
      "units": {"length": "mm", "image": "px"},
      "rig": {
        "projector": {
          "size": {"width": 1824, "height": 1140},
          "matrix": [[2601.5, 0.0, 866.5], [0.0, 2601.5, 1109.1], [0.0, 0.0, 1.0]],
          "distortion": [-0.0315, 0.0, 0.0, 0.0, 0.0]
        },
        "proj_from_world": {
          "rotation": [[0.964402318, -0.120346159, 0.235467508],
                       [0.153437316, 0.979882836, -0.127619177],
                       [-0.215372086, 0.159205735, 0.963466883]],
          "translation_mm": [-145.282562, -36.4983406, 67.9231644]
        },
        "cameras": [
          {
            "model": {
              "size": {"width": 1688, "height": 1352},
              "matrix": [[2195.1, 0.0, 843.5], [0.0, 2195.1, 675.5], [0.0, 0.0, 1.0]],
              "distortion": [-0.058, 0.0, 0.0, 0.0, 0.0]
            },
            "cam_from_world": {
              "rotation": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
              "translation_mm": [0.0, 0.0, 0.0]
            }
          }
        ]
      },
      "errors": {"camera_rms_px": [0.282], "projector_rms_px": 0.463, "stereo_rms_px": 0.422},
      "source": "SLStudio example calibration, six checkerboard poses"
    }

Fields
------
``format`` (required)
    Always ``"lightscan-rig"``.
``version`` (required)
    The integer ``1``.
``units`` (optional)
    If given, ``{"length": "mm", "image": "px"}``: lengths in millimetres, image
    coordinates in pixels. No other units are accepted.
``rig`` (required)
    ``projector``
        A lens model: ``size`` in pixels, ``matrix`` the 3x3 camera matrix
        ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]`` in pixels with ``(u, v)`` =
        (column, row) and integer values at pixel centres (OpenCV's convention),
        ``distortion`` OpenCV's ``(k1, k2, p1, p2, k3)`` (fewer are padded with zeros).
    ``proj_from_world``
        A pose ``{"rotation": R, "translation_mm": t}`` mapping world points to the
        projector frame, ``x_proj = R @ x_world + t`` (R orthonormal, det +1, to 1e-6).
    ``cameras``
        A list with one entry per camera: ``model`` (a lens model as above) and
        ``cam_from_world`` (a pose, ``x_cam = R @ x_world + t``). The world frame is
        usually camera 0's frame, whose pose is then the identity.
``errors`` (optional)
    RMS reprojection errors in pixels, each optional: ``camera_rms_px`` (a list,
    one number per camera), ``projector_rms_px``, ``stereo_rms_px``.
``source`` (optional)
    Free text: how, when and from which data the calibration was made.

Unknown top-level or ``errors`` keys are rejected, so that a misspelt key is not
silently ignored.

:func:`load_rig_calibration` also reads OpenCV FileStorage files (``.xml``,
``.yml``, ``.yaml``) through :mod:`lightscan.calibrate.opencv_storage`.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lightscan._core.errors import FileFormatError, InputError, MissingFileError
from lightscan._core.files import atomic_write_text
from lightscan.geometry.rig_model import RigModel

__all__ = ["FORMAT_NAME", "FORMAT_VERSION", "RigCalibration", "load_rig_calibration", "save_rig_calibration"]

FORMAT_NAME = "lightscan-rig"
FORMAT_VERSION = 1
_UNITS = {"length": "mm", "image": "px"}
_TOP_KEYS = ("format", "version", "units", "rig", "errors", "source")
_ERROR_KEYS = ("camera_rms_px", "projector_rms_px", "stereo_rms_px")
_JSON_SUFFIXES = (".json",)
_OPENCV_SUFFIXES = (".xml", ".yml", ".yaml")


def _check_rms(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f"{name}: expected a finite number >= 0 (px), got {value!r}")
    v = float(value)
    if not (math.isfinite(v) and v >= 0):
        raise InputError(f"{name}: expected a finite number >= 0 (px), got {value!r}")
    return v


@dataclass(frozen=True, eq=False)
class RigCalibration:
    """A calibrated rig model with the errors the calibration reached.

    Parameters
    ----------
    model : RigModel
        Intrinsics and poses of the cameras and the projector.
    camera_rms_px : tuple of float or None
        RMS reprojection error of each camera's calibration (px), one per camera.
    projector_rms_px : float or None
        RMS reprojection error of the projector's calibration (px).
    stereo_rms_px : float or None
        RMS reprojection error of the joint (stereo) calibration (px).
    source : str
        Free text on where the calibration comes from.

    Raises
    ------
    InputError
        When ``model`` is not a RigModel, an error is negative or not finite, or
        ``camera_rms_px`` does not have one value per camera.

    Notes
    -----
    Two calibrations compare equal when their :meth:`to_dict` documents are equal.
    """

    model: RigModel
    camera_rms_px: tuple[float, ...] | None = None
    projector_rms_px: float | None = None
    stereo_rms_px: float | None = None
    source: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.model, RigModel):
            raise InputError(f"RigCalibration.model: expected a RigModel, got {type(self.model).__name__}")
        if self.camera_rms_px is not None:
            if isinstance(self.camera_rms_px, (str, bytes)) or not hasattr(self.camera_rms_px, "__iter__"):
                raise InputError(
                    f"RigCalibration.camera_rms_px: expected a sequence of numbers (px), got {self.camera_rms_px!r}"
                )
            values = tuple(
                _check_rms(v, f"RigCalibration.camera_rms_px[{i}]") for i, v in enumerate(self.camera_rms_px)
            )
            if len(values) != len(self.model.cameras):
                raise InputError(
                    f"RigCalibration.camera_rms_px: expected {len(self.model.cameras)} value(s), one per camera, "
                    f"got {len(values)}"
                )
            object.__setattr__(self, "camera_rms_px", values)
        for name in ("projector_rms_px", "stereo_rms_px"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, _check_rms(value, f"RigCalibration.{name}"))
        if not isinstance(self.source, str):
            raise InputError(f"RigCalibration.source: expected a str, got {type(self.source).__name__}")

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, RigCalibration):
            return NotImplemented
        return self.to_dict() == other.to_dict()

    __hash__ = None  # type: ignore[assignment]

    def to_dict(self) -> dict[str, Any]:
        """The JSON document of this calibration (see the module notes for the format)."""
        errors: dict[str, Any] = {}
        if self.camera_rms_px is not None:
            errors["camera_rms_px"] = list(self.camera_rms_px)
        if self.projector_rms_px is not None:
            errors["projector_rms_px"] = self.projector_rms_px
        if self.stereo_rms_px is not None:
            errors["stereo_rms_px"] = self.stereo_rms_px
        return {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "units": dict(_UNITS),
            "rig": self.model.to_dict(),
            "errors": errors,
            "source": self.source,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RigCalibration:
        """Read a document written by :meth:`to_dict` (or by hand).

        Raises
        ------
        FileFormatError
            When the document is not a ``lightscan-rig`` version 1 document or a
            field is missing or malformed; the message names the field.
        """
        if not isinstance(data, Mapping):
            raise FileFormatError(f"expected a JSON object at the top level, got {type(data).__name__}")
        fmt = data.get("format")
        if fmt != FORMAT_NAME:
            raise FileFormatError(f"'format': expected {FORMAT_NAME!r}, got {fmt!r}")
        version = data.get("version")
        if isinstance(version, bool) or not isinstance(version, int):
            raise FileFormatError(f"'version': expected the integer {FORMAT_VERSION}, got {version!r}")
        if version > FORMAT_VERSION:
            raise FileFormatError(
                f"'version': this is version {version} of {FORMAT_NAME!r}, written by a newer lightscan; "
                f"this one reads version {FORMAT_VERSION}"
            )
        if version != FORMAT_VERSION:
            raise FileFormatError(f"'version': expected {FORMAT_VERSION}, got {version}")
        unknown = sorted(set(data) - set(_TOP_KEYS))
        if unknown:
            raise FileFormatError(f"unknown key(s) {unknown}; expected only {list(_TOP_KEYS)}")
        units = data.get("units", _UNITS)
        if not isinstance(units, Mapping) or dict(units) != _UNITS:
            raise FileFormatError(f"'units': expected {_UNITS}, got {units!r}")
        if "rig" not in data:
            raise FileFormatError("'rig': missing (expected the rig model: projector, proj_from_world, cameras)")
        try:
            model = RigModel.from_dict(data["rig"])
        except (InputError, ValueError, TypeError, KeyError, AttributeError) as exc:
            raise FileFormatError(f"'rig': {exc}") from None
        errors = data.get("errors", {})
        if not isinstance(errors, Mapping):
            raise FileFormatError(f"'errors': expected an object, got {errors!r}")
        unknown = sorted(set(errors) - set(_ERROR_KEYS))
        if unknown:
            raise FileFormatError(f"'errors': unknown key(s) {unknown}; expected some of {list(_ERROR_KEYS)}")
        camera_rms = errors.get("camera_rms_px")
        if camera_rms is not None and not isinstance(camera_rms, list):
            raise FileFormatError(f"'errors.camera_rms_px': expected a list, one number per camera, got {camera_rms!r}")
        source = data.get("source", "")
        try:
            return cls(
                model,
                None if camera_rms is None else tuple(camera_rms),
                errors.get("projector_rms_px"),
                errors.get("stereo_rms_px"),
                source,
            )
        except InputError as exc:
            raise FileFormatError(str(exc)) from None


# -- files ------------------------------------------------------------------------------


def _suffix(path: Path) -> str:
    return path.suffix.lower()


def save_rig_calibration(path: str | os.PathLike[str], calib: RigCalibration, *, overwrite: bool = False) -> Path:
    """Write a rig calibration file, atomically.

    Parameters
    ----------
    path : str or path-like
        ``.json`` for lightscan's format (see the module notes); ``.xml``, ``.yml``
        or ``.yaml`` for an OpenCV FileStorage file with SLStudio's keys (one
        camera only; see :func:`lightscan.calibrate.save_opencv_calibration`).
    calib : RigCalibration
    overwrite : bool, default False
        Replace an existing file.

    Returns
    -------
    Path
        The path written.

    Raises
    ------
    OutputExistsError
        When ``path`` exists and ``overwrite`` is False.
    MissingFileError
        When the folder of ``path`` does not exist.
    InputError
        For an unsupported suffix or a ``calib`` that is not a RigCalibration.
    """
    path = Path(path)
    if not isinstance(calib, RigCalibration):
        raise InputError(f"calib: expected a RigCalibration, got {type(calib).__name__}")
    suffix = _suffix(path)
    if suffix in _OPENCV_SUFFIXES:
        from lightscan.calibrate.opencv_storage import save_opencv_calibration

        return save_opencv_calibration(path, calib, overwrite=overwrite)
    if suffix not in _JSON_SUFFIXES:
        raise InputError(
            f"path: expected a name ending in one of {list(_JSON_SUFFIXES + _OPENCV_SUFFIXES)}, got {path.name!r}"
        )
    text = json.dumps(calib.to_dict(), indent=2, ensure_ascii=False, allow_nan=False) + "\n"
    atomic_write_text(path, text, overwrite=overwrite)
    return path


def load_rig_calibration(path: str | os.PathLike[str]) -> RigCalibration:
    """Read a rig calibration file, choosing the reader by the file's suffix.

    Parameters
    ----------
    path : str or path-like
        ``.json``: lightscan's format (see the module notes). ``.xml``, ``.yml``,
        ``.yaml``: an OpenCV FileStorage file (SLStudio or OpenCV stereo key sets,
        see :func:`lightscan.calibrate.load_opencv_calibration`).

    Returns
    -------
    RigCalibration

    Raises
    ------
    MissingFileError
        When ``path`` does not exist.
    FileFormatError
        When the file is not valid JSON (the message gives line and column), has
        the wrong ``format`` or ``version``, or a field is missing or malformed.
    InputError
        For an unsupported suffix.
    """
    path = Path(path)
    if not path.exists():
        raise MissingFileError(f"path: no rig calibration file at {path}")
    suffix = _suffix(path)
    if suffix in _OPENCV_SUFFIXES:
        from lightscan.calibrate.opencv_storage import load_opencv_calibration

        return load_opencv_calibration(path)
    if suffix not in _JSON_SUFFIXES:
        raise InputError(
            f"path: expected a name ending in one of {list(_JSON_SUFFIXES + _OPENCV_SUFFIXES)}, got {path.name!r}"
        )
    if not path.is_file():
        raise FileFormatError(f"{path}: expected a file, got a directory")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise FileFormatError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise FileFormatError(f"{path}: not valid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}") from None
    try:
        with np.errstate(over="raise", invalid="raise"):
            return RigCalibration.from_dict(data)
    except FileFormatError as exc:
        raise FileFormatError(f"{path}: {exc}") from None
    except FloatingPointError as exc:
        raise FileFormatError(f"{path}: a value is out of range ({exc})") from None
