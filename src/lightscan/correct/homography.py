"""One homography per projection board: board millimetres to projector pixels.

A board is planar, so the projector pixel that lands on a board point is a homography of
the point's board coordinates (exact for a projector without lens distortion, a close
approximation with it). Board coordinates are in mm in the board's own frame, ``x`` along
its width and ``y`` along its height, as an image on the board is read (``y`` down).
Each homography carries the board's *region*: the rectangle of board coordinates that
content is fitted into (by default the rectangle spanned by the points of interest, as in
the sensor boards whose sensors sit in the four corners).

:func:`fit_homography` estimates it from a board's correspondences with
``cv2.findHomography`` (plain least squares on all good points; with exactly four points
it is exact and the residual is zero, with more it is over-determined and the RMS
residual says how well the points agree). :func:`homographies_from_detection` does that
for every board of a detection and leaves failed boards out: a board reported as failed is
never warped.

Examples
--------
>>> import numpy as np
>>> board = np.array([[0.0, 0.0], [200.0, 0.0], [200.0, 150.0], [0.0, 150.0]])
>>> proj = np.array([[100.0, 80.0], [500.0, 90.0], [480.0, 400.0], [110.0, 380.0]])
>>> h = fit_homography(board, proj, board_id=0)
>>> np.round(h.board_to_projector(np.array([[200.0, 150.0]])), 6).tolist()
[[480.0, 400.0]]
>>> h.rms_px < 1e-9
True
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.validation import check_positive

if TYPE_CHECKING:
    from lightscan._core.sensor_boards import SensorBoard
    from lightscan.correct.model import DetectionResult

__all__ = [
    "MIN_POINTS",
    "BoardHomography",
    "apply_homography",
    "check_region",
    "fit_homography",
    "homographies_from_detection",
]

#: Fewest good correspondences a homography is fitted from (8 unknowns, two equations per point).
MIN_POINTS = 4
#: Smallest |det| of the normalized 2x2 part accepted (a degenerate, collinear set of points gives ~0).
_DEGENERATE_TOL = 1e-9


def apply_homography(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Map points ``(N, 2)`` through the 3x3 homography ``matrix``; ``(N, 2)`` float64.

    Raises
    ------
    ShapeError
        ``matrix`` is not 3x3 or ``points`` not ``(N, 2)``.
    """
    m = np.asarray(matrix, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64)
    if m.shape != (3, 3):
        raise ShapeError(f"matrix: expected shape (3, 3), got {m.shape}")
    if p.ndim != 2 or p.shape[1] != 2:
        raise ShapeError(f"points: expected shape (N, 2), got {p.shape}")
    q = p @ m[:, :2].T + m[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        return q[:, :2] / q[:, 2:3]


@dataclass(frozen=True, eq=False)
class BoardHomography:
    """The homography of one board and how well its correspondences fit it.

    ============== ======= ===============================================================
    attribute      unit    meaning
    ============== ======= ===============================================================
    board_id       --      the board's id
    proj_from_board --     (3, 3) homography, board mm -> projector px (``H[2, 2] = 1``)
    region_mm      mm      ``(x_min, y_min, x_max, y_max)``: the board rectangle content goes into
    rms_px         px      RMS distance between the measured and the fitted projector points
    max_px         px      largest of those distances
    n_points       --      good correspondences used (>= 4)
    ============== ======= ===============================================================

    Raises
    ------
    InputError, ShapeError
        Bad values (non-finite or singular matrix, negative residuals, too few points).
    """

    board_id: int
    proj_from_board: np.ndarray
    region_mm: tuple[float, float, float, float]
    rms_px: float
    max_px: float
    n_points: int

    def __post_init__(self) -> None:
        b = self.board_id
        if isinstance(b, bool) or not isinstance(b, (int, np.integer)) or b < 0:
            raise InputError(f"BoardHomography.board_id: expected an integer >= 0, got {b!r}")
        object.__setattr__(self, "board_id", int(b))
        m = np.array(self.proj_from_board, dtype=np.float64)
        if m.shape != (3, 3):
            raise ShapeError(f"BoardHomography.proj_from_board: expected shape (3, 3), got {m.shape}")
        if not np.all(np.isfinite(m)) or abs(np.linalg.det(m)) == 0:
            raise InputError("BoardHomography.proj_from_board: expected a finite, invertible 3x3 matrix")
        m.setflags(write=False)
        object.__setattr__(self, "proj_from_board", m)
        object.__setattr__(self, "region_mm", check_region(self.region_mm, "BoardHomography.region_mm"))
        for name in ("rms_px", "max_px"):
            object.__setattr__(
                self, name, check_positive(getattr(self, name), f"BoardHomography.{name}", allow_zero=True)
            )
        n = self.n_points
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < MIN_POINTS:
            raise InputError(f"BoardHomography.n_points: expected an integer >= {MIN_POINTS}, got {n!r}")
        object.__setattr__(self, "n_points", int(n))

    def board_to_projector(self, points_mm: np.ndarray) -> np.ndarray:
        """Projector px ``(N, 2)`` of board points ``(N, 2)`` in mm."""
        return apply_homography(self.proj_from_board, points_mm)

    def projector_to_board(self, points_px: np.ndarray) -> np.ndarray:
        """Board mm ``(N, 2)`` of projector points ``(N, 2)`` in px (the inverse homography)."""
        return apply_homography(np.linalg.inv(self.proj_from_board), points_px)

    @property
    def width_mm(self) -> float:
        """Width of the region (mm)."""
        return self.region_mm[2] - self.region_mm[0]

    @property
    def height_mm(self) -> float:
        """Height of the region (mm)."""
        return self.region_mm[3] - self.region_mm[1]

    def corners_mm(self) -> np.ndarray:
        """``(4, 2)`` board mm of the region's corners: top-left, top-right, bottom-right, bottom-left."""
        x0, y0, x1, y1 = self.region_mm
        return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])

    def corners_px(self) -> np.ndarray:
        """``(4, 2)`` projector px of the region's corners (order of :meth:`corners_mm`)."""
        return self.board_to_projector(self.corners_mm())

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready values (the matrix as nested lists)."""
        return {
            "board_id": self.board_id,
            "proj_from_board": self.proj_from_board.tolist(),
            "region_mm": list(self.region_mm),
            "rms_px": self.rms_px,
            "max_px": self.max_px,
            "n_points": self.n_points,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> BoardHomography:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        InputError
            Not a mapping, a key missing or a bad value.
        """
        if not isinstance(data, dict):
            raise InputError(f"BoardHomography: expected a mapping, got {type(data).__name__}")
        try:
            return cls(
                board_id=data["board_id"],
                proj_from_board=np.asarray(data["proj_from_board"], dtype=np.float64),
                region_mm=tuple(data["region_mm"]),
                rms_px=data["rms_px"],
                max_px=data["max_px"],
                n_points=data["n_points"],
            )
        except KeyError as exc:
            raise InputError(f"BoardHomography: missing key {exc.args[0]!r}") from None


def fit_homography(
    board_mm: np.ndarray,
    proj_px: np.ndarray,
    ok: np.ndarray | None = None,
    *,
    board_id: int,
    region_mm: tuple[float, float, float, float] | None = None,
) -> BoardHomography:
    """Fit the homography board mm -> projector px of one board from its correspondences.

    Parameters
    ----------
    board_mm : (K, 2) array_like
        Board coordinates of the points of interest (sensors, corners), mm.
    proj_px : (K, 2) array_like
        The projector pixel each one was found at; NaN where it was not read.
    ok : (K,) bool array_like, optional
        Which points are good (default: all finite ones). Points that are not finite are
        never used, whatever ``ok`` says.
    board_id : int
        The board's id.
    region_mm : (x_min, y_min, x_max, y_max), optional
        The board rectangle content goes into (mm); default: the rectangle spanned by
        all of ``board_mm`` (good or not).

    Returns
    -------
    BoardHomography
        With the RMS and largest residual (projector px) of the points used.

    Raises
    ------
    ShapeError
        ``board_mm``, ``proj_px`` or ``ok`` have the wrong shape.
    InputError
        Fewer than :data:`MIN_POINTS` good points, or the good points are degenerate
        (collinear: no homography).
    """
    src = np.asarray(board_mm, dtype=np.float64)
    dst = np.asarray(proj_px, dtype=np.float64)
    if src.ndim != 2 or src.shape[1] != 2:
        raise ShapeError(f"board_mm: expected shape (K, 2), got {src.shape}")
    if dst.shape != src.shape:
        raise ShapeError(f"proj_px: expected shape {src.shape} (one per board point), got {dst.shape}")
    good = np.all(np.isfinite(src), axis=1) & np.all(np.isfinite(dst), axis=1)
    if ok is not None:
        mask = np.asarray(ok)
        if mask.shape != (src.shape[0],) or mask.dtype != np.bool_:
            raise ShapeError(f"ok: expected a ({src.shape[0]},) bool array, got {mask.shape} {mask.dtype}")
        good &= mask
    n = int(good.sum())
    if n < MIN_POINTS:
        raise InputError(
            f"board {board_id!r}: expected at least {MIN_POINTS} good correspondences for a homography, got {n}"
        )
    s, d = src[good], dst[good]
    # collinear points give no homography: check the spread of the board points
    centred = (s - s.mean(axis=0)) / max(float(np.abs(s - s.mean(axis=0)).max()), 1e-300)
    if np.linalg.svd(centred, compute_uv=False)[-1] < _DEGENERATE_TOL * np.sqrt(n):
        raise InputError(f"board {board_id!r}: the {n} good board points are collinear; no homography")
    matrix, _ = cv2.findHomography(s, d, method=0)
    if matrix is None or not np.all(np.isfinite(matrix)):
        raise InputError(f"board {board_id!r}: the {n} correspondences give no homography (degenerate)")
    matrix = matrix / matrix[2, 2]
    residual = np.linalg.norm(apply_homography(matrix, s) - d, axis=1)
    if region_mm is None:
        finite = src[np.all(np.isfinite(src), axis=1)]
        lo, hi = finite.min(axis=0), finite.max(axis=0)
        region_mm = (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))
    return BoardHomography(
        board_id=board_id,
        proj_from_board=matrix,
        region_mm=region_mm,
        rms_px=float(np.sqrt(np.mean(residual**2))),
        max_px=float(residual.max()),
        n_points=n,
    )


def homographies_from_detection(
    detection: DetectionResult, boards: Sequence[SensorBoard] | None = None
) -> tuple[BoardHomography, ...]:
    """The homography of every board of ``detection`` that did not fail, in the detection's order.

    A board whose status is not ``"ok"`` is left out: it is never warped.

    Parameters
    ----------
    detection : DetectionResult
    boards : sequence of SensorBoard, optional
        The boards' descriptions: content then fills each whole board. Without them the
        region of a board is the rectangle spanned by its sensors.

    Raises
    ------
    InputError
        The good sensors of an ``"ok"`` board are degenerate (collinear), or a board of
        the detection is not among ``boards``.
    """
    by_id = {} if boards is None else {b.board_id: b for b in boards}
    out = []
    for b in detection.boards:
        if b.status != "ok":
            continue
        region = None
        if boards is not None:
            if b.board_id not in by_id:
                raise InputError(f"boards: expected a description of board {b.board_id}, got ids {sorted(by_id)}")
            desc = by_id[b.board_id]
            region = (0.0, 0.0, desc.width_mm, desc.height_mm)
        out.append(
            fit_homography(b.sensors_mm, b.proj_px, np.asarray(b.ok, dtype=bool), board_id=b.board_id, region_mm=region)
        )
    return tuple(out)


def check_region(value: Any, name: str) -> tuple[float, float, float, float]:
    """``value`` as ``(x_min, y_min, x_max, y_max)`` floats with ``x_min < x_max`` and ``y_min < y_max``.

    Raises
    ------
    InputError
        Not four finite numbers of a non-empty rectangle.
    """
    try:
        r = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        r = np.zeros(0)
    if r.shape != (4,) or not np.all(np.isfinite(r)) or not (r[0] < r[2] and r[1] < r[3]):
        raise InputError(f"{name}: expected (x_min, y_min, x_max, y_max) in mm of a non-empty rectangle, got {value!r}")
    return (float(r[0]), float(r[1]), float(r[2]), float(r[3]))
