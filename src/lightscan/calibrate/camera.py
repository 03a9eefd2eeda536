"""Camera intrinsics by Zhang's method (``cv2.calibrateCamera``), with per-view errors and outlier views.

A calibration takes a set of :class:`BoardView` (the board's object points and where they
were found in one image) and returns a :class:`CameraCalibration`: the
:class:`~lightscan.geometry.CameraModel`, the RMS reprojection error overall and per view,
the board pose of every view, and the views that were left out with the reason
(too few points, or a reprojection error that is an outlier among the views).

Which lens parameters are estimated is a :class:`LensModel` (radial terms, tangential
terms, a fixed principal point, square pixels); :func:`calibrate_camera` and the joint
refinement of :mod:`lightscan.calibrate.projector` use the same parametrization.

RMS errors follow OpenCV: the root mean square over points of the reprojection error
*distance* (px), ``sqrt(sum |x_i - x̂_i|² / N)``. With independent Gaussian noise of
standard deviation ``sigma`` per image coordinate and ``p`` estimated parameters it is
expected to be ``sigma * sqrt(2 - p / N)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from lightscan._core.errors import CalibrationError, InputError, ShapeError
from lightscan._core.types import ImageSize
from lightscan._core.validation import check_positive
from lightscan.calibrate.boards import Board, BoardDetection
from lightscan.geometry.camera import CameraModel
from lightscan.geometry.pose import Pose

__all__ = [
    "DEFAULT_OUTLIER_FACTOR",
    "MIN_POINTS_PER_VIEW",
    "BoardView",
    "CameraCalibration",
    "LensModel",
    "calibrate_camera",
    "reprojection_residuals",
]

#: Fewest board points a view needs (a homography needs 4; 6 leave some redundancy).
MIN_POINTS_PER_VIEW = 6
#: A view is an outlier when its RMS exceeds this many times the median view RMS...
DEFAULT_OUTLIER_FACTOR = 3.0
#: ... and also exceeds this floor (px): views far below a pixel are never outliers.
OUTLIER_FLOOR_PX = 0.5
_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)


@dataclass(frozen=True)
class LensModel:
    """Which lens parameters a calibration estimates (the others stay at their initial value).

    Parameters
    ----------
    radial_terms : {0, 1, 2, 3}
        Number of radial distortion coefficients ``k1, k2, k3`` estimated.
    tangential : bool
        Estimate the tangential coefficients ``p1, p2``.
    fix_principal_point : bool
        Keep the principal point at the image centre ``((W - 1) / 2, (H - 1) / 2)``.
    fix_aspect_ratio : bool
        Square pixels: ``fx = fy``.

    Examples
    --------
    >>> LensModel.preset("slstudio").n_intrinsics
    2
    """

    radial_terms: int = 2
    tangential: bool = False
    fix_principal_point: bool = False
    fix_aspect_ratio: bool = False

    def __post_init__(self) -> None:
        r = self.radial_terms
        if isinstance(r, bool) or not isinstance(r, (int, np.integer)) or not 0 <= r <= 3:
            raise InputError(f"LensModel.radial_terms: expected 0, 1, 2 or 3, got {r!r}")
        object.__setattr__(self, "radial_terms", int(r))
        for name in ("tangential", "fix_principal_point", "fix_aspect_ratio"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise InputError(f"LensModel.{name}: expected True or False, got {getattr(self, name)!r}")
            object.__setattr__(self, name, bool(getattr(self, name)))

    PRESETS = ("standard", "full", "slstudio", "simple")

    @classmethod
    def preset(cls, name: str) -> LensModel:
        """Named models: ``standard`` (fx, fy, cx, cy, k1, k2), ``full`` (+ p1, p2, k3),
        ``slstudio`` (f, k1, principal point at the centre, as SLStudio's camera),
        ``simple`` (f, cx, cy, k1)."""
        table = {
            "standard": cls(2, False, False, False),
            "full": cls(3, True, False, False),
            "slstudio": cls(1, False, True, True),
            "simple": cls(1, False, False, True),
        }
        if name not in table:
            raise InputError(f"lens model: expected one of {', '.join(repr(k) for k in table)}, got {name!r}")
        return table[name]

    @property
    def n_intrinsics(self) -> int:
        """Number of estimated intrinsic parameters."""
        return (
            (1 if self.fix_aspect_ratio else 2)
            + (0 if self.fix_principal_point else 2)
            + self.radial_terms
            + (2 if self.tangential else 0)
        )

    def cv_flags(self) -> int:
        """The ``cv2.calibrateCamera`` flags of this model."""
        flags = 0
        if self.fix_principal_point:
            flags |= cv2.CALIB_FIX_PRINCIPAL_POINT
        if self.fix_aspect_ratio:
            flags |= cv2.CALIB_FIX_ASPECT_RATIO
        if not self.tangential:
            flags |= cv2.CALIB_ZERO_TANGENT_DIST
        for k, flag in ((1, cv2.CALIB_FIX_K1), (2, cv2.CALIB_FIX_K2), (3, cv2.CALIB_FIX_K3)):
            if self.radial_terms < k:
                flags |= flag
        return flags

    # -- parameter vectors (used by the joint refinement) ----------------------------------------------------------------
    def pack(self, model: CameraModel) -> np.ndarray:
        """The estimated parameters of ``model`` as a vector (see :meth:`unpack`)."""
        k, d = model.matrix, model.distortion
        out = [k[0, 0]] if self.fix_aspect_ratio else [k[0, 0], k[1, 1]]
        if not self.fix_principal_point:
            out += [k[0, 2], k[1, 2]]
        out += [d[0], d[1], d[4]][: self.radial_terms]
        if self.tangential:
            out += [d[2], d[3]]
        return np.asarray(out, dtype=np.float64)

    def unpack(self, vector: np.ndarray, template: CameraModel) -> tuple[np.ndarray, np.ndarray]:
        """Camera matrix ``(3, 3)`` and distortion ``(5,)`` from a vector; fixed values come from ``template``."""
        v = list(np.asarray(vector, dtype=np.float64))
        k = np.array(template.matrix, dtype=np.float64)
        d = np.array(template.distortion, dtype=np.float64)
        if self.fix_aspect_ratio:
            ratio = template.fy / template.fx
            f = v.pop(0)
            k[0, 0], k[1, 1] = f, f * ratio
        else:
            k[0, 0], k[1, 1] = v.pop(0), v.pop(0)
        if not self.fix_principal_point:
            k[0, 2], k[1, 2] = v.pop(0), v.pop(0)
        for idx in (0, 1, 4)[: self.radial_terms]:
            d[idx] = v.pop(0)
        if self.tangential:
            d[2], d[3] = v.pop(0), v.pop(0)
        return k, d

    def parameter_names(self) -> list[str]:
        names = ["f"] if self.fix_aspect_ratio else ["fx", "fy"]
        if not self.fix_principal_point:
            names += ["cx", "cy"]
        names += ["k1", "k2", "k3"][: self.radial_terms]
        if self.tangential:
            names += ["p1", "p2"]
        return names

    def describe(self) -> str:
        return ", ".join(self.parameter_names())

    def to_dict(self) -> dict[str, Any]:
        return {
            "radial_terms": self.radial_terms,
            "tangential": self.tangential,
            "fix_principal_point": self.fix_principal_point,
            "fix_aspect_ratio": self.fix_aspect_ratio,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LensModel:
        known = {"radial_terms", "tangential", "fix_principal_point", "fix_aspect_ratio"}
        unknown = set(data) - known
        if unknown:
            raise InputError(f"LensModel: unknown keys {sorted(unknown)}, expected some of {sorted(known)}")
        return cls(**data)


@dataclass(frozen=True, eq=False)
class BoardView:
    """The board points found in one image.

    Parameters
    ----------
    name : str
        Name of the view (its file or folder).
    object_points : (N, 3) array_like
        Board coordinates of the points (mm).
    image_points : (N, 2) array_like
        Their pixels ``(u, v)``.
    """

    name: str
    object_points: np.ndarray
    image_points: np.ndarray

    def __post_init__(self) -> None:
        obj = np.asarray(self.object_points, dtype=np.float64)
        img = np.asarray(self.image_points, dtype=np.float64)
        if obj.ndim != 2 or obj.shape[1] != 3:
            raise ShapeError(f"BoardView.object_points: expected shape (N, 3), got {obj.shape}")
        if img.shape != (obj.shape[0], 2):
            raise ShapeError(f"BoardView.image_points: expected shape ({obj.shape[0]}, 2), got {img.shape}")
        object.__setattr__(self, "object_points", obj)
        object.__setattr__(self, "image_points", img)

    @property
    def n_points(self) -> int:
        return int(self.object_points.shape[0])

    @classmethod
    def from_detection(cls, name: str, board: Board, detection: BoardDetection) -> BoardView:
        """The view of a detection (only its found points)."""
        return cls(name, board.object_points()[detection.point_ids], detection.image_points)


@dataclass(frozen=True, eq=False)
class CameraCalibration:
    """The result of :func:`calibrate_camera`.

    Attributes
    ----------
    camera : CameraModel
    lens_model : LensModel
    rms_px : float
        RMS reprojection error over all points of the used views (px).
    view_names : tuple of str
        The views used, in input order.
    view_rms_px : tuple of float
        RMS error of each used view (px).
    cam_from_board : tuple of Pose
        Board pose of each used view.
    image_points : tuple of (N_i, 2) ndarray
        The measured points of each used view (px).
    residuals_px : tuple of (N_i, 2) ndarray
        Measured minus reprojected, per used view (px).
    rejected : dict of str to str
        Views left out, with the reason.
    parameter_std : dict of str to float
        Standard deviation of each estimated intrinsic (px or dimensionless), from OpenCV.
    """

    camera: CameraModel
    lens_model: LensModel
    rms_px: float
    view_names: tuple[str, ...]
    view_rms_px: tuple[float, ...]
    cam_from_board: tuple[Pose, ...]
    image_points: tuple[np.ndarray, ...]
    residuals_px: tuple[np.ndarray, ...]
    rejected: dict[str, str] = field(default_factory=dict)
    parameter_std: dict[str, float] = field(default_factory=dict)

    @property
    def n_points(self) -> int:
        return int(sum(len(p) for p in self.image_points))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (no per-point arrays)."""
        return {
            "camera": self.camera.to_dict(),
            "lens_model": self.lens_model.to_dict(),
            "rms_px": self.rms_px,
            "n_points": self.n_points,
            "views": [
                {"name": n, "rms_px": r, "n_points": len(p), "cam_from_board": pose.to_dict()}
                for n, r, p, pose in zip(
                    self.view_names, self.view_rms_px, self.image_points, self.cam_from_board, strict=True
                )
            ],
            "rejected": dict(self.rejected),
            "parameter_std": dict(self.parameter_std),
        }


def reprojection_residuals(
    camera: CameraModel, sensor_from_board: Pose, object_points: np.ndarray, image_points: np.ndarray
) -> np.ndarray:
    """Measured minus projected pixels ``(N, 2)`` of board points seen at ``sensor_from_board``."""
    proj, _ = cv2.projectPoints(
        np.asarray(object_points, dtype=np.float64).reshape(-1, 1, 3),
        sensor_from_board.rvec,
        sensor_from_board.translation_mm,
        np.ascontiguousarray(camera.matrix),
        np.ascontiguousarray(camera.distortion),
    )
    return np.asarray(image_points, dtype=np.float64) - proj.reshape(-1, 2)


def _rms(res: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(np.asarray(res) ** 2, axis=-1)))) if len(res) else float("nan")


def _run_opencv(
    views: list[BoardView], size: ImageSize, lens: LensModel, initial: CameraModel | None
) -> tuple[float, CameraModel, list[Pose], np.ndarray]:
    obj = [v.object_points.astype(np.float64).reshape(-1, 1, 3) for v in views]
    img = [v.image_points.astype(np.float64).reshape(-1, 1, 2) for v in views]
    flags = lens.cv_flags()
    if initial is not None:
        k0 = np.array(initial.matrix, dtype=np.float64)
        d0 = np.array(initial.distortion, dtype=np.float64)
        flags |= cv2.CALIB_USE_INTRINSIC_GUESS
    else:
        k0 = np.eye(3)
        d0 = np.zeros(5)
    try:
        rms, k, d, rvecs, tvecs, std_intr, _std_extr, _per_view = cv2.calibrateCameraExtended(
            obj, img, (size.width, size.height), k0, d0, flags=flags, criteria=_CRITERIA
        )
    except cv2.error as exc:
        raise CalibrationError(f"camera calibration failed in OpenCV: {str(exc).strip().splitlines()[-1]}") from None
    d = np.asarray(d, dtype=np.float64).reshape(-1)[:5]
    k = np.asarray(k, dtype=np.float64)
    k[0, 1] = 0.0
    k[1, 0] = 0.0
    model = CameraModel(size, k, d)
    poses = [Pose.from_rvec_tvec(r, t) for r, t in zip(rvecs, tvecs, strict=True)]
    return float(rms), model, poses, np.asarray(std_intr, dtype=np.float64).reshape(-1)


def _std_table(std: np.ndarray, lens: LensModel) -> dict[str, float]:
    # OpenCV order: fx, fy, cx, cy, k1, k2, p1, p2, k3, ...
    index = {"fx": 0, "fy": 1, "cx": 2, "cy": 3, "k1": 4, "k2": 5, "p1": 6, "p2": 7, "k3": 8}
    out = {}
    for name in lens.parameter_names():
        i = index["fx" if name == "f" else name]
        if i < len(std):
            out[name] = float(std[i])
    return out


def calibrate_camera(
    views: Sequence[BoardView],
    image_size: ImageSize,
    *,
    lens_model: LensModel | None = None,
    min_views: int = 3,
    outlier_factor: float | None = DEFAULT_OUTLIER_FACTOR,
    initial: CameraModel | None = None,
) -> CameraCalibration:
    """Calibrate a camera (or a projector seen as an inverse camera) from board views.

    Parameters
    ----------
    views : sequence of BoardView
        Every view the board was found in. Views with fewer than
        :data:`MIN_POINTS_PER_VIEW` points are left out (and reported).
    image_size : ImageSize
        Size of the images (or of the projector).
    lens_model : LensModel, optional
        The parameters to estimate (default :class:`LensModel` ``()``: fx, fy, cx, cy, k1, k2).
    min_views : int
        Fewest views a calibration may use (>= 2; Zhang's method needs 3 for all five
        camera-matrix entries).
    outlier_factor : float or None
        A view whose RMS exceeds ``outlier_factor`` times the median view RMS (and
        :data:`OUTLIER_FLOOR_PX`) is left out and the calibration repeated, worst view
        first, while at least ``min_views`` remain. ``None`` keeps every view.
    initial : CameraModel, optional
        Starting intrinsics (needed when the principal point is fixed away from the centre).

    Returns
    -------
    CameraCalibration

    Raises
    ------
    CalibrationError
        Fewer than ``min_views`` usable views (the message lists why views were left
        out), or OpenCV fails.
    InputError
        Bad arguments.

    Examples
    --------
    >>> from lightscan._core.boards import Board
    >>> board = Board("checkerboard", 8, 6, 20.0)
    >>> cam = CameraModel.from_fov(ImageSize(640, 480), 0.9)
    >>> views = []
    >>> for i, rv in enumerate([(0.3, 0, 0), (0, 0.3, 0), (-0.3, 0.2, 0.1), (0.2, -0.3, 0)]):
    ...     pose = Pose.from_rvec_tvec(rv, (-70, -50, 400))
    ...     uv = cam.project(pose.apply(board.object_points()))
    ...     views.append(BoardView(f"v{i}", board.object_points(), uv))
    >>> result = calibrate_camera(views, cam.size)
    >>> bool(abs(result.camera.fx - cam.fx) < 1e-3)
    True
    """
    if not isinstance(image_size, ImageSize):
        raise InputError(f"image_size: expected an ImageSize, got {type(image_size).__name__}")
    lens = LensModel() if lens_model is None else lens_model
    if not isinstance(lens, LensModel):
        raise InputError(f"lens_model: expected a LensModel, got {type(lens).__name__}")
    if isinstance(min_views, bool) or not isinstance(min_views, (int, np.integer)) or min_views < 2:
        raise InputError(f"min_views: expected an integer >= 2, got {min_views!r}")
    if outlier_factor is not None:
        outlier_factor = check_positive(outlier_factor, "outlier_factor")
    rejected: dict[str, str] = {}
    usable: list[BoardView] = []
    names: set[str] = set()
    for v in views:
        if not isinstance(v, BoardView):
            raise InputError(f"views: expected BoardView items, got {type(v).__name__}")
        if v.name in names:
            raise InputError(f"views: view names must be unique, {v.name!r} appears twice")
        names.add(v.name)
        finite = np.all(np.isfinite(v.image_points), axis=1)
        if finite.sum() < MIN_POINTS_PER_VIEW:
            rejected[v.name] = f"only {int(finite.sum())} board points, need {MIN_POINTS_PER_VIEW}"
            continue
        usable.append(v if finite.all() else BoardView(v.name, v.object_points[finite], v.image_points[finite]))
    _check_enough(usable, min_views, rejected)

    while True:
        _, model, poses, std = _run_opencv(usable, image_size, lens, initial)
        residuals = [
            reprojection_residuals(model, p, v.object_points, v.image_points)
            for v, p in zip(usable, poses, strict=True)
        ]
        view_rms = np.array([_rms(r) for r in residuals])
        if outlier_factor is None or len(usable) <= min_views:
            break
        limit = max(outlier_factor * float(np.median(view_rms)), OUTLIER_FLOOR_PX)
        worst = int(np.argmax(view_rms))
        if view_rms[worst] <= limit:
            break
        rejected[usable[worst].name] = (
            f"reprojection error {view_rms[worst]:.3f} px is an outlier (limit {limit:.3f} px = "
            f"{outlier_factor:g} x the median view error)"
        )
        del usable[worst]

    all_res = np.concatenate(residuals)
    return CameraCalibration(
        camera=model,
        lens_model=lens,
        rms_px=_rms(all_res),
        view_names=tuple(v.name for v in usable),
        view_rms_px=tuple(float(x) for x in view_rms),
        cam_from_board=tuple(poses),
        image_points=tuple(v.image_points for v in usable),
        residuals_px=tuple(residuals),
        rejected=rejected,
        parameter_std=_std_table(std, lens),
    )


def _check_enough(usable: list[Any], min_views: int, rejected: dict[str, str]) -> None:
    if len(usable) < min_views:
        why = "; ".join(f"{k}: {v}" for k, v in rejected.items())
        raise CalibrationError(
            f"too few views: a calibration needs at least {min_views} views with the board, got {len(usable)}"
            + (f" (left out: {why})" if why else "")
        )
