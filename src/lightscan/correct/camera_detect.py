"""Camera variant of the detection: a camera, not sensors, finds each board and reads its projector coordinates.

Each board carries four ArUco markers (:class:`MarkerLayout`), one near each corner, with
ids ``4 * board_id .. 4 * board_id + 3`` (top-left, top-right, bottom-right, bottom-left).
:func:`detect_boards_camera`:

1. shows white and grabs a camera image, finds the markers there (``cv2.aruco``) and
   from their corners (known in board mm) the homography board mm -> camera px of
   each board;
2. shows the X and Y Gray code (with inverses, all bits: 1 px stripes) and decodes the
   captures with lightscan's Gray-code codec into projector coordinates per camera pixel;
3. for each point of interest of a board (its ``sensors_mm``: where the sensors would be),
   fits ``u`` and ``v`` as affine functions of the camera pixel to the decoded map in a
   window around the point's camera position, using only pixels on the board's plain
   surface (off the markers, away from the edges), with one pass that drops outliers;
   evaluating the fit at the point gives its projector coordinates, sub-pixel (the fit
   averages the 1 px stripe quantization over the window).

The result is the same :class:`~lightscan.correct.model.DetectionResult` as the sensor
boards give. A board whose markers are not all found, or a point with too few decoded
pixels around it, makes the board ``"failed"`` with the reason.

:class:`MarkerBoardObject` is such a board in the virtual rig (a scene object), and
:meth:`MarkerLayout.image` the picture to print.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np

from lightscan._core.errors import InputError
from lightscan._core.sensor_boards import SensorBoard
from lightscan._core.validation import check_positive
from lightscan.correct.model import BoardDetection, DetectionResult
from lightscan.geometry.pose import Pose
from lightscan.patterns.gray import GrayCodeCodec, GrayCodeParams
from lightscan.rig.devices import Camera, Projector

__all__ = [
    "FIT_WINDOW_PX",
    "MIN_FIT_PIXELS",
    "MarkerBoardObject",
    "MarkerLayout",
    "detect_boards_camera",
]

#: Half side of the window around a point whose decoded pixels are fitted (camera px).
FIT_WINDOW_PX = 12
#: Fewest decoded pixels a point's fit needs.
MIN_FIT_PIXELS = 20
#: Decoded pixels further than this from the first fit are dropped before the second (projector px).
OUTLIER_PX = 2.0
#: Pixels this close to a board edge or a marker are not used (camera px: blur, mixed pixels).
EDGE_GUARD_PX = 2
_TEXELS_PER_MM = 8.0
_PARALLEL_EPS = 1e-15


@dataclass(frozen=True)
class MarkerLayout:
    """Where the four ArUco markers of a board are.

    ============== ====== ==========================================================
    attribute      unit   meaning
    ============== ====== ==========================================================
    marker_mm      mm     side of each marker (its black border included)
    inset_mm       mm     distance of each marker from the board's two nearest edges
    dictionary     --     OpenCV predefined dictionary name (``cv2.aruco.DICT_...``)
    ============== ====== ==========================================================

    Raises
    ------
    InputError
        Non-positive sizes or an unknown dictionary.
    """

    marker_mm: float = 20.0
    inset_mm: float = 12.0
    dictionary: str = "DICT_4X4_50"

    def __post_init__(self) -> None:
        object.__setattr__(self, "marker_mm", check_positive(self.marker_mm, "MarkerLayout.marker_mm"))
        object.__setattr__(self, "inset_mm", check_positive(self.inset_mm, "MarkerLayout.inset_mm"))
        if not self.dictionary.startswith("DICT_") or not hasattr(cv2.aruco, self.dictionary):
            raise InputError(f"MarkerLayout.dictionary: expected a cv2.aruco DICT_... name, got {self.dictionary!r}")

    def aruco_dictionary(self) -> cv2.aruco.Dictionary:
        return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))

    def marker_ids(self, board: SensorBoard) -> tuple[int, int, int, int]:
        """Ids of the top-left, top-right, bottom-right and bottom-left markers of ``board``."""
        base = 4 * board.board_id
        return (base, base + 1, base + 2, base + 3)

    def marker_corners_mm(self, board: SensorBoard) -> np.ndarray:
        """``(4, 4, 2)`` board mm of each marker's corners, in ArUco's order (top-left, clockwise)."""
        s, m = self.marker_mm, self.inset_mm
        w, h = board.width_mm, board.height_mm
        if w < 2 * (m + s) or h < 2 * (m + s):
            raise InputError(
                f"board {board.board_id}: expected at least {2 * (m + s)} mm on each side for its markers, got {w} x {h}"
            )
        origins = [(m, m), (w - m - s, m), (w - m - s, h - m - s), (m, h - m - s)]
        square = np.array([[0.0, 0.0], [s, 0.0], [s, s], [0.0, s]])
        return np.array([square + np.array(o) for o in origins])

    def image(self, board: SensorBoard, px_per_mm: float = _TEXELS_PER_MM) -> np.ndarray:
        """The board's face as a picture to print: (H, W) uint8, white with the four markers."""
        scale = check_positive(px_per_mm, "px_per_mm")
        w, h = round(board.width_mm * scale), round(board.height_mm * scale)
        img = np.full((h, w), 255, np.uint8)
        side = max(8, round(self.marker_mm * scale))
        dictionary = self.aruco_dictionary()
        for marker_id, corners in zip(self.marker_ids(board), self.marker_corners_mm(board), strict=True):
            x0, y0 = (np.round(corners[0] * scale)).astype(int)
            marker = cv2.aruco.generateImageMarker(dictionary, marker_id, side, borderBits=1)
            img[y0 : y0 + side, x0 : x0 + side] = marker[: h - y0, : w - x0]
        return img


@dataclass(frozen=True, eq=False)
class MarkerBoardObject:
    """A board with its four markers, as an object of the virtual rig's scene.

    Parameters
    ----------
    board : SensorBoard
    world_from_board : Pose
        Board frame of :class:`SensorBoard` (the face is ``z = 0``).
    layout : MarkerLayout
    white_albedo, black_albedo : float
        Albedo of the board and of the markers' ink.
    """

    board: SensorBoard
    world_from_board: Pose
    layout: MarkerLayout = field(default_factory=MarkerLayout)
    white_albedo: float = 0.85
    black_albedo: float = 0.08
    albedo: float = field(init=False)

    def __post_init__(self) -> None:
        if not isinstance(self.board, SensorBoard):
            raise InputError(f"MarkerBoardObject.board: expected a SensorBoard, got {type(self.board).__name__}")
        if not isinstance(self.world_from_board, Pose):
            raise InputError("MarkerBoardObject.world_from_board: expected a Pose")
        ink = 1.0 - self.layout.image(self.board, _TEXELS_PER_MM).astype(np.float32) / 255.0
        object.__setattr__(self, "_ink", cv2.GaussianBlur(ink, (0, 0), 0.5))
        object.__setattr__(self, "_board_from_world", self.world_from_board.inverse())
        object.__setattr__(self, "albedo", 0.5 * (self.white_albedo + self.black_albedo))

    def intersect(self, origins: np.ndarray, dirs: np.ndarray, t_min: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Nearest hit with the board's rectangle beyond ``t_min`` (mm); ``inf`` and zero normals where none."""
        n = self.world_from_board.rotation[:, 2]
        p0 = self.world_from_board.translation_mm
        denom = dirs @ n
        dist = (p0 - origins) @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(np.abs(denom) > _PARALLEL_EPS, dist / denom, np.inf)
        t = np.where(t > t_min, t, np.inf)
        finite = np.isfinite(t)
        pts = origins + np.where(finite, t, 0.0)[:, None] * dirs
        local = self._board_from_world.apply(pts)  # type: ignore[attr-defined]
        inside = finite & (local[:, 0] >= 0) & (local[:, 0] <= self.board.width_mm)
        inside &= (local[:, 1] >= 0) & (local[:, 1] <= self.board.height_mm)
        t = np.where(inside, t, np.inf)
        return t, np.where(inside[:, None], n, 0.0)

    def albedo_at(self, points_mm: np.ndarray) -> np.ndarray:
        """Albedo ``(M,)`` at world points on the board."""
        local = self._board_from_world.apply(np.asarray(points_mm, dtype=np.float64))  # type: ignore[attr-defined]
        from scipy.ndimage import map_coordinates

        # texel (i, j) covers [j / s, (j + 1) / s) mm: its centre is at (j + 0.5) / s
        coords = np.stack([local[:, 1] * _TEXELS_PER_MM - 0.5, local[:, 0] * _TEXELS_PER_MM - 0.5])
        ink = map_coordinates(self._ink, coords, order=1, mode="nearest")  # type: ignore[attr-defined]
        return (self.white_albedo + (self.black_albedo - self.white_albedo) * ink.ravel()).astype(np.float64)


def _grey8(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    if img.dtype != np.uint8:
        top = float(img.max()) if img.size else 1.0
        img = np.clip(img.astype(np.float64) * (255.0 / max(top, 1.0)), 0, 255).astype(np.uint8)
    return img


def _find_markers(white: np.ndarray, layout: MarkerLayout) -> dict[int, np.ndarray]:
    """Marker id -> (4, 2) camera px corners (ArUco order), sub-pixel."""
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    detector = cv2.aruco.ArucoDetector(layout.aruco_dictionary(), params)
    corners, ids, _ = detector.detectMarkers(_grey8(white))
    if ids is None:
        return {}
    return {int(i): c.reshape(4, 2).astype(np.float64) for i, c in zip(ids.ravel(), corners, strict=True)}


def _plain_mask(
    cam_from_board: np.ndarray, board: SensorBoard, layout: MarkerLayout, shape: tuple[int, int]
) -> np.ndarray:
    """Camera pixels on the board's plain face: inside the board, off the markers, away from edges."""
    w, h = board.width_mm, board.height_mm
    outline = np.array([[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]])
    mask = np.zeros(shape, np.uint8)
    cv2.fillPoly(mask, [np.round(_apply(cam_from_board, outline) * 16).astype(np.int32)], 1, shift=4)
    for corners in layout.marker_corners_mm(board):
        cv2.fillPoly(mask, [np.round(_apply(cam_from_board, corners) * 16).astype(np.int32)], 0, shift=4)
    k = 2 * EDGE_GUARD_PX + 1
    return cv2.erode(mask, np.ones((k, k), np.uint8)).astype(bool)


def _apply(m: np.ndarray, pts: np.ndarray) -> np.ndarray:
    q = pts @ m[:, :2].T + m[:, 2]
    return q[:, :2] / q[:, 2:3]


def _fit_point(
    uv_cam: np.ndarray, u_map: np.ndarray, v_map: np.ndarray, usable: np.ndarray
) -> tuple[np.ndarray | None, str | None]:
    """Projector px at camera point ``uv_cam`` from an affine fit of the decoded maps around it."""
    hgt, wid = usable.shape
    cu, cv_ = float(uv_cam[0]), float(uv_cam[1])
    if not (0 <= cu < wid and 0 <= cv_ < hgt):
        return None, "outside the camera image"
    r = FIT_WINDOW_PX
    x0, x1 = max(0, int(cu) - r), min(wid, int(cu) + r + 1)
    y0, y1 = max(0, int(cv_) - r), min(hgt, int(cv_) + r + 1)
    sel = usable[y0:y1, x0:x1]
    ys, xs = np.nonzero(sel)
    if xs.size < MIN_FIT_PIXELS:
        return None, f"{xs.size} decoded pixels around it (expected {MIN_FIT_PIXELS})"
    dx = xs + x0 - cu
    dy = ys + y0 - cv_
    a = np.column_stack([np.ones(dx.size), dx, dy])
    targets = np.column_stack([u_map[y0:y1, x0:x1][sel], v_map[y0:y1, x0:x1][sel]])
    keep = np.ones(dx.size, bool)
    coef = np.zeros((3, 2))
    for _ in range(2):
        if keep.sum() < MIN_FIT_PIXELS:
            return None, f"{int(keep.sum())} consistent decoded pixels around it (expected {MIN_FIT_PIXELS})"
        coef, *_ = np.linalg.lstsq(a[keep], targets[keep], rcond=None)
        resid = np.linalg.norm(a @ coef - targets, axis=1)
        keep = resid < OUTLIER_PX
    return coef[0].copy(), None


def detect_boards_camera(
    projector: Projector,
    camera: Camera,
    boards: Sequence[SensorBoard],
    *,
    layout: MarkerLayout | None = None,
) -> DetectionResult:
    """Find every board with the camera and read the projector coordinates of its points of interest.

    Parameters
    ----------
    projector : Projector
        Shows the white frame and the Gray code (its size is the projector's).
    camera : Camera
        Sees the boards; each grab is taken after the projector shows the frame.
    boards : sequence of SensorBoard
        The boards (size, id) and their points of interest (``sensors_mm``).
    layout : MarkerLayout, optional
        Where the markers are on the boards.

    Returns
    -------
    DetectionResult
        Per board the projector px of each point (``proj_px``), ``"ok"`` or ``"failed"``
        with the reason; ``n_frames`` counts every frame shown;
        ``duration_s_at_60hz = n_frames / 60``.

    Raises
    ------
    InputError
        No boards, repeated ids, wrong device types.
    """
    items = tuple(boards)
    if not items:
        raise InputError("boards: expected at least one SensorBoard, got none")
    for i, b in enumerate(items):
        if not isinstance(b, SensorBoard):
            raise InputError(f"boards[{i}]: expected a SensorBoard, got {type(b).__name__}")
    if not isinstance(projector, Projector) or not isinstance(camera, Camera):
        raise InputError("projector, camera: expected a Projector (size, show) and a Camera (size, grab)")
    lay = MarkerLayout() if layout is None else layout
    size = projector.size
    codec = GrayCodeCodec(GrayCodeParams(size, axes="uv"))
    frames = codec.generate()
    captures = []
    for frame in frames:
        projector.show(frame)
        captures.append(camera.grab())
    stack = np.stack(captures)
    white = stack[codec.white_index]
    corr = codec.decode(stack)
    assert corr.u_proj is not None and corr.v_proj is not None
    markers = _find_markers(white, lay)
    results = []
    for board in items:
        results.append(_board_detection(board, lay, markers, corr.u_proj, corr.v_proj, corr.valid))
    n = int(frames.shape[0])
    return DetectionResult(tuple(results), size, n_frames=n, duration_s_at_60hz=n / 60.0)


def _board_detection(
    board: SensorBoard,
    layout: MarkerLayout,
    markers: dict[int, np.ndarray],
    u_map: np.ndarray,
    v_map: np.ndarray,
    valid: np.ndarray,
) -> BoardDetection:
    k = board.n_sensors
    nan = np.full((k, 2), np.nan)
    ids = layout.marker_ids(board)
    missing = [i for i in ids if i not in markers]
    if missing:
        reason = f"markers {missing} not found in the camera image"
        return BoardDetection(board.board_id, board.sensors_mm, nan, np.zeros(k, bool), "failed", reason)
    board_pts = layout.marker_corners_mm(board).reshape(-1, 2)
    cam_pts = np.concatenate([markers[i] for i in ids])
    cam_from_board, _ = cv2.findHomography(board_pts, cam_pts, method=0)
    if cam_from_board is None:
        reason = "its markers give no homography"
        return BoardDetection(board.board_id, board.sensors_mm, nan, np.zeros(k, bool), "failed", reason)
    usable = valid & _plain_mask(cam_from_board, board, layout, valid.shape)
    cam_sensors = _apply(cam_from_board, board.sensors_mm)
    proj = nan.copy()
    ok = np.zeros(k, bool)
    reasons = []
    for j in range(k):
        value, why = _fit_point(cam_sensors[j], u_map, v_map, usable)
        if value is None:
            reasons.append(f"point {j}: {why}")
            continue
        proj[j] = value
        ok[j] = True
    if ok.all():
        return BoardDetection(board.board_id, board.sensors_mm, proj, ok, "ok", None)
    proj[~ok] = np.nan
    return BoardDetection(board.board_id, board.sensors_mm, proj, ok, "failed", "; ".join(reasons))
