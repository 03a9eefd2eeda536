"""Calibration boards: checkerboards, circle grids and ChArUco boards, and finding them in images.

A :class:`Board` describes the printed target: its kind, how many features it has
and their spacing in millimetres. :meth:`Board.object_points` gives the feature
positions in the board frame (mm, z = 0, x along the rows of features, y down the
columns); :func:`detect_board` finds the features in a grey image with sub-pixel
refinement and returns a :class:`BoardDetection`, which is a result even when the
board is not found (``found=False`` with the reason), never an exception.

========================  ==============================================================
kind                      ``columns`` x ``rows`` counts / ``pitch_mm``
========================  ==============================================================
``checkerboard``          inner corners per row x per column; square side
``circles``               circles per row x per column; centre-to-centre distance
``asymmetric_circles``    circles per row x number of rows (OpenCV's layout: odd rows
                          shifted by one pitch); ``pitch_mm`` is the row-to-row distance,
                          circles in one row are ``2 * pitch_mm`` apart
``charuco``               squares per row x per column; square side, with
                          ``marker_mm`` the ArUco marker side and ``dictionary`` an
                          OpenCV predefined dictionary name (``"DICT_4X4_50"``)
========================  ==============================================================

Circle grids under projected patterns: a detected circle centre is the centre of the
imaged ellipse, which is not the image of the circle's centre (a perspective bias of a few
hundredths of a pixel on a tilted board), and the circle's dark print decodes poorly. The
calibration workflows correct the bias and read the projector coordinates over the bright
board around each circle (:mod:`lightscan.calibrate.circles`); read that way, circle
centres are more accurate than checkerboard corners in both the camera and the projector
(on the virtual rig by 20-45 %: see :func:`lightscan.calibrate.workflow.compare_boards`),
while read like corners they are not.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from lightscan._core.boards import BOARD_KINDS, Board
from lightscan._core.errors import InputError, ShapeError
from lightscan._core.types import ImageSize

__all__ = ["BOARD_KINDS", "Board", "BoardDetection", "detect_board"]

#: Half size of the cornerSubPix search window (px) for corners; scaled down for small squares.
SUBPIX_HALF_WINDOW_PX = 10
_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)


@dataclass(frozen=True, eq=False)
class BoardDetection:
    """The board features found in one image.

    Attributes
    ----------
    found : bool
        The board was found (for ChArUco: at least ``min_points`` corners).
    image_points : (N, 2) float64
        Sub-pixel feature positions ``(u, v)`` (px); empty ``(0, 2)`` when not found.
    point_ids : (N,) int64
        Index of each feature into :meth:`Board.object_points` (all of them, in order,
        for full-board detections).
    image_size : ImageSize
    reason : str
        Why the board was not found (empty when found).
    """

    found: bool
    image_points: np.ndarray
    point_ids: np.ndarray
    image_size: ImageSize
    reason: str = ""

    def __post_init__(self) -> None:
        pts = np.asarray(self.image_points, dtype=np.float64).reshape(-1, 2)
        ids = np.asarray(self.point_ids, dtype=np.int64).reshape(-1)
        if len(ids) != len(pts):
            raise ShapeError(f"BoardDetection.point_ids: expected {len(pts)} ids, got {len(ids)}")
        object.__setattr__(self, "image_points", pts)
        object.__setattr__(self, "point_ids", ids)

    @property
    def n_points(self) -> int:
        return len(self.point_ids)

    @classmethod
    def not_found(cls, image_size: ImageSize, reason: str) -> BoardDetection:
        return cls(False, np.zeros((0, 2)), np.zeros(0, dtype=np.int64), image_size, reason)


def _as_gray_u8(image: np.ndarray) -> np.ndarray:
    """8-bit grey image for OpenCV's detectors, stretched to the 0.1 / 99.9 % percentiles."""
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] == 3:
        img = cv2.cvtColor(img.astype(np.float32), cv2.COLOR_RGB2GRAY)
    if img.ndim != 2:
        raise ShapeError(f"image: expected a (H, W) grey or (H, W, 3) colour image, got shape {img.shape}")
    f = img.astype(np.float32)
    lo, hi = np.percentile(f, [0.1, 99.9])
    if not np.isfinite(hi - lo) or hi - lo <= 0:
        return np.zeros(img.shape, dtype=np.uint8)
    return np.clip((f - lo) * (255.0 / (hi - lo)), 0, 255).astype(np.uint8)


def _subpix_window(points: np.ndarray, pattern: tuple[int, int]) -> int:
    """A cornerSubPix half window that stays inside the squares: a third of the smallest corner spacing."""
    c, r = pattern
    grid = points.reshape(r, c, 2)
    d = []
    if c > 1:
        d.append(np.linalg.norm(np.diff(grid, axis=1), axis=-1).min())
    if r > 1:
        d.append(np.linalg.norm(np.diff(grid, axis=0), axis=-1).min())
    spacing = float(min(d)) if d else 3.0 * SUBPIX_HALF_WINDOW_PX
    return int(max(2, min(SUBPIX_HALF_WINDOW_PX, spacing // 2.5)))


def _orient(points: np.ndarray, pattern: tuple[int, int]) -> np.ndarray:
    """Put the first corner nearest the image's top-left, so symmetric boards get one numbering in all views.

    A checkerboard (or symmetric grid) is the same after a half turn, and OpenCV may number it
    from either end; reversing the order is the half turn.
    """
    if points[0, 0] + points[0, 1] > points[-1, 0] + points[-1, 1]:
        return points[::-1].copy()
    return points


def detect_board(
    image: np.ndarray, board: Board, *, refine: bool = True, min_points: int = 6, orient: bool = True
) -> BoardDetection:
    """Find ``board`` in ``image`` with sub-pixel refinement.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) array
        Any dtype; it is stretched to 8 bits for detection, refinement runs on the float image.
    board : Board
    refine : bool
        Refine corners with ``cv2.cornerSubPix`` (circle centres are already sub-pixel).
    min_points : int
        ChArUco: fewest corners accepted (and at least 6, enough for a homography).
    orient : bool
        For checkerboards and symmetric grids, number the features from the end nearest
        the image's top-left corner (their numbering is otherwise ambiguous by a half turn).

    Returns
    -------
    BoardDetection
        ``found=False`` with a reason when the board is not in the image.

    Raises
    ------
    ShapeError
        If ``image`` is not a 2-D grey or 3-channel image.
    InputError
        If ``board`` is not a :class:`Board`.
    """
    if not isinstance(board, Board):
        raise InputError(f"board: expected a Board, got {type(board).__name__}")
    gray = _as_gray_u8(image)
    size = ImageSize(gray.shape[1], gray.shape[0])
    pattern = board.pattern_size
    if board.kind == "charuco":
        return _detect_charuco(gray, board, size, max(6, int(min_points)))
    if board.kind == "checkerboard":
        flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        ok, corners = cv2.findChessboardCorners(gray, pattern, flags=flags)
        if not ok:
            ok, corners = cv2.findChessboardCornersSB(gray, pattern, flags=cv2.CALIB_CB_EXHAUSTIVE)
        if not ok or corners is None or len(corners) != board.n_points:
            return BoardDetection.not_found(size, f"no {pattern[0]}x{pattern[1]} checkerboard corners found")
        pts = corners.reshape(-1, 2).astype(np.float32)
        if refine:
            half = _subpix_window(pts.astype(np.float64), pattern)
            src = np.asarray(image, dtype=np.float32) if np.asarray(image).ndim == 2 else gray.astype(np.float32)
            refined = cv2.cornerSubPix(src, pts.reshape(-1, 1, 2), (half, half), (-1, -1), _SUBPIX_CRITERIA)
            pts = np.asarray(refined, dtype=np.float32).reshape(-1, 2)
        pts64 = pts.astype(np.float64)
        if orient:
            pts64 = _orient(pts64, pattern)
        return BoardDetection(True, pts64, np.arange(board.n_points), size)
    flag = cv2.CALIB_CB_SYMMETRIC_GRID if board.kind == "circles" else cv2.CALIB_CB_ASYMMETRIC_GRID
    # circles are dark on a bright board: the blob detector looks for dark blobs by default
    ok, centres = cv2.findCirclesGrid(gray, pattern, flags=flag | cv2.CALIB_CB_CLUSTERING)
    if not ok:
        ok, centres = cv2.findCirclesGrid(gray, pattern, flags=flag)
    if not ok or centres is None or len(centres) != board.n_points:
        return BoardDetection.not_found(size, f"no {pattern[0]}x{pattern[1]} {board.kind.replace('_', ' ')} grid found")
    pts64 = centres.reshape(-1, 2).astype(np.float64)
    if orient and board.kind == "circles":
        pts64 = _orient(pts64, pattern)
    return BoardDetection(True, pts64, np.arange(board.n_points), size)


def _detect_charuco(gray: np.ndarray, board: Board, size: ImageSize, min_points: int) -> BoardDetection:
    detector = cv2.aruco.CharucoDetector(board.aruco_board())
    corners, ids, _marker_corners, _marker_ids = detector.detectBoard(gray)
    if ids is None or corners is None or len(ids) < min_points:
        n = 0 if ids is None else len(ids)
        return BoardDetection.not_found(size, f"only {n} ChArUco corners found, need {min_points}")
    return BoardDetection(True, corners.reshape(-1, 2).astype(np.float64), ids.reshape(-1).astype(np.int64), size)
