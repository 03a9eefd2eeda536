"""Several cameras sharing one projector (e.g. four cameras around one DLP), in one frame.

Each camera is first calibrated with the projector as a pair
(:func:`~lightscan.calibrate.projector.calibrate_projector_camera`); the pairs give every
camera's pose relative to the projector and the board pose of every view. A joint
bundle adjustment then refines everything at once, in the projector's frame: the
intrinsics of every camera and of the projector, each ``cam_i_from_proj`` and the board
pose of each view (shared by every camera that saw it), with the reprojection errors of
every camera and of the projector (through each camera's decoded corners). The result
is expressed with camera 0's frame as the world frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lightscan._core.errors import CalibrationError, InputError, ShapeError
from lightscan._core.types import ImageSize
from lightscan.calibrate.camera import DEFAULT_OUTLIER_FACTOR, LensModel, _rms
from lightscan.calibrate.projector import (
    JointObservation,
    ProjectorView,
    StereoCalibration,
    ViewErrors,
    calibrate_projector_camera,
    joint_refine,
)
from lightscan.calibrate.rig_file import RigCalibration
from lightscan.geometry.pose import Pose
from lightscan.geometry.rig_model import RigModel

__all__ = ["MultiCameraCalibration", "MultiView", "calibrate_multi_camera"]


@dataclass(frozen=True, eq=False)
class MultiView:
    """One board pose seen by several cameras.

    Parameters
    ----------
    name : str
    object_points : (N, 3) array_like
        Board coordinates (mm).
    image_points : sequence of (N, 2) array or None
        Per camera, the pixels of the points (NaN where not found), or ``None`` when the
        camera did not find the board.
    projector_points : sequence of (N, 2) array or None
        Per camera, the projector coordinates read through that camera (NaN where not decoded).
    """

    name: str
    object_points: np.ndarray
    image_points: tuple[np.ndarray | None, ...]
    projector_points: tuple[np.ndarray | None, ...]

    def __post_init__(self) -> None:
        obj = np.asarray(self.object_points, dtype=np.float64)
        if obj.ndim != 2 or obj.shape[1] != 3:
            raise ShapeError(f"MultiView.object_points: expected shape (N, 3), got {obj.shape}")
        object.__setattr__(self, "object_points", obj)
        imgs = tuple(None if p is None else np.asarray(p, dtype=np.float64) for p in self.image_points)
        projs = tuple(None if p is None else np.asarray(p, dtype=np.float64) for p in self.projector_points)
        if len(imgs) != len(projs):
            raise InputError(
                f"MultiView {self.name!r}: expected one projector-point array per camera, got {len(projs)} for {len(imgs)}"
            )
        for arr in (*imgs, *projs):
            if arr is not None and arr.shape != (obj.shape[0], 2):
                raise ShapeError(f"MultiView {self.name!r}: expected point arrays ({obj.shape[0]}, 2), got {arr.shape}")
        object.__setattr__(self, "image_points", imgs)
        object.__setattr__(self, "projector_points", projs)

    @property
    def n_cameras(self) -> int:
        return len(self.image_points)


@dataclass(frozen=True, eq=False)
class MultiCameraCalibration:
    """Every camera and the projector in one frame (camera 0's).

    Attributes
    ----------
    rig : RigModel
    camera_rms_px : tuple of float
        RMS reprojection error of each camera after the joint refinement.
    projector_rms_px : float
        RMS in the projector over the corners decoded through every camera.
    stereo_rms_px : float
        RMS over all points of all devices.
    camera_view_errors : tuple of tuple of ViewErrors
        Per camera, the errors of each view it took part in.
    pairs : tuple of StereoCalibration
        The per-camera pair calibrations the refinement started from.
    rejected : dict of str to str
        Views (``"camera i / view"``) left out, with the reason.
    camera_points, camera_residuals_px : tuple of tuple of (N, 2) ndarray
        Per camera and used view: measured points and residuals.
    projector_points, projector_residuals_px : tuple of tuple of (N, 2) ndarray
        Per camera and used view: projector points decoded through that camera and their residuals.
    camera_parameter_std : tuple of dict
        Per camera, the standard deviations of its refined intrinsics (px; distortion unitless),
        from the joint fit's Jacobian scaled by its residuals.
    projector_parameter_std : dict
        The same for the projector.
    camera_pose_std : tuple of (6,) ndarray
        Per camera, the std of ``cam_i_from_proj`` (rotation vector, rad; translation, mm).
    """

    rig: RigModel
    camera_rms_px: tuple[float, ...]
    projector_rms_px: float
    stereo_rms_px: float
    camera_view_errors: tuple[tuple[ViewErrors, ...], ...]
    pairs: tuple[StereoCalibration, ...]
    rejected: dict[str, str] = field(default_factory=dict)
    camera_points: tuple[tuple[np.ndarray, ...], ...] = ()
    camera_residuals_px: tuple[tuple[np.ndarray, ...], ...] = ()
    projector_points: tuple[tuple[np.ndarray, ...], ...] = ()
    projector_residuals_px: tuple[tuple[np.ndarray, ...], ...] = ()
    camera_parameter_std: tuple[dict[str, float], ...] = ()
    projector_parameter_std: dict[str, float] = field(default_factory=dict)
    camera_pose_std: tuple[np.ndarray, ...] = ()

    def to_rig_calibration(self, source: str = "") -> RigCalibration:
        return RigCalibration(self.rig, self.camera_rms_px, self.projector_rms_px, self.stereo_rms_px, source)

    def to_dict(self) -> dict[str, Any]:
        return {
            "rig": self.rig.to_dict(),
            "camera_rms_px": list(self.camera_rms_px),
            "projector_rms_px": self.projector_rms_px,
            "stereo_rms_px": self.stereo_rms_px,
            "camera_views": [[e.to_dict() for e in errs] for errs in self.camera_view_errors],
            "rejected": dict(self.rejected),
            "camera_parameter_std": [dict(s) for s in self.camera_parameter_std],
            "projector_parameter_std": dict(self.projector_parameter_std),
            "camera_pose_std": [{"rvec_rad": s[:3].tolist(), "t_mm": s[3:].tolist()} for s in self.camera_pose_std],
        }


def calibrate_multi_camera(
    views: Sequence[MultiView],
    camera_sizes: Sequence[ImageSize],
    projector_size: ImageSize,
    *,
    camera_lens: LensModel | None = None,
    projector_lens: LensModel | None = None,
    min_views: int = 3,
    outlier_factor: float | None = DEFAULT_OUTLIER_FACTOR,
) -> MultiCameraCalibration:
    """Calibrate several cameras and one projector into one frame.

    Parameters
    ----------
    views : sequence of MultiView
        Board poses; each camera needs ``min_views`` views in which it found the board.
    camera_sizes : sequence of ImageSize
        One per camera.
    projector_size : ImageSize
    camera_lens, projector_lens : LensModel, optional
    min_views : int
    outlier_factor : float or None
        As for :func:`~lightscan.calibrate.projector.calibrate_projector_camera` (per pair).

    Returns
    -------
    MultiCameraCalibration
        World frame: camera 0.

    Raises
    ------
    CalibrationError
        A camera has too few usable views.
    InputError
        Inconsistent camera counts.
    """
    views = list(views)
    sizes = list(camera_sizes)
    n_cam = len(sizes)
    if n_cam < 1:
        raise InputError("camera_sizes: expected at least one camera, got none")
    for v in views:
        if not isinstance(v, MultiView):
            raise InputError(f"views: expected MultiView items, got {type(v).__name__}")
        if v.n_cameras != n_cam:
            raise InputError(f"views: view {v.name!r} has data for {v.n_cameras} cameras, expected {n_cam}")
    cam_lens = LensModel() if camera_lens is None else camera_lens
    proj_lens = LensModel() if projector_lens is None else projector_lens
    rejected: dict[str, str] = {}
    pairs = []
    for i in range(n_cam):
        pviews = [
            ProjectorView(
                v.name,
                v.object_points,
                v.image_points[i],  # type: ignore[arg-type]
                _or_nan(v.projector_points[i], len(v.object_points)),
            )
            for v in views
            if v.image_points[i] is not None
        ]
        for v in views:
            if v.image_points[i] is None:
                rejected[f"camera {i} / {v.name}"] = "board not found"
        try:
            pair = calibrate_projector_camera(
                pviews,
                sizes[i],
                projector_size,
                camera_lens=cam_lens,
                projector_lens=proj_lens,
                min_views=min_views,
                outlier_factor=outlier_factor,
                joint=False,
            )
        except CalibrationError as exc:
            raise CalibrationError(f"camera {i}: {exc}") from None
        rejected.update({f"camera {i} / {k}": r for k, r in pair.rejected.items()})
        pairs.append(pair)

    # board poses in the projector frame, from the first pair that used each view
    names = [v.name for v in views]
    proj_from_board: dict[str, Pose] = {}
    for pair in pairs:
        for e, cam_from_board in zip(pair.views, pair.cam_from_board, strict=True):
            proj_from_board.setdefault(e.name, pair.proj_from_cam @ cam_from_board)
    used_names = [n for n in names if n in proj_from_board]
    view_index = {n: k for k, n in enumerate(used_names)}
    by_name = {v.name: v for v in views}
    obs = []
    obs_keys: list[tuple[int, str, str]] = []  # (camera, view name, "camera" | "projector")
    for i, pair in enumerate(pairs):
        for e in pair.views:
            v = by_name[e.name]
            img = v.image_points[i]
            prj = v.projector_points[i]
            assert img is not None
            ok_c = np.all(np.isfinite(img), axis=1)
            obs.append(JointObservation(1 + i, view_index[e.name], v.object_points[ok_c], img[ok_c]))
            obs_keys.append((i, e.name, "camera"))
            if prj is not None:
                ok_p = ok_c & np.all(np.isfinite(prj), axis=1)
                obs.append(JointObservation(0, view_index[e.name], v.object_points[ok_p], prj[ok_p]))
                obs_keys.append((i, e.name, "projector"))
    # projector intrinsics from the pair with the most views
    best = max(range(n_cam), key=lambda i: len(pairs[i].views))
    res = joint_refine(
        [pairs[best].projector, *[p.camera for p in pairs]],
        [proj_lens, *([cam_lens] * n_cam)],
        [Pose.identity(), *[p.proj_from_cam.inverse() for p in pairs]],
        [proj_from_board[n] for n in used_names],
        obs,
    )
    projector = res.models[0]
    cameras = res.models[1:]
    cams_from_proj = res.sensors_from_proj[1:]
    cam0_from_proj = cams_from_proj[0]
    proj_from_world = cam0_from_proj.inverse()
    cams_from_world = tuple(c @ proj_from_world for c in cams_from_proj)
    rig = RigModel(projector, tuple(cameras), proj_from_world, cams_from_world)

    cam_pts: list[list[np.ndarray]] = [[] for _ in range(n_cam)]
    cam_res: list[list[np.ndarray]] = [[] for _ in range(n_cam)]
    prj_pts: list[list[np.ndarray]] = [[] for _ in range(n_cam)]
    prj_res: list[list[np.ndarray]] = [[] for _ in range(n_cam)]
    per_view: list[dict[str, dict[str, np.ndarray]]] = [{} for _ in range(n_cam)]
    for ob, key, r in zip(obs, obs_keys, res.residuals_px, strict=True):
        i, name, kind = key
        per_view[i].setdefault(name, {})[kind] = r
        if kind == "camera":
            cam_pts[i].append(ob.image_points)
            cam_res[i].append(r)
        else:
            prj_pts[i].append(ob.image_points)
            prj_res[i].append(r)
    view_errors = []
    for i in range(n_cam):
        errs = []
        for name, d in per_view[i].items():
            rc = d.get("camera", np.zeros((0, 2)))
            rp = d.get("projector", np.zeros((0, 2)))
            errs.append(ViewErrors(name, _rms(rc), _rms(rp), len(rc), len(rp)))
        view_errors.append(tuple(errs))
    all_proj = np.concatenate([r for rs in prj_res for r in rs]) if any(prj_res) else np.zeros((0, 2))
    return MultiCameraCalibration(
        rig=rig,
        camera_rms_px=tuple(_rms(np.concatenate(rs)) for rs in cam_res),
        projector_rms_px=_rms(all_proj),
        stereo_rms_px=res.cost_rms_px,
        camera_view_errors=tuple(view_errors),
        pairs=tuple(pairs),
        rejected=rejected,
        camera_points=tuple(tuple(x) for x in cam_pts),
        camera_residuals_px=tuple(tuple(x) for x in cam_res),
        projector_points=tuple(tuple(x) for x in prj_pts),
        projector_residuals_px=tuple(tuple(x) for x in prj_res),
        camera_parameter_std=tuple(dict(s) for s in res.parameter_std[1:]),
        projector_parameter_std=dict(res.parameter_std[0]),
        camera_pose_std=tuple(np.asarray(s, dtype=np.float64) for s in res.pose_std[1:]),
    )


def _or_nan(points: np.ndarray | None, n: int) -> np.ndarray:
    """``points``, or ``n`` NaN rows where a device did not see the view."""
    return np.full((n, 2), np.nan) if points is None else points
