"""Calibrations you can trust: a 3-D self-check, cross-validation, uncertainty and pose advice.

A calibration that reprojects well can still measure wrong. This module checks a
camera-projector calibration (:class:`~lightscan.calibrate.projector.StereoCalibration`)
in millimetres, the way it will be used.

3-D self-check (:func:`self_check`)
-----------------------------------
Every board view is triangulated with the calibration (the camera ray of each board
point against the projector ray of its decoded projector coordinate, the midpoint of
their common perpendicular, in the camera frame) and compared with the board's true
geometry:

==================== ====== ==================================================================
figure               unit   definition
==================== ====== ==================================================================
``corner_rms_um``    µm     RMS distance of the points from the board after the best *rigid* fit
``scale_error_ppm``  ppm    ``s - 1`` with ``s`` the scale of the best *similarity* fit
``flatness_rms_um``  µm     RMS distance of the points from their own best plane
``flatness_pv_um``   µm     peak to valley of those distances
==================== ====== ==================================================================

Cross-validation (:func:`cross_validate`)
-----------------------------------------
Each view is held out in turn (leave-one-view-out up to :data:`MAX_FOLDS` views, else
:data:`MAX_FOLDS` folds with the views dealt round-robin), the rig is calibrated from the
others, and the held-out view is measured with it: its reprojection error (its board
pose fitted to its camera and projector points with the rig fixed) and its 3-D board
error. The calibration is flagged *weakly constrained* when any held-out view has

- ``|scale_error_ppm|`` above :data:`MAX_HELD_OUT_SCALE_PPM` (500 ppm), or
- ``corner_rms_um`` above :data:`MAX_HELD_OUT_CORNER_UM` (200 µm), or
- a reprojection RMS (camera and projector together) above
  :data:`MAX_HELD_OUT_RATIO` (3) times the same view's in-sample RMS, or
- a fold that cannot be calibrated.

Uncertainty (:class:`RigUncertainty`)
-------------------------------------
The covariance ``Σθ`` of the rig parameters ``θ`` (both devices' intrinsics and
``cam_from_proj``; board poses marginalized) comes from the joint bundle adjustment
(:class:`~lightscan.calibrate.projector.ParameterCovariance`). A point ``X`` is
projected into both devices with ``θ`` and triangulated back; the Jacobian
``J = ∂X/∂θ`` (central differences, steps of :data:`JACOBIAN_STEP_STD` standard
deviations) gives ``Cov(X) = J Σθ Jᵀ``, and a length ``L = |p - q|`` has
``var(L) = g Σθ gᵀ`` with ``g = uᵀ (J_p - J_q)``, ``u = (p - q) / L``. This is the
uncertainty the calibration adds to every measurement (a bias shared by all scans made
with it), not the noise of one scan's decoding. Points are in the rig's world frame (for a
camera-projector calibration the camera frame) and are triangulated from both projector
coordinates (camera ray against projector ray); a scan that decodes one projector axis only
has a somewhat different sensitivity. The map over the volume
(:meth:`RigUncertainty.volume_map`) covers the box the calibration boards filled
(:func:`board_volume`), and the *worst-case length uncertainty* is the largest standard
uncertainty over the box's edges, face axes and body diagonals (:func:`box_lengths`).

Pose advice (:func:`advise_poses`)
----------------------------------
Candidate board poses are drawn with :func:`~lightscan.sim.board.random_board_poses`
in the calibrated rig; each candidate's board points are projected into both devices,
and its information ``Jθᵀ Jθ - Jθᵀ Jb (Jbᵀ Jb)⁻¹ Jbᵀ Jθ`` (its own pose ``b``
eliminated), divided by the residual variance, is added to the information ``Σθ⁻¹`` of
the current views — no recalibration. The candidates are chosen greedily: each next one
is the one that leaves the smallest worst-case length uncertainty.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from scipy.optimize import least_squares

from lightscan._core.errors import CalibrationError, FileFormatError, InputError, MissingFileError, ShapeError
from lightscan._core.validation import as_rng
from lightscan.calibrate.boards import Board
from lightscan.calibrate.camera import LensModel
from lightscan.calibrate.projector import ParameterCovariance, ProjectorView, StereoCalibration
from lightscan.calibrate.report import ReportTable
from lightscan.geometry.camera import CameraModel
from lightscan.geometry.pose import Pose
from lightscan.geometry.rig_model import RigModel
from lightscan.geometry.triangulate import closest_point_rays

__all__ = [
    "JACOBIAN_STEP_STD",
    "MAX_FOLDS",
    "MAX_HELD_OUT_CORNER_UM",
    "MAX_HELD_OUT_RATIO",
    "MAX_HELD_OUT_SCALE_PPM",
    "BoardCheck",
    "CrossValidation",
    "HeldOutView",
    "PoseAdvice",
    "PoseCandidate",
    "RigUncertainty",
    "SelfCheck",
    "TrustReport",
    "UncertaintyMap",
    "advise_poses",
    "assess_calibration",
    "board_volume",
    "box_lengths",
    "check_board_points",
    "cross_validate",
    "self_check",
    "synthetic_board_views",
    "triangulate_points",
]

#: Held-out views may show at most this scale error (ppm) ...
MAX_HELD_OUT_SCALE_PPM = 500.0
#: ... and this corner RMS after a rigid fit (µm) ...
MAX_HELD_OUT_CORNER_UM = 200.0
#: ... and a reprojection RMS at most this many times their in-sample RMS.
MAX_HELD_OUT_RATIO = 3.0
#: Leave-one-view-out up to this many views, else this many folds.
MAX_FOLDS = 12
#: Central-difference step of the triangulation Jacobian, in standard deviations of each parameter.
JACOBIAN_STEP_STD = 0.1
#: A candidate pose counts when at least this fraction of its board points is inside both images.
MIN_VISIBLE_FRACTION = 0.9
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-12)
_UM = 1000.0
_PPM = 1e6


# ---------------------------------------------------------------------------------------------------------------------
# the rig as a parameter vector
# ---------------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class _RigState:
    """What the uncertainty needs of a calibration (a :class:`StereoCalibration` has the same attributes)."""

    camera: CameraModel
    projector: CameraModel
    proj_from_cam: Pose
    camera_lens: LensModel
    projector_lens: LensModel
    covariance: ParameterCovariance | None


class _RigParameters:
    """The rig parameters of a calibration in the order of its covariance, and what depends on them."""

    def __init__(self, cal: StereoCalibration | _RigState) -> None:
        self.cal = cal
        self.n_proj = cal.projector_lens.n_intrinsics
        self.n_cam = cal.camera_lens.n_intrinsics
        cam_from_proj = cal.proj_from_cam.inverse()
        self.theta = np.concatenate(
            [
                cal.projector_lens.pack(cal.projector),
                cal.camera_lens.pack(cal.camera),
                cam_from_proj.rvec,
                cam_from_proj.translation_mm,
            ]
        )

    @property
    def n(self) -> int:
        return len(self.theta)

    def split(self, theta: np.ndarray) -> tuple[np.ndarray, ...]:
        """``(k_cam, d_cam, k_proj, d_proj, rvec_cam_from_proj, t_cam_from_proj)``."""
        kp, dp = self.cal.projector_lens.unpack(theta[: self.n_proj], self.cal.projector)
        kc, dc = self.cal.camera_lens.unpack(theta[self.n_proj : self.n_proj + self.n_cam], self.cal.camera)
        pose = theta[self.n_proj + self.n_cam :]
        return kc, dc, kp, dp, pose[:3].copy(), pose[3:].copy()

    def triangulate(self, theta: np.ndarray, uv_cam: np.ndarray, uv_proj: np.ndarray) -> np.ndarray:
        kc, dc, kp, dp, rvec, t = self.split(theta)
        rot = cv2.Rodrigues(rvec)[0]
        xc = _normalized(uv_cam, kc, dc)
        xp = _normalized(uv_proj, kp, dp)
        rays_c = np.column_stack([xc, np.ones(len(xc))])
        rays_p = np.column_stack([xp, np.ones(len(xp))]) @ rot.T
        pts, _ = closest_point_rays(np.zeros(3), rays_c, t, rays_p)
        return pts

    def project(
        self, theta: np.ndarray, points_cam: np.ndarray, proj_from_points: tuple[np.ndarray, np.ndarray] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Camera and projector pixels of points (camera frame, or board frame with ``proj_from_points``)."""
        kc, dc, kp, dp, rvec, t = self.split(theta)
        obj = np.ascontiguousarray(points_cam, dtype=np.float64).reshape(-1, 1, 3)
        if proj_from_points is None:
            r_pc, t_pc = -rvec, -(cv2.Rodrigues(-rvec)[0] @ t)
            r_cb, t_cb = np.zeros(3), np.zeros(3)
        else:
            r_pc, t_pc = proj_from_points
            rv, tv, *_ = cv2.composeRT(r_pc, t_pc, rvec, t)
            r_cb, t_cb = np.asarray(rv, dtype=np.float64).reshape(3), np.asarray(tv, dtype=np.float64).reshape(3)
        uc = cv2.projectPoints(obj, r_cb, t_cb, kc, dc)[0].reshape(-1, 2)
        up = cv2.projectPoints(obj, np.asarray(r_pc, float), np.asarray(t_pc, float), kp, dp)[0].reshape(-1, 2)
        return uc, up


def _normalized(uv: np.ndarray, k: np.ndarray, d: np.ndarray) -> np.ndarray:
    pts = np.ascontiguousarray(uv, dtype=np.float64).reshape(-1, 1, 2)
    return cv2.undistortPoints(pts, k, d, None, None, None, _UNDISTORT_CRITERIA).reshape(-1, 2)


def triangulate_points(calibration: StereoCalibration, uv_cam: np.ndarray, uv_proj: np.ndarray) -> np.ndarray:
    """Triangulate camera pixels with their projector coordinates (both axes) into the camera frame.

    Parameters
    ----------
    calibration : StereoCalibration
    uv_cam : (N, 2) array_like
        Camera pixels (px).
    uv_proj : (N, 2) array_like
        Projector pixels ``(u_p, v_p)`` of the same points (projector px).

    Returns
    -------
    (N, 3) ndarray
        Midpoints of the camera and projector rays (mm, camera frame); NaN for parallel rays.

    Raises
    ------
    ShapeError
        The inputs are not both ``(N, 2)``.
    """
    uc, up = np.asarray(uv_cam, dtype=np.float64), np.asarray(uv_proj, dtype=np.float64)
    if uc.ndim != 2 or uc.shape[1] != 2 or up.shape != uc.shape:
        raise ShapeError(f"uv_cam, uv_proj: expected two (N, 2) arrays, got {uc.shape} and {up.shape}")
    rp = _RigParameters(calibration)
    return rp.triangulate(rp.theta, uc, up)


def synthetic_board_views(
    rig: RigModel,
    board: Board,
    world_from_board: Sequence[Pose],
    *,
    noise_px: float = 0.0,
    rng: np.random.Generator | int | None = None,
    camera_index: int = 0,
    prefix: str = "view",
) -> list[ProjectorView]:
    """Board views as a rig sees them, without rendering: the true pixels plus Gaussian noise.

    Each board point is projected into camera ``camera_index`` and into the projector with the
    rig's models (distortion included); ``noise_px`` is the standard deviation of the noise added
    to each image coordinate in both devices (px). Points outside an image are NaN there.

    Parameters
    ----------
    rig : RigModel
    board : Board
    world_from_board : sequence of Pose
        Board poses (e.g. :func:`~lightscan.sim.board.random_board_poses`).
    noise_px : float
    rng : Generator, int or None
    camera_index : int
    prefix : str
        Views are named ``f"{prefix}{k}"``.

    Returns
    -------
    list of ProjectorView

    Raises
    ------
    InputError
        Negative noise or a bad camera index.
    """
    if not (np.isfinite(noise_px) and noise_px >= 0):
        raise InputError(f"noise_px: expected a finite value >= 0 (px), got {noise_px!r}")
    if not 0 <= camera_index < len(rig.cameras):
        raise InputError(f"camera_index: expected 0..{len(rig.cameras) - 1}, got {camera_index!r}")
    gen = as_rng(rng)
    cam = rig.cameras[camera_index]
    cam_from_world = rig.cams_from_world[camera_index]
    proj_from_cam = rig.proj_from_cam(camera_index)
    obj = board.object_points()
    out = []
    for k, pose in enumerate(world_from_board):
        pts_cam = (cam_from_world @ pose).apply(obj)
        views = []
        for model, pts in ((cam, pts_cam), (rig.projector, proj_from_cam.apply(pts_cam))):
            uv = model.project(pts) + gen.normal(0.0, noise_px, (len(obj), 2)) if noise_px > 0 else model.project(pts)
            inside = (uv[:, 0] >= 0) & (uv[:, 0] <= model.size.width - 1) & (uv[:, 1] >= 0)
            inside &= uv[:, 1] <= model.size.height - 1
            uv[~inside] = np.nan
            views.append(uv)
        out.append(ProjectorView(f"{prefix}{k}", obj, views[0], views[1]))
    return out


# ---------------------------------------------------------------------------------------------------------------------
# 3-D self-check
# ---------------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class BoardCheck:
    """One board view triangulated and compared with the board (see the module notes for the definitions)."""

    name: str
    n_points: int
    corner_rms_um: float
    corner_max_um: float
    scale_error_ppm: float
    flatness_rms_um: float
    flatness_pv_um: float

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def _similarity(src: np.ndarray, dst: np.ndarray, with_scale: bool) -> tuple[float, np.ndarray, np.ndarray]:
    """Umeyama: ``dst ≈ s R src + t``; returns ``(s, R, t)``."""
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    a, b = src - mu_s, dst - mu_d
    u, sv, vt = np.linalg.svd(b.T @ a / len(src))
    sign = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt)) or 1.0])
    rot = u @ sign @ vt
    s = float(np.trace(np.diag(sv) @ sign) / np.mean(np.sum(a**2, axis=1))) if with_scale else 1.0
    return s, rot, mu_d - s * rot @ mu_s


def check_board_points(name: str, object_points: np.ndarray, points_mm: np.ndarray) -> BoardCheck:
    """Compare measured board points with the board's geometry.

    Parameters
    ----------
    name : str
    object_points : (N, 3) array_like
        True board coordinates (mm).
    points_mm : (N, 3) array_like
        The measured points (mm, any frame); rows with NaN are left out.

    Returns
    -------
    BoardCheck

    Raises
    ------
    ShapeError
        Mismatched shapes.
    InputError
        Fewer than 4 finite points.
    """
    obj = np.asarray(object_points, dtype=np.float64)
    pts = np.asarray(points_mm, dtype=np.float64)
    if obj.ndim != 2 or obj.shape[1] != 3 or pts.shape != obj.shape:
        raise ShapeError(f"object_points, points_mm: expected two (N, 3) arrays, got {obj.shape} and {pts.shape}")
    ok = np.all(np.isfinite(pts), axis=1)
    if ok.sum() < 4:
        raise InputError(f"points_mm: view {name!r} needs at least 4 finite points, got {int(ok.sum())}")
    obj, pts = obj[ok], pts[ok]
    _, rot, t = _similarity(obj, pts, with_scale=False)
    d = np.linalg.norm(pts - (obj @ rot.T + t), axis=1)
    scale, *_ = _similarity(obj, pts, with_scale=True)
    centred = pts - pts.mean(axis=0)
    normal = np.linalg.svd(centred, full_matrices=False)[2][-1]
    h = centred @ normal
    return BoardCheck(
        name=name,
        n_points=int(ok.sum()),
        corner_rms_um=float(np.sqrt(np.mean(d**2)) * _UM),
        corner_max_um=float(d.max() * _UM),
        scale_error_ppm=float((scale - 1.0) * _PPM),
        flatness_rms_um=float(np.sqrt(np.mean(h**2)) * _UM),
        flatness_pv_um=float((h.max() - h.min()) * _UM),
    )


@dataclass(frozen=True)
class SelfCheck:
    """The 3-D self-check of a calibration over its views.

    Attributes
    ----------
    views : tuple of BoardCheck
    corner_rms_um : float
        RMS over every point of every view (µm).
    scale_error_ppm : float
        Mean of the views' scale errors (ppm).
    max_abs_scale_error_ppm : float
    flatness_rms_um : float
        RMS over every point of the distances from their view's plane (µm).
    """

    views: tuple[BoardCheck, ...]
    corner_rms_um: float
    scale_error_ppm: float
    max_abs_scale_error_ppm: float
    flatness_rms_um: float

    @classmethod
    def of(cls, views: Sequence[BoardCheck]) -> SelfCheck:
        n = np.array([v.n_points for v in views], dtype=np.float64)
        rms = np.array([v.corner_rms_um for v in views])
        flat = np.array([v.flatness_rms_um for v in views])
        scale = np.array([v.scale_error_ppm for v in views])
        return cls(
            tuple(views),
            float(np.sqrt(np.sum(n * rms**2) / n.sum())),
            float(scale.mean()),
            float(np.abs(scale).max()),
            float(np.sqrt(np.sum(n * flat**2) / n.sum())),
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "views": [v.to_dict() for v in self.views],
            "corner_rms_um": self.corner_rms_um,
            "scale_error_ppm": self.scale_error_ppm,
            "max_abs_scale_error_ppm": self.max_abs_scale_error_ppm,
            "flatness_rms_um": self.flatness_rms_um,
        }


def _check_view(cal: StereoCalibration, view: ProjectorView) -> BoardCheck:
    ok = view.projector_valid
    pts = triangulate_points(cal, view.image_points[ok], view.projector_points[ok])
    return check_board_points(view.name, view.object_points[ok], pts)


def self_check(calibration: StereoCalibration, views: Sequence[ProjectorView]) -> SelfCheck:
    """Triangulate each board view with the calibration and compare it with the board.

    Parameters
    ----------
    calibration : StereoCalibration
    views : sequence of ProjectorView
        Board views with their camera and projector points (e.g. the views the calibration used).

    Returns
    -------
    SelfCheck

    Raises
    ------
    InputError
        No views, or a view with fewer than 4 points decoded in both devices.
    """
    views = list(views)
    if not views:
        raise InputError("views: expected at least one board view, got none")
    return SelfCheck.of([_check_view(calibration, v) for v in views])


# ---------------------------------------------------------------------------------------------------------------------
# cross-validation
# ---------------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class HeldOutView:
    """One view measured by a calibration that did not see it, beside its in-sample figures.

    ``board`` is ``None`` (and the errors NaN) when the fold could not be calibrated (``failure`` says why).
    """

    name: str
    fold: int
    camera_rms_px: float
    projector_rms_px: float
    in_sample_rms_px: float
    held_out_rms_px: float
    board: BoardCheck | None
    in_sample_board: BoardCheck
    failure: str = ""

    def to_dict(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d["board"] = None if self.board is None else self.board.to_dict()
        d["in_sample_board"] = self.in_sample_board.to_dict()
        return d


@dataclass(frozen=True)
class CrossValidation:
    """Held-out errors of every view, and whether the calibration is weakly constrained (see the module notes)."""

    views: tuple[HeldOutView, ...]
    n_folds: int
    weakly_constrained: bool
    reasons: tuple[str, ...]

    def to_dict(self) -> dict[str, Any]:
        return {
            "views": [v.to_dict() for v in self.views],
            "n_folds": self.n_folds,
            "weakly_constrained": self.weakly_constrained,
            "reasons": list(self.reasons),
            "thresholds": {
                "max_abs_scale_error_ppm": MAX_HELD_OUT_SCALE_PPM,
                "max_corner_rms_um": MAX_HELD_OUT_CORNER_UM,
                "max_held_out_over_in_sample": MAX_HELD_OUT_RATIO,
            },
        }


def _fit_board_pose(cal: StereoCalibration, view: ProjectorView) -> tuple[float, float]:
    """Camera and projector RMS (px) of a view whose board pose is fitted with the rig fixed."""
    rp = _RigParameters(cal)
    ok = view.projector_valid
    obj = view.object_points[ok]
    found, rvec, tvec = cv2.solvePnP(obj, view.image_points[ok], rp.split(rp.theta)[0], rp.split(rp.theta)[1])
    if not found:
        return float("nan"), float("nan")
    cam_from_board = Pose.from_rvec_tvec(rvec.reshape(3), tvec.reshape(3))
    pfb = cal.proj_from_cam @ cam_from_board
    obs_c, obs_p = view.image_points[ok], view.projector_points[ok]

    def res(x: np.ndarray) -> np.ndarray:
        uc, up = rp.project(rp.theta, obj, (x[:3], x[3:]))
        return np.concatenate([(obs_c - uc).ravel(), (obs_p - up).ravel()])

    sol = least_squares(res, np.concatenate([pfb.rvec, pfb.translation_mm]), method="lm")
    r = sol.fun.reshape(-1, 2)
    n = len(obj)
    return float(np.sqrt(np.mean(np.sum(r[:n] ** 2, axis=1)))), float(np.sqrt(np.mean(np.sum(r[n:] ** 2, axis=1))))


def cross_validate(
    views: Sequence[ProjectorView],
    calibrate: Callable[[list[ProjectorView]], StereoCalibration],
    full: StereoCalibration,
    *,
    max_folds: int = MAX_FOLDS,
    progress: Callable[[int, int], None] | None = None,
) -> CrossValidation:
    """Hold out each view (or fold), calibrate from the others and measure the held-out views.

    Parameters
    ----------
    views : sequence of ProjectorView
        The views ``full`` was calibrated from (only those it used are held out).
    calibrate : callable
        Calibrates a list of views with the options of ``full``.
    full : StereoCalibration
        The calibration from every view (the in-sample figures).
    max_folds : int
        Leave-one-view-out up to this many views, else this many folds.
    progress : callable, optional
        ``progress(done, total)`` after each fold.

    Returns
    -------
    CrossValidation

    Raises
    ------
    InputError
        Fewer than 2 used views, or ``max_folds`` < 2.
    """
    if isinstance(max_folds, bool) or not isinstance(max_folds, int) or max_folds < 2:
        raise InputError(f"max_folds: expected an integer >= 2, got {max_folds!r}")
    used_names = [v.name for v in full.views]
    by_name = {v.name: v for v in views}
    used = [by_name[n] for n in used_names if n in by_name]
    if len(used) < 2:
        raise InputError(f"views: cross-validation needs at least 2 used views, got {len(used)}")
    n_folds = min(len(used), max_folds)
    in_sample = {e.name: e for e in full.views}
    rows: list[HeldOutView] = []
    reasons: list[str] = []
    for fold in range(n_folds):
        held = [v for k, v in enumerate(used) if k % n_folds == fold]
        train = [v for k, v in enumerate(used) if k % n_folds != fold]
        try:
            cal: StereoCalibration | None = calibrate(train)
            failure = ""
        except CalibrationError as exc:
            cal, failure = None, str(exc)
        for v in held:
            e = in_sample[v.name]
            n_in = e.n_camera_points + e.n_projector_points
            rms_in = float(
                np.sqrt((e.camera_rms_px**2 * e.n_camera_points + e.projector_rms_px**2 * e.n_projector_points) / n_in)
            )
            board_in = _check_view(full, v)
            if cal is None:
                rows.append(HeldOutView(v.name, fold, np.nan, np.nan, rms_in, np.nan, None, board_in, failure))
                reasons.append(f"{v.name}: the calibration without it failed ({failure})")
                continue
            rc, rpj = _fit_board_pose(cal, v)
            rms_out = float(np.sqrt((rc**2 + rpj**2) / 2))
            board = _check_view(cal, v)
            rows.append(HeldOutView(v.name, fold, rc, rpj, rms_in, rms_out, board, board_in))
            if abs(board.scale_error_ppm) > MAX_HELD_OUT_SCALE_PPM:
                reasons.append(
                    f"{v.name}: held-out scale error {board.scale_error_ppm:+.0f} ppm exceeds ±{MAX_HELD_OUT_SCALE_PPM:.0f} ppm"
                )
            if board.corner_rms_um > MAX_HELD_OUT_CORNER_UM:
                reasons.append(
                    f"{v.name}: held-out corner RMS {board.corner_rms_um:.0f} µm exceeds {MAX_HELD_OUT_CORNER_UM:.0f} µm"
                )
            if not np.isfinite(rms_out) or rms_out > MAX_HELD_OUT_RATIO * rms_in:
                reasons.append(
                    f"{v.name}: held-out reprojection RMS {rms_out:.3f} px is above {MAX_HELD_OUT_RATIO:g} x "
                    f"its in-sample {rms_in:.3f} px"
                )
        if progress is not None:
            progress(fold + 1, n_folds)
    return CrossValidation(tuple(rows), n_folds, bool(reasons), tuple(reasons))


# ---------------------------------------------------------------------------------------------------------------------
# uncertainty
# ---------------------------------------------------------------------------------------------------------------------
def board_volume(calibration: StereoCalibration, views: Sequence[ProjectorView]) -> tuple[np.ndarray, np.ndarray]:
    """The box (camera frame, mm) the calibration's board points filled: ``(lo (3,), hi (3,))``.

    Raises
    ------
    InputError
        None of ``views`` was used by the calibration.
    """
    by_name = {v.name: v for v in views}
    pts = [
        pose.apply(by_name[e.name].object_points)
        for e, pose in zip(calibration.views, calibration.cam_from_board, strict=True)
        if e.name in by_name
    ]
    if not pts:
        raise InputError("views: none of the views was used by the calibration")
    allp = np.concatenate(pts)
    return allp.min(axis=0), allp.max(axis=0)


def box_lengths(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Test lengths of a box: its 12 edges, 3 face-centre axes and 4 body diagonals, as ``(p (19, 3), q (19, 3))``."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    corners = np.array(
        [[(lo, hi)[i][0], (lo, hi)[j][1], (lo, hi)[k][2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)]
    )
    p, q = [], []
    for a in range(8):
        for b in range(a + 1, 8):
            diff = bin(a ^ b).count("1")
            if diff in (1, 3):
                p.append(corners[a])
                q.append(corners[b])
    mid = (lo + hi) / 2
    for axis in range(3):
        a, b = mid.copy(), mid.copy()
        a[axis], b[axis] = lo[axis], hi[axis]
        p.append(a)
        q.append(b)
    return np.array(p), np.array(q)


@dataclass(frozen=True, eq=False)
class UncertaintyMap:
    """Calibration uncertainty over a box, on a few depth slices.

    Attributes
    ----------
    lo_mm, hi_mm : (3,) ndarray
        The box (camera frame).
    depths_mm : (S,) ndarray
        Depth ``z`` of each slice.
    x_mm, y_mm : (G,) ndarray
        Grid of each slice.
    point_std_um : (S, G, G) ndarray
        ``sqrt(trace(Cov(X)))`` of a point at each grid node (µm), indexed ``[slice, y, x]``.
    worst_length_std_um : float
        Largest standard uncertainty of the box's test lengths (:func:`box_lengths`), µm.
    worst_length_mm : float
        That length.
    """

    lo_mm: np.ndarray
    hi_mm: np.ndarray
    depths_mm: np.ndarray
    x_mm: np.ndarray
    y_mm: np.ndarray
    point_std_um: np.ndarray
    worst_length_std_um: float
    worst_length_mm: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "lo_mm": self.lo_mm.tolist(),
            "hi_mm": self.hi_mm.tolist(),
            "depths_mm": self.depths_mm.tolist(),
            "x_mm": self.x_mm.tolist(),
            "y_mm": self.y_mm.tolist(),
            "point_std_um": self.point_std_um.tolist(),
            "worst_length_std_um": self.worst_length_std_um,
            "worst_length_mm": self.worst_length_mm,
        }


class RigUncertainty:
    """The calibration's uncertainty carried to 3-D points and lengths (see the module notes).

    Parameters
    ----------
    calibration : StereoCalibration
        A jointly refined calibration (it carries the parameter covariance). A calibration
        folder written by the workflows is read with :meth:`load`.

    Raises
    ------
    CalibrationError
        The calibration has no covariance (the joint refinement did not run).

    Examples
    --------
    >>> from lightscan.calibrate.trust import RigUncertainty   # doctest: +SKIP
    >>> unc = RigUncertainty(run.result)                        # doctest: +SKIP
    >>> unc.length_std_mm([0, 0, 500], [100, 0, 500])           # doctest: +SKIP
    """

    def __init__(self, calibration: StereoCalibration | _RigState) -> None:
        if calibration.covariance is None:
            raise CalibrationError(
                "calibration: expected a jointly refined calibration with a parameter covariance, got one without "
                "(refinement 'separate')"
            )
        self.calibration = calibration
        self._rig = _RigParameters(calibration)
        cov = calibration.covariance
        if len(cov.names) != self._rig.n:
            raise CalibrationError(
                f"calibration: the covariance has {len(cov.names)} parameters, expected {self._rig.n}"
            )
        self.covariance = cov.matrix
        self.parameter_names = cov.names
        std = np.sqrt(np.clip(np.diag(cov.matrix), 0.0, None))
        self._steps = np.where(std > 0, JACOBIAN_STEP_STD * std, 1e-9 * (1 + np.abs(self._rig.theta)))

    @classmethod
    def load(cls, folder: str | os.PathLike[str]) -> RigUncertainty:
        """The uncertainty of a calibration folder: its ``rig.json`` and ``trust.json``.

        Raises
        ------
        MissingFileError
            Either file is missing.
        FileFormatError
            ``trust.json`` holds no rig parameters (a calibration without the joint
            refinement), or they do not belong to ``rig.json``.
        """
        from lightscan.calibrate.rig_file import load_rig_calibration

        root = Path(folder)
        trust_path = root / "trust.json"
        if not trust_path.is_file():
            raise MissingFileError(f"folder: expected {str(trust_path)!r} (written by the rig calibration), not found")
        rig = load_rig_calibration(root / "rig.json").model
        try:
            doc = json.loads(trust_path.read_text())
        except json.JSONDecodeError as exc:
            raise FileFormatError(f"{trust_path}: not valid JSON ({exc})") from None
        params = doc.get("rig_parameters") if isinstance(doc, dict) else None
        if not params:
            raise FileFormatError(
                f"{trust_path}: expected the rig parameters and their covariance, got none "
                "(the calibration ran without the joint refinement)"
            )
        state = _RigState(
            rig.cameras[0],
            rig.projector,
            rig.proj_from_cam(0),
            LensModel.from_dict(params["camera_lens"]),
            LensModel.from_dict(params["projector_lens"]),
            ParameterCovariance.from_dict(params["covariance"]),
        )
        theta = _RigParameters(state).theta
        assert state.covariance is not None
        if theta.shape != state.covariance.values.shape or not np.allclose(
            theta, state.covariance.values, rtol=1e-9, atol=1e-9
        ):
            raise FileFormatError(f"{trust_path}: the covariance's parameter values do not match {root / 'rig.json'}")
        return cls(state)

    def point_jacobian(self, points_world: np.ndarray) -> np.ndarray:
        """``∂X/∂θ`` of points (camera frame = world frame, mm), ``(N, 3, P)``.

        Raises
        ------
        ShapeError
            ``points_world`` is not ``(N, 3)``.
        """
        pts = np.asarray(points_world, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ShapeError(f"points_world: expected shape (N, 3), got {pts.shape}")
        rp = self._rig
        uc, up = rp.project(rp.theta, pts)
        jac = np.empty((len(pts), 3, rp.n))
        for i, h in enumerate(self._steps):
            e = np.zeros(rp.n)
            e[i] = h
            jac[:, :, i] = (rp.triangulate(rp.theta + e, uc, up) - rp.triangulate(rp.theta - e, uc, up)) / (2 * h)
        return jac

    def point_covariance_mm(self, points_world: np.ndarray) -> np.ndarray:
        """Covariance ``(N, 3, 3)`` (mm²) of points measured with this calibration.

        Parameters
        ----------
        points_world : (N, 3) array_like
            Points in the rig's world frame (the camera frame), mm.

        Raises
        ------
        ShapeError
            ``points_world`` is not ``(N, 3)``.
        """
        jac = self.point_jacobian(points_world)
        return np.einsum("nip,pq,njq->nij", jac, self.covariance, jac)

    def length_gradients(self, p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``∂L/∂θ`` ``(N, P)`` and the lengths ``(N,)`` of segments ``p`` to ``q`` ``(N, 3)`` mm."""
        p2, q2 = np.atleast_2d(np.asarray(p, dtype=np.float64)), np.atleast_2d(np.asarray(q, dtype=np.float64))
        if p2.shape != q2.shape or p2.shape[1] != 3:
            raise ShapeError(f"p, q: expected two (N, 3) or (3,) arrays of one shape, got {p2.shape} and {q2.shape}")
        jac = self.point_jacobian(np.concatenate([p2, q2]))
        n = len(p2)
        d = p2 - q2
        length = np.linalg.norm(d, axis=1)
        if np.any(length <= 0):
            raise InputError("p, q: expected segments of non-zero length, got coincident end points")
        u = d / length[:, None]
        return np.einsum("ni,nip->np", u, jac[:n] - jac[n:]), length

    def length_std_mm(self, p: np.ndarray, q: np.ndarray) -> np.ndarray | float:
        """Standard uncertainty (mm) of the distance between points ``p`` and ``q``.

        Parameters
        ----------
        p, q : (3,) or (N, 3) array_like
            End points in the world (camera) frame, mm.

        Returns
        -------
        float or (N,) ndarray

        Raises
        ------
        ShapeError, InputError
            Mismatched shapes or coincident end points.
        """
        g, _ = self.length_gradients(p, q)
        std = np.sqrt(np.einsum("np,pq,nq->n", g, self.covariance, g))
        return float(std[0]) if np.asarray(p).ndim == 1 else std

    def volume_map(self, lo: np.ndarray, hi: np.ndarray, *, n_slices: int = 3, n_grid: int = 9) -> UncertaintyMap:
        """Point uncertainty on ``n_slices`` depth slices of a box and its worst-case length uncertainty."""
        lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
        depths = np.linspace(lo[2], hi[2], n_slices)
        xs, ys = np.linspace(lo[0], hi[0], n_grid), np.linspace(lo[1], hi[1], n_grid)
        gx, gy = np.meshgrid(xs, ys)
        stds = []
        for z in depths:
            pts = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, z)])
            cov = self.point_covariance_mm(pts)
            stds.append(np.sqrt(np.trace(cov, axis1=1, axis2=2)).reshape(gx.shape) * _UM)
        p, q = box_lengths(lo, hi)
        lstd = np.asarray(self.length_std_mm(p, q))
        k = int(np.argmax(lstd))
        return UncertaintyMap(
            lo, hi, depths, xs, ys, np.array(stds), float(lstd[k] * _UM), float(np.linalg.norm(p[k] - q[k]))
        )


# ---------------------------------------------------------------------------------------------------------------------
# pose advice
# ---------------------------------------------------------------------------------------------------------------------
_ROWS = ("top", "middle", "bottom")
_COLS = ("left", "centre", "right")


def _region(u: float, v: float, width: int, height: int) -> str:
    c = int(np.clip(3 * u / width, 0, 2))
    r = int(np.clip(3 * v / height, 0, 2))
    return "centre" if (r, c) == (1, 1) else f"{_ROWS[r]} {_COLS[c]}".replace("middle ", "")


@dataclass(frozen=True, eq=False)
class PoseCandidate:
    """A board pose to add, described as a user places it.

    Attributes
    ----------
    cam_from_board : Pose
    tilt_deg : float
        Angle between the board's normal and the camera's optical axis.
    tilt_about_x_deg, tilt_about_y_deg : float
        Inclination of the board's normal ``n`` (taken pointing away from the camera) in the
        camera's y-z and x-z planes: ``atan2(n_y, n_z)`` and ``atan2(n_x, n_z)``. Positive
        about x: the board's lower edge (larger v) is nearer to the camera; positive about y:
        its right edge (larger u) is nearer.
    distance_mm : float
        Depth of the board's centre in the camera frame.
    image_region, projector_region : str
        Where the board's centre falls in each image (3 x 3 cells: "top left" ... "centre").
    image_centre_px, projector_centre_px : (2,) ndarray
    predicted_worst_length_std_um : float
        The worst-case length uncertainty predicted once this pose (and the ones advised before it) is added.
    """

    cam_from_board: Pose
    tilt_deg: float
    tilt_about_x_deg: float
    tilt_about_y_deg: float
    distance_mm: float
    image_region: str
    projector_region: str
    image_centre_px: np.ndarray
    projector_centre_px: np.ndarray
    predicted_worst_length_std_um: float

    def describe(self) -> str:
        return (
            f"tilt {self.tilt_deg:.0f}° (about x {self.tilt_about_x_deg:+.0f}°, about y {self.tilt_about_y_deg:+.0f}°), "
            f"distance {self.distance_mm:.0f} mm, camera image {self.image_region}, "
            f"projector image {self.projector_region}"
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "cam_from_board": self.cam_from_board.to_dict(),
            "tilt_deg": self.tilt_deg,
            "tilt_about_x_deg": self.tilt_about_x_deg,
            "tilt_about_y_deg": self.tilt_about_y_deg,
            "distance_mm": self.distance_mm,
            "image_region": self.image_region,
            "projector_region": self.projector_region,
            "image_centre_px": self.image_centre_px.tolist(),
            "projector_centre_px": self.projector_centre_px.tolist(),
            "predicted_worst_length_std_um": self.predicted_worst_length_std_um,
            "description": self.describe(),
        }


@dataclass(frozen=True, eq=False)
class PoseAdvice:
    """The board poses that most reduce the worst-case length uncertainty, best first (greedy)."""

    current_worst_length_std_um: float
    advised: tuple[PoseCandidate, ...]
    n_candidates: int

    def to_dict(self) -> dict[str, Any]:
        return {
            "current_worst_length_std_um": self.current_worst_length_std_um,
            "advised": [a.to_dict() for a in self.advised],
            "n_candidates": self.n_candidates,
        }


def _candidate_information(
    rp: _RigParameters, obj: np.ndarray, proj_from_board: Pose, steps: np.ndarray
) -> np.ndarray | None:
    """The rig-parameter information (unit residual variance) of one synthetic board view, its pose eliminated."""
    pose0 = np.concatenate([proj_from_board.rvec, proj_from_board.translation_mm])
    cal = rp.cal
    uc, up = rp.project(rp.theta, obj, (pose0[:3], pose0[3:]))
    inside = (
        (uc[:, 0] >= 0) & (uc[:, 0] <= cal.camera.size.width - 1) & (uc[:, 1] >= 0)
        & (uc[:, 1] <= cal.camera.size.height - 1) & (up[:, 0] >= 0) & (up[:, 0] <= cal.projector.size.width - 1)
        & (up[:, 1] >= 0) & (up[:, 1] <= cal.projector.size.height - 1)
    )  # fmt: skip
    if inside.mean() < MIN_VISIBLE_FRACTION:
        return None
    obj = obj[inside]
    x0 = np.concatenate([rp.theta, pose0])
    n = rp.n
    all_steps = np.concatenate([steps, np.full(3, 1e-6), np.full(3, 1e-4)])

    def pred(x: np.ndarray) -> np.ndarray:
        a, b = rp.project(x[:n], obj, (x[n : n + 3], x[n + 3 :]))
        return np.concatenate([a.ravel(), b.ravel()])

    jac = np.empty((2 * 2 * len(obj), len(x0)))
    for i, h in enumerate(all_steps):
        e = np.zeros(len(x0))
        e[i] = h
        jac[:, i] = (pred(x0 + e) - pred(x0 - e)) / (2 * h)
    jt, jb = jac[:, :n], jac[:, n:]
    btb = jb.T @ jb
    return jt.T @ jt - jt.T @ jb @ np.linalg.solve(btb, jb.T @ jt)


def advise_poses(
    calibration: StereoCalibration,
    board: Board,
    *,
    box: tuple[np.ndarray, np.ndarray],
    n_candidates: int = 60,
    n_advice: int = 3,
    rng: np.random.Generator | int | None = 0,
    candidates: Sequence[Pose] | None = None,
) -> PoseAdvice:
    """The board poses that would most reduce the worst-case length uncertainty (see the module notes).

    Parameters
    ----------
    calibration : StereoCalibration
        A jointly refined calibration.
    board : Board
        The calibration board.
    box : (lo (3,), hi (3,))
        The volume whose test lengths count (camera frame, mm), e.g. :func:`board_volume`.
    n_candidates : int
        Candidate poses drawn (half with tilts up to 35°, half up to 50°).
    n_advice : int
        Poses advised.
    rng : Generator, int or None
        Draws the candidates.
    candidates : sequence of Pose, optional
        ``cam_from_board`` candidates to choose from instead of drawing them.

    Returns
    -------
    PoseAdvice

    Raises
    ------
    CalibrationError
        The calibration has no covariance.
    InputError
        Bad counts, or no candidate pose keeps the board inside both images.
    """
    from lightscan.sim.board import random_board_poses

    unc = RigUncertainty(calibration)
    for name, val in (("n_candidates", n_candidates), ("n_advice", n_advice)):
        if isinstance(val, bool) or not isinstance(val, int) or val < 1:
            raise InputError(f"{name}: expected a positive integer, got {val!r}")
    rp = unc._rig
    cov = calibration.covariance
    assert cov is not None
    sigma2 = max(cov.sigma2_px2, 1e-12)
    if candidates is None:
        gen = as_rng(rng)
        rig = calibration.rig_model()
        half = max(n_candidates // 2, 1)
        poses = random_board_poses(rig, board, half, rng=gen)
        poses += random_board_poses(rig, board, max(n_candidates - half, 1), max_tilt_deg=50.0, rng=gen)
        cam_from_world = rig.cams_from_world[0]
        cands = [cam_from_world @ p for p in poses]
    else:
        cands = list(candidates)
    obj = board.object_points()
    p, q = box_lengths(*box)
    grads, _ = unc.length_gradients(p, q)
    info0 = np.linalg.pinv(unc.covariance)
    infos: list[tuple[Pose, np.ndarray]] = []
    for c in cands:
        inf = _candidate_information(rp, obj, calibration.proj_from_cam @ c, unc._steps)
        if inf is not None:
            infos.append((c, inf / sigma2))
    if not infos:
        raise InputError("board: no candidate pose keeps the whole board inside both images")

    def worst(info: np.ndarray) -> float:
        c = np.linalg.pinv(info)
        return float(np.sqrt(np.max(np.einsum("np,pq,nq->n", grads, c, grads))) * _UM)

    current = worst(info0)
    chosen: list[PoseCandidate] = []
    info = info0
    remaining = list(range(len(infos)))
    for _ in range(min(n_advice, len(infos))):
        scores = [worst(info + infos[k][1]) for k in remaining]
        best = remaining[int(np.argmin(scores))]
        info = info + infos[best][1]
        remaining.remove(best)
        chosen.append(_describe(calibration, obj, infos[best][0], min(scores)))
    return PoseAdvice(current, tuple(chosen), len(infos))


def _describe(cal: StereoCalibration, obj: np.ndarray, cam_from_board: Pose, score: float) -> PoseCandidate:
    centre_board = obj.mean(axis=0)
    centre = cam_from_board.apply(centre_board[None])[0]
    normal = cam_from_board.rotation[:, 2]
    normal = normal if normal[2] > 0 else -normal
    uc = cal.camera.project(centre[None])[0]
    up = cal.projector.project(cal.proj_from_cam.apply(centre[None]))[0]
    return PoseCandidate(
        cam_from_board=cam_from_board,
        tilt_deg=float(np.degrees(np.arccos(np.clip(normal[2], -1, 1)))),
        tilt_about_x_deg=float(np.degrees(np.arctan2(normal[1], normal[2]))),
        tilt_about_y_deg=float(np.degrees(np.arctan2(normal[0], normal[2]))),
        distance_mm=float(centre[2]),
        image_region=_region(uc[0], uc[1], cal.camera.size.width, cal.camera.size.height),
        projector_region=_region(up[0], up[1], cal.projector.size.width, cal.projector.size.height),
        image_centre_px=np.asarray(uc, dtype=np.float64),
        projector_centre_px=np.asarray(up, dtype=np.float64),
        predicted_worst_length_std_um=score,
    )


# ---------------------------------------------------------------------------------------------------------------------
# everything together
# ---------------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class TrustReport:
    """The self-check, cross-validation, uncertainty map and pose advice of one calibration."""

    self_check: SelfCheck
    cross_validation: CrossValidation | None = None
    uncertainty: UncertaintyMap | None = None
    advice: PoseAdvice | None = None
    notes: tuple[str, ...] = field(default_factory=tuple)
    rig_parameters: dict[str, Any] | None = None

    @property
    def weakly_constrained(self) -> bool:
        return self.cross_validation is not None and self.cross_validation.weakly_constrained

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": "lightscan-calibration-trust",
            "version": 1,
            "self_check": self.self_check.to_dict(),
            "cross_validation": None if self.cross_validation is None else self.cross_validation.to_dict(),
            "uncertainty": None if self.uncertainty is None else self.uncertainty.to_dict(),
            "advice": None if self.advice is None else self.advice.to_dict(),
            "weakly_constrained": self.weakly_constrained,
            "notes": list(self.notes),
            "rig_parameters": self.rig_parameters,
        }

    def summary(self) -> dict[str, Any]:
        """Headline figures for the report's figure list."""
        s: dict[str, Any] = {
            "board_corner_rms_um": self.self_check.corner_rms_um,
            "board_scale_error_ppm": self.self_check.scale_error_ppm,
            "board_max_abs_scale_error_ppm": self.self_check.max_abs_scale_error_ppm,
            "board_flatness_rms_um": self.self_check.flatness_rms_um,
        }
        if self.cross_validation is not None:
            boards = [v.board for v in self.cross_validation.views if v.board is not None]
            if boards:
                s["held_out_max_abs_scale_error_ppm"] = max(abs(b.scale_error_ppm) for b in boards)
                s["held_out_max_corner_rms_um"] = max(b.corner_rms_um for b in boards)
            s["weakly_constrained"] = self.weakly_constrained
        if self.uncertainty is not None:
            s["worst_length_std_um"] = self.uncertainty.worst_length_std_um
        return s

    def tables(self) -> list[ReportTable]:
        sc = self.self_check
        check_rows: list[tuple[Any, ...]] = [
            (b.name, b.n_points, b.corner_rms_um, b.corner_max_um, b.scale_error_ppm, b.flatness_rms_um,
             b.flatness_pv_um)
            for b in sc.views
        ]  # fmt: skip
        total = sum(b.n_points for b in sc.views)
        check_rows.append(("all", total, sc.corner_rms_um, "", sc.scale_error_ppm, sc.flatness_rms_um, ""))
        header = ("view", "points", "corner RMS (µm)", "corner max (µm)", "scale error (ppm)", "flatness RMS (µm)",
                  "flatness PV (µm)")  # fmt: skip
        out = [ReportTable("3-D self-check: each board triangulated with the calibration", header, tuple(check_rows))]
        cv = self.cross_validation
        if cv is not None:
            rows: list[tuple[Any, ...]] = []
            for v in cv.views:
                b = v.board
                rows.append((
                    v.name, v.fold, v.in_sample_rms_px, v.held_out_rms_px, v.in_sample_board.corner_rms_um,
                    np.nan if b is None else b.corner_rms_um, v.in_sample_board.scale_error_ppm,
                    np.nan if b is None else b.scale_error_ppm,
                ))  # fmt: skip
            verdict = "weakly constrained: " + "; ".join(cv.reasons) if cv.weakly_constrained else "well constrained"
            out.append(
                ReportTable(
                    f"Cross-validation ({cv.n_folds} folds; {verdict})",
                    (
                        "view",
                        "fold",
                        "in-sample RMS (px)",
                        "held-out RMS (px)",
                        "in-sample corner RMS (µm)",
                        "held-out corner RMS (µm)",
                        "in-sample scale (ppm)",
                        "held-out scale (ppm)",
                    ),
                    tuple(rows),
                )
            )
        u = self.uncertainty
        if u is not None:
            slice_rows: list[tuple[Any, ...]] = [
                (f"{z:.0f}", float(s.min()), float(np.median(s)), float(s.max()))
                for z, s in zip(u.depths_mm, u.point_std_um, strict=True)
            ]
            out.append(
                ReportTable(
                    f"Calibration uncertainty of a point (µm) on depth slices; worst-case length uncertainty "
                    f"{u.worst_length_std_um:.1f} µm on a {u.worst_length_mm:.0f} mm length",
                    ("depth (mm)", "min", "median", "max"),
                    tuple(slice_rows),
                )
            )
        a = self.advice
        if a is not None:
            out.append(
                ReportTable(
                    f"Board poses to add (worst-case length uncertainty now {a.current_worst_length_std_um:.1f} µm)",
                    ("rank", "pose", "predicted worst-case length uncertainty (µm)"),
                    tuple((k + 1, c.describe(), c.predicted_worst_length_std_um) for k, c in enumerate(a.advised)),
                )
            )
        return out


def assess_calibration(
    calibration: StereoCalibration,
    views: Sequence[ProjectorView],
    *,
    board: Board | None = None,
    calibrate: Callable[[list[ProjectorView]], StereoCalibration] | None = None,
    advise: bool = False,
    rng: np.random.Generator | int | None = 0,
    progress: Callable[[int, int], None] | None = None,
) -> TrustReport:
    """Self-check, cross-validate (with ``calibrate``), map the uncertainty and advise poses.

    Parameters
    ----------
    calibration : StereoCalibration
    views : sequence of ProjectorView
        The views the calibration started from.
    board : Board, optional
        Needed for pose advice.
    calibrate : callable, optional
        Re-runs the calibration on a subset of views; without it there is no cross-validation.
    advise : bool
        Advise poses even when the calibration is not weakly constrained (it always is advised
        when it is, and ``board`` is given).
    rng : Generator, int or None
        Candidate poses of the advice.
    progress : callable, optional
        ``progress(done, total)`` over the cross-validation folds.

    Returns
    -------
    TrustReport

    Raises
    ------
    InputError
        No usable view.
    """
    by_name = {v.name: v for v in views}
    used = [by_name[e.name] for e in calibration.views if e.name in by_name]
    check = self_check(calibration, used)
    cv = None
    notes: list[str] = []
    if calibrate is not None and len(used) >= 2:
        cv = cross_validate(used, calibrate, calibration, progress=progress)
    unc_map = None
    advice = None
    params = None
    if calibration.covariance is not None:
        params = {
            "camera_lens": calibration.camera_lens.to_dict(),
            "projector_lens": calibration.projector_lens.to_dict(),
            "covariance": calibration.covariance.to_dict(),
        }
        box = board_volume(calibration, used)
        unc_map = RigUncertainty(calibration).volume_map(*box)
        if board is not None and (advise or (cv is not None and cv.weakly_constrained)):
            try:
                advice = advise_poses(calibration, board, box=box, rng=rng)
            except InputError as exc:
                notes.append(f"no pose advice: {exc}")
    else:
        notes.append("no uncertainty: the joint refinement did not run")
    return TrustReport(check, cv, unc_map, advice, tuple(notes), params)
