"""Projector calibration as an inverse camera, and the joint refinement of camera and projector.

The projector cannot see the board, but the codes it projects tell, for every camera
pixel, which projector pixel lights it (a :class:`~lightscan.decode.Correspondence`).
The projector coordinates of a board corner are read from those maps at the corner's
sub-pixel camera position (:func:`projector_corners`); the projector is then
calibrated like a camera from those points (Zhang's method), the camera-projector
pose found with ``cv2.stereoCalibrate``, and finally everything is refined together
(:func:`calibrate_projector_camera`): a bundle adjustment with
``scipy.optimize.least_squares`` over the intrinsics and distortion of both devices,
their relative pose and the pose of the board in every view, minimizing the
reprojection errors in the camera and in the projector at once.

Reading the projector coordinates at a corner
---------------------------------------------
``method="local_polynomial"`` (default): in a window of ``(2 r + 1)²`` camera pixels
around the corner, ``u_p(u_c, v_c)`` and ``v_p(u_c, v_c)`` are each fitted by a
polynomial of low degree (default 2) in the camera offsets from the corner, by
weighted least squares over the valid decoded pixels only (weights: the decoded
contrast, because phase noise falls with it), with two rounds of rejecting pixels off
by more than 3.5 robust standard deviations (decoding errors, blur at the print's
edges). The value of the fit at the corner is the projector coordinate. A plane maps
to the projector by a homography and the lens distortions are smooth, so a quadratic
is an excellent local model, and fitting over hundreds of pixels averages the
decoding noise and the quantization of codes such as the Gray code.

``method="local_homography"`` fits a homography from the window's camera pixels to
their projector coordinates instead (Moreno & Taubin, 2012). **Note:** that method
may be covered by US patent 10,008,007 B2; it is offered for comparison only and is
not the default.

The joint refinement
--------------------
Device poses are parametrized relative to the projector: each board pose is
``proj_from_board`` and each camera has ``cam_from_proj`` (the stereo pose), so that
several cameras sharing one projector (:mod:`lightscan.calibrate.multi`) use the same
machinery. Residuals are in pixels of the device they are measured in; camera and
projector residuals have unit weight unless ``projector_weight`` says otherwise.
Parameter standard deviations come from the Jacobian at the solution,
``sqrt(diag((JᵀJ)⁻¹) · SSE / (m - n))``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import cv2
import numpy as np
from scipy.optimize import least_squares

from lightscan._core.correspondence import Correspondence
from lightscan._core.errors import CalibrationError, InputError, ShapeError
from lightscan._core.types import ImageSize
from lightscan._core.validation import check_choice, check_positive
from lightscan.calibrate.camera import (
    DEFAULT_OUTLIER_FACTOR,
    MIN_POINTS_PER_VIEW,
    OUTLIER_FLOOR_PX,
    BoardView,
    CameraCalibration,
    LensModel,
    _check_enough,
    _rms,
    calibrate_camera,
)
from lightscan.calibrate.rig_file import RigCalibration
from lightscan.geometry.camera import CameraModel
from lightscan.geometry.pose import Pose
from lightscan.geometry.rig_model import RigModel

__all__ = [
    "CORNER_METHODS",
    "DEFAULT_WINDOW_PX",
    "JointObservation",
    "JointResult",
    "POSE_PARAMETER_NAMES",
    "ParameterCovariance",
    "ProjectorCorners",
    "ProjectorView",
    "StereoCalibration",
    "ViewErrors",
    "calibrate_projector_camera",
    "joint_parameter_names",
    "joint_refine",
    "projector_corners",
]

CORNER_METHODS = ("local_polynomial", "local_homography")
PIXEL_WEIGHTS = ("contrast", "inverse_variance")
#: Default half width of the window around a corner (camera px).
DEFAULT_WINDOW_PX = 12
#: Fewest valid decoded pixels a window needs, as a fraction of its pixels.
MIN_VALID_FRACTION = 0.3
#: Pixels farther than this many robust standard deviations from the fit are rejected.
REJECT_SIGMAS = 3.5
_REJECT_ROUNDS = 2


# ---------------------------------------------------------------------------------------------------------------------
# projector coordinates of board corners
# ---------------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class ProjectorCorners:
    """Projector coordinates read at board corners.

    Attributes
    ----------
    points : (N, 2) float64
        Projector pixel ``(u_p, v_p)`` of each corner; NaN where it could not be read.
    valid : (N,) bool
    n_pixels : (N,) int64
        Decoded pixels used by each fit (after rejection).
    fit_rms_px : (N, 2) float64
        RMS residual of the fit of ``u_p`` and ``v_p`` (projector px), NaN where invalid.
    """

    points: np.ndarray
    valid: np.ndarray
    n_pixels: np.ndarray
    fit_rms_px: np.ndarray


def _pixel_weight_map(corr: Correspondence, kind: str) -> np.ndarray | None:
    """Per-pixel fit weights: the contrast, or the inverse variance of the decoded coordinate."""
    if kind == "inverse_variance":
        if corr.uncertainty_px is not None:
            sigma = np.asarray(corr.uncertainty_px, dtype=np.float64)
            with np.errstate(divide="ignore", invalid="ignore"):
                return np.where(np.isfinite(sigma) & (sigma > 0), 1.0 / np.maximum(sigma, 1e-6) ** 2, 0.0)
        if corr.contrast is not None:
            return np.asarray(corr.contrast, dtype=np.float64) ** 2
        return None
    return None if corr.contrast is None else np.asarray(corr.contrast, dtype=np.float64)


def _design(du: np.ndarray, dv: np.ndarray, degree: int) -> np.ndarray:
    cols = [du**i * dv**j for total in range(degree + 1) for j in range(total + 1) for i in (total - j,)]
    return np.stack(cols, axis=1)


def _robust_fit(a: np.ndarray, y: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted least squares with rejection; returns (coefficients, inlier mask)."""
    keep = np.ones(len(y), dtype=bool)
    coef = np.zeros(a.shape[1])
    for round_ in range(_REJECT_ROUNDS + 1):
        sw = np.sqrt(w[keep])
        coef, *_ = np.linalg.lstsq(a[keep] * sw[:, None], y[keep] * sw, rcond=None)
        if round_ == _REJECT_ROUNDS:
            break
        res = y - a @ coef
        mad = np.median(np.abs(res[keep] - np.median(res[keep])))
        sigma = max(1.4826 * mad, 1e-3)
        new_keep = np.abs(res) <= REJECT_SIGMAS * sigma
        if new_keep.sum() < a.shape[1] * 3 or np.array_equal(new_keep, keep):
            break
        keep = new_keep
    return coef, keep


def projector_corners(
    corr: Correspondence,
    image_points: np.ndarray,
    *,
    method: Literal["local_polynomial", "local_homography"] = "local_polynomial",
    window_px: int = DEFAULT_WINDOW_PX,
    degree: int = 2,
    min_valid_fraction: float = MIN_VALID_FRACTION,
    pixel_weights: Literal["contrast", "inverse_variance"] = "contrast",
    exclude: np.ndarray | None = None,
) -> ProjectorCorners:
    """Projector coordinates of board corners from decoded projector-coordinate maps.

    Parameters
    ----------
    corr : Correspondence
        Decoded maps with both ``u_proj`` and ``v_proj``.
    image_points : (N, 2) array_like
        Sub-pixel corner positions in the camera image (px).
    method : {"local_polynomial", "local_homography"}
        See the module notes; ``"local_homography"`` may be patented (US 10,008,007 B2).
    window_px : int
        Half width ``r`` of the square window (camera px).
    degree : int
        Polynomial degree (1..3) for ``"local_polynomial"``.
    min_valid_fraction : float
        A corner whose window has fewer valid pixels than this fraction is not read.
    pixel_weights : {"contrast", "inverse_variance"}
        Weight of each decoded pixel in the polynomial fit: its contrast, or the inverse
        variance of its decoded coordinate (``1 / uncertainty_px²``, or the squared contrast
        when the correspondence has no uncertainty).
    exclude : (H, W) bool array, optional
        Pixels never used in the fits (e.g. the dark print of a circle and its edge).

    Returns
    -------
    ProjectorCorners

    Raises
    ------
    InputError
        The correspondence lacks ``u_proj`` or ``v_proj``, or bad parameters.
    ShapeError
        ``image_points`` is not ``(N, 2)``.
    """
    check_choice(method, CORNER_METHODS, "method")
    check_choice(pixel_weights, PIXEL_WEIGHTS, "pixel_weights")
    if not isinstance(corr, Correspondence):
        raise InputError(f"corr: expected a Correspondence, got {type(corr).__name__}")
    if corr.u_proj is None or corr.v_proj is None:
        raise InputError(f"corr: projector calibration needs both u_proj and v_proj, got axes {corr.axes!r}")
    if isinstance(window_px, bool) or not isinstance(window_px, (int, np.integer)) or window_px < 2:
        raise InputError(f"window_px: expected an integer >= 2 (px), got {window_px!r}")
    if isinstance(degree, bool) or not isinstance(degree, (int, np.integer)) or not 1 <= degree <= 3:
        raise InputError(f"degree: expected 1, 2 or 3, got {degree!r}")
    pts = np.asarray(image_points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ShapeError(f"image_points: expected shape (N, 2), got {pts.shape}")
    h, w = corr.shape
    u_map, v_map = corr.u_proj, corr.v_proj
    ok_map = corr.valid & np.isfinite(u_map) & np.isfinite(v_map)
    if exclude is not None:
        excl = np.asarray(exclude)
        if excl.shape != corr.shape or excl.dtype != np.bool_:
            raise ShapeError(f"exclude: expected a {corr.shape} bool array, got {excl.shape} {excl.dtype}")
        ok_map = ok_map & ~excl
    weight_map = _pixel_weight_map(corr, pixel_weights)
    r = int(window_px)
    n = len(pts)
    out = np.full((n, 2), np.nan)
    n_pix = np.zeros(n, dtype=np.int64)
    fit_rms = np.full((n, 2), np.nan)
    min_pixels = max(int(np.ceil(min_valid_fraction * (2 * r + 1) ** 2)), 12)
    for i, (uc, vc) in enumerate(pts):
        if not (np.isfinite(uc) and np.isfinite(vc)):
            continue
        c0, r0 = round(uc), round(vc)
        c_lo, c_hi = max(c0 - r, 0), min(c0 + r + 1, w)
        r_lo, r_hi = max(r0 - r, 0), min(r0 + r + 1, h)
        if c_hi - c_lo < r + 1 or r_hi - r_lo < r + 1:
            continue
        ok = ok_map[r_lo:r_hi, c_lo:c_hi]
        if ok.sum() < min_pixels:
            continue
        rows, cols = np.nonzero(ok)
        rows = rows + r_lo
        cols = cols + c_lo
        du = cols - uc
        dv = rows - vc
        up = u_map[rows, cols]
        vp = v_map[rows, cols]
        if method == "local_homography":
            src = np.stack([du, dv], axis=1).astype(np.float64)
            dst = np.stack([up, vp], axis=1).astype(np.float64)
            hmat, mask = cv2.findHomography(src, dst, cv2.RANSAC, 1.0)
            if hmat is None:
                continue
            p = hmat @ np.array([0.0, 0.0, 1.0])
            out[i] = p[:2] / p[2]
            inl = mask.reshape(-1).astype(bool)
            n_pix[i] = int(inl.sum())
            mapped = cv2.perspectiveTransform(src[inl].reshape(-1, 1, 2), hmat).reshape(-1, 2)
            fit_rms[i] = np.sqrt(np.mean((mapped - dst[inl]) ** 2, axis=0))
            continue
        wts = np.ones(len(rows)) if weight_map is None else np.maximum(weight_map[rows, cols], 1e-6)
        scale = float(r)
        a = _design(du / scale, dv / scale, int(degree))
        cu, ku = _robust_fit(a, up, wts)
        cv_, kv = _robust_fit(a, vp, wts)
        keep = ku & kv
        if keep.sum() < min_pixels:
            continue
        out[i] = (cu[0], cv_[0])
        n_pix[i] = int(keep.sum())
        fit_rms[i] = (
            np.sqrt(np.mean((up[keep] - a[keep] @ cu) ** 2)),
            np.sqrt(np.mean((vp[keep] - a[keep] @ cv_) ** 2)),
        )
    valid = np.all(np.isfinite(out), axis=1)
    return ProjectorCorners(out, valid, n_pix, fit_rms)


# ---------------------------------------------------------------------------------------------------------------------
# joint refinement (bundle adjustment)
# ---------------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class JointObservation:
    """Board points seen by one device in one view, for :func:`joint_refine`.

    ``device`` 0 is the projector, ``1 + i`` camera ``i``.
    """

    device: int
    view: int
    object_points: np.ndarray
    image_points: np.ndarray


@dataclass(frozen=True, eq=False)
class JointResult:
    """The outcome of :func:`joint_refine`.

    Attributes
    ----------
    models : tuple of CameraModel
        Projector first, then each camera.
    sensors_from_proj : tuple of Pose
        Identity for the projector, ``cam_from_proj`` for each camera.
    proj_from_board : tuple of Pose
        One per view.
    residuals_px : tuple of (N, 2) ndarray
        Measured minus reprojected, per observation (device px).
    parameter_std : tuple of dict
        Standard deviation of each estimated intrinsic, per device.
    pose_std : tuple of (6,) ndarray
        Standard deviation of ``(rvec (rad), t (mm))`` of each ``cam_from_proj`` (zeros for the projector).
    cost_rms_px : float
        RMS over every point of every device (px).
    n_iterations : int
    covariance : (P, P) ndarray or None
        Covariance of every estimated parameter at the solution, ``(JᵀJ)⁺ · SSE / (m - n)``,
        in the order of ``parameter_names`` (units: px, mm, rad, unitless distortion).
    parameter_names : tuple of str
        Name of each parameter of the bundle adjustment: ``"<device>.<intrinsic>"``
        (``device`` is ``projector`` or ``camera<i>``), ``"camera<i>.cam_from_proj.<rx|ry|rz|tx|ty|tz>"``
        and ``"view<k>.proj_from_board.<rx|...|tz>"``.
    sigma2_px2 : float
        Residual variance per coordinate, ``SSE / (m - n)`` (px²).
    parameters : (P,) ndarray or None
        The parameter vector at the solution, in the order of ``parameter_names``.
    """

    models: tuple[CameraModel, ...]
    sensors_from_proj: tuple[Pose, ...]
    proj_from_board: tuple[Pose, ...]
    residuals_px: tuple[np.ndarray, ...]
    parameter_std: tuple[dict[str, float], ...]
    pose_std: tuple[np.ndarray, ...]
    cost_rms_px: float
    n_iterations: int
    covariance: np.ndarray | None = None
    parameter_names: tuple[str, ...] = ()
    sigma2_px2: float = float("nan")
    parameters: np.ndarray | None = None


#: Names of the six pose parameters of the bundle adjustment (rotation vector in rad, translation in mm).
POSE_PARAMETER_NAMES = ("rx", "ry", "rz", "tx", "ty", "tz")


def _device_name(device: int) -> str:
    return "projector" if device == 0 else f"camera{device - 1}"


def joint_parameter_names(lens_models: Sequence[LensModel], n_views: int) -> tuple[str, ...]:
    """Names of the parameters of :func:`joint_refine` in its order (see :attr:`JointResult.parameter_names`)."""
    names = [f"{_device_name(d)}.{p}" for d, lm in enumerate(lens_models) for p in lm.parameter_names()]
    names += [f"{_device_name(d)}.cam_from_proj.{p}" for d in range(1, len(lens_models)) for p in POSE_PARAMETER_NAMES]
    names += [f"view{k}.proj_from_board.{p}" for k in range(n_views) for p in POSE_PARAMETER_NAMES]
    return tuple(names)


def _pose_vec(p: Pose) -> np.ndarray:
    return np.concatenate([p.rvec, p.translation_mm])


def _project(obj: np.ndarray, rvec: np.ndarray, tvec: np.ndarray, k: np.ndarray, d: np.ndarray) -> np.ndarray:
    out, _ = cv2.projectPoints(obj, rvec, tvec, k, d)
    return out.reshape(-1, 2)


def _compose(r1: np.ndarray, t1: np.ndarray, r2: np.ndarray, t2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """rvec/tvec of ``a_from_b @ b_from_c`` given ``(r1, t1) = a_from_b`` and ``(r2, t2) = b_from_c``."""
    rv, tv, *_ = cv2.composeRT(r2, t2, r1, t1)
    return rv.reshape(3), tv.reshape(3)


def joint_refine(
    models: Sequence[CameraModel],
    lens_models: Sequence[LensModel],
    sensors_from_proj: Sequence[Pose],
    proj_from_board: Sequence[Pose],
    observations: Sequence[JointObservation],
    *,
    weights: Sequence[float] | None = None,
    max_evaluations: int = 200,
) -> JointResult:
    """Bundle adjustment of intrinsics, distortions, device poses and board poses.

    Parameters
    ----------
    models : sequence of CameraModel
        Initial intrinsics: projector first, then the cameras.
    lens_models : sequence of LensModel
        Which intrinsics of each device are estimated.
    sensors_from_proj : sequence of Pose
        Initial ``cam_from_proj`` of each device (the projector's entry must be the identity; it is not estimated).
    proj_from_board : sequence of Pose
        Initial board pose of each view.
    observations : sequence of JointObservation
    weights : sequence of float, optional
        Residual weight of each device (default 1 for all).
    max_evaluations : int
        Budget of Jacobian evaluations (``least_squares(max_nfev=...)``).

    Returns
    -------
    JointResult

    Raises
    ------
    InputError
        Inconsistent lengths or indices.
    CalibrationError
        The optimizer failed.
    """
    models = list(models)
    lens_models = list(lens_models)
    sensors_from_proj = list(sensors_from_proj)
    proj_from_board = list(proj_from_board)
    n_dev = len(models)
    if len(lens_models) != n_dev or len(sensors_from_proj) != n_dev:
        raise InputError(
            f"joint_refine: expected one lens model and one pose per device ({n_dev}), "
            f"got {len(lens_models)} and {len(sensors_from_proj)}"
        )
    w_dev = np.ones(n_dev) if weights is None else np.asarray(weights, dtype=np.float64)
    if w_dev.shape != (n_dev,) or np.any(w_dev <= 0):
        raise InputError(f"weights: expected {n_dev} positive numbers, got {weights!r}")
    n_views = len(proj_from_board)
    for ob in observations:
        if not (0 <= ob.device < n_dev and 0 <= ob.view < n_views):
            raise InputError(f"observation: device {ob.device} / view {ob.view} out of range ({n_dev}, {n_views})")

    # parameter layout: [intrinsics of each device][pose of each camera (6)][pose of each view (6)]
    intr_slices, start = [], 0
    for lm in lens_models:
        intr_slices.append(slice(start, start + lm.n_intrinsics))
        start += lm.n_intrinsics
    pose_slices: list[slice | None] = [None]
    for _ in range(1, n_dev):
        pose_slices.append(slice(start, start + 6))
        start += 6
    view_slices = []
    for _ in range(n_views):
        view_slices.append(slice(start, start + 6))
        start += 6
    x0 = np.zeros(start)
    for dev in range(n_dev):
        x0[intr_slices[dev]] = lens_models[dev].pack(models[dev])
        if pose_slices[dev] is not None:
            x0[pose_slices[dev]] = _pose_vec(sensors_from_proj[dev])
    for k in range(n_views):
        x0[view_slices[k]] = _pose_vec(proj_from_board[k])

    obs = [(ob, np.ascontiguousarray(ob.object_points, dtype=np.float64).reshape(-1, 1, 3)) for ob in observations]
    sizes = [len(ob.image_points) for ob in observations]
    offsets = np.concatenate([[0], np.cumsum(sizes)]) * 2
    m = int(offsets[-1])

    def unpack(x: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        return [lens_models[d].unpack(x[intr_slices[d]], models[d]) for d in range(n_dev)]

    def residuals(x: np.ndarray) -> np.ndarray:
        intr = unpack(x)
        out = np.empty(m)
        for i, (ob, obj) in enumerate(obs):
            vr, vt = x[view_slices[ob.view]][:3], x[view_slices[ob.view]][3:]
            ps = pose_slices[ob.device]
            if ps is not None:
                rv, tv = _compose(x[ps][:3], x[ps][3:], vr, vt)
            else:
                rv, tv = vr, vt
            k, d = intr[ob.device]
            pred = _project(obj, rv, tv, k, d)
            out[offsets[i] : offsets[i + 1]] = (w_dev[ob.device] * (ob.image_points - pred)).reshape(-1)
        return out

    def jacobian(x: np.ndarray) -> np.ndarray:
        intr = unpack(x)
        jac = np.zeros((m, start))
        for i, (ob, obj) in enumerate(obs):
            rows = slice(int(offsets[i]), int(offsets[i + 1]))
            vs = view_slices[ob.view]
            vr, vt = x[vs][:3].reshape(3, 1), x[vs][3:].reshape(3, 1)
            ps = pose_slices[ob.device]
            k, d = intr[ob.device]
            if ps is not None:
                sr, st = x[ps][:3].reshape(3, 1), x[ps][3:].reshape(3, 1)
                rv, tv, dr3dr1, dr3dt1, dr3dr2, dr3dt2, dt3dr1, dt3dt1, dt3dr2, dt3dt2 = cv2.composeRT(vr, vt, sr, st)
            else:
                rv, tv = vr, vt
            _, jp = cv2.projectPoints(obj, rv, tv, k, d)
            jp = -w_dev[ob.device] * jp  # residual = measured - predicted
            d_r, d_t = jp[:, 0:3], jp[:, 3:6]
            if ps is not None:
                jac[rows, vs] = np.hstack([d_r @ dr3dr1 + d_t @ dt3dr1, d_r @ dr3dt1 + d_t @ dt3dt1])
                jac[rows, ps] = np.hstack([d_r @ dr3dr2 + d_t @ dt3dr2, d_r @ dr3dt2 + d_t @ dt3dt2])
            else:
                jac[rows, vs] = np.hstack([d_r, d_t])
            lm = lens_models[ob.device]
            cols = []
            if lm.fix_aspect_ratio:
                ratio = models[ob.device].fy / models[ob.device].fx
                cols.append(jp[:, 6] + ratio * jp[:, 7])
            else:
                cols += [jp[:, 6], jp[:, 7]]
            if not lm.fix_principal_point:
                cols += [jp[:, 8], jp[:, 9]]
            cols += [jp[:, 10 + j] for j in (0, 1, 4)[: lm.radial_terms]]
            if lm.tangential:
                cols += [jp[:, 12], jp[:, 13]]
            if cols:
                jac[rows, intr_slices[ob.device]] = np.stack(cols, axis=1)
        return jac

    try:
        sol = least_squares(
            residuals,
            x0,
            jac=jacobian,
            method="lm",
            x_scale="jac",
            xtol=1e-12,
            ftol=1e-12,
            gtol=1e-12,
            max_nfev=max_evaluations,
        )
    except (ValueError, np.linalg.LinAlgError, cv2.error) as exc:
        raise CalibrationError(f"joint refinement failed: {exc}") from None
    x = sol.x
    res = residuals(x)
    intr = unpack(x)
    new_models = tuple(CameraModel(models[d].size, intr[d][0], intr[d][1]) for d in range(n_dev))
    new_poses = tuple(
        Pose.identity() if pose_slices[d] is None else Pose.from_rvec_tvec(x[pose_slices[d]][:3], x[pose_slices[d]][3:])  # type: ignore[index]
        for d in range(n_dev)
    )
    boards = tuple(Pose.from_rvec_tvec(x[s][:3], x[s][3:]) for s in view_slices)
    per_obs = tuple(
        (res[offsets[i] : offsets[i + 1]].reshape(-1, 2) / w_dev[ob.device]) for i, (ob, _) in enumerate(obs)
    )
    # parameter uncertainty from the Jacobian at the solution
    jac = np.asarray(sol.jac)
    dof = max(m - start, 1)
    sigma2 = float(res @ res) / dof
    cov: np.ndarray | None
    try:
        cov = np.linalg.pinv(jac.T @ jac) * sigma2
        std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    except np.linalg.LinAlgError:
        cov = None
        std = np.full(start, np.nan)
    param_std = tuple(
        dict(zip(lens_models[d].parameter_names(), (float(s) for s in std[intr_slices[d]]), strict=True))
        for d in range(n_dev)
    )
    pose_std = tuple(np.zeros(6) if pose_slices[d] is None else std[pose_slices[d]] for d in range(n_dev))  # type: ignore[index]
    all_res = np.concatenate(per_obs) if per_obs else np.zeros((0, 2))
    return JointResult(
        new_models, new_poses, boards, per_obs, param_std, pose_std, _rms(all_res), int(sol.nfev),
        cov, joint_parameter_names(lens_models, n_views), sigma2, np.array(x),
    )  # fmt: skip


# ---------------------------------------------------------------------------------------------------------------------
# camera + projector
# ---------------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class ProjectorView:
    """One board pose seen by the camera, with the projector coordinates of its points.

    Parameters
    ----------
    name : str
    object_points : (N, 3) array_like
        Board coordinates (mm).
    image_points : (N, 2) array_like
        Camera pixels of the points.
    projector_points : (N, 2) array_like
        Projector pixels of the points, NaN where they could not be decoded.
    """

    name: str
    object_points: np.ndarray
    image_points: np.ndarray
    projector_points: np.ndarray

    def __post_init__(self) -> None:
        obj = np.asarray(self.object_points, dtype=np.float64)
        if obj.ndim != 2 or obj.shape[1] != 3:
            raise ShapeError(f"ProjectorView.object_points: expected shape (N, 3), got {obj.shape}")
        for name in ("image_points", "projector_points"):
            arr = np.asarray(getattr(self, name), dtype=np.float64)
            if arr.shape != (obj.shape[0], 2):
                raise ShapeError(f"ProjectorView.{name}: expected shape ({obj.shape[0]}, 2), got {arr.shape}")
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "object_points", obj)

    @property
    def projector_valid(self) -> np.ndarray:
        return np.all(np.isfinite(self.projector_points), axis=1) & np.all(np.isfinite(self.image_points), axis=1)


@dataclass(frozen=True)
class ViewErrors:
    """Reprojection errors of one view after the joint refinement (px)."""

    name: str
    camera_rms_px: float
    projector_rms_px: float
    n_camera_points: int
    n_projector_points: int

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "camera_rms_px": self.camera_rms_px,
            "projector_rms_px": self.projector_rms_px,
            "n_camera_points": self.n_camera_points,
            "n_projector_points": self.n_projector_points,
        }


@dataclass(frozen=True, eq=False)
class ParameterCovariance:
    """The covariance of a camera-projector calibration's rig parameters, from the joint bundle adjustment.

    The board poses are marginalized out (this is the block of the full covariance that
    belongs to the rig parameters), so the matrix describes what every later measurement
    with this calibration shares.

    Attributes
    ----------
    names : tuple of str
        Parameter names in order: the projector's intrinsics (``projector.fx`` ...), the
        camera's (``camera0.fx`` ...), then ``camera0.cam_from_proj.rx .. tz`` (rad, mm).
    values : (P,) ndarray
        The parameter values at the solution, in the same order.
    matrix : (P, P) ndarray
        Covariance (units of the parameters squared), scaled by ``sigma2_px2``.
    sigma2_px2 : float
        Residual variance per image coordinate at the solution (px²).
    n_residuals : int
        Image coordinates in the adjustment (twice the number of observed points).
    n_parameters : int
        Parameters of the adjustment, board poses included.
    """

    names: tuple[str, ...]
    values: np.ndarray
    matrix: np.ndarray
    sigma2_px2: float
    n_residuals: int
    n_parameters: int

    def __post_init__(self) -> None:
        names = tuple(str(n) for n in self.names)
        vals = np.asarray(self.values, dtype=np.float64)
        mat = np.asarray(self.matrix, dtype=np.float64)
        p = len(names)
        if vals.shape != (p,):
            raise ShapeError(f"ParameterCovariance.values: expected shape ({p},), got {vals.shape}")
        if mat.shape != (p, p):
            raise ShapeError(f"ParameterCovariance.matrix: expected shape ({p}, {p}), got {mat.shape}")
        if not (np.isfinite(self.sigma2_px2) and self.sigma2_px2 >= 0):
            raise InputError(f"ParameterCovariance.sigma2_px2: expected a finite value >= 0, got {self.sigma2_px2!r}")
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "values", vals)
        object.__setattr__(self, "matrix", 0.5 * (mat + mat.T))

    @property
    def std(self) -> dict[str, float]:
        """Standard deviation of each parameter."""
        return dict(zip(self.names, np.sqrt(np.clip(np.diag(self.matrix), 0, None)).tolist(), strict=True))

    def to_dict(self) -> dict[str, Any]:
        return {
            "names": list(self.names),
            "values": self.values.tolist(),
            "matrix": self.matrix.tolist(),
            "sigma2_px2": self.sigma2_px2,
            "n_residuals": self.n_residuals,
            "n_parameters": self.n_parameters,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ParameterCovariance:
        try:
            return cls(
                tuple(data["names"]), np.asarray(data["values"]), np.asarray(data["matrix"]),
                float(data["sigma2_px2"]), int(data["n_residuals"]), int(data["n_parameters"]),
            )  # fmt: skip
        except KeyError as exc:
            raise InputError(f"ParameterCovariance: missing key {exc}") from None


def _rig_covariance(res: JointResult) -> ParameterCovariance | None:
    """The rig block (everything but the board poses) of a joint refinement's covariance."""
    if res.covariance is None:
        return None
    keep = [i for i, n in enumerate(res.parameter_names) if not n.startswith("view")]
    names = tuple(res.parameter_names[i] for i in keep)
    if res.parameters is None:
        return None
    vals = res.parameters[keep]
    m = int(sum(2 * len(r) for r in res.residuals_px))
    return ParameterCovariance(
        names, vals, res.covariance[np.ix_(keep, keep)], res.sigma2_px2, m, len(res.parameter_names)
    )


@dataclass(frozen=True, eq=False)
class StereoCalibration:
    """A calibrated camera-projector pair.

    Attributes
    ----------
    camera, projector : CameraModel
    proj_from_cam : Pose
    camera_rms_px, projector_rms_px : float
        RMS reprojection errors in the camera and in the projector after the joint refinement.
    stereo_rms_px : float
        RMS over the points of both devices after the joint refinement.
    initial_camera_rms_px, initial_projector_rms_px, initial_stereo_rms_px : float
        The same from the separate calibrations (``cv2.calibrateCamera`` each,
        ``cv2.stereoCalibrate`` with fixed intrinsics), before the joint refinement.
    views : tuple of ViewErrors
        The views used.
    cam_from_board : tuple of Pose
        Board pose in each used view.
    camera_points, camera_residuals_px, projector_points, projector_residuals_px : tuple of (N, 2) ndarray
        Measured points and residuals per used view (for reports).
    rejected : dict of str to str
        Views left out, with the reason.
    camera_lens, projector_lens : LensModel
    parameter_std : dict
        ``{"camera": {...}, "projector": {...}, "proj_from_cam": {"rvec_rad": [...], "t_mm": [...]}}``.
    joint : bool
        Whether the joint refinement ran.
    covariance : ParameterCovariance or None
        Covariance of the rig parameters from the joint refinement (``None`` without it).
    """

    camera: CameraModel
    projector: CameraModel
    proj_from_cam: Pose
    camera_rms_px: float
    projector_rms_px: float
    stereo_rms_px: float
    initial_camera_rms_px: float
    initial_projector_rms_px: float
    initial_stereo_rms_px: float
    views: tuple[ViewErrors, ...]
    cam_from_board: tuple[Pose, ...]
    camera_points: tuple[np.ndarray, ...]
    camera_residuals_px: tuple[np.ndarray, ...]
    projector_points: tuple[np.ndarray, ...]
    projector_residuals_px: tuple[np.ndarray, ...]
    rejected: dict[str, str] = field(default_factory=dict)
    camera_lens: LensModel = field(default_factory=LensModel)
    projector_lens: LensModel = field(default_factory=LensModel)
    parameter_std: dict[str, Any] = field(default_factory=dict)
    joint: bool = True
    covariance: ParameterCovariance | None = None

    @property
    def baseline_mm(self) -> float:
        """Distance between the camera and projector centres (mm)."""
        return float(np.linalg.norm(self.proj_from_cam.translation_mm))

    def rig_model(self) -> RigModel:
        """The rig: world frame = camera frame."""
        return RigModel.single(self.camera, self.projector, self.proj_from_cam)

    def to_rig_calibration(self, source: str = "") -> RigCalibration:
        """The rig calibration file content (errors: the jointly refined RMS values)."""
        return RigCalibration(
            self.rig_model(), (self.camera_rms_px,), self.projector_rms_px, self.stereo_rms_px, source
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "camera": self.camera.to_dict(),
            "projector": self.projector.to_dict(),
            "proj_from_cam": self.proj_from_cam.to_dict(),
            "baseline_mm": self.baseline_mm,
            "camera_rms_px": self.camera_rms_px,
            "projector_rms_px": self.projector_rms_px,
            "stereo_rms_px": self.stereo_rms_px,
            "initial_camera_rms_px": self.initial_camera_rms_px,
            "initial_projector_rms_px": self.initial_projector_rms_px,
            "initial_stereo_rms_px": self.initial_stereo_rms_px,
            "views": [v.to_dict() for v in self.views],
            "rejected": dict(self.rejected),
            "camera_lens": self.camera_lens.to_dict(),
            "projector_lens": self.projector_lens.to_dict(),
            "parameter_std": self.parameter_std,
            "joint": self.joint,
            "covariance": None if self.covariance is None else self.covariance.to_dict(),
        }


def _stereo_initial(
    camera: CameraCalibration, projector: CameraCalibration, common: list[ProjectorView]
) -> tuple[Pose, float]:
    """``proj_from_cam`` from ``cv2.stereoCalibrate`` with both intrinsics fixed, and its RMS."""
    obj, img_c, img_p = [], [], []
    for v in common:
        ok = v.projector_valid
        obj.append(v.object_points[ok].astype(np.float64).reshape(-1, 1, 3))
        img_c.append(v.image_points[ok].astype(np.float64).reshape(-1, 1, 2))
        img_p.append(v.projector_points[ok].astype(np.float64).reshape(-1, 1, 2))
    try:
        rms, _k1, _d1, _k2, _d2, r, t, _e, _f = cv2.stereoCalibrate(
            obj,
            img_c,
            img_p,
            np.array(camera.camera.matrix),
            np.array(camera.camera.distortion),
            np.array(projector.camera.matrix),
            np.array(projector.camera.distortion),
            (camera.camera.size.width, camera.camera.size.height),
            flags=cv2.CALIB_FIX_INTRINSIC,
            criteria=(cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12),
        )
    except cv2.error as exc:
        raise CalibrationError(f"stereo calibration failed in OpenCV: {str(exc).strip().splitlines()[-1]}") from None
    u, _, vt = np.linalg.svd(np.asarray(r, dtype=np.float64))
    return Pose(u @ vt, np.asarray(t, dtype=np.float64).reshape(3)), float(rms)


def calibrate_projector_camera(
    views: Sequence[ProjectorView],
    camera_size: ImageSize,
    projector_size: ImageSize,
    *,
    camera_lens: LensModel | None = None,
    projector_lens: LensModel | None = None,
    min_views: int = 3,
    min_projector_points: int = MIN_POINTS_PER_VIEW,
    outlier_factor: float | None = DEFAULT_OUTLIER_FACTOR,
    joint: bool = True,
    projector_weight: float = 1.0,
    joint_object_points: Mapping[str, np.ndarray] | None = None,
) -> StereoCalibration:
    """Calibrate a camera and a projector (as an inverse camera) and their pose, then refine jointly.

    Parameters
    ----------
    views : sequence of ProjectorView
        Board views with camera points and the projector coordinates read at them
        (:func:`projector_corners`).
    camera_size, projector_size : ImageSize
    camera_lens, projector_lens : LensModel, optional
        Parameters to estimate (default :class:`LensModel` ``()`` for both).
    min_views : int
        Fewest views used by each step.
    min_projector_points : int
        A view needs this many decoded corners to count for the projector.
    outlier_factor : float or None
        Outlier views (camera or projector error above ``outlier_factor`` times the
        median and :data:`~lightscan.calibrate.camera.OUTLIER_FLOOR_PX`) are left out,
        worst first; ``None`` keeps all.
    joint : bool
        Run the joint refinement (otherwise the separate calibrations are returned).
    projector_weight : float
        Weight of projector residuals relative to camera residuals in the refinement.
    joint_object_points : mapping of str to (N, 3) array, optional
        Board coordinates (mm) the joint refinement uses for the views of these names, e.g.
        a non-flat board (:mod:`lightscan.calibrate.board_shape`); the separate calibrations
        that start it always use the views' own (planar) points.

    Returns
    -------
    StereoCalibration

    Raises
    ------
    CalibrationError
        Too few usable views (the message names those left out and why), or a solver failure.
    InputError
        Bad arguments.
    """
    for name, size in (("camera_size", camera_size), ("projector_size", projector_size)):
        if not isinstance(size, ImageSize):
            raise InputError(f"{name}: expected an ImageSize, got {type(size).__name__}")
    cam_lens = LensModel() if camera_lens is None else camera_lens
    proj_lens = LensModel() if projector_lens is None else projector_lens
    projector_weight = check_positive(projector_weight, "projector_weight")
    views = list(views)
    shaped = {} if joint_object_points is None else dict(joint_object_points)
    for name, pts in shaped.items():
        match = [v for v in views if v.name == name]
        if match and np.shape(pts) != match[0].object_points.shape:
            raise ShapeError(
                f"joint_object_points[{name!r}]: expected shape {match[0].object_points.shape}, got {np.shape(pts)}"
            )
    for v in views:
        if not isinstance(v, ProjectorView):
            raise InputError(f"views: expected ProjectorView items, got {type(v).__name__}")
    rejected: dict[str, str] = {}

    cam = calibrate_camera(
        [BoardView(v.name, v.object_points, v.image_points) for v in views],
        camera_size,
        lens_model=cam_lens,
        min_views=min_views,
        outlier_factor=outlier_factor,
    )
    rejected.update({k: f"camera: {r}" for k, r in cam.rejected.items()})
    cam_ok = set(cam.view_names)
    proj_views = []
    for v in views:
        if v.name not in cam_ok:
            continue
        ok = v.projector_valid
        if ok.sum() < min_projector_points:
            rejected[v.name] = (
                f"projector: only {int(ok.sum())} of {len(ok)} corners decoded, need {min_projector_points}"
            )
            continue
        proj_views.append(BoardView(v.name, v.object_points[ok], v.projector_points[ok]))
    _check_enough(proj_views, min_views, rejected)
    proj = calibrate_camera(
        proj_views,
        projector_size,
        lens_model=proj_lens,
        min_views=min_views,
        outlier_factor=outlier_factor,
        initial=None,
    )
    rejected.update({k: f"projector: {r}" for k, r in proj.rejected.items()})
    used_names = [n for n in cam.view_names if n in set(proj.view_names)]
    by_name = {v.name: v for v in views}
    used = [by_name[n] for n in used_names]
    _check_enough(used, min_views, rejected)
    proj_from_cam, stereo_rms = _stereo_initial(cam, proj, used)

    cam_pose = dict(zip(cam.view_names, cam.cam_from_board, strict=True))
    proj_pose = dict(zip(proj.view_names, proj.cam_from_board, strict=True))
    while True:
        result = _refine_pair(
            cam.camera, proj.camera, cam_lens, proj_lens, proj_from_cam, used, cam_pose, proj_pose,
            joint, projector_weight, shaped,
        )  # fmt: skip
        errs = result["view_errors"]
        if outlier_factor is None or len(used) <= min_views:
            break
        worst, reason = _worst_view(errs, outlier_factor)
        if worst is None:
            break
        rejected[used[worst].name] = reason
        del used[worst]
    return _stereo_result(result, cam, proj, stereo_rms, used, rejected, cam_lens, proj_lens, joint)


def _worst_view(errs: list[ViewErrors], factor: float) -> tuple[int | None, str]:
    for attr, label in (("projector_rms_px", "projector"), ("camera_rms_px", "camera")):
        vals = np.array([getattr(e, attr) for e in errs])
        limit = max(factor * float(np.median(vals)), OUTLIER_FLOOR_PX)
        worst = int(np.argmax(vals))
        if vals[worst] > limit:
            return worst, (
                f"joint refinement: {label} error {vals[worst]:.3f} px is an outlier "
                f"(limit {limit:.3f} px = {factor:g} x the median view error)"
            )
    return None, ""


def _refine_pair(
    camera: CameraModel,
    projector: CameraModel,
    cam_lens: LensModel,
    proj_lens: LensModel,
    proj_from_cam: Pose,
    used: list[ProjectorView],
    cam_pose: dict[str, Pose],
    proj_pose: dict[str, Pose],
    joint: bool,
    projector_weight: float,
    shaped: Mapping[str, np.ndarray] | None = None,
) -> dict[str, Any]:
    cam_from_proj = proj_from_cam.inverse()
    boards = [proj_pose.get(v.name, proj_from_cam @ cam_pose[v.name]) for v in used]
    obs = []
    for k, v in enumerate(used):
        obj = np.asarray((shaped or {}).get(v.name, v.object_points), dtype=np.float64)
        cam_ok = np.all(np.isfinite(v.image_points), axis=1)
        obs.append(JointObservation(1, k, obj[cam_ok], v.image_points[cam_ok]))
        ok = v.projector_valid
        obs.append(JointObservation(0, k, obj[ok], v.projector_points[ok]))
    if joint:
        res = joint_refine(
            [projector, camera],
            [proj_lens, cam_lens],
            [Pose.identity(), cam_from_proj],
            boards,
            obs,
            weights=[projector_weight, 1.0],
        )
        projector, camera = res.models
        cam_from_proj = res.sensors_from_proj[1]
        residuals = res.residuals_px
        boards = list(res.proj_from_board)
        std = {
            "camera": res.parameter_std[1],
            "projector": res.parameter_std[0],
            "cam_from_proj": {"rvec_rad": res.pose_std[1][:3].tolist(), "t_mm": res.pose_std[1][3:].tolist()},
        }
        covariance = _rig_covariance(res)
    else:
        from lightscan.calibrate.camera import reprojection_residuals

        residuals = tuple(
            reprojection_residuals(
                camera if ob.device == 1 else projector,
                (cam_from_proj @ boards[ob.view]) if ob.device == 1 else boards[ob.view],
                ob.object_points,
                ob.image_points,
            )
            for ob in obs
        )
        std = {}
        covariance = None
    errs = []
    for k, v in enumerate(used):
        rc, rp = residuals[2 * k], residuals[2 * k + 1]
        errs.append(ViewErrors(v.name, _rms(rc), _rms(rp), len(rc), len(rp)))
    return {
        "camera": camera,
        "projector": projector,
        "proj_from_cam": cam_from_proj.inverse(),
        "residuals": residuals,
        "obs": obs,
        "boards": boards,
        "view_errors": errs,
        "std": std,
        "covariance": covariance,
    }


def _stereo_result(
    result: dict[str, Any],
    cam: CameraCalibration,
    proj: CameraCalibration,
    stereo_rms: float,
    used: list[ProjectorView],
    rejected: dict[str, str],
    cam_lens: LensModel,
    proj_lens: LensModel,
    joint: bool,
) -> StereoCalibration:
    residuals = result["residuals"]
    obs = result["obs"]
    cam_res = tuple(residuals[2 * k] for k in range(len(used)))
    proj_res = tuple(residuals[2 * k + 1] for k in range(len(used)))
    cam_pts = tuple(obs[2 * k].image_points for k in range(len(used)))
    proj_pts = tuple(obs[2 * k + 1].image_points for k in range(len(used)))
    cam_from_proj = result["proj_from_cam"].inverse()
    return StereoCalibration(
        camera=result["camera"],
        projector=result["projector"],
        proj_from_cam=result["proj_from_cam"],
        camera_rms_px=_rms(np.concatenate(cam_res)),
        projector_rms_px=_rms(np.concatenate(proj_res)),
        stereo_rms_px=_rms(np.concatenate(cam_res + proj_res)),
        initial_camera_rms_px=cam.rms_px,
        initial_projector_rms_px=proj.rms_px,
        initial_stereo_rms_px=stereo_rms,
        views=tuple(result["view_errors"]),
        cam_from_board=tuple(cam_from_proj @ b for b in result["boards"]),
        camera_points=cam_pts,
        camera_residuals_px=cam_res,
        projector_points=proj_pts,
        projector_residuals_px=proj_res,
        rejected=dict(rejected),
        camera_lens=cam_lens,
        projector_lens=proj_lens,
        parameter_std=result["std"],
        joint=joint,
        covariance=result["covariance"],
    )
