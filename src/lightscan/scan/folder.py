"""The scan folder: one directory per scan, with a JSON manifest.

Layout (paths relative to the scan folder; ``<i>`` is the camera index)::

    manifest.json                 ScanManifest: format, version, codec, rig, cameras, outputs, stats
    cam<i>/captures/frame_000.png  the captured frames, lossless PNG (uint8 or uint16), grey or RGB, in pattern order
    cam<i>/decoded.npz            decoded maps: u_proj, v_proj, valid, contrast, uncertainty_px (what the codec gives)
    cam<i>/pointmap.npz           points_mm (H, W, 3), valid (H, W) [, residual_mm] [, sigma_mm: each point's
                                  standard deviation along its camera ray, when the codec gives uncertainty_px]
    cloud.ply                     the point cloud, binary PLY, mm (several cameras: all their points, world frame)
    cloud.xyz                     the same points, ASCII "x y z" lines, mm
    depth.png                     colour-mapped depth picture of camera 0 (invalid pixels black)
    cam<i>/depth.png              (several cameras, i >= 1) camera i's depth picture and depth_figure.png
    depth_figure.png              the depth figure with colour bar and valid-pixel count
    rig.json                      the rig calibration used (written by lightscan.calibrate)

Every file is written atomically (:mod:`lightscan._core.files`). The manifest is
written last and marks a complete scan: :meth:`ScanFolder.open` refuses a folder
without one. A folder made with :meth:`ScanFolder.stage` is written under a staging
name (``<name>.partial-<pid>-<random>``) and renamed into place when its manifest is
written, so a scan killed at any point leaves no folder (or the previous one) rather
than a half-written one. A folder made with ``ScanFolder.create(path, overwrite=True)`` keeps
every file it does not write; the files it writes are replaced.

Examples
--------
>>> import numpy as np, tempfile, pathlib
>>> root = pathlib.Path(tempfile.mkdtemp()) / "scan"
>>> scan = ScanFolder.create(root)
>>> _ = scan.write_captures(0, np.zeros((2, 4, 6), np.uint8))
>>> _ = scan.write_maps("cam0/pointmap", points_mm=np.zeros((4, 6, 3)), valid=np.ones((4, 6), bool))
>>> _ = scan.write_manifest(ScanManifest(codec={"name": "gray"}, rig_source="virtual"))
>>> ScanFolder.open(root).read_maps("cam0/pointmap")["valid"].shape
(4, 6)
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import re
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath, PureWindowsPath
from typing import Any

import numpy as np

from lightscan import __version__
from lightscan._core.errors import FileFormatError, InputError, MissingFileError
from lightscan._core.files import StagedDir, atomic_path, atomic_write_text, ensure_new_dir
from lightscan._core.images import read_image_stack, write_image_stack
from lightscan._core.types import ImageSize

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "MANIFEST_NAME",
    "ScanFolder",
    "ScanManifest",
    "camera_entry",
]

PathLike = str | os.PathLike[str]

MANIFEST_NAME = "manifest.json"
FORMAT_NAME = "lightscan-scan"
FORMAT_VERSION = 1
_CAPTURE_PATTERN = "frame_*.png"
_MAP_NAME = re.compile(r"[A-Za-z0-9_\-]+(/[A-Za-z0-9_\-]+)*")
#: Keyword names ``numpy.savez_compressed`` takes itself.
_RESERVED_MAP_KEYS = frozenset({"file", "allow_pickle"})


# --------------------------------------------------------------------------- helpers


def _utc_now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if hasattr(value, "to_dict"):
        return value.to_dict()
    raise TypeError(f"{type(value).__name__} is not JSON-serialisable")


def _as_json(value: Any, name: str) -> Any:
    """``value`` as plain JSON data (NumPy scalars → numbers, tuples → lists)."""
    try:
        return json.loads(json.dumps(value, default=_json_default, allow_nan=False))
    except (TypeError, ValueError) as exc:
        raise InputError(
            f"{name}: expected JSON data (numbers, str, bool, None, lists, dicts; no NaN or inf): {exc}"
        ) from None


def _relative(rel: Any, name: str) -> str:
    """Check a path relative to the scan folder; return it in POSIX form."""
    if not isinstance(rel, (str, os.PathLike)):
        raise InputError(f"{name}: expected a relative path, got {type(rel).__name__}")
    text = os.fspath(rel)
    if not isinstance(text, str) or not text or "\\" in text:
        raise InputError(f"{name}: expected a relative path with '/' separators, got {rel!r}")
    posix = PurePosixPath(text)
    if posix.is_absolute() or PureWindowsPath(text).is_absolute() or PureWindowsPath(text).drive:
        raise InputError(f"{name}: expected a path relative to the scan folder, got the absolute path {text!r}")
    if ".." in posix.parts or posix.as_posix() in ("", "."):
        raise InputError(f"{name}: expected a path inside the scan folder, got {text!r}")
    return posix.as_posix()


def _camera_index(camera_index: Any) -> int:
    if isinstance(camera_index, bool) or not isinstance(camera_index, (int, np.integer)) or camera_index < 0:
        raise InputError(f"camera_index: expected an integer >= 0, got {camera_index!r}")
    return int(camera_index)


def camera_entry(
    camera_index: int, *, n_frames: int, size: ImageSize, channels: int = 1, **extra: Any
) -> dict[str, Any]:
    """One element of :attr:`ScanManifest.cameras`.

    Returns ``{"captures": "cam<i>/captures", "n_frames": n_frames, "size": {"width", "height"},
    "channels": channels, **extra}`` (``channels`` 1 for grey frames, 3 for RGB; ``extra``
    e.g. ``dtype="uint8"``).

    Raises
    ------
    InputError
        A bad index, size or channel count.
    """
    i = _camera_index(camera_index)
    if not isinstance(size, ImageSize):
        raise InputError(f"size: expected an ImageSize, got {type(size).__name__}")
    if channels not in (1, 3) or isinstance(channels, bool):
        raise InputError(f"channels: expected 1 (grey) or 3 (RGB), got {channels!r}")
    return {
        "captures": f"cam{i}/captures",
        "n_frames": int(n_frames),
        "size": size.to_dict(),
        "channels": int(channels),
        **extra,
    }


# --------------------------------------------------------------------------- manifest


@dataclass(frozen=True, kw_only=True)
class ScanManifest:
    """The index of a scan folder (``manifest.json``).

    Attributes
    ----------
    codec : dict
        The codec's parameters (``Codec.to_dict()``), JSON data.
    rig_source : str
        Where the rig model came from: ``"virtual"`` or the path of a calibration file.
    cameras : tuple of dict
        Per camera: ``{"captures": "cam0/captures", "n_frames": int, "size": {"width", "height"}}``,
        optionally ``"channels"`` (1 grey, 3 RGB; absent means 1), and any further JSON keys
        (e.g. ``"dtype"``); see :func:`camera_entry`. ``captures``
        is relative to the scan folder, or absolute for captures kept outside it (a
        decode-only run); write an absolute path rather than one relative to the
        working directory.
    outputs : dict of str to str
        Output name → path relative to the scan folder (``"cloud_ply": "cloud.ply"``).
    stats : dict
        Figures of the scan (``"valid_pixels": 93876``, errors in mm, ...), JSON data.
    notes : str
        Free text.
    created : str
        ISO 8601 time in UTC, e.g. ``"2025-01-31T12:00:00+00:00"``; default now.
    lightscan_version : str
        Version of lightscan that wrote the scan; default the running one.

    All JSON-valued fields are normalised to plain JSON types on construction
    (NumPy scalars → Python numbers, tuples → lists), so a manifest equals itself
    after ``from_dict(to_dict())``. NaN and inf are refused (JSON has no such
    values; use ``None``).

    Raises
    ------
    InputError
        A field outside its domain (the message names it).
    """

    codec: dict[str, Any]
    rig_source: str
    cameras: tuple[dict[str, Any], ...] = ()
    outputs: dict[str, str] = field(default_factory=dict)
    stats: dict[str, Any] = field(default_factory=dict)
    notes: str = ""
    created: str = field(default_factory=_utc_now)
    lightscan_version: str = __version__

    def __post_init__(self) -> None:
        if not isinstance(self.codec, Mapping):
            raise InputError(f"ScanManifest.codec: expected a dict, got {type(self.codec).__name__}")
        object.__setattr__(self, "codec", _as_json(dict(self.codec), "ScanManifest.codec"))
        if not isinstance(self.rig_source, str) or not self.rig_source:
            raise InputError(f"ScanManifest.rig_source: expected a non-empty str, got {self.rig_source!r}")
        if isinstance(self.cameras, (str, bytes, Mapping)) or not hasattr(self.cameras, "__iter__"):
            raise InputError(f"ScanManifest.cameras: expected a sequence of dicts, got {type(self.cameras).__name__}")
        cameras = []
        for i, cam in enumerate(self.cameras):
            where = f"ScanManifest.cameras[{i}]"
            if not isinstance(cam, Mapping):
                raise InputError(f"{where}: expected a dict, got {type(cam).__name__}")
            missing = [k for k in ("captures", "n_frames", "size") if k not in cam]
            if missing:
                raise InputError(f"{where}: missing keys {missing}")
            entry = _as_json(dict(cam), where)
            if not isinstance(entry["captures"], str) or not entry["captures"]:
                raise InputError(f"{where}['captures']: expected a non-empty path str, got {entry['captures']!r}")
            n_frames = entry["n_frames"]
            if isinstance(n_frames, bool) or not isinstance(n_frames, int) or n_frames < 0:
                raise InputError(f"{where}['n_frames']: expected an integer >= 0, got {n_frames!r}")
            if not isinstance(entry["size"], Mapping):
                raise InputError(f"{where}['size']: expected {{'width', 'height'}}, got {entry['size']!r}")
            try:
                ImageSize.from_dict(dict(entry["size"]))
            except (TypeError, ValueError) as exc:
                if isinstance(exc, InputError):
                    raise
                raise InputError(f"{where}['size']: expected integer width and height, got {entry['size']!r}") from None
            if entry.get("channels", 1) not in (1, 3) or isinstance(entry.get("channels"), bool):
                raise InputError(f"{where}['channels']: expected 1 (grey) or 3 (RGB), got {entry['channels']!r}")
            cameras.append(entry)
        object.__setattr__(self, "cameras", tuple(cameras))
        if not isinstance(self.outputs, Mapping):
            raise InputError(f"ScanManifest.outputs: expected a dict, got {type(self.outputs).__name__}")
        outputs = {}
        for key, rel in self.outputs.items():
            if not isinstance(key, str) or not key:
                raise InputError(f"ScanManifest.outputs: expected non-empty str names, got {key!r}")
            outputs[key] = _relative(rel, f"ScanManifest.outputs[{key!r}]")
        object.__setattr__(self, "outputs", outputs)
        if not isinstance(self.stats, Mapping) or not all(isinstance(k, str) for k in self.stats):
            raise InputError(f"ScanManifest.stats: expected a dict with str keys, got {self.stats!r}")
        object.__setattr__(self, "stats", _as_json(dict(self.stats), "ScanManifest.stats"))
        if not isinstance(self.notes, str):
            raise InputError(f"ScanManifest.notes: expected a str, got {type(self.notes).__name__}")
        if not isinstance(self.lightscan_version, str) or not self.lightscan_version:
            raise InputError(
                f"ScanManifest.lightscan_version: expected a non-empty str, got {self.lightscan_version!r}"
            )
        try:
            when = _dt.datetime.fromisoformat(self.created) if isinstance(self.created, str) else None
        except ValueError:
            when = None
        if when is None or when.utcoffset() != _dt.timedelta(0):
            raise InputError(
                f"ScanManifest.created: expected an ISO 8601 time in UTC such as '2025-01-31T12:00:00+00:00', "
                f"got {self.created!r}"
            )

    def to_dict(self) -> dict[str, Any]:
        """The manifest as JSON data, with ``format`` and ``version`` first."""
        return {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "created": self.created,
            "lightscan_version": self.lightscan_version,
            "codec": self.codec,
            "rig_source": self.rig_source,
            "cameras": [dict(c) for c in self.cameras],
            "outputs": dict(self.outputs),
            "stats": self.stats,
            "notes": self.notes,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ScanManifest:
        """Build a manifest from :meth:`to_dict` data (e.g. a parsed ``manifest.json``).

        Raises
        ------
        FileFormatError
            ``format`` is not ``"lightscan-scan"``, ``version`` is not 1, a key is
            missing or a value is invalid.
        """
        if not isinstance(data, Mapping):
            raise FileFormatError(f"manifest: expected a JSON object, got {type(data).__name__}")
        if data.get("format") != FORMAT_NAME:
            raise FileFormatError(f"manifest: expected format {FORMAT_NAME!r}, got {data.get('format')!r}")
        version = data.get("version")
        if version != FORMAT_VERSION or isinstance(version, bool):
            newer = isinstance(version, int) and not isinstance(version, bool) and version > FORMAT_VERSION
            why = " (written by a newer lightscan)" if newer else ""
            raise FileFormatError(f"manifest: expected version {FORMAT_VERSION}, got {version!r}{why}")
        missing = [k for k in ("created", "lightscan_version", "codec", "rig_source") if k not in data]
        if missing:
            raise FileFormatError(f"manifest: missing keys {missing}")
        try:
            return cls(
                codec=data["codec"],
                rig_source=data["rig_source"],
                cameras=tuple(data.get("cameras", ())),
                outputs=data.get("outputs", {}),
                stats=data.get("stats", {}),
                notes=data.get("notes", ""),
                created=data["created"],
                lightscan_version=data["lightscan_version"],
            )
        except (InputError, TypeError) as exc:
            raise FileFormatError(f"manifest: {exc}") from None


# --------------------------------------------------------------------------- folder


class ScanFolder:
    """A scan folder on disk (layout in the module docstring).

    Make one with :meth:`create` (new output) or :meth:`open` (an existing, complete
    scan). Files are replaced only when the folder was made with ``overwrite=True``;
    the manifest, the folder's own index, is always replaced (atomically) by
    :meth:`write_manifest`.
    """

    def __init__(self, path: PathLike, *, overwrite: bool = False) -> None:
        self._path = Path(path)
        self._overwrite = bool(overwrite)
        self._staged: StagedDir | None = None

    @property
    def path(self) -> Path:
        """The scan folder (while a staged folder is being written: its staging folder)."""
        return self._path

    @property
    def destination(self) -> Path:
        """Where the scan folder ends up (:attr:`path` unless staged and not yet complete)."""
        return self._staged.final if self._staged is not None else self._path

    def __enter__(self) -> ScanFolder:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if exc_type is not None:
            self.discard()

    def discard(self) -> None:
        """Delete the staging folder of an incomplete staged scan (nothing else is touched)."""
        if self._staged is not None and not self._staged.committed:
            self._staged.discard()

    @property
    def overwrite(self) -> bool:
        """Whether writes replace existing files."""
        return self._overwrite

    def __repr__(self) -> str:
        return f"ScanFolder({str(self._path)!r}, overwrite={self._overwrite})"

    @classmethod
    def create(cls, path: PathLike, *, overwrite: bool = False) -> ScanFolder:
        """Create a new scan folder (and its parents).

        Raises
        ------
        OutputExistsError
            ``path`` is a non-empty folder and ``overwrite`` is false, or a file.
            With ``overwrite`` nothing is deleted: the files written are replaced.
        """
        return cls(ensure_new_dir(path, overwrite=overwrite), overwrite=overwrite)

    @classmethod
    def stage(cls, path: PathLike, *, overwrite: bool = False) -> ScanFolder:
        """Start a new scan folder under a staging name; :meth:`write_manifest` puts it in place.

        Until the manifest is written, :attr:`path` is the staging folder
        ``<path>.partial-<pid>-<random>`` next to ``path``; then it is renamed onto
        ``path`` in one step and :attr:`path` becomes ``path``. Used as a context
        manager, an exception deletes the staging folder (see :meth:`discard`).
        With ``overwrite`` the files of an existing scan are kept unless written again,
        and the old folder is replaced only at the end.

        Raises
        ------
        OutputExistsError
            ``path`` is a non-empty folder and ``overwrite`` is false, or a file.
        """
        staged = StagedDir(path, overwrite=overwrite)
        folder = cls(staged.path, overwrite=overwrite)
        folder._staged = staged
        return folder

    @classmethod
    def open(cls, path: PathLike, *, overwrite: bool = False) -> ScanFolder:
        """Open a complete scan folder (one with a valid manifest).

        Raises
        ------
        MissingFileError
            ``path`` does not exist.
        FileFormatError
            ``path`` is not a folder, has no ``manifest.json``, or the manifest is invalid.
        """
        root = Path(path)
        if not root.exists():
            raise MissingFileError(f"path: scan folder {str(root)!r} does not exist")
        if not root.is_dir():
            raise FileFormatError(f"path: {str(root)!r} is a file, not a scan folder")
        if not (root / MANIFEST_NAME).is_file():
            raise FileFormatError(
                f"path: {str(root)!r} is not a lightscan scan folder: it has no {MANIFEST_NAME} "
                "(an interrupted scan, or another kind of folder)"
            )
        folder = cls(root, overwrite=overwrite)
        folder.read_manifest()
        return folder

    # ---- paths

    def path_of(self, relative: PathLike) -> Path:
        """The absolute path of ``relative`` (a path inside the scan folder, '/' separated).

        Raises
        ------
        InputError
            ``relative`` is absolute or leaves the folder (``..``).
        """
        return self._path / _relative(relative, "relative")

    @staticmethod
    def captures_relative(camera_index: int) -> str:
        """``"cam<i>/captures"``."""
        return f"cam{_camera_index(camera_index)}/captures"

    def camera_indices(self) -> list[int]:
        """Indices of the cameras that have a ``cam<i>/captures`` folder, ascending."""
        found = []
        for d in self._path.iterdir() if self._path.is_dir() else ():
            m = re.fullmatch(r"cam(\d+)", d.name)
            if m and (d / "captures").is_dir():
                found.append(int(m.group(1)))
        return sorted(found)

    # ---- captures

    def write_captures(self, camera_index: int, stack: np.ndarray) -> list[Path]:
        """Write camera ``camera_index``'s ``(T, H, W)`` or RGB ``(T, H, W, 3)`` uint8/uint16 stack as PNG frames.

        Returns the files written (``cam<i>/captures/frame_000.png`` ...).
        See :func:`lightscan._core.images.write_image_stack` for the rules.
        """
        folder = self.path_of(self.captures_relative(camera_index))
        return write_image_stack(folder, stack, prefix="frame_", overwrite=self._overwrite)

    def read_captures(self, camera_index: int, *, expected_count: int | None = None) -> np.ndarray:
        """Read camera ``camera_index``'s frames as they were written: ``(T, H, W)`` or RGB ``(T, H, W, 3)``, their dtype.

        Raises
        ------
        MissingFileError, FileFormatError, ShapeError
            As for :func:`lightscan._core.images.read_image_stack`.
        """
        folder = self.path_of(self.captures_relative(camera_index))
        stack, _ = read_image_stack(folder, pattern=_CAPTURE_PATTERN, expected_count=expected_count, colour=True)
        return stack

    # ---- maps

    def _maps_path(self, name: str) -> Path:
        if not isinstance(name, str):
            raise InputError(f"name: expected a str such as 'cam0/decoded', got {type(name).__name__}")
        stem = name[: -len(".npz")] if name.endswith(".npz") else name
        if not _MAP_NAME.fullmatch(stem):
            raise InputError(
                f"name: expected a map name such as 'cam0/decoded' (letters, digits, '_', '-', '/'), got {name!r}"
            )
        return self.path_of(stem + ".npz")

    def write_maps(self, name: str, /, **arrays: np.ndarray) -> Path:
        """Write named arrays to ``<name>.npz`` (compressed), atomically.

        Parameters
        ----------
        name : str
            Path of the file inside the scan folder without ``.npz``, e.g.
            ``"cam0/decoded"`` or ``"cam0/pointmap"``; its folder is created.
        **arrays : ndarray
            The arrays (not object dtype), e.g. ``u_proj=..., valid=...``.

        Returns
        -------
        Path
            The file written.

        Raises
        ------
        InputError
            A bad ``name``, no arrays, an object array, or an array named ``file``
            or ``allow_pickle``.
        OutputExistsError
            The file exists and the folder is not in overwrite mode.
        """
        path = self._maps_path(name)
        if not arrays:
            raise InputError(f"arrays: expected at least one array to write to {name!r}")
        clash = sorted(_RESERVED_MAP_KEYS & arrays.keys())
        if clash:
            raise InputError(f"arrays: the names {clash} are reserved by NumPy's NPZ writer; rename them")
        data = {}
        for key, value in arrays.items():
            arr = np.asarray(value)
            if arr.dtype.hasobject:
                raise InputError(f"arrays[{key!r}]: expected a numeric or bool array, got dtype {arr.dtype}")
            data[key] = arr
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path, overwrite=self._overwrite) as tmp, open(tmp, "xb") as f:
            savez: Any = np.savez_compressed  # typed as if every keyword were ``allow_pickle``
            savez(f, **data)
        return path

    def read_maps(self, name: str) -> dict[str, np.ndarray]:
        """Read the arrays of ``<name>.npz`` (see :meth:`write_maps`).

        Raises
        ------
        MissingFileError
            The file does not exist.
        FileFormatError
            The file is not a readable NPZ archive.
        """
        path = self._maps_path(name)
        if not path.is_file():
            raise MissingFileError(f"name: maps file {str(path)!r} does not exist")
        try:
            with np.load(path, allow_pickle=False) as npz:
                return {key: npz[key] for key in npz.files}
        except (zipfile.BadZipFile, ValueError, OSError, EOFError, KeyError) as exc:
            raise FileFormatError(f"maps file {str(path)!r} is not a readable NPZ archive: {exc}") from None

    # ---- manifest

    def write_manifest(self, manifest: ScanManifest) -> Path:
        """Write ``manifest.json`` (always replacing it, atomically); return its path.

        For a folder made with :meth:`stage` this completes the scan: the staging
        folder is renamed onto its destination, which :attr:`path` then is.

        Raises
        ------
        InputError
            ``manifest`` is not a :class:`ScanManifest`.
        OutputExistsError
            A staged folder's destination was filled by someone else meanwhile.
        """
        if not isinstance(manifest, ScanManifest):
            raise InputError(f"manifest: expected a ScanManifest, got {type(manifest).__name__}")
        text = json.dumps(manifest.to_dict(), indent=2, allow_nan=False) + "\n"
        written = atomic_write_text(self._path / MANIFEST_NAME, text, overwrite=True)
        if self._staged is not None and not self._staged.committed:
            self._path = self._staged.commit()
            return self._path / MANIFEST_NAME
        return written

    def read_manifest(self) -> ScanManifest:
        """Read and check ``manifest.json``.

        Raises
        ------
        MissingFileError
            There is no manifest yet.
        FileFormatError
            It is not valid JSON or not a valid manifest (format, version, fields).
        """
        path = self._path / MANIFEST_NAME
        if not path.is_file():
            raise MissingFileError(f"manifest: {str(path)!r} does not exist")
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (ValueError, UnicodeDecodeError) as exc:
            raise FileFormatError(f"manifest {str(path)!r} is not valid JSON: {exc}") from None
        try:
            return ScanManifest.from_dict(data)
        except FileFormatError as exc:
            raise FileFormatError(f"{str(path)!r}: {exc}") from None
