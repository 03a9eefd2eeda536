"""Circle-grid boards through the rig calibration: centre bias of imaged circles, projector reading, correction.

The centre of the ellipse a camera sees is not the image of the circle's centre
-------------------------------------------------------------------------------
A circle of radius ``R`` on the board plane is imaged (through a pinhole) as an ellipse,
and the ellipse's centre, which a blob detector finds, is displaced from the image of the
circle's centre by a *perspective bias* that grows with ``R²`` and with the tilt of the
board. :func:`circle_centre_bias` computes it from a calibration: the circle's conic
``C`` in the board plane is mapped by the plane's homography ``H = [r1 r2 t]`` (board
to normalized camera coordinates) to ``C' = H⁻ᵀ C H⁻¹``, whose centre is the pole of
the line at infinity, ``C'⁻¹ (0, 0, 1)ᵀ``. With lens distortion the ellipse is bent on
its way to pixels, and the detected centre is the centroid of the bent region: its
boundary, sampled from the conic, is distorted and the polygon's centroid taken. The
bias is that centre minus the projection of the circle's centre (distortion applied).

:func:`calibrate_circles` calibrates from the detected ellipse centres, computes the bias
of every circle under the estimated lens and board pose, subtracts it from the
detections, reads the projector coordinates again at the corrected points and
recalibrates, until the bias changes by less than ``tol_px`` between two calibrations
(on the virtual rig one correction already leaves a change of ~1e-5 px; at most
``rounds`` corrections).

The projector side
------------------
The projector, an inverse camera, also "sees" each circle as an ellipse, but no ellipse is
ever measured there: the projector coordinate of a circle centre is read from the decoded
maps at a camera point. Read at the camera's ellipse centre, it is the projector image of
the board point behind that (biased) camera point, off by the camera bias carried through
the camera-to-projector mapping; read at the *corrected* camera point it is the projector
image of the circle's true centre. So the projector side is corrected by reading at the
corrected camera centre, and subtracting a projector-side conic bias as well would
correct twice.

Reading a circle centre in the projector
----------------------------------------
A circle centre lies inside the dark print, where the projected codes have low
modulation and the decoded coordinates are noisy, and the print's edge mixes dark and
bright board in each camera pixel. :func:`circle_centres_in_projector` therefore fits the
decoded coordinates (the local polynomial of
:func:`~lightscan.calibrate.projector.projector_corners`) over the bright board around
the circle only: pixels of the disc, and a band of ``edge_band_px`` around it, are left
out; the window is widened to reach past the circle; pixels are weighted by the inverse
variance of their decoded coordinate (``uncertainty_px`` of the correspondence, or the
squared contrast when the codec gives no uncertainty). The fit's value at the circle
centre is the projector coordinate (the board is a plane, so the decoded maps are smooth
across the disc).

=====================================  =============================================
name                                   what
=====================================  =============================================
:func:`circle_image_centres`           ellipse centres of imaged circles (px)
:func:`circle_centre_bias`             ellipse centre minus projected centre (px)
:func:`circle_centres_in_projector`    projector coordinates of circle centres
:func:`circle_radius_px`               imaged circle radius from the centres' spacing
:func:`calibrate_circles`              the rig calibration with the bias corrected
:func:`calibrate_camera_circles`       the same for a camera alone
=====================================  =============================================
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from lightscan._core.boards import Board
from lightscan._core.correspondence import Correspondence
from lightscan._core.errors import CalibrationError, InputError, ShapeError
from lightscan._core.validation import check_positive
from lightscan.calibrate.camera import BoardView, CameraCalibration
from lightscan.calibrate.projector import (
    DEFAULT_WINDOW_PX,
    ProjectorCorners,
    ProjectorView,
    StereoCalibration,
    projector_corners,
)
from lightscan.geometry.camera import CameraModel
from lightscan.geometry.pose import Pose

__all__ = [
    "CIRCLE_KINDS",
    "CameraCircleCalibration",
    "DEFAULT_CORRECTION_ROUNDS",
    "DEFAULT_CORRECTION_TOL_PX",
    "CircleCalibration",
    "CircleRound",
    "CircleView",
    "calibrate_camera_circles",
    "calibrate_circles",
    "circle_centre_bias",
    "circle_centres_in_projector",
    "circle_image_centres",
    "circle_radius_px",
    "circle_window_px",
]

CIRCLE_KINDS = ("circles", "asymmetric_circles")
#: Most correction rounds after the first calibration.
DEFAULT_CORRECTION_ROUNDS = 3
#: The correction has converged when no circle's bias changes by more than this (px) between rounds.
DEFAULT_CORRECTION_TOL_PX = 2e-3
#: Band around the imaged disc left out of the projector fit (camera px): the print's edge
#: (camera blur and the smooth print edge mix dark and bright board in these pixels).
DEFAULT_EDGE_BAND_PX = 2.0
#: Boundary samples of an imaged circle when the lens distortion bends its ellipse.
BOUNDARY_SAMPLES = 128
#: The projector fit's window reaches this many circle radii from the centre.
WINDOW_RADII = 2.2


def _check_circle_board(board: Board) -> None:
    if not isinstance(board, Board):
        raise InputError(f"board: expected a Board, got {type(board).__name__}")
    if board.kind not in CIRCLE_KINDS:
        raise InputError(f"board: expected a circle grid ({', '.join(CIRCLE_KINDS)}), got a {board.kind!r} board")


def _as_points3(points: Any, name: str) -> np.ndarray:
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ShapeError(f"{name}: expected shape (N, 3), got {pts.shape}")
    return pts


def circle_image_centres(
    model: CameraModel, sensor_from_board: Pose, centres_board: np.ndarray, radius_mm: float
) -> np.ndarray:
    """Centres (px) of the ellipses that circles on the board are imaged as.

    Parameters
    ----------
    model : CameraModel
        The camera (or the projector, as an inverse camera) with its distortion.
    sensor_from_board : Pose
        Board pose in the device frame.
    centres_board : (N, 3) array_like
        Circle centres in the board frame (mm, ``z = 0``).
    radius_mm : float
        Circle radius (mm).

    Returns
    -------
    (N, 2) ndarray
        Centre of each imaged circle (px): the centre of the circle's image conic in
        normalized coordinates; with lens distortion, the area centroid of that ellipse
        after the distortion (what a blob detector measures). NaN for circles that are not
        imaged as ellipses (they cross the device's plane at infinity).

    Raises
    ------
    InputError
        Wrong types or a non-positive radius.
    ShapeError
        ``centres_board`` is not ``(N, 3)``.
    """
    if not isinstance(model, CameraModel):
        raise InputError(f"model: expected a CameraModel, got {type(model).__name__}")
    if not isinstance(sensor_from_board, Pose):
        raise InputError(f"sensor_from_board: expected a Pose, got {type(sensor_from_board).__name__}")
    pts = _as_points3(centres_board, "centres_board")
    r = check_positive(radius_mm, "radius_mm")
    rot, t = sensor_from_board.rotation, sensor_from_board.translation_mm
    # board plane (x, y, 1) -> normalized image (homogeneous), for a plane through the board origin at z = 0
    h_inv = np.linalg.inv(np.column_stack([rot[:, 0], rot[:, 1], t]))
    out = np.full((len(pts), 2), np.nan)
    for i, (cx, cy, cz) in enumerate(pts):
        if abs(cz) > 1e-9 * max(1.0, r):
            raise InputError(f"centres_board: expected points on the board plane z = 0, got z = {cz} mm")
        conic = np.array([[1.0, 0.0, -cx], [0.0, 1.0, -cy], [-cx, -cy, cx * cx + cy * cy - r * r]])
        ellipse = _ellipse(h_inv.T @ conic @ h_inv)
        if ellipse is None:
            continue
        centre, shape = ellipse
        out[i] = (
            _distorted_centroid(model, centre, shape) if model.has_distortion else model.normalized_to_pixel(centre)
        )
    return out


def _ellipse(conic: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Centre ``c`` and shape ``M`` (``(x - c)ᵀ M (x - c) = 1``) of a conic, or None unless it is a real ellipse."""
    pole = np.linalg.solve(conic, np.array([0.0, 0.0, 1.0]))  # the centre is the pole of the line at infinity
    if abs(pole[2]) < 1e-15:
        return None
    c_h = pole / pole[2]
    level = float(c_h @ conic @ c_h)
    block = conic[:2, :2]
    if np.linalg.det(block) <= 0 or level == 0:
        return None
    shape = block / -level
    if shape[0, 0] <= 0:
        return None
    return c_h[:2], shape


def _distorted_centroid(model: CameraModel, centre: np.ndarray, shape: np.ndarray) -> np.ndarray:
    """Area centroid (px) of the image of a normalized-plane ellipse through the lens distortion.

    The ellipse's boundary is sampled and distorted, and the centroid of the polygon taken
    (shoelace formula): a blob detector's centre is the centroid of the imaged region, and
    the distortion bends the ellipse, so its centre alone would be off by the distortion's
    curvature over the ellipse.
    """
    t = np.linspace(0.0, 2.0 * np.pi, BOUNDARY_SAMPLES, endpoint=False)
    low = np.linalg.cholesky(shape)  # shape = L Lᵀ: x = c + L⁻ᵀ (cos t, sin t)
    ring = centre + np.linalg.solve(low.T, np.stack([np.cos(t), np.sin(t)])).T
    uv = model.normalized_to_pixel(ring)
    x, y = uv[:, 0], uv[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    return np.array([((x + xn) * cross).sum(), ((y + yn) * cross).sum()]) / (3.0 * cross.sum())


def circle_centre_bias(
    model: CameraModel, sensor_from_board: Pose, centres_board: np.ndarray, radius_mm: float
) -> np.ndarray:
    """Perspective bias of imaged circle centres: ellipse centre minus the projection of the circle's centre (px).

    Parameters and exceptions as :func:`circle_image_centres`.

    Returns
    -------
    (N, 2) ndarray
        ``(du, dv)`` (px) to subtract from a detected ellipse centre to get the image of the circle's centre.

    Examples
    --------
    >>> from lightscan._core.types import ImageSize
    >>> cam = CameraModel(ImageSize(640, 480), [[800, 0, 319.5], [0, 800, 239.5], [0, 0, 1]])
    >>> facing = Pose.from_rvec_tvec((0, 0, 0), (0, 0, 400))
    >>> float(abs(circle_centre_bias(cam, facing, [[0, 0, 0]], 5.0)).max()) < 1e-9
    True
    """
    pts = _as_points3(centres_board, "centres_board")
    ellipse = circle_image_centres(model, sensor_from_board, pts, radius_mm)
    return ellipse - model.project(sensor_from_board.apply(pts))


def circle_radius_px(image_points: np.ndarray, board: Board) -> float:
    """Radius of the imaged circles (px) estimated from the spacing of the detected centres.

    Raises
    ------
    InputError
        ``board`` is not a circle grid.
    ShapeError
        ``image_points`` is not ``(N, 2)`` with the board's number of points.
    """
    _check_circle_board(board)
    pts = np.asarray(image_points, dtype=np.float64)
    if pts.shape != (board.n_points, 2):
        raise ShapeError(f"image_points: expected shape ({board.n_points}, 2), got {pts.shape}")
    obj = board.object_points()[:, :2]
    # nearest board neighbours and their image distance: px per mm
    d_obj = np.linalg.norm(obj[:, None] - obj[None], axis=-1)
    np.fill_diagonal(d_obj, np.inf)
    j = np.argmin(d_obj, axis=1)
    d_img = np.linalg.norm(pts - pts[j], axis=1)
    ok = np.isfinite(d_img)
    if not ok.any():
        return float("nan")
    px_per_mm = float(np.median(d_img[ok] / d_obj[np.arange(len(j)), j][ok]))
    return px_per_mm * board.circle_radius_mm()


def circle_window_px(radius_px: float) -> int:
    """Half width (camera px) of the projector fit's window around a circle of ``radius_px``."""
    return max(DEFAULT_WINDOW_PX, int(np.ceil(WINDOW_RADII * radius_px)))


def circle_centres_in_projector(
    corr: Correspondence,
    image_points: np.ndarray,
    board: Board,
    *,
    radius_px: float | None = None,
    edge_band_px: float = DEFAULT_EDGE_BAND_PX,
    degree: int = 2,
) -> ProjectorCorners:
    """Projector coordinates of circle centres, fitted over the bright board around each circle.

    Parameters
    ----------
    corr : Correspondence
        Decoded maps with ``u_proj`` and ``v_proj``.
    image_points : (N, 2) array_like
        Camera pixels of the circle centres (px), in the board's order.
    board : Board
        A circle grid.
    radius_px : float, optional
        Radius of the imaged circles (px); default from the spacing of ``image_points``
        (:func:`circle_radius_px`).
    edge_band_px : float
        Pixels closer than ``radius_px + edge_band_px`` to a centre are left out (px).
    degree : int
        Degree of the local polynomial (1..3).

    Returns
    -------
    ProjectorCorners

    Raises
    ------
    InputError
        Not a circle grid, a correspondence without both axes, bad parameters.
    ShapeError
        ``image_points`` is not ``(N, 2)`` with the board's number of points.
    """
    _check_circle_board(board)
    if not isinstance(corr, Correspondence):
        raise InputError(f"corr: expected a Correspondence, got {type(corr).__name__}")
    pts = np.asarray(image_points, dtype=np.float64)
    if pts.shape != (board.n_points, 2):
        raise ShapeError(f"image_points: expected shape ({board.n_points}, 2), got {pts.shape}")
    rad = circle_radius_px(pts, board) if radius_px is None else check_positive(radius_px, "radius_px")
    band = check_positive(edge_band_px, "edge_band_px", allow_zero=True)
    if not np.isfinite(rad):
        return projector_corners(corr, pts, degree=degree, pixel_weights="inverse_variance")
    exclude = np.zeros(corr.shape, dtype=bool)
    h, w = corr.shape
    reach = rad + band
    r_box = int(np.ceil(reach)) + 1
    for uc, vc in pts:
        if not (np.isfinite(uc) and np.isfinite(vc)):
            continue
        c0, r0 = round(uc), round(vc)
        c_lo, c_hi = max(c0 - r_box, 0), min(c0 + r_box + 1, w)
        r_lo, r_hi = max(r0 - r_box, 0), min(r0 + r_box + 1, h)
        if c_lo >= c_hi or r_lo >= r_hi:
            continue
        rows, cols = np.mgrid[r_lo:r_hi, c_lo:c_hi]
        exclude[r_lo:r_hi, c_lo:c_hi] |= (cols - uc) ** 2 + (rows - vc) ** 2 <= reach**2
    window = circle_window_px(rad)
    return projector_corners(
        corr,
        pts,
        window_px=window,
        degree=degree,
        pixel_weights="inverse_variance",
        exclude=exclude,
        min_valid_fraction=0.2,
    )


# ---------------------------------------------------------------------------------------------------------------------
# the calibration with the perspective bias corrected
# ---------------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class CircleView:
    """One board view of a circle grid, with what the correction needs to read it again.

    Parameters
    ----------
    name : str
    object_points : (N, 3) array_like
        Circle centres in the board frame (mm).
    detected_points : (N, 2) array_like
        Ellipse centres found in the camera image (px).
    correspondence : Correspondence
        The decoded maps of the view, or a crop of them (see :meth:`cropped`).
    origin : (int, int)
        Camera pixel ``(u, v)`` of the maps' first column and row (``(0, 0)`` for whole maps).
    """

    name: str
    object_points: np.ndarray
    detected_points: np.ndarray
    correspondence: Correspondence
    origin: tuple[int, int] = (0, 0)

    def __post_init__(self) -> None:
        obj = _as_points3(self.object_points, "CircleView.object_points")
        det = np.asarray(self.detected_points, dtype=np.float64)
        if det.shape != (len(obj), 2):
            raise ShapeError(f"CircleView.detected_points: expected shape ({len(obj)}, 2), got {det.shape}")
        if not isinstance(self.correspondence, Correspondence):
            raise InputError(
                f"CircleView.correspondence: expected a Correspondence, got {type(self.correspondence).__name__}"
            )
        object.__setattr__(self, "object_points", obj)
        object.__setattr__(self, "detected_points", det)
        object.__setattr__(self, "origin", (int(self.origin[0]), int(self.origin[1])))

    @classmethod
    def cropped(
        cls,
        name: str,
        object_points: np.ndarray,
        detected_points: np.ndarray,
        correspondence: Correspondence,
        margin_px: int,
    ) -> CircleView:
        """A view keeping only the maps around the detected circles (``margin_px`` beyond them), to save memory."""
        det = np.asarray(detected_points, dtype=np.float64)
        h, w = correspondence.shape
        ok = np.all(np.isfinite(det), axis=1)
        if not ok.any():
            return cls(name, object_points, det, correspondence)
        m = int(margin_px)
        c0 = max(int(np.floor(det[ok, 0].min())) - m, 0)
        c1 = min(int(np.ceil(det[ok, 0].max())) + m + 1, w)
        r0 = max(int(np.floor(det[ok, 1].min())) - m, 0)
        r1 = min(int(np.ceil(det[ok, 1].max())) + m + 1, h)

        def crop(a: np.ndarray | None) -> np.ndarray | None:
            return None if a is None else np.ascontiguousarray(a[r0:r1, c0:c1])

        c = correspondence
        sub = Correspondence(
            crop(c.u_proj),
            crop(c.v_proj),
            np.ascontiguousarray(c.valid[r0:r1, c0:c1]),
            c.projector_size,
            crop(c.contrast),
            crop(c.uncertainty_px),
        )
        return cls(name, object_points, det, sub, (c0, r0))


@dataclass(frozen=True)
class CircleRound:
    """One calibration of the correction loop (round 0: from the detected ellipse centres).

    Attributes
    ----------
    round : int
    camera_rms_px, projector_rms_px : float
        Reprojection RMS of the calibration of this round.
    bias_rms_px, bias_max_px : float
        RMS and largest magnitude of the camera bias computed from this round's calibration.
    change_max_px : float
        Largest change of any circle's bias since the previous round (NaN in round 0).
    """

    round: int
    camera_rms_px: float
    projector_rms_px: float
    bias_rms_px: float
    bias_max_px: float
    change_max_px: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "round": self.round,
            "camera_rms_px": self.camera_rms_px,
            "projector_rms_px": self.projector_rms_px,
            "bias_rms_px": self.bias_rms_px,
            "bias_max_px": self.bias_max_px,
            "change_max_px": self.change_max_px,
        }


@dataclass(frozen=True, eq=False)
class CircleCalibration:
    """The outcome of :func:`calibrate_circles`.

    Attributes
    ----------
    result : StereoCalibration
        The calibration from the corrected points (the last round).
    uncorrected : StereoCalibration
        The calibration from the detected ellipse centres (round 0).
    views : tuple of ProjectorView
        The corrected views the result was calibrated from.
    uncorrected_views : tuple of ProjectorView
        The views of round 0 (ellipse centres, projector read there).
    camera_bias_px : tuple of (N, 2) ndarray
        The bias subtracted from each view's detections (px).
    rounds : tuple of CircleRound
    converged : bool
        The bias changed by less than the tolerance in the last round.
    """

    result: StereoCalibration
    uncorrected: StereoCalibration
    views: tuple[ProjectorView, ...]
    uncorrected_views: tuple[ProjectorView, ...]
    camera_bias_px: tuple[np.ndarray, ...]
    rounds: tuple[CircleRound, ...]
    converged: bool

    def to_dict(self) -> dict[str, Any]:
        return {"rounds": [r.to_dict() for r in self.rounds], "converged": self.converged}


def _read_views(views: Sequence[CircleView], points: Sequence[np.ndarray], board: Board) -> list[ProjectorView]:
    out = []
    for v, p in zip(views, points, strict=True):
        local = p - np.asarray(v.origin, dtype=np.float64)
        pc = circle_centres_in_projector(v.correspondence, local, board, radius_px=circle_radius_px(p, board))
        out.append(ProjectorView(v.name, v.object_points, p, pc.points))
    return out


def _view_pose(
    camera: CameraModel, poses: dict[str, Pose], name: str, object_points: np.ndarray, image_points: np.ndarray
) -> Pose:
    """``cam_from_board`` of a view: the calibration's, or solvePnP under its camera for a view it left out."""
    if name in poses:
        return poses[name]
    ok = np.all(np.isfinite(image_points), axis=1)
    found, rvec, tvec = cv2.solvePnP(
        object_points[ok], image_points[ok], np.array(camera.matrix), np.array(camera.distortion)
    )
    if not found:
        raise CalibrationError(f"view {name!r}: no board pose under the calibrated camera")
    return Pose.from_rvec_tvec(np.asarray(rvec).reshape(3), np.asarray(tvec).reshape(3))


def _check_loop(board: Board, views: list[Any], kind: type, rounds: int, tol_px: float) -> float:
    _check_circle_board(board)
    if not views:
        raise InputError("views: expected at least one circle-grid view, got none")
    for v in views:
        if not isinstance(v, kind):
            raise InputError(f"views: expected {kind.__name__} items, got {type(v).__name__}")
    if isinstance(rounds, bool) or not isinstance(rounds, (int, np.integer)) or rounds < 1:
        raise InputError(f"rounds: expected an integer >= 1, got {rounds!r}")
    return check_positive(tol_px, "tol_px")


@dataclass(frozen=True, eq=False)
class _Fit:
    """What the correction loop needs of one calibration."""

    result: Any
    camera: CameraModel
    poses: dict[str, Pose]
    camera_rms_px: float
    projector_rms_px: float


def _correction_loop(
    names: list[str],
    object_points: list[np.ndarray],
    detected: list[np.ndarray],
    board: Board,
    fit: Callable[[list[np.ndarray]], tuple[list[Any], _Fit]],
    rounds: int,
    tol: float,
) -> tuple[_Fit, _Fit, list[Any], list[Any], list[np.ndarray], list[CircleRound], bool]:
    """Calibrate, compute the bias, subtract it, calibrate again, ... (see :func:`calibrate_circles`).

    ``fit(camera_points)`` builds the views from the camera points of every view and calibrates them.
    """
    radius = board.circle_radius_mm()
    first_views, first = fit(detected)
    current, current_views = first, first_views
    used_bias = [np.zeros_like(d) for d in detected]
    history: list[CircleRound] = []
    converged = False
    for k in range(rounds + 1):
        # the bias under this round's calibration, and how far it moved from the one this round was corrected by
        bias = []
        for name, obj, pts in zip(
            names, object_points, [d - u for d, u in zip(detected, used_bias, strict=True)], strict=True
        ):
            pose = _view_pose(current.camera, current.poses, name, obj, pts)
            b = circle_centre_bias(current.camera, pose, obj, radius)
            bias.append(np.where(np.isfinite(b), b, 0.0))
        change = max(float(np.abs(b - u).max()) for b, u in zip(bias, used_bias, strict=True))
        norms = np.linalg.norm(np.concatenate(bias), axis=1)
        history.append(
            CircleRound(
                k,
                current.camera_rms_px,
                current.projector_rms_px,
                float(np.sqrt(np.mean(norms**2))),
                float(norms.max()),
                float("nan") if k == 0 else change,
            )
        )
        if k > 0 and change < tol:
            converged = True
            break
        if k == rounds:
            break
        used_bias = bias
        current_views, current = fit([d - b for d, b in zip(detected, used_bias, strict=True)])
    return current, first, current_views, first_views, used_bias, history, converged


def calibrate_circles(
    views: Sequence[CircleView],
    board: Board,
    calibrate: Callable[[list[ProjectorView]], StereoCalibration],
    *,
    rounds: int = DEFAULT_CORRECTION_ROUNDS,
    tol_px: float = DEFAULT_CORRECTION_TOL_PX,
) -> CircleCalibration:
    """Calibrate from circle-grid views, correcting the perspective bias of the circle centres.

    Round 0 calibrates from the detected ellipse centres (projector coordinates read there).
    Each further round computes the bias of every circle (:func:`circle_centre_bias`) under
    the last calibration's camera and board poses, subtracts it from the detections, reads
    the projector coordinates at the corrected points (:func:`circle_centres_in_projector`)
    and calibrates again; it stops when no bias changes by more than ``tol_px``.

    Parameters
    ----------
    views : sequence of CircleView
    board : Board
        The circle grid (its radius sets the bias).
    calibrate : callable
        ``calibrate(projector_views) -> StereoCalibration`` (e.g.
        :func:`~lightscan.calibrate.projector.calibrate_projector_camera` with its options).
    rounds : int
        Most correction rounds (>= 1).
    tol_px : float
        Convergence tolerance on the change of the bias (px).

    Returns
    -------
    CircleCalibration

    Raises
    ------
    InputError
        Not a circle grid, no views, bad parameters.
    CalibrationError
        From ``calibrate``, or a view without a pose under the calibrated camera.
    """
    views = list(views)
    tol = _check_loop(board, views, CircleView, rounds, tol_px)

    def fit(points: list[np.ndarray]) -> tuple[list[Any], _Fit]:
        pviews = _read_views(views, points, board)
        res = calibrate(pviews)
        poses = {v.name: p for v, p in zip(res.views, res.cam_from_board, strict=True)}
        return pviews, _Fit(res, res.camera, poses, res.camera_rms_px, res.projector_rms_px)

    last, first, last_views, first_views, bias, history, converged = _correction_loop(
        [v.name for v in views], [v.object_points for v in views], [v.detected_points for v in views],
        board, fit, rounds, tol,
    )  # fmt: skip
    return CircleCalibration(
        last.result, first.result, tuple(last_views), tuple(first_views), tuple(bias), tuple(history), converged
    )


@dataclass(frozen=True, eq=False)
class CameraCircleCalibration:
    """The outcome of :func:`calibrate_camera_circles` (a camera alone).

    Attributes
    ----------
    result : CameraCalibration
        From the corrected points.
    uncorrected : CameraCalibration
        From the detected ellipse centres.
    views : tuple of BoardView
        The corrected views.
    camera_bias_px : tuple of (N, 2) ndarray
    rounds : tuple of CircleRound
        ``projector_rms_px`` is NaN.
    converged : bool
    """

    result: CameraCalibration
    uncorrected: CameraCalibration
    views: tuple[BoardView, ...]
    camera_bias_px: tuple[np.ndarray, ...]
    rounds: tuple[CircleRound, ...]
    converged: bool


def calibrate_camera_circles(
    views: Sequence[BoardView],
    board: Board,
    calibrate: Callable[[list[BoardView]], CameraCalibration],
    *,
    rounds: int = DEFAULT_CORRECTION_ROUNDS,
    tol_px: float = DEFAULT_CORRECTION_TOL_PX,
) -> CameraCircleCalibration:
    """A camera alone calibrated from circle-grid views with the centres' perspective bias corrected.

    As :func:`calibrate_circles` without a projector: ``views`` hold the detected ellipse
    centres and ``calibrate(views) -> CameraCalibration`` (e.g.
    :func:`~lightscan.calibrate.camera.calibrate_camera` with its options).

    Raises
    ------
    InputError
        Not a circle grid, no views, bad parameters.
    CalibrationError
        From ``calibrate``, or a view without a pose under the calibrated camera.
    """
    views = list(views)
    tol = _check_loop(board, views, BoardView, rounds, tol_px)

    def fit(points: list[np.ndarray]) -> tuple[list[Any], _Fit]:
        bviews = [BoardView(v.name, v.object_points, p) for v, p in zip(views, points, strict=True)]
        res = calibrate(bviews)
        poses = dict(zip(res.view_names, res.cam_from_board, strict=True))
        return bviews, _Fit(res, res.camera, poses, res.rms_px, float("nan"))

    last, first, last_views, _first_views, bias, history, converged = _correction_loop(
        [v.name for v in views], [v.object_points for v in views], [v.image_points for v in views],
        board, fit, rounds, tol,
    )  # fmt: skip
    return CameraCircleCalibration(last.result, first.result, tuple(last_views), tuple(bias), tuple(history), converged)
