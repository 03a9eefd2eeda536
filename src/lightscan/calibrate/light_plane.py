"""Calibration of a light plane (laser line or one projector column) with a calibrated camera.

The line of light is captured on a plane of known pose (a calibration board, whose pose
comes from the board's detection in the calibrated camera, or any plane of known pose) at
several poses. Per view the line's pixels are found with sub-pixel precision
(:func:`line_pixels`: the peak across each row), their camera rays are intersected with the
board plane, and all views' 3-D line points are fitted by one plane
(:func:`~lightscan.geometry.light_plane.fit_plane`). One view gives only a line, so at
least two views at different poses are needed; the fit's orthogonal residual RMS says how
well the light is a plane (and how well the line was found).

The result, :class:`LightPlaneCalibration`, is the plane in the camera frame, ready for
:func:`~lightscan.geometry.light_plane.stripe_points`.

"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from lightscan._core.errors import CalibrationError, FileFormatError, InputError, MissingFileError, ShapeError
from lightscan._core.files import atomic_write_text
from lightscan.geometry.camera import CameraModel
from lightscan.geometry.light_plane import Plane, PlaneFit, fit_plane, stripe_points
from lightscan.geometry.pose import Pose
from lightscan.patterns.line_sweep import peak_position

__all__ = [
    "LIGHT_PLANE_FILE_VERSION",
    "LightPlaneCalibration",
    "LightPlaneView",
    "board_plane",
    "calibrate_light_plane",
    "line_pixels",
]

LIGHT_PLANE_FILE_VERSION = 1
#: Two views' lines must not be (nearly) one line: the second singular value of the centred points over the
#: first must exceed this.
MIN_SPREAD_RATIO = 1e-3


def board_plane(cam_from_board: Pose) -> Plane:
    """The plane ``z = 0`` of a board (its own frame) in the camera frame, from the board's pose."""
    if not isinstance(cam_from_board, Pose):
        raise InputError(f"cam_from_board: expected a Pose, got {type(cam_from_board).__name__}")
    return Plane((0.0, 0.0, 1.0), 0.0).transformed(cam_from_board)


def line_pixels(
    image: np.ndarray,
    *,
    background: np.ndarray | None = None,
    min_peak_dn: float = 10.0,
    along: Literal["rows", "columns"] = "rows",
    method: Literal["gaussian", "centroid"] = "gaussian",
) -> np.ndarray:
    """Sub-pixel centre of a line of light: one point per row (or per column).

    Parameters
    ----------
    image : (H, W) array
        The capture with the line (DN; grey).
    background : (H, W) array, optional
        The same view without the line (subtracted first).
    min_peak_dn : float
        Rows whose peak (above the background) is below this give no point (DN).
    along : str
        ``"rows"``: the line crosses the rows (a near-vertical line, one point per row);
        ``"columns"``: one point per column.
    method : str
        Peak interpolation, as :func:`~lightscan.patterns.line_sweep.peak_position`.

    Returns
    -------
    (N, 2) float64
        ``(u, v)`` pixels of the line's centre.

    Raises
    ------
    ShapeError
        For an image that is not 2-D, or a background of another shape.
    InputError
        For a bad ``along`` or ``min_peak_dn``.
    """
    img = np.asarray(image, dtype=np.float64)
    if img.ndim != 2:
        raise ShapeError(f"image: expected a (H, W) grey image, got shape {img.shape}")
    if background is not None:
        bg = np.asarray(background, dtype=np.float64)
        if bg.shape != img.shape:
            raise ShapeError(f"background: expected the image's shape {img.shape}, got {bg.shape}")
        img = img - bg
    if along not in ("rows", "columns"):
        raise InputError(f"along: expected 'rows' or 'columns', got {along!r}")
    if isinstance(min_peak_dn, bool) or not isinstance(min_peak_dn, (int, float)) or not min_peak_dn > 0:
        raise InputError(f"min_peak_dn: expected a number > 0, got {min_peak_dn!r}")
    samples = img.T if along == "rows" else img  # peaks along axis 0: columns of each row (or rows of each column)
    position, peak = peak_position(np.maximum(samples, 0.0), method)
    keep = peak >= min_peak_dn
    index = np.flatnonzero(keep).astype(np.float64)
    if along == "rows":
        return np.stack([position[keep], index], axis=-1)
    return np.stack([index, position[keep]], axis=-1)


@dataclass(frozen=True)
class LightPlaneView:
    """One pose of the board: the line's pixels and the board plane in the camera frame.

    Attributes
    ----------
    line_uv : (N, 2) array
        Line pixels (px), e.g. from :func:`line_pixels`.
    plane : Plane
        The board's plane in the camera frame (e.g. :func:`board_plane` of its detected pose).
    """

    line_uv: np.ndarray
    plane: Plane

    def __post_init__(self) -> None:
        uv = np.asarray(self.line_uv, dtype=np.float64)
        if uv.ndim != 2 or uv.shape[1] != 2:
            raise ShapeError(f"line_uv: expected shape (N, 2), got {uv.shape}")
        if not isinstance(self.plane, Plane):
            raise InputError(f"plane: expected a Plane, got {type(self.plane).__name__}")
        object.__setattr__(self, "line_uv", uv)


@dataclass(frozen=True)
class LightPlaneCalibration:
    """A calibrated light plane.

    Attributes
    ----------
    fit : PlaneFit
        The plane in the camera frame (mm) and the orthogonal residuals of all line points.
    view_rms_mm : tuple of float
        Residual RMS of each view's points (mm).
    n_views : int
    """

    fit: PlaneFit
    view_rms_mm: tuple[float, ...]
    n_views: int

    @property
    def plane(self) -> Plane:
        return self.fit.plane

    def to_dict(self) -> dict[str, Any]:
        return {
            "version": LIGHT_PLANE_FILE_VERSION,
            "fit": self.fit.to_dict(),
            "view_rms_mm": list(self.view_rms_mm),
            "n_views": self.n_views,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LightPlaneCalibration:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        FileFormatError
            For data that is not a light-plane calibration of this version.
        """
        if not isinstance(data, dict) or data.get("version") != LIGHT_PLANE_FILE_VERSION:
            raise FileFormatError(
                f"light plane: expected a mapping with version {LIGHT_PLANE_FILE_VERSION}, got {str(data)[:80]!r}"
            )
        try:
            return cls(
                PlaneFit.from_dict(data["fit"]), tuple(float(x) for x in data["view_rms_mm"]), int(data["n_views"])
            )
        except (KeyError, TypeError, ValueError, InputError) as exc:
            raise FileFormatError(f"light plane: expected fields fit, view_rms_mm, n_views ({exc})") from exc

    def save(self, path: str | Path, *, overwrite: bool = False) -> Path:
        """Write the calibration as JSON (atomically).

        Raises
        ------
        OutputExistsError
            If ``path`` exists and ``overwrite`` is false.
        """
        return atomic_write_text(path, json.dumps(self.to_dict(), indent=2), overwrite=overwrite)

    @classmethod
    def load(cls, path: str | Path) -> LightPlaneCalibration:
        """Read a file written by :meth:`save`.

        Raises
        ------
        MissingFileError
            If the file does not exist.
        FileFormatError
            If it is not a light-plane calibration.
        """
        p = Path(path)
        if not p.is_file():
            raise MissingFileError(f"path: expected a light-plane calibration file, got {str(p)!r} (no such file)")
        try:
            data = json.loads(p.read_text())
        except (OSError, ValueError) as exc:
            raise FileFormatError(f"{p}: expected JSON, got unreadable content ({exc})") from exc
        return cls.from_dict(data)


def calibrate_light_plane(views: list[LightPlaneView], camera: CameraModel) -> LightPlaneCalibration:
    """Fit the light plane to the line points of several board poses.

    Parameters
    ----------
    views : list of LightPlaneView
        At least two poses whose lines are not one line.
    camera : CameraModel
        The calibrated camera.

    Returns
    -------
    LightPlaneCalibration

    Raises
    ------
    CalibrationError
        For fewer than two views with line points, or all points on one line.
    InputError
        For views that are not LightPlaneView or a camera that is not a CameraModel.
    """
    if not isinstance(camera, CameraModel):
        raise InputError(f"camera: expected a CameraModel, got {type(camera).__name__}")
    per_view: list[np.ndarray] = []
    for i, view in enumerate(views):
        if not isinstance(view, LightPlaneView):
            raise InputError(f"views[{i}]: expected a LightPlaneView, got {type(view).__name__}")
        points = stripe_points(camera, view.line_uv, view.plane)
        points = points[np.isfinite(points).all(axis=1)]
        if len(points) >= 2:
            per_view.append(points)
    if len(per_view) < 2:
        raise CalibrationError(
            f"views: expected at least 2 board poses with line points, got {len(per_view)} of {len(views)}"
        )
    allp = np.concatenate(per_view)
    s = np.linalg.svd(allp - allp.mean(axis=0), compute_uv=False)
    if s[1] < MIN_SPREAD_RATIO * s[0]:
        raise CalibrationError(
            "views: expected board poses whose lines span a plane (tilt or move the board between views), "
            "got points on one line"
        )
    fit = fit_plane(allp)
    view_rms = tuple(float(np.sqrt(np.mean(fit.plane.distance_mm(p) ** 2))) for p in per_view)
    return LightPlaneCalibration(fit, view_rms, len(per_view))
