"""A non-flat calibration board: a low-order surface estimated with the calibration, and whether it helps.

A printed board glued on a plate is rarely flat to better than a few tenths of a millimetre,
and a calibration that assumes it is bends its errors into the rig. Here the board's height
is modelled as a polynomial of total degree 2 to ``degree`` in the board coordinates
(centred on the board and divided by its half size, so the coefficients are heights in mm at
the board's edge); the constant and linear terms are left out because the board pose absorbs
them.

:func:`calibrate_with_board_shape` alternates: calibrate with the current shape (the joint
refinement uses the shaped board points, see ``joint_object_points`` of
:func:`~lightscan.calibrate.projector.calibrate_projector_camera`), triangulate every view
with it, fit the shape to the heights of the points above the shaped board after a rigid fit
(:func:`estimate_board_shape`), repeat.

Whether it helps is decided by cross-validation (:func:`compare_board_models`): each view is
held out, the flat and the shaped model are both calibrated from the others (the shape from
those views only) and the held-out view is measured against each model's board. The shaped
board is *preferred* when it lowers the mean held-out corner RMS by more than
:data:`MIN_IMPROVEMENT` (relative) without raising the largest held-out scale error.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from lightscan._core.errors import InputError
from lightscan._core.types import ImageSize
from lightscan.calibrate.projector import ProjectorView, StereoCalibration, calibrate_projector_camera
from lightscan.calibrate.trust import _similarity, check_board_points, triangulate_points

__all__ = [
    "MIN_IMPROVEMENT",
    "BoardModelComparison",
    "BoardShape",
    "ShapedCalibration",
    "calibrate_with_board_shape",
    "compare_board_models",
    "estimate_board_shape",
]

#: The shaped board must lower the mean held-out corner RMS by this fraction to be preferred.
MIN_IMPROVEMENT = 0.05


def _terms(degree: int) -> list[tuple[int, int]]:
    return [(t - j, j) for t in range(2, degree + 1) for j in range(t + 1)]


@dataclass(frozen=True)
class BoardShape:
    """Height of the board above its plane, ``z = Σ c_ij x'^i y'^j`` over ``2 <= i + j <= degree``.

    Attributes
    ----------
    degree : int
        2 to 4.
    coefficients : tuple of float
        ``c_ij`` (mm) in the order ``(2,0), (1,1), (0,2), (3,0), ...``.
    centre_mm, half_size_mm : tuple of float
        ``x' = (x - centre_x) / half_x``, ``y' = (y - centre_y) / half_y`` (board mm).
    """

    degree: int
    coefficients: tuple[float, ...]
    centre_mm: tuple[float, float]
    half_size_mm: tuple[float, float]

    def __post_init__(self) -> None:
        if isinstance(self.degree, bool) or not isinstance(self.degree, int) or not 2 <= self.degree <= 4:
            raise InputError(f"BoardShape.degree: expected 2, 3 or 4, got {self.degree!r}")
        n = len(_terms(self.degree))
        if len(self.coefficients) != n:
            raise InputError(
                f"BoardShape.coefficients: expected {n} values for degree {self.degree}, got {len(self.coefficients)}"
            )
        if not all(h > 0 for h in self.half_size_mm):
            raise InputError(f"BoardShape.half_size_mm: expected positive values, got {self.half_size_mm!r}")
        object.__setattr__(self, "coefficients", tuple(float(c) for c in self.coefficients))

    @classmethod
    def flat(cls, object_points: np.ndarray, degree: int = 2) -> BoardShape:
        """A flat board of the extent of ``object_points`` (N, 3)."""
        obj = np.asarray(object_points, dtype=np.float64)
        lo, hi = obj[:, :2].min(axis=0), obj[:, :2].max(axis=0)
        centre = (lo + hi) / 2
        half = np.maximum((hi - lo) / 2, 1e-9)
        return cls(degree, (0.0,) * len(_terms(degree)), (float(centre[0]), float(centre[1])),
                   (float(half[0]), float(half[1])))  # fmt: skip

    def design(self, object_points: np.ndarray) -> np.ndarray:
        obj = np.asarray(object_points, dtype=np.float64)
        x = (obj[:, 0] - self.centre_mm[0]) / self.half_size_mm[0]
        y = (obj[:, 1] - self.centre_mm[1]) / self.half_size_mm[1]
        return np.stack([x**i * y**j for i, j in _terms(self.degree)], axis=1)

    def apply(self, object_points: np.ndarray) -> np.ndarray:
        """The board points with their heights (mm)."""
        obj = np.array(object_points, dtype=np.float64)
        obj[:, 2] = self.design(obj) @ np.asarray(self.coefficients)
        return obj

    def peak_to_valley_mm(self, object_points: np.ndarray) -> float:
        z = self.apply(object_points)[:, 2]
        return float(z.max() - z.min())

    def to_dict(self) -> dict[str, Any]:
        return {"degree": self.degree, "coefficients": list(self.coefficients),
                "centre_mm": list(self.centre_mm), "half_size_mm": list(self.half_size_mm)}  # fmt: skip

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> BoardShape:
        try:
            cx, cy = (float(v) for v in data["centre_mm"])
            hx, hy = (float(v) for v in data["half_size_mm"])
            return cls(int(data["degree"]), tuple(float(c) for c in data["coefficients"]), (cx, cy), (hx, hy))
        except KeyError as exc:
            raise InputError(f"BoardShape: missing key {exc}") from None


def _shaped(views: Sequence[ProjectorView], shape: BoardShape) -> list[ProjectorView]:
    return [replace(v, object_points=shape.apply(v.object_points)) for v in views]


def estimate_board_shape(
    calibration: StereoCalibration, views: Sequence[ProjectorView], shape: BoardShape
) -> BoardShape:
    """One update of the board's shape from the views triangulated with a calibration.

    Each view (its board points already shaped by ``shape``) is triangulated, fitted rigidly to
    its shaped board, and the heights of the points above it (along the board normal) are
    fitted, over all views at once, by the shape's polynomial plus a plane per view.

    Raises
    ------
    InputError
        No view with at least 4 points decoded in both devices.
    """
    rows, heights, n_views = [], [], 0
    blocks = []
    for v in views:
        ok = v.projector_valid
        if ok.sum() < 4:
            continue
        pts = triangulate_points(calibration, v.image_points[ok], v.projector_points[ok])
        obj = shape.apply(v.object_points[ok])
        good = np.all(np.isfinite(pts), axis=1)
        pts, obj = pts[good], obj[good]
        _, rot, t = _similarity(obj, pts, with_scale=False)
        local = (pts - t) @ rot  # board frame
        rows.append(shape.design(obj))
        heights.append(local[:, 2] - obj[:, 2])
        blocks.append(np.column_stack([np.ones(len(obj)), obj[:, 0], obj[:, 1]]))
        n_views += 1
    if not n_views:
        raise InputError("views: expected at least one view with 4 points decoded in both devices, got none")
    n_terms = rows[0].shape[1]
    total = sum(len(h) for h in heights)
    a = np.zeros((total, n_terms + 3 * n_views))
    start = 0
    for k, (r, b) in enumerate(zip(rows, blocks, strict=True)):
        a[start : start + len(r), :n_terms] = r
        a[start : start + len(r), n_terms + 3 * k : n_terms + 3 * k + 3] = b
        start += len(r)
    coef, *_ = np.linalg.lstsq(a, np.concatenate(heights), rcond=None)
    return replace(shape, coefficients=tuple(np.asarray(shape.coefficients) + coef[:n_terms]))


@dataclass(frozen=True, eq=False)
class ShapedCalibration:
    """A calibration with the board's shape estimated alongside.

    Attributes
    ----------
    calibration : StereoCalibration
    shape : BoardShape
    views : tuple of ProjectorView
        The views with the shaped board points (for :func:`~lightscan.calibrate.trust.self_check`).
    """

    calibration: StereoCalibration
    shape: BoardShape
    views: tuple[ProjectorView, ...]


def calibrate_with_board_shape(
    views: Sequence[ProjectorView],
    camera_size: ImageSize,
    projector_size: ImageSize,
    *,
    degree: int = 2,
    rounds: int = 4,
    **calibrate_kwargs: Any,
) -> ShapedCalibration:
    """Calibrate a camera and a projector and the shape of a non-flat board (see the module notes).

    Parameters
    ----------
    views : sequence of ProjectorView
        Views of the (nominally flat) board.
    camera_size, projector_size : ImageSize
    degree : int
        Highest total degree of the board's polynomial (2..4).
    rounds : int
        Alternations of calibration and shape.
    **calibrate_kwargs
        Further arguments of :func:`~lightscan.calibrate.projector.calibrate_projector_camera`.

    Returns
    -------
    ShapedCalibration

    Raises
    ------
    InputError, CalibrationError
        Bad arguments, too few views.
    """
    views = list(views)
    if not views:
        raise InputError("views: expected board views, got none")
    if isinstance(rounds, bool) or not isinstance(rounds, int) or rounds < 1:
        raise InputError(f"rounds: expected a positive integer, got {rounds!r}")
    shape = BoardShape.flat(views[0].object_points, degree)
    cal = calibrate_projector_camera(views, camera_size, projector_size, **calibrate_kwargs)
    for _ in range(rounds):
        shape = estimate_board_shape(cal, _shaped(views, shape), shape)
        shaped = {v.name: shape.apply(v.object_points) for v in views}
        cal = calibrate_projector_camera(
            views, camera_size, projector_size, joint_object_points=shaped, **calibrate_kwargs
        )
    return ShapedCalibration(cal, shape, tuple(_shaped(views, shape)))


@dataclass(frozen=True)
class BoardModelComparison:
    """Held-out errors of the flat and the shaped board model (see the module notes).

    Attributes
    ----------
    names : tuple of str
        The held-out views.
    flat_corner_rms_um, shaped_corner_rms_um : tuple of float
    flat_scale_ppm, shaped_scale_ppm : tuple of float
    shape : BoardShape
        The shape estimated from every view.
    prefer_shaped : bool
    """

    names: tuple[str, ...]
    flat_corner_rms_um: tuple[float, ...]
    shaped_corner_rms_um: tuple[float, ...]
    flat_scale_ppm: tuple[float, ...]
    shaped_scale_ppm: tuple[float, ...]
    shape: BoardShape
    prefer_shaped: bool

    def to_dict(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d["shape"] = self.shape.to_dict()
        return d


def compare_board_models(
    views: Sequence[ProjectorView],
    camera_size: ImageSize,
    projector_size: ImageSize,
    *,
    degree: int = 2,
    rounds: int = 3,
    **calibrate_kwargs: Any,
) -> BoardModelComparison:
    """Leave-one-view-out: the flat board against the shaped one (shape from the training views only).

    Raises
    ------
    InputError, CalibrationError
        Fewer than 4 views, or a fold that cannot be calibrated.
    """
    views = list(views)
    if len(views) < 4:
        raise InputError(f"views: expected at least 4 views to compare board models, got {len(views)}")
    names, fc, sc, fs, ss = [], [], [], [], []
    for k, held in enumerate(views):
        train = views[:k] + views[k + 1 :]
        flat = calibrate_projector_camera(train, camera_size, projector_size, **calibrate_kwargs)
        shaped = calibrate_with_board_shape(train, camera_size, projector_size, degree=degree, rounds=rounds,
                                            **calibrate_kwargs)  # fmt: skip
        ok = held.projector_valid
        b_flat = check_board_points(
            held.name, held.object_points[ok],
            triangulate_points(flat, held.image_points[ok], held.projector_points[ok]),
        )  # fmt: skip
        b_shaped = check_board_points(
            held.name, shaped.shape.apply(held.object_points[ok]),
            triangulate_points(shaped.calibration, held.image_points[ok], held.projector_points[ok]),
        )  # fmt: skip
        names.append(held.name)
        fc.append(b_flat.corner_rms_um)
        sc.append(b_shaped.corner_rms_um)
        fs.append(b_flat.scale_error_ppm)
        ss.append(b_shaped.scale_error_ppm)
    full = calibrate_with_board_shape(views, camera_size, projector_size, degree=degree, rounds=rounds,
                                      **calibrate_kwargs)  # fmt: skip
    better = float(np.mean(sc)) < (1 - MIN_IMPROVEMENT) * float(np.mean(fc))
    no_worse_scale = max(abs(x) for x in ss) <= max(abs(x) for x in fs)
    return BoardModelComparison(tuple(names), tuple(fc), tuple(sc), tuple(fs), tuple(ss), full.shape,
                                bool(better and no_worse_scale))  # fmt: skip
