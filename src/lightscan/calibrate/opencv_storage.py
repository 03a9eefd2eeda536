"""Projector-camera calibrations in OpenCV FileStorage files (XML or YAML).

Readers of other systems' calibrations, by the set of keys a file holds. Every key
set describes one camera and one projector; the pose maps camera coordinates to
projector coordinates, ``X_p = R @ X_c + T`` (``proj_from_cam``, mm), and the world
frame of the resulting :class:`~lightscan.geometry.RigModel` is the camera frame.

=================  ===================================================================
key set            keys (required; errors are optional)
=================  ===================================================================
``slstudio``       SLStudio's ``calibration.xml``: ``Kc``, ``kc`` (camera matrix and
                   distortion), ``Kp``, ``kp`` (projector), ``Rp``, ``Tp`` (pose),
                   ``frameWidth``, ``frameHeight`` (camera px), ``screenResX``,
                   ``screenResY`` (projector px); errors ``cam_error``,
                   ``proj_error``, ``stereo_error``.
``opencv-stereo``  ``cv2.stereoCalibrate`` output with the camera as device 1 and the
                   projector as device 2: ``K1``, ``D1``, ``K2``, ``D2``, ``R``, ``T``,
                   ``image_width``, ``image_height`` (camera), ``projector_width``,
                   ``projector_height``; error ``rms`` (stereo).
``opencv-camera``  OpenCV's camera-calibration sample keys for the camera
                   (``camera_matrix``, ``distortion_coefficients``, ``image_width``,
                   ``image_height``, error ``avg_reprojection_error``), the same with a
                   ``projector_`` prefix for the projector (``projector_matrix``,
                   ``projector_distortion_coefficients``, ``projector_width``,
                   ``projector_height``, ``projector_avg_reprojection_error``), and
                   ``R``, ``T``; error ``rms`` (stereo).
=================  ===================================================================

Sizes missing from a file can be given to :func:`load_opencv_calibration`
(``camera_size=``, ``projector_size=``). Distortion vectors of 4 to 14 coefficients
are accepted when every coefficient after ``k3`` is zero (lightscan's lens model has
``k1, k2, p1, p2, k3``). Rotations stored in single precision (SLStudio writes
``dt f``) are orthonormal to ~1e-7 only; they are re-orthonormalized (nearest
rotation, by SVD) when the correction is below 1e-5, and rejected otherwise.

:func:`save_opencv_calibration` writes the ``slstudio`` key set (in double precision),
which SLStudio and this module read back.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lightscan._core.errors import FileFormatError, InputError, MissingFileError
from lightscan._core.files import atomic_path
from lightscan._core.types import ImageSize
from lightscan.calibrate.rig_file import RigCalibration
from lightscan.geometry.camera import CameraModel
from lightscan.geometry.pose import Pose
from lightscan.geometry.rig_model import RigModel

__all__ = ["OPENCV_KEY_SETS", "OpenCVKeySet", "load_opencv_calibration", "save_opencv_calibration"]

_SUFFIXES = (".xml", ".yml", ".yaml")
# Rotations off orthonormality by more than this are re-orthonormalized (float64 round-off is ~1e-16).
_REORTHO_FROM = 1e-12
# A stored rotation may differ from the nearest rotation by at most this (float32 storage gives ~1e-7).
_REORTHO_MAX = 1e-5


@dataclass(frozen=True)
class OpenCVKeySet:
    """The key names one calibration program uses in its FileStorage files.

    The ``*_error`` fields name optional RMS errors (px); ``None`` when the program has none.
    """

    name: str
    camera_matrix: str
    camera_distortion: str
    camera_width: str
    camera_height: str
    projector_matrix: str
    projector_distortion: str
    projector_width: str
    projector_height: str
    rotation: str
    translation: str
    camera_error: str | None = None
    projector_error: str | None = None
    stereo_error: str | None = None

    def required(self, *, with_camera_size: bool = True, with_projector_size: bool = True) -> tuple[str, ...]:
        keys = [self.camera_matrix, self.camera_distortion, self.projector_matrix, self.projector_distortion]
        keys += [self.rotation, self.translation]
        if with_camera_size:
            keys += [self.camera_width, self.camera_height]
        if with_projector_size:
            keys += [self.projector_width, self.projector_height]
        return tuple(keys)


_KEY_SET_LIST = (
    OpenCVKeySet(
        name="slstudio",
        camera_matrix="Kc",
        camera_distortion="kc",
        camera_width="frameWidth",
        camera_height="frameHeight",
        projector_matrix="Kp",
        projector_distortion="kp",
        projector_width="screenResX",
        projector_height="screenResY",
        rotation="Rp",
        translation="Tp",
        camera_error="cam_error",
        projector_error="proj_error",
        stereo_error="stereo_error",
    ),
    OpenCVKeySet(
        name="opencv-stereo",
        camera_matrix="K1",
        camera_distortion="D1",
        camera_width="image_width",
        camera_height="image_height",
        projector_matrix="K2",
        projector_distortion="D2",
        projector_width="projector_width",
        projector_height="projector_height",
        rotation="R",
        translation="T",
        stereo_error="rms",
    ),
    OpenCVKeySet(
        name="opencv-camera",
        camera_matrix="camera_matrix",
        camera_distortion="distortion_coefficients",
        camera_width="image_width",
        camera_height="image_height",
        projector_matrix="projector_matrix",
        projector_distortion="projector_distortion_coefficients",
        projector_width="projector_width",
        projector_height="projector_height",
        rotation="R",
        translation="T",
        camera_error="avg_reprojection_error",
        projector_error="projector_avg_reprojection_error",
        stereo_error="rms",
    ),
)
#: The key sets :func:`load_opencv_calibration` recognizes, tried in this order.
OPENCV_KEY_SETS: dict[str, OpenCVKeySet] = {ks.name: ks for ks in _KEY_SET_LIST}


def _yaml_matrix(loader: Any, suffix: str, node: Any) -> dict[str, Any]:
    """An ``!!opencv-matrix`` node, checked: OpenCV reads past ``data`` when it is shorter than rows x cols."""
    import re

    import yaml

    if not isinstance(node, yaml.MappingNode):
        raise ValueError(f"!!opencv-{suffix}: expected a map with rows, cols, dt and data")
    m = loader.construct_mapping(node, deep=True)
    rows, cols, dt, data = m.get("rows"), m.get("cols"), m.get("dt"), m.get("data")
    sizes = m.get("sizes")
    if suffix == "nd-matrix" and isinstance(sizes, list) and sizes and all(isinstance(v, int) for v in sizes):
        # cv2 writes 1-D arrays (e.g. a distortion vector of shape (5,)) as n-dimensional matrices.
        rows, cols = int(np.prod(sizes[:-1], dtype=np.int64)) if len(sizes) > 1 else 1, sizes[-1]
    kind = re.fullmatch(r"([1-9]\d*)?[ucwsifdh]", dt) if isinstance(dt, str) else None
    if not all(isinstance(v, int) and not isinstance(v, bool) and 0 <= v < 2**20 for v in (rows, cols)) or not kind:
        raise ValueError(
            f"!!opencv-{suffix}: expected integer rows and cols and a type dt, got {rows!r}, {cols!r}, {dt!r}"
        )
    channels = int(kind.group(1) or 1)
    assert isinstance(rows, int) and isinstance(cols, int)
    if not isinstance(data, list) or len(data) != rows * cols * channels:
        have = len(data) if isinstance(data, list) else type(data).__name__
        raise ValueError(f"!!opencv-{suffix}: expected {rows * cols * channels} data values, got {have}")
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in data):
        raise ValueError(f"!!opencv-{suffix}: expected numbers in data")
    return m


def _xml_matrix(el: Any) -> None:
    """Check an XML ``opencv-matrix`` element as :func:`_yaml_matrix` does."""
    fields = {child.tag: (child.text or "").split() for child in el}
    try:
        rows, cols = (int(fields[k][0]) for k in ("rows", "cols"))
        dt = fields["dt"][0]
        values = [float(v) for v in fields["data"]]
    except (KeyError, IndexError, ValueError):
        raise ValueError(f"opencv-matrix {el.tag!r}: expected rows, cols, dt and data") from None
    channels = int(dt[:-1]) if dt[:-1].isdigit() else 1
    if not (0 <= rows < 2**20 and 0 <= cols < 2**20) or len(values) != rows * cols * channels:
        raise ValueError(f"opencv-matrix {el.tag!r}: expected {rows}x{cols}x{channels} values, got {len(values)}")


def _check_syntax(path: Path) -> None:
    """Refuse text that is not well-formed XML or YAML before OpenCV parses it.

    OpenCV's FileStorage parsers can corrupt memory (and abort the process) on
    malformed input, so the file is first parsed by Python's own XML / YAML parsers.
    """
    import re
    import xml.etree.ElementTree as ET

    import yaml

    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise FileFormatError(f"{path}: not a readable OpenCV FileStorage file (not UTF-8 text: {exc})") from None
    try:
        if path.suffix.lower() == ".xml":
            for el in ET.fromstring(text).iter():
                if el.get("type_id") == "opencv-matrix":
                    _xml_matrix(el)
            return
        loader: Any = type("_OpenCVLoader", (yaml.SafeLoader,), {})
        loader.add_multi_constructor("tag:yaml.org,2002:opencv-", _yaml_matrix)
        data = yaml.load(re.sub(r"\A%YAML[: ]1\.\d+[ \t]*\r?\n", "", text), Loader=loader)
    except (ET.ParseError, yaml.YAMLError, ValueError, TypeError, RecursionError) as exc:
        detail = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise FileFormatError(f"{path}: not a readable OpenCV FileStorage file ({detail})") from None
    if not isinstance(data, dict):
        raise FileFormatError(f"{path}: not a readable OpenCV FileStorage file (expected a map of keys at the top)")


def _open(path: Path) -> Any:
    import cv2

    _check_syntax(path)
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as exc:
        cause = exc.__cause__ if exc.__cause__ is not None else exc
        detail = str(cause).strip().splitlines()[-1] if str(cause).strip() else type(cause).__name__
        raise FileFormatError(f"{path}: not a readable OpenCV FileStorage file ({detail})") from None
    if not fs.isOpened():
        raise FileFormatError(f"{path}: OpenCV could not open it as a FileStorage file")
    return fs


def _matrix(fs: Any, key: str, path: Path) -> np.ndarray:
    import cv2

    node = fs.getNode(key)
    try:
        mat = node.mat() if node.isMap() else None
    except cv2.error:
        mat = None
    if mat is None:
        raise FileFormatError(f"{path}: key {key!r}: expected an opencv-matrix")
    return np.asarray(mat, dtype=np.float64)


def _real(fs: Any, key: str, path: Path) -> float:
    node = fs.getNode(key)
    if not (node.isReal() or node.isInt()):
        raise FileFormatError(f"{path}: key {key!r}: expected a number")
    return float(node.real())


def _size(fs: Any, width_key: str, height_key: str, path: Path) -> ImageSize:
    values = []
    for key in (width_key, height_key):
        value = _real(fs, key, path)
        if value != int(value) or value < 1:
            raise FileFormatError(f"{path}: key {key!r}: expected a positive integer (px), got {value!r}")
        values.append(int(value))
    return ImageSize(width=values[0], height=values[1])


def _lens(fs: Any, matrix_key: str, distortion_key: str, size: ImageSize, path: Path) -> CameraModel:
    k = _matrix(fs, matrix_key, path)
    if k.shape != (3, 3):
        raise FileFormatError(f"{path}: key {matrix_key!r}: expected a 3x3 camera matrix, got shape {k.shape}")
    d = _matrix(fs, distortion_key, path).reshape(-1)
    if d.size not in (4, 5, 8, 12, 14):
        raise FileFormatError(
            f"{path}: key {distortion_key!r}: expected 4, 5, 8, 12 or 14 distortion coefficients, got {d.size}"
        )
    if np.any(d[5:] != 0):
        raise FileFormatError(
            f"{path}: key {distortion_key!r}: coefficients after k3 are not zero ({d[5:].tolist()}); "
            "lightscan's lens model has k1, k2, p1, p2, k3 only"
        )
    try:
        return CameraModel(size, k, d[:5])
    except InputError as exc:
        raise FileFormatError(f"{path}: keys {matrix_key!r}/{distortion_key!r}: {exc}") from None


def _rotation(r: np.ndarray, key: str, path: Path) -> np.ndarray:
    if r.shape != (3, 3) or not np.all(np.isfinite(r)):
        raise FileFormatError(f"{path}: key {key!r}: expected a finite 3x3 rotation matrix, got shape {r.shape}")
    if np.abs(r @ r.T - np.eye(3)).max() <= _REORTHO_FROM and np.linalg.det(r) > 0:
        return r
    u, _, vt = np.linalg.svd(r)
    nearest = u @ vt
    if np.linalg.det(nearest) < 0:
        raise FileFormatError(f"{path}: key {key!r}: the matrix is a reflection (det < 0), not a rotation")
    correction = float(np.abs(nearest - r).max())
    if correction > _REORTHO_MAX:
        raise FileFormatError(
            f"{path}: key {key!r}: not a rotation: it differs from the nearest rotation by {correction:.3g} "
            f"(at most {_REORTHO_MAX:g} is accepted as storage round-off)"
        )
    return nearest


def _optional_error(fs: Any, key: str | None, path: Path) -> float | None:
    if key is None or fs.getNode(key).empty():
        return None
    value = _real(fs, key, path)
    if not (np.isfinite(value) and value >= 0):
        raise FileFormatError(f"{path}: key {key!r}: expected an RMS error >= 0 (px), got {value!r}")
    return value


def _describe_key_sets(present: set[str], camera_size: bool, projector_size: bool) -> str:
    lines = []
    for ks in OPENCV_KEY_SETS.values():
        required = ks.required(with_camera_size=camera_size, with_projector_size=projector_size)
        missing = [k for k in required if k not in present]
        lines.append(f"  {ks.name}: {', '.join(required)} (missing: {', '.join(missing)})")
    return "\n".join(lines)


def load_opencv_calibration(
    path: str | os.PathLike[str],
    *,
    camera_size: ImageSize | None = None,
    projector_size: ImageSize | None = None,
) -> RigCalibration:
    """Read a projector-camera calibration from an OpenCV FileStorage file.

    Parameters
    ----------
    path : str or path-like
        An XML or YAML FileStorage file holding one of the key sets of the module
        notes (the first complete one in the order ``slstudio``, ``opencv-stereo``,
        ``opencv-camera`` is used).
    camera_size, projector_size : ImageSize or None
        Sizes to use instead of (or when the file lacks) the size keys.

    Returns
    -------
    RigCalibration
        A one-camera rig (world frame = camera frame) with the file's RMS errors;
        ``source`` names the file and the key set found (and holds the file's
        ``source`` string, if it has one).

    Raises
    ------
    MissingFileError
        When ``path`` does not exist.
    FileFormatError
        When OpenCV cannot parse the file, no key set is complete (the message
        lists the keys found and, per key set, the keys expected and missing), or a
        value is malformed (wrong shape, a non-rotation, unsupported distortion).
    InputError
        For an unsupported suffix or sizes that are not ImageSize.

    Examples
    --------
    >>> calib = load_opencv_calibration("calibration.xml")  # doctest: +SKIP
    >>> calib.model.cameras[0].size, calib.stereo_rms_px  # doctest: +SKIP
    (ImageSize(width=1688, height=1352), 0.421997...)
    """
    path = Path(path)
    if not path.exists():
        raise MissingFileError(f"path: no calibration file at {path}")
    if path.suffix.lower() not in _SUFFIXES:
        raise InputError(f"path: expected a name ending in one of {list(_SUFFIXES)}, got {path.name!r}")
    for name, size in (("camera_size", camera_size), ("projector_size", projector_size)):
        if size is not None and not isinstance(size, ImageSize):
            raise InputError(f"{name}: expected an ImageSize or None, got {type(size).__name__}")
    if not path.is_file():
        raise FileFormatError(f"{path}: expected a file, got a directory")
    import cv2

    fs = _open(path)
    try:
        try:
            present = set(fs.root().keys())
        except (cv2.error, UnicodeDecodeError) as exc:
            raise FileFormatError(f"{path}: not a readable OpenCV FileStorage file ({type(exc).__name__})") from None
        need_cam, need_proj = camera_size is None, projector_size is None
        found = None
        for ks in OPENCV_KEY_SETS.values():
            if all(k in present for k in ks.required(with_camera_size=need_cam, with_projector_size=need_proj)):
                found = ks
                break
        if found is None:
            raise FileFormatError(
                f"{path}: no complete projector-camera key set. Keys found: {', '.join(sorted(present)) or 'none'}.\n"
                f"Expected one of:\n{_describe_key_sets(present, need_cam, need_proj)}"
            )
        ks = found
        cam_size = camera_size or _size(fs, ks.camera_width, ks.camera_height, path)
        proj_size = projector_size or _size(fs, ks.projector_width, ks.projector_height, path)
        camera = _lens(fs, ks.camera_matrix, ks.camera_distortion, cam_size, path)
        projector = _lens(fs, ks.projector_matrix, ks.projector_distortion, proj_size, path)
        rotation = _rotation(_matrix(fs, ks.rotation, path), ks.rotation, path)
        translation = _matrix(fs, ks.translation, path).reshape(-1)
        if translation.size != 3 or not np.all(np.isfinite(translation)):
            raise FileFormatError(f"{path}: key {ks.translation!r}: expected a finite 3-vector (mm)")
        proj_from_cam = Pose(rotation, translation)
        cam_error = _optional_error(fs, ks.camera_error, path)
        proj_error = _optional_error(fs, ks.projector_error, path)
        stereo_error = _optional_error(fs, ks.stereo_error, path)
        source = f"OpenCV FileStorage {path.name} ({ks.name} keys)"
        source_node = fs.getNode("source")
        if not source_node.empty() and source_node.isString() and source_node.string():
            source += f": {source_node.string()}"
    finally:
        fs.release()
    return RigCalibration(
        RigModel.single(camera, projector, proj_from_cam),
        None if cam_error is None else (cam_error,),
        proj_error,
        stereo_error,
        source,
    )


def save_opencv_calibration(path: str | os.PathLike[str], calib: RigCalibration, *, overwrite: bool = False) -> Path:
    """Write a one-camera calibration with SLStudio's keys to an OpenCV FileStorage file, atomically.

    Matrices are written in double precision (``dt d``, exact round trip). The pose
    written is ``proj_from_cam`` of camera 0 (``Rp``, ``Tp``), so the world frame of
    ``calib.model`` is not kept: read back, the world is the camera frame. RMS errors
    that are ``None`` are left out; ``calib.source`` goes to a ``source`` string key.

    Parameters
    ----------
    path : str or path-like
        A name ending in ``.xml``, ``.yml`` or ``.yaml`` (this picks the syntax).
    calib : RigCalibration
        A calibration of a rig with exactly one camera.
    overwrite : bool, default False
        Replace an existing file.

    Returns
    -------
    Path
        The path written.

    Raises
    ------
    InputError
        For an unsupported suffix, a ``calib`` that is not a RigCalibration or a rig
        with more than one camera.
    OutputExistsError
        When ``path`` exists and ``overwrite`` is False.
    MissingFileError
        When the folder of ``path`` does not exist.
    """
    import cv2

    path = Path(path)
    if path.suffix.lower() not in _SUFFIXES:
        raise InputError(f"path: expected a name ending in one of {list(_SUFFIXES)}, got {path.name!r}")
    if not isinstance(calib, RigCalibration):
        raise InputError(f"calib: expected a RigCalibration, got {type(calib).__name__}")
    model = calib.model
    if len(model.cameras) != 1:
        raise InputError(
            f"calib: SLStudio's key set holds one camera, the rig has {len(model.cameras)}; "
            "use a .json rig calibration file"
        )
    camera, projector = model.cameras[0], model.projector
    pose = model.proj_from_cam(0)

    def write(tmp: Path) -> None:
        fs = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE)
        try:
            fs.write("Kc", np.ascontiguousarray(camera.matrix))
            fs.write("kc", camera.distortion.reshape(5, 1).copy())
            fs.write("Kp", np.ascontiguousarray(projector.matrix))
            fs.write("kp", projector.distortion.reshape(5, 1).copy())
            fs.write("Rp", np.ascontiguousarray(pose.rotation))
            fs.write("Tp", pose.translation_mm.reshape(3, 1).copy())
            if calib.camera_rms_px is not None:
                fs.write("cam_error", float(calib.camera_rms_px[0]))
            if calib.projector_rms_px is not None:
                fs.write("proj_error", float(calib.projector_rms_px))
            if calib.stereo_rms_px is not None:
                fs.write("stereo_error", float(calib.stereo_rms_px))
            fs.write("frameWidth", int(camera.size.width))
            fs.write("frameHeight", int(camera.size.height))
            fs.write("screenResX", int(projector.size.width))
            fs.write("screenResY", int(projector.size.height))
            if calib.source:
                fs.write("source", calib.source)
        finally:
            fs.release()

    with atomic_path(path, overwrite=overwrite) as tmp:
        write(tmp)
    return path
