"""A scan's measurable points and the regions of interest that pick the points of one feature.

:class:`ScanPoints` holds one camera's point map as a measurement sees it: the points
``(H, W, 3)`` in mm, the valid mask and, when the scan has it, each point's standard deviation
along its camera ray ``sigma_mm`` (see :func:`~lightscan.geometry.uncertainty.point_sigma_mm`).
:func:`load_scan_points` reads it from a scan folder.

A region of interest (ROI) turns a :class:`ScanPoints` into an ``(H, W)`` bool mask with
``roi.select(scan_points)``; ``roi_a & roi_b`` keeps the pixels both select. Every ROI has
``to_dict`` / :func:`roi_from_dict`, and :func:`roi_from_string` parses the short form the
command line takes:

======================= ============================================ ====================================
ROI                     selects                                      string form
======================= ============================================ ====================================
:class:`BoxROI`         points inside an axis-aligned box (mm, the   ``box:x0,y0,z0,x1,y1,z1``
                        scan's frame)
:class:`PixelROI`       pixels in a rectangle of the camera image,   ``pixels:u0,v0,u1,v1``
                        bounds included (``u`` column, ``v`` row)
:class:`PolygonROI`     pixels whose centre is inside a polygon of   ``polygon:u0,v0,u1,v1,u2,v2,...``
                        image vertices
:class:`MaskROI`        the non-zero pixels of a mask image (PNG)    ``mask:PATH``
                        or array
:class:`DistanceROI`    points within a band of distances            ``distance:PATH:MAX`` or
                        ``[min, max]`` mm of a fitted or nominal     ``distance:PATH:MIN:MAX`` (PATH: a
                        element (``|reference.distance(p)|``)        fit result's JSON, ``to_dict``)
:class:`AndROI`         the pixels every part selects                parts joined by ``&``
======================= ============================================ ====================================

Only valid points are ever selected.

Examples
--------
>>> import numpy as np
>>> v, u = np.mgrid[0:4, 0:6]
>>> pts = np.dstack([u, v, np.full(u.shape, 500.0)]).astype(float)
>>> scan = ScanPoints(pts, np.ones((4, 6), bool))
>>> roi = roi_from_string("pixels:1,1,3,2 & box:0,0,0,2,10,1000")
>>> scan.points(roi)[:, :2].tolist()
[[1.0, 1.0], [2.0, 1.0], [1.0, 2.0], [2.0, 2.0]]
"""

from __future__ import annotations

import base64
import json
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from matplotlib.path import Path as PolygonPath

from lightscan._core.errors import FileFormatError, InputError, MissingFileError, ShapeError
from lightscan._core.images import read_image
from lightscan.calibrate.rig_file import load_rig_calibration
from lightscan.geometry.pointmap import PointMap
from lightscan.measure.fit import FitResult, fit_from_dict
from lightscan.scan.folder import ScanFolder

__all__ = [
    "ROI",
    "ROI_FORMAT_VERSION",
    "AndROI",
    "BoxROI",
    "DistanceROI",
    "MaskROI",
    "PixelROI",
    "PolygonROI",
    "ScanPoints",
    "combine",
    "load_scan_points",
    "roi_from_dict",
    "roi_from_string",
]

PathLike = str | os.PathLike[str]

#: Version of the ROI dictionaries (``to_dict``).
ROI_FORMAT_VERSION = 1


# =========================================================================== scan points


@dataclass(frozen=True, eq=False)
class ScanPoints:
    """One camera's points as a measurement uses them.

    Attributes
    ----------
    points_mm : (H, W, 3) float64
        Points in the frame named by ``frame`` (mm), NaN where invalid.
    valid : (H, W) bool
    sigma_mm : (H, W) float or None
        Standard deviation of each point along its camera ray (mm), NaN where unknown;
        ``None`` when the scan has none.
    frame : str
        Coordinate frame of the points (a scan's point maps are in ``"world"`` = camera 0's frame).
    source : str
        Where the points come from (a file path, or a free description).
    viewpoint_mm : (3,) float64 or None
        The centre of the camera that measured the points, in ``frame`` (mm), when known: pass
        it to the fits as ``viewpoint_mm`` with ``sigma_mm`` (see :mod:`lightscan.measure.fit`).
    """

    points_mm: np.ndarray
    valid: np.ndarray
    sigma_mm: np.ndarray | None = None
    frame: str = "world"
    source: str = ""
    viewpoint_mm: np.ndarray | None = None

    def __post_init__(self) -> None:
        valid = np.asarray(self.valid)
        if valid.ndim != 2 or valid.dtype != np.bool_:
            raise ShapeError(f"ScanPoints.valid: expected an (H, W) bool array, got {valid.shape} {valid.dtype}")
        pts = np.asarray(self.points_mm, dtype=np.float64)
        if pts.shape != (*valid.shape, 3):
            raise ShapeError(f"ScanPoints.points_mm: expected shape {(*valid.shape, 3)}, got {pts.shape}")
        object.__setattr__(self, "points_mm", pts)
        object.__setattr__(self, "valid", valid & np.isfinite(pts).all(axis=-1))
        if self.sigma_mm is not None:
            sigma = np.asarray(self.sigma_mm)
            if sigma.shape != valid.shape:
                raise ShapeError(f"ScanPoints.sigma_mm: expected shape {valid.shape}, got {sigma.shape}")
            object.__setattr__(self, "sigma_mm", sigma)
        if not isinstance(self.frame, str) or not isinstance(self.source, str):
            raise InputError("ScanPoints.frame, ScanPoints.source: expected strings")
        if self.viewpoint_mm is not None:
            object.__setattr__(self, "viewpoint_mm", _finite_vector(self.viewpoint_mm, 3, "ScanPoints.viewpoint_mm"))

    @classmethod
    def from_pointmap(cls, pointmap: PointMap, sigma_mm: np.ndarray | None = None, source: str = "") -> ScanPoints:
        """The points of a :class:`~lightscan.geometry.pointmap.PointMap` (its frame kept)."""
        return cls(pointmap.points_mm, pointmap.valid, sigma_mm, pointmap.frame, source)

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)`` of the camera image."""
        return tuple(self.valid.shape)  # type: ignore[return-value]

    def mask(self, roi: ROI | None = None, *, require_sigma: bool = False) -> np.ndarray:
        """``(H, W)`` bool: the valid pixels ``roi`` selects (all valid ones without ``roi``).

        ``require_sigma`` also drops pixels without a finite ``sigma_mm`` (raises when the
        scan has no sigma at all).

        Raises
        ------
        InputError
            ``roi`` is not an ROI, or ``require_sigma`` without ``sigma_mm``.
        ShapeError
            A mask of another image size.
        """
        m = self.valid.copy()
        if roi is not None:
            if not isinstance(roi, ROI):
                raise InputError(f"roi: expected an ROI, got {type(roi).__name__}")
            m &= roi.select(self)
        if require_sigma:
            if self.sigma_mm is None:
                raise InputError(
                    f"require_sigma: the points of {self.source or 'this scan'} have no sigma_mm "
                    "(scanned with a codec that states no uncertainty)"
                )
            m &= np.isfinite(self.sigma_mm) & (self.sigma_mm > 0)
        return m

    def points(self, roi: ROI | None = None, *, require_sigma: bool = False) -> np.ndarray:
        """The selected points, ``(N, 3)`` float64 in row-major pixel order."""
        return self.points_mm[self.mask(roi, require_sigma=require_sigma)]

    def sigma(self, roi: ROI | None = None, *, require_sigma: bool = True) -> np.ndarray | None:
        """``sigma_mm`` of the selected points ``(N,)`` float64 (same order as :meth:`points`), or ``None``."""
        if self.sigma_mm is None:
            return None
        return np.asarray(self.sigma_mm[self.mask(roi, require_sigma=require_sigma)], dtype=np.float64)

    def pixels(self, roi: ROI | None = None, *, require_sigma: bool = False) -> np.ndarray:
        """``(N, 2)`` float64 ``(u, v)`` pixel coordinates of the selected points (same order)."""
        v, u = np.nonzero(self.mask(roi, require_sigma=require_sigma))
        return np.column_stack([u, v]).astype(np.float64)


def load_scan_points(scan_dir: PathLike, camera_index: int = 0) -> ScanPoints:
    """Read camera ``camera_index``'s points from a scan folder (``cam<i>/pointmap.npz``).

    Parameters
    ----------
    scan_dir : path-like
        A complete scan folder (:class:`~lightscan.scan.folder.ScanFolder`).
    camera_index : int

    Returns
    -------
    ScanPoints
        ``frame`` ``"world"`` (camera 0's frame), ``sigma_mm`` when the scan stored it,
        ``viewpoint_mm`` the camera's centre from the scan's ``rig.json`` (``None`` without one).

    Raises
    ------
    MissingFileError
        The folder, or that camera's point map, does not exist (the message lists the cameras
        the scan has).
    FileFormatError
        Not a scan folder, or a point map without ``points_mm`` / ``valid`` or with
        inconsistent shapes.
    InputError
        ``camera_index`` not an integer >= 0.
    """
    if isinstance(camera_index, bool) or not isinstance(camera_index, int | np.integer) or camera_index < 0:
        raise InputError(f"camera_index: expected an integer >= 0, got {camera_index!r}")
    folder = ScanFolder.open(scan_dir)
    name = f"cam{int(camera_index)}/pointmap"
    path = folder.path_of(name + ".npz")
    if not path.is_file():
        have = sorted(
            int(m.group(1))
            for p in Path(folder.path).glob("cam*/pointmap.npz")
            if (m := re.fullmatch(r"cam(\d+)", p.parent.name))
        )
        raise MissingFileError(
            f"camera_index: the scan {str(folder.path)!r} has no point map for camera {camera_index} "
            f"(cameras with point maps: {have or 'none'})"
        )
    maps = folder.read_maps(name)
    for key in ("points_mm", "valid"):
        if key not in maps:
            raise FileFormatError(f"point map {str(path)!r}: expected an array {key!r}, found {sorted(maps)}")
    try:
        return ScanPoints(
            maps["points_mm"],
            np.asarray(maps["valid"]).astype(bool),
            maps.get("sigma_mm"),
            "world",
            str(path),
            _camera_centre(folder, int(camera_index)),
        )
    except InputError as exc:
        raise FileFormatError(f"point map {str(path)!r}: {exc}") from None


def _camera_centre(folder: ScanFolder, camera_index: int) -> np.ndarray | None:
    """Camera ``camera_index``'s centre in the world frame from the scan's ``rig.json``, if it has one."""
    rig_path = folder.path_of("rig.json")
    if not rig_path.is_file():
        return None
    model = load_rig_calibration(rig_path).model
    if camera_index >= len(model.cams_from_world):
        raise FileFormatError(
            f"rig.json of {str(folder.path)!r}: it has {len(model.cams_from_world)} cameras, "
            f"the point map is of camera {camera_index}"
        )
    return np.asarray(model.cams_from_world[camera_index].inverse().translation_mm, dtype=np.float64)


# =========================================================================== ROIs


class ROI:
    """Base class of the regions of interest: ``select``, ``&``, ``to_dict``."""

    kind: ClassVar[str] = ""

    def select(self, scan_points: ScanPoints) -> np.ndarray:
        """``(H, W)`` bool: the pixels of ``scan_points`` in the region (only valid ones).

        Raises
        ------
        InputError, ShapeError
            For something that is not a :class:`ScanPoints`, or of another image size.
        """
        if not isinstance(scan_points, ScanPoints):
            raise InputError(f"scan_points: expected a ScanPoints, got {type(scan_points).__name__}")
        return self._select(scan_points) & scan_points.valid

    def _select(self, scan: ScanPoints) -> np.ndarray:
        raise NotImplementedError

    def __and__(self, other: object) -> AndROI:
        if not isinstance(other, ROI):
            return NotImplemented
        left = self.parts if isinstance(self, AndROI) else (self,)
        right = other.parts if isinstance(other, AndROI) else (other,)
        return AndROI((*left, *right))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary (``kind``, ``version`` and the ROI's fields)."""
        return {"kind": self.kind, "version": ROI_FORMAT_VERSION, **self._fields()}

    def _fields(self) -> dict[str, Any]:
        raise NotImplementedError

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ROI:
        """Rebuild an ROI from :meth:`to_dict` output (see :func:`roi_from_dict`)."""
        roi = roi_from_dict(data)
        if cls is not ROI and not isinstance(roi, cls):
            raise FileFormatError(f"{cls.__name__}.from_dict: expected kind {cls.kind!r}, got {roi.kind!r}")
        return roi


def _finite_vector(value: Any, n: int, name: str) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=np.float64).ravel()
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected {n} numbers, got {value!r}") from None
    if a.shape != (n,) or not np.isfinite(a).all():
        raise InputError(f"{name}: expected {n} finite numbers, got {np.asarray(value).tolist()!r}")
    return a


def _finite(value: Any, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a number, got {value!r}") from None
    if not np.isfinite(v):
        raise InputError(f"{name}: expected a finite number, got {value!r}")
    return v


@dataclass(frozen=True, eq=False)
class BoxROI(ROI):
    """Points inside the axis-aligned box ``min_mm <= p <= max_mm`` (mm, the scan's frame).

    Attributes
    ----------
    min_mm, max_mm : (3,) float64
        Opposite corners, ``min_mm <= max_mm`` component-wise (bounds included).
    """

    min_mm: np.ndarray
    max_mm: np.ndarray

    kind: ClassVar[str] = "box"

    def __post_init__(self) -> None:
        lo = _finite_vector(self.min_mm, 3, "BoxROI.min_mm")
        hi = _finite_vector(self.max_mm, 3, "BoxROI.max_mm")
        if np.any(lo > hi):
            raise InputError(f"BoxROI: expected min_mm <= max_mm in every axis, got {lo.tolist()} and {hi.tolist()}")
        object.__setattr__(self, "min_mm", lo)
        object.__setattr__(self, "max_mm", hi)

    def _select(self, scan: ScanPoints) -> np.ndarray:
        p = scan.points_mm
        with np.errstate(invalid="ignore"):
            return np.all((p >= self.min_mm) & (p <= self.max_mm), axis=-1)

    def _fields(self) -> dict[str, Any]:
        return {"min_mm": self.min_mm.tolist(), "max_mm": self.max_mm.tolist()}


@dataclass(frozen=True, eq=False)
class PixelROI(ROI):
    """A rectangle of camera pixels, bounds included: ``u_min <= u <= u_max``, ``v_min <= v <= v_max``.

    ``u`` is the column, ``v`` the row (pixel centres at integers).
    """

    u_min: float
    v_min: float
    u_max: float
    v_max: float

    kind: ClassVar[str] = "pixels"

    def __post_init__(self) -> None:
        for name in ("u_min", "v_min", "u_max", "v_max"):
            object.__setattr__(self, name, _finite(getattr(self, name), f"PixelROI.{name}"))
        if self.u_min > self.u_max or self.v_min > self.v_max:
            raise InputError(
                f"PixelROI: expected u_min <= u_max and v_min <= v_max, got u {self.u_min}..{self.u_max}, "
                f"v {self.v_min}..{self.v_max}"
            )

    def _select(self, scan: ScanPoints) -> np.ndarray:
        h, w = scan.shape
        u = np.arange(w)
        v = np.arange(h)
        cols = (u >= self.u_min) & (u <= self.u_max)
        rows = (v >= self.v_min) & (v <= self.v_max)
        return rows[:, None] & cols[None, :]

    def _fields(self) -> dict[str, Any]:
        return {"u_min": self.u_min, "v_min": self.v_min, "u_max": self.u_max, "v_max": self.v_max}


@dataclass(frozen=True, eq=False)
class PolygonROI(ROI):
    """Pixels whose centre lies inside a polygon of image vertices ``(u, v)`` (px).

    Attributes
    ----------
    vertices_px : (K, 2) float64
        At least 3 vertices in order (the polygon closes itself).
    """

    vertices_px: np.ndarray

    kind: ClassVar[str] = "polygon"

    def __post_init__(self) -> None:
        try:
            v = np.asarray(self.vertices_px, dtype=np.float64)
        except (TypeError, ValueError):
            raise InputError(f"PolygonROI.vertices_px: expected (K, 2) numbers, got {self.vertices_px!r}") from None
        if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3:
            raise ShapeError(f"PolygonROI.vertices_px: expected shape (K >= 3, 2), got {v.shape}")
        if not np.isfinite(v).all():
            raise InputError("PolygonROI.vertices_px: expected finite vertices, got NaN or inf")
        object.__setattr__(self, "vertices_px", v)

    def _select(self, scan: ScanPoints) -> np.ndarray:
        h, w = scan.shape
        out = np.zeros((h, w), bool)
        lo = np.maximum(np.floor(self.vertices_px.min(axis=0)).astype(int), 0)
        hi = np.minimum(np.ceil(self.vertices_px.max(axis=0)).astype(int), [w - 1, h - 1])
        if np.any(hi < lo):
            return out
        vv, uu = np.mgrid[lo[1] : hi[1] + 1, lo[0] : hi[0] + 1]
        inside = PolygonPath(self.vertices_px).contains_points(np.column_stack([uu.ravel(), vv.ravel()]))
        out[lo[1] : hi[1] + 1, lo[0] : hi[0] + 1] = inside.reshape(uu.shape)
        return out

    def _fields(self) -> dict[str, Any]:
        return {"vertices_px": self.vertices_px.tolist()}


@dataclass(frozen=True, eq=False)
class MaskROI(ROI):
    """The ``True`` (non-zero) pixels of a mask the size of the camera image.

    Attributes
    ----------
    mask : (H, W) bool, or a path
        The mask, or a mask image to read (as :meth:`from_file`).
    path : str or None
        The mask image it was read from (:meth:`from_file`); ``to_dict`` then stores the path,
        else the mask itself (bit-packed, base64).
    """

    mask: np.ndarray
    path: str | None = None

    kind: ClassVar[str] = "mask"

    def __post_init__(self) -> None:
        if isinstance(self.mask, str | os.PathLike):
            read = MaskROI.from_file(self.mask)
            object.__setattr__(self, "mask", read.mask)
            object.__setattr__(self, "path", read.path)
        m = np.asarray(self.mask)
        if m.ndim != 2:
            raise ShapeError(f"MaskROI.mask: expected an (H, W) array, got shape {m.shape}")
        object.__setattr__(self, "mask", m != 0)
        if self.path is not None:
            object.__setattr__(self, "path", str(self.path))

    @classmethod
    def from_file(cls, path: PathLike) -> MaskROI:
        """Read a mask image (PNG ...): non-zero pixels are in the region (colour images: any channel).

        Raises
        ------
        MissingFileError, FileFormatError
            The file is missing or not an image.
        """
        image = read_image(path, to_gray=False, colour=True)
        mask = image != 0 if image.ndim == 2 else np.any(image != 0, axis=-1)
        return cls(mask, str(path))

    def _select(self, scan: ScanPoints) -> np.ndarray:
        if self.mask.shape != scan.shape:
            raise ShapeError(f"MaskROI.mask: expected the scan's image shape {scan.shape}, got {self.mask.shape}")
        return self.mask

    def _fields(self) -> dict[str, Any]:
        if self.path is not None:
            return {"path": self.path}
        bits = base64.b64encode(np.packbits(self.mask.ravel()).tobytes()).decode("ascii")
        return {"shape": list(self.mask.shape), "bits": bits}


@dataclass(frozen=True, eq=False)
class DistanceROI(ROI):
    """Points whose distance to a reference element lies in ``[min_distance_mm, max_distance_mm]``.

    The distance is ``|reference.distance(p)|``: the absolute geometric residual to a fitted
    element (any :mod:`~lightscan.measure.fit` result) or a nominal one (``PlaneFit.nominal``,
    ``SphereFit.nominal`` ...). Use it to take the points near a first, rough fit and refit,
    or to leave out a band around an edge.
    """

    reference: FitResult
    max_distance_mm: float
    min_distance_mm: float = 0.0

    kind: ClassVar[str] = "distance"

    def __post_init__(self) -> None:
        if not isinstance(self.reference, FitResult):
            raise InputError(f"DistanceROI.reference: expected a fit result, got {type(self.reference).__name__}")
        hi = _finite(self.max_distance_mm, "DistanceROI.max_distance_mm")
        lo = _finite(self.min_distance_mm, "DistanceROI.min_distance_mm")
        if not 0 <= lo <= hi or hi <= 0:
            raise InputError(
                f"DistanceROI: expected 0 <= min_distance_mm <= max_distance_mm and max_distance_mm > 0, "
                f"got {lo} and {hi}"
            )
        object.__setattr__(self, "max_distance_mm", hi)
        object.__setattr__(self, "min_distance_mm", lo)

    def _select(self, scan: ScanPoints) -> np.ndarray:
        out = np.zeros(scan.shape, bool)
        if self.reference._dim() != 3:
            raise InputError(f"DistanceROI.reference: expected a 3-D element, got a {self.reference._dim()}-D one")
        m = scan.valid
        d = np.abs(self.reference.distance(scan.points_mm[m]))
        out[m] = (d >= self.min_distance_mm) & (d <= self.max_distance_mm)
        return out

    def _fields(self) -> dict[str, Any]:
        return {
            "reference": self.reference.to_dict(),
            "max_distance_mm": self.max_distance_mm,
            "min_distance_mm": self.min_distance_mm,
        }


@dataclass(frozen=True, eq=False)
class AndROI(ROI):
    """The pixels every part selects (``roi_a & roi_b & ...``)."""

    parts: tuple[ROI, ...]

    kind: ClassVar[str] = "and"

    def __post_init__(self) -> None:
        parts = tuple(self.parts)
        if len(parts) < 1 or not all(isinstance(p, ROI) for p in parts):
            raise InputError(f"AndROI.parts: expected one or more ROIs, got {self.parts!r}")
        object.__setattr__(self, "parts", parts)

    def _select(self, scan: ScanPoints) -> np.ndarray:
        out = scan.valid.copy()
        for p in self.parts:
            out &= p.select(scan)
        return out

    def _fields(self) -> dict[str, Any]:
        return {"parts": [p.to_dict() for p in self.parts]}


# =========================================================================== parsing

_ROI_TYPES: dict[str, type[ROI]] = {
    cls.kind: cls for cls in (BoxROI, PixelROI, PolygonROI, MaskROI, DistanceROI, AndROI)
}


def _mask_from_dict(data: Mapping[str, Any]) -> MaskROI:
    if data.get("path") is not None:
        return MaskROI.from_file(str(data["path"]))
    try:
        h, w = (int(x) for x in data["shape"])
        bits = np.frombuffer(base64.b64decode(data["bits"]), np.uint8)
    except (KeyError, TypeError, ValueError) as exc:
        raise FileFormatError(f"mask ROI: expected 'path' or 'shape' and 'bits', got an error: {exc}") from None
    flat = np.unpackbits(bits)[: h * w]
    if flat.size != h * w:
        raise FileFormatError(f"mask ROI: 'bits' hold {flat.size} pixels, the shape {h}x{w} needs {h * w}")
    return MaskROI(flat.reshape(h, w).astype(bool))


def roi_from_dict(data: Mapping[str, Any]) -> ROI:
    """Rebuild any ROI from its ``to_dict`` output (dispatch on ``"kind"``).

    Raises
    ------
    FileFormatError
        Unknown kind, another version, missing or bad fields.
    """
    if not isinstance(data, Mapping):
        raise FileFormatError(f"ROI: expected a mapping, got {type(data).__name__}")
    kind = data.get("kind")
    if kind not in _ROI_TYPES:
        raise FileFormatError(f"ROI: expected kind one of {sorted(_ROI_TYPES)}, got {kind!r}")
    if data.get("version") != ROI_FORMAT_VERSION:
        raise FileFormatError(f"ROI: expected version {ROI_FORMAT_VERSION}, got {data.get('version')!r}")
    try:
        if kind == "box":
            return BoxROI(data["min_mm"], data["max_mm"])
        if kind == "pixels":
            return PixelROI(data["u_min"], data["v_min"], data["u_max"], data["v_max"])
        if kind == "polygon":
            return PolygonROI(data["vertices_px"])
        if kind == "mask":
            return _mask_from_dict(data)
        if kind == "distance":
            return DistanceROI(
                fit_from_dict(data["reference"]), data["max_distance_mm"], data.get("min_distance_mm", 0.0)
            )
        return AndROI(tuple(roi_from_dict(p) for p in data["parts"]))
    except KeyError as exc:
        raise FileFormatError(f"ROI {kind!r}: missing field {exc.args[0]!r}") from None
    except InputError as exc:
        raise FileFormatError(f"ROI {kind!r}: {exc}") from None


_STRING_FORMS = (
    "box:x0,y0,z0,x1,y1,z1 | pixels:u0,v0,u1,v1 | polygon:u0,v0,u1,v1,u2,v2,... | mask:PATH | "
    "distance:PATH:MAX | distance:PATH:MIN:MAX, joined by '&'"
)


def _numbers(text: str, part: str) -> list[float]:
    try:
        return [float(x) for x in text.split(",")]
    except ValueError:
        raise InputError(f"roi: expected comma-separated numbers in {part!r}") from None


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _load_reference(path: str) -> FitResult:
    p = Path(path)
    if not p.is_file():
        raise MissingFileError(f"roi: reference fit file {path!r} does not exist")
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise FileFormatError(f"roi: reference fit file {path!r} is not JSON: {exc}") from None
    return fit_from_dict(data)


def _parse_part(part: str) -> ROI:
    kind, sep, rest = part.partition(":")
    kind = kind.strip().lower()
    rest = rest.strip()
    if not sep or not rest:
        raise InputError(f"roi: expected KIND:ARGS ({_STRING_FORMS}), got {part!r}")
    if kind == "box":
        v = _numbers(rest, part)
        if len(v) != 6:
            raise InputError(f"roi: box needs 6 numbers x0,y0,z0,x1,y1,z1 (mm), got {len(v)} in {part!r}")
        return BoxROI(np.array(v[:3]), np.array(v[3:]))
    if kind == "pixels":
        v = _numbers(rest, part)
        if len(v) != 4:
            raise InputError(f"roi: pixels needs 4 numbers u0,v0,u1,v1 (px), got {len(v)} in {part!r}")
        return PixelROI(*v)
    if kind == "polygon":
        v = _numbers(rest, part)
        if len(v) < 6 or len(v) % 2:
            raise InputError(f"roi: polygon needs at least 3 vertices u,v (px), got {len(v)} numbers in {part!r}")
        return PolygonROI(np.reshape(v, (-1, 2)))
    if kind == "mask":
        return MaskROI.from_file(rest)
    if kind == "distance":
        head, _, last = rest.rpartition(":")
        if not head or not _is_number(last):
            raise InputError(f"roi: distance needs PATH:MAX or PATH:MIN:MAX (mm), got {part!r}")
        path, _, before = head.rpartition(":")
        if path and _is_number(before):
            return DistanceROI(_load_reference(path), float(last), float(before))
        return DistanceROI(_load_reference(head), float(last))
    raise InputError(f"roi: expected one of box, pixels, polygon, mask, distance, got {kind!r} in {part!r}")


def roi_from_string(text: str) -> ROI:
    """Parse the command line's ROI form (see the module docstring's table).

    Parameters
    ----------
    text : str
        E.g. ``"pixels:100,80,220,190"``, ``"box:-20,-20,480,20,20,520 & pixels:0,0,300,200"``,
        ``"distance:plane.json:0.5"``.

    Returns
    -------
    ROI
        An :class:`AndROI` when parts are joined by ``&``.

    Raises
    ------
    InputError
        A form not in the table, wrong counts of numbers, bad bounds.
    MissingFileError, FileFormatError
        A mask or reference file that is missing or unreadable.
    """
    if not isinstance(text, str) or not text.strip():
        raise InputError(f"roi: expected a string like {_STRING_FORMS}, got {text!r}")
    parts = [_parse_part(p.strip()) for p in text.split("&")]
    return parts[0] if len(parts) == 1 else AndROI(tuple(parts))


def combine(rois: Sequence[ROI]) -> ROI:
    """All of ``rois`` at once (their ``&``).

    Raises
    ------
    InputError
        For an empty sequence or a non-ROI.
    """
    if not rois:
        raise InputError("rois: expected at least one ROI, got none")
    out = rois[0]
    for r in rois[1:]:
        out = out & r
    return out
