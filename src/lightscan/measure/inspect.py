"""Inspections: step height, distance and angle between features, flatness, volume, pin coplanarity.

Pure functions on point sets (``(N, 3)``, mm), scan point maps and fit results
(:mod:`lightscan.measure.fit`). Each returns a frozen result with the measured ``value``,
its standard ``uncertainty`` (k = 1, ``None`` where no model gives one), the ``unit``,
the fits it used and ``to_dict`` / ``records`` (rows for the results store).

======================== ============================================================ ======
function                 value                                                        unit
======================== ============================================================ ======
:func:`step_height`      distance of the top region's centroid from the base plane     mm
                         (positive when the top is nearer the camera), and the angle
                         between the two planes
:func:`distance`         distance between two features (point, plane, line, sphere or  mm
                         circle centre, cylinder axis)
:func:`angle`            angle between two features' directions (plane and circle      rad
                         normals, lines, cylinder axes)
:func:`flatness`         range of the residuals to the least-squares plane, optionally mm
                         after discarding the 0.3 % largest (VDI/VDE 2634-2)
:func:`volume_above`     volume between a reference plane and the surface: each        mm^3
                         pixel's footprint on the plane, or a gridded height map
:func:`pin_coplanarity`  max - min of the pin tops' distances to their common plane;   mm
                         pins found by :func:`detect_pins` or given as regions
======================== ============================================================ ======

Uncertainties propagate the fits' covariances (:mod:`lightscan.measure.fit`: from the
residual scatter, or from per-point ``sigma_mm``, scaled by the fit's ``chi2_reduced``
when the scatter is larger than that sigma says) through each value by its Jacobian
(numerical central differences on the fits' parameter vectors). They are the noise part
only: noise correlated between neighbouring pixels (blur, fringe width) makes the true
uncertainty larger, and calibration errors are not in them.

Examples
--------
>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> xy = rng.uniform(-5, 5, (400, 2))
>>> base = np.column_stack([xy, 150 + rng.normal(0, 0.005, 400)])
>>> top = np.column_stack([xy + 20, 148 + rng.normal(0, 0.005, 400)])
>>> r = step_height(base, top)
>>> round(r.value, 3), bool(r.uncertainty < 0.002)
(2.0, True)
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.validation import check_choice, check_positive, check_range
from lightscan.measure.fit import CircleFit, CylinderFit, FitResult, LineFit, PlaneFit, SphereFit, fit_plane
from lightscan.measure.roi import ROI, ScanPoints

__all__ = [
    "DEFAULT_EXCLUDE_FRACTION",
    "AngleResult",
    "CoplanarityResult",
    "DistanceResult",
    "FlatnessResult",
    "InspectionResult",
    "PinDetection",
    "PinResult",
    "StepHeightResult",
    "VolumeResult",
    "angle",
    "detect_pins",
    "distance",
    "flatness",
    "pin_coplanarity",
    "step_height",
    "volume_above",
]

#: Fraction of an artefact's points VDI/VDE 2634-2 lets a flatness test discard as outliers.
DEFAULT_EXCLUDE_FRACTION = 0.003
#: Relative step of the numerical Jacobians (times ``max(1, |parameter|)``).
_JACOBIAN_STEP = 1e-6
#: Two directions closer than this angle (rad) count as parallel (distance between parallel lines/planes).
PARALLEL_RAD = 1e-6
#: Fewest points a fitted region must keep.
MIN_REGION_POINTS = 3

Feature = Any  # PlaneFit | SphereFit | CylinderFit | CircleFit | LineFit | (3,) point


# =========================================================================== results
@dataclass(frozen=True, kw_only=True)
class InspectionResult:
    """What every inspection returns.

    Attributes
    ----------
    quantity : str
        Name of the measured quantity (``"step_height"``, ``"flatness"`` ...).
    value : float
        The measured value, in ``unit``.
    uncertainty : float or None
        Standard uncertainty (k = 1), in ``unit``; ``None`` where no model gives one.
    unit : str
    fits : tuple of FitResult
        The fits the value was computed from.
    """

    quantity: str
    value: float
    uncertainty: float | None
    unit: str
    fits: tuple[FitResult, ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.quantity, str) or not self.quantity:
            raise InputError(f"quantity: expected a non-empty str, got {self.quantity!r}")
        object.__setattr__(self, "value", float(self.value))
        if not math.isfinite(self.value):
            raise InputError(f"{self.quantity}: the measured value is not finite ({self.value})")
        if self.uncertainty is not None:
            u = float(self.uncertainty)
            if not u >= 0:
                raise InputError(f"uncertainty: expected a number >= 0 or None, got {self.uncertainty!r}")
            object.__setattr__(self, "uncertainty", u)
        fits = tuple(self.fits)
        for f in fits:
            if not isinstance(f, FitResult):
                raise InputError(f"fits: expected FitResult items, got {type(f).__name__}")
        object.__setattr__(self, "fits", fits)

    def _details(self) -> dict[str, Any]:
        return {}

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: quantity, value, uncertainty, unit, the details of the inspection and the fits (without residuals)."""
        out: dict[str, Any] = {
            "quantity": self.quantity,
            "value": self.value,
            "uncertainty": self.uncertainty,
            "unit": self.unit,
        }
        out.update(self._details())
        out["fits"] = [_fit_summary(f) for f in self.fits]
        return out

    def records(
        self, *, lower_limit: float | None = None, upper_limit: float | None = None, feature: str | None = None
    ) -> list[Any]:
        """Rows for the results store: the value (judged against the limits when given) and its companions."""
        from lightscan.measure.store import MeasurementRecord

        passed = _judge(self.value, lower_limit, upper_limit)
        rows = [
            MeasurementRecord(
                self.quantity,
                self.value,
                self.unit,
                self.uncertainty,
                lower_limit,
                upper_limit,
                passed,
                feature,
                _json_extra(self._details()),
            )
        ]
        rows.extend(self._extra_records())
        return rows

    def _extra_records(self) -> list[Any]:
        return []


def _judge(value: float, lower: float | None, upper: float | None) -> bool | None:
    if lower is None and upper is None:
        return None
    return (lower is None or value >= lower) and (upper is None or value <= upper)


def _json_extra(d: Mapping[str, Any]) -> dict[str, Any]:
    """Small scalar details only (the store's extra column), lists of numbers kept short."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, (bool, int, float, str)) or v is None:
            out[k] = v if not (isinstance(v, float) and not math.isfinite(v)) else None
    return out


def _fit_summary(f: FitResult) -> dict[str, Any]:
    d = f.to_dict()
    for key in ("residuals_mm", "inliers", "covariance"):
        d.pop(key, None)
    return d


@dataclass(frozen=True, kw_only=True)
class StepHeightResult(InspectionResult):
    """A step height: the top region's centroid's distance from the base plane.

    Attributes
    ----------
    angle_rad : float
        Angle between the two fitted planes (rad): the step is well defined when small.
    at_mm : (3,) array
        Where it was measured: the top region's centroid (mm).
    base, top : PlaneFit
    """

    angle_rad: float
    at_mm: np.ndarray
    base: PlaneFit
    top: PlaneFit

    def _details(self) -> dict[str, Any]:
        return {
            "angle_rad": self.angle_rad,
            "at_mm": np.asarray(self.at_mm).tolist(),
            "base_rms_mm": self.base.rms_mm,
            "top_rms_mm": self.top.rms_mm,
            "base_points": self.base.n_inliers,
            "top_points": self.top.n_inliers,
        }

    def _extra_records(self) -> list[Any]:
        from lightscan.measure.store import MeasurementRecord

        return [MeasurementRecord("step_angle", self.angle_rad, "rad", feature="base/top")]


@dataclass(frozen=True, kw_only=True)
class DistanceResult(InspectionResult):
    """A distance between two features (mm); ``kinds`` names them (``"point"``, ``"plane"``, ``"line"``)."""

    kinds: tuple[str, str]
    signed_mm: float | None = None

    def _details(self) -> dict[str, Any]:
        return {"kind_a": self.kinds[0], "kind_b": self.kinds[1], "signed_mm": self.signed_mm}


@dataclass(frozen=True, kw_only=True)
class AngleResult(InspectionResult):
    """An angle between two features (rad, in [0, pi/2]); ``kinds`` names them."""

    kinds: tuple[str, str]

    def _details(self) -> dict[str, Any]:
        return {"kind_a": self.kinds[0], "kind_b": self.kinds[1], "degrees": math.degrees(self.value)}


@dataclass(frozen=True, kw_only=True)
class FlatnessResult(InspectionResult):
    """Flatness: range of the residuals to the least-squares plane of the kept points.

    Attributes
    ----------
    n_points, n_excluded : int
        Points given, and points discarded (largest ``|residual|``) before the range.
    rms_mm : float
        RMS residual of the kept points.
    plane : PlaneFit
        The least-squares plane of the kept points.
    residuals_mm : (N,) array
        Every given point's signed residual to ``plane`` (mm).
    kept : (N,) bool
    """

    n_points: int
    n_excluded: int
    rms_mm: float
    plane: PlaneFit
    residuals_mm: np.ndarray
    kept: np.ndarray

    def _details(self) -> dict[str, Any]:
        return {"n_points": self.n_points, "n_excluded": self.n_excluded, "rms_mm": self.rms_mm}


@dataclass(frozen=True, kw_only=True)
class VolumeResult(InspectionResult):
    """Volume between a reference plane and the surface above it (mm^3).

    Attributes
    ----------
    method : {"footprint", "grid"}
        How the heights were integrated (see :func:`volume_above`).
    above_mm3, below_mm3 : float
        Integral of the positive and of the negative heights (``value = above - below``).
    n_samples : int
        Pixels (footprint) or grid cells holding points (grid) integrated.
    area_mm2 : float
        Area of the reference plane they cover.
    height_map_mm : array
        Height above the plane: per camera pixel ``(H, W)`` (footprint) or per grid cell
        ``(R, C)`` (grid); NaN where nothing was integrated.
    cell_mm : float or None
        Side of the grid cells (grid method).
    origin_mm : (2,) array or None
        In-plane coordinates of the first cell's corner along ``axes`` (grid method).
    axes : (2, 3) array
        In-plane unit axes of the reference plane (world).
    reference : PlaneFit
    """

    method: str
    above_mm3: float
    below_mm3: float
    n_samples: int
    area_mm2: float
    height_map_mm: np.ndarray
    cell_mm: float | None
    origin_mm: np.ndarray | None
    axes: np.ndarray
    reference: PlaneFit

    def _details(self) -> dict[str, Any]:
        return {
            "method": self.method,
            "above_mm3": self.above_mm3,
            "below_mm3": self.below_mm3,
            "n_samples": self.n_samples,
            "area_mm2": self.area_mm2,
            "cell_mm": self.cell_mm,
        }


@dataclass(frozen=True)
class PinResult:
    """One pin of a coplanarity inspection.

    Attributes
    ----------
    index : int
    centre_mm : (3,) array
        Centre of the pin's fitted top (centroid of its inlier points, mm).
    deviation_mm : float
        Signed distance of the centre to the common plane (positive toward the camera).
    uncertainty_mm : float
        Standard uncertainty of the pin top's height at its centre (from its plane fit).
    n_points : int
    flagged : bool
        ``|deviation_mm|`` beyond the tolerance.
    fit : PlaneFit
        The plane fitted to the pin's top.
    pixel_mask : (H, W) bool or None
        The pixels used, when the points came from a scan.
    """

    index: int
    centre_mm: np.ndarray
    deviation_mm: float
    uncertainty_mm: float
    n_points: int
    flagged: bool
    fit: PlaneFit
    pixel_mask: np.ndarray | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "centre_mm": np.asarray(self.centre_mm).tolist(),
            "deviation_mm": self.deviation_mm,
            "uncertainty_mm": self.uncertainty_mm,
            "n_points": self.n_points,
            "flagged": self.flagged,
            "top_rms_mm": self.fit.rms_mm,
        }


@dataclass(frozen=True, kw_only=True)
class CoplanarityResult(InspectionResult):
    """Pin coplanarity: ``max - min`` of the pin tops' distances to their common plane.

    Attributes
    ----------
    pins : tuple of PinResult
    common : PlaneFit
        The plane through the pin-top centres (LSQ or RANSAC).
    tolerance_mm : float
        A pin whose ``|deviation|`` exceeds it is flagged.
    """

    pins: tuple[PinResult, ...]
    common: PlaneFit
    tolerance_mm: float

    @property
    def flagged(self) -> tuple[int, ...]:
        """Indices of the flagged pins."""
        return tuple(p.index for p in self.pins if p.flagged)

    @property
    def deviations_mm(self) -> np.ndarray:
        return np.array([p.deviation_mm for p in self.pins])

    def _details(self) -> dict[str, Any]:
        return {"n_pins": len(self.pins), "tolerance_mm": self.tolerance_mm, "n_flagged": len(self.flagged)}

    def to_dict(self) -> dict[str, Any]:
        out = super().to_dict()
        out["flagged"] = list(self.flagged)
        out["pins"] = [p.to_dict() for p in self.pins]
        return out

    def _extra_records(self) -> list[Any]:
        from lightscan.measure.store import MeasurementRecord

        return [
            MeasurementRecord(
                "pin_deviation",
                p.deviation_mm,
                "mm",
                p.uncertainty_mm,
                -self.tolerance_mm,
                self.tolerance_mm,
                not p.flagged,
                f"pin {p.index}",
                {"n_points": p.n_points, "centre_mm": np.asarray(p.centre_mm).tolist()},
            )
            for p in self.pins
        ]


# =========================================================================== helpers
def _points(points_mm: Any, name: str, need: int = MIN_REGION_POINTS) -> np.ndarray:
    p = np.asarray(points_mm, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ShapeError(f"{name}: expected points of shape (N, 3), got {p.shape}")
    p = p[np.all(np.isfinite(p), axis=1)]
    if len(p) < need:
        raise InputError(f"{name}: expected at least {need} finite points, got {len(p)}")
    return p


def _region_points(x: Any, name: str) -> PlaneFit | np.ndarray:
    """A PlaneFit as it is, else the finite ``(N, 3)`` points of a region (checked before any fit)."""
    if isinstance(x, PlaneFit):
        return x
    if isinstance(x, FitResult):
        raise InputError(f"{name}: expected points (N, 3) or a PlaneFit, got a {type(x).__name__}")
    return _points(x, name)


def _fit_region(
    x: PlaneFit | np.ndarray, name: str, method: str, threshold_mm: float | None, rng: Any, **kw: Any
) -> PlaneFit:
    """Fit a plane to a region's points; the fit's errors name the region."""
    if isinstance(x, PlaneFit):
        return x
    try:
        return fit_plane(x, method=method, threshold_mm=threshold_mm, rng=rng, **kw)  # type: ignore[arg-type]
    except InputError as exc:
        raise InputError(f"{name}: {exc}") from None


def _cov(fit: FitResult) -> np.ndarray:
    """The fit's covariance, scaled by ``chi2_reduced`` when that exceeds 1 (a stated sigma too small for the scatter)."""
    chi2 = fit.chi2_reduced
    return fit.covariance * max(1.0, chi2) if chi2 is not None else fit.covariance


def _plane_height_var(plane: PlaneFit, at_mm: np.ndarray) -> float:
    """Variance of the plane's signed height ``normal . x + offset`` at the point ``at_mm`` (mm^2)."""
    g = np.array([*at_mm, 1.0])
    return float(g @ _cov(plane) @ g)


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 0 else v


# -- features as parameter vectors ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Element:
    """A feature reduced to geometry: ``kind`` in point / line / plane, a point and a direction, a covariance."""

    kind: Literal["point", "line", "plane"]
    vector: np.ndarray
    covariance: np.ndarray
    build: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]] = field(repr=False)
    fit: FitResult | None = None


def _element(x: Feature, name: str, want: Literal["location", "direction"]) -> _Element:
    """The feature as the geometric element distances (``location``) or angles (``direction``) use."""
    zero = np.zeros(3)
    if isinstance(x, PlaneFit):
        centroid = x.point_mm.copy()

        def plane_build(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            # the plane n . p + offset = 0 of the (perturbed) parameters; its reference point is the
            # fitted centroid projected onto it
            norm = float(np.linalg.norm(v[:3]))
            nrm, off = v[:3] / norm, v[3] / norm
            return centroid - (float(nrm @ centroid) + off) * nrm, nrm

        return _Element("plane", np.array([*x.normal, x.offset_mm]), _cov(x), plane_build, x)
    if isinstance(x, LineFit):
        if x.point_mm.shape != (3,):
            raise InputError(f"{name}: expected a 3-D line, got a 2-D LineFit")
        return _Element("line", np.array([*x.point_mm, *x.direction]), _cov(x), lambda v: (v[:3], _unit(v[3:])), x)
    if isinstance(x, CylinderFit):
        cov = _cov(x)[:6, :6]
        vec = np.array([*x.axis_point_mm, *x.axis_direction])
        return _Element("line", vec, cov, lambda v: (v[:3], _unit(v[3:6])), x)
    if isinstance(x, SphereFit):
        if want == "direction":
            raise InputError(f"{name}: a sphere has no direction to measure an angle to")
        return _Element("point", x.centre_mm.copy(), _cov(x)[:3, :3], lambda v: (v[:3], zero), x)
    if isinstance(x, CircleFit):
        if x.normal is None:
            raise InputError(f"{name}: expected a 3-D circle, got a 2-D CircleFit")
        if want == "direction":
            # the circle's plane: its normal through its centre
            vec = np.array([*x.centre_mm, *x.normal])
            return _Element("plane", vec, _cov(x)[:6, :6], lambda v: (v[:3], _unit(v[3:6])), x)
        return _Element("point", x.centre_mm.copy(), _cov(x)[:3, :3], lambda v: (v[:3], zero), x)
    if isinstance(x, FitResult):
        raise InputError(f"{name}: unsupported fit {type(x).__name__}")
    try:
        p = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        p = np.full(1, np.nan)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise InputError(
            f"{name}: expected a fit result (plane, line, sphere, cylinder, circle) or a finite (3,) point, "
            f"got {type(x).__name__} of shape {np.shape(x)}"
        )
    if want == "direction":
        raise InputError(f"{name}: a point has no direction to measure an angle to")
    return _Element("point", p, np.zeros((3, 3)), lambda v: (v[:3], zero))


def _propagate(fn: Callable[[np.ndarray, np.ndarray], float], a: _Element, b: _Element) -> tuple[float, float]:
    """Value and standard uncertainty of ``fn(vector_a, vector_b)`` (central-difference Jacobians)."""
    value = fn(a.vector, b.vector)
    var = 0.0
    for which, el in ((0, a), (1, b)):
        if not np.any(el.covariance):
            continue
        g = np.zeros(el.vector.size)
        for i in range(el.vector.size):
            h = _JACOBIAN_STEP * max(1.0, abs(float(el.vector[i])))
            up, dn = el.vector.copy(), el.vector.copy()
            up[i] += h
            dn[i] -= h
            if which == 0:
                g[i] = (fn(up, b.vector) - fn(dn, b.vector)) / (2 * h)
            else:
                g[i] = (fn(a.vector, up) - fn(a.vector, dn)) / (2 * h)
        var += float(g @ el.covariance @ g)
    return value, math.sqrt(max(var, 0.0))


def _fits_of(*els: _Element) -> tuple[FitResult, ...]:
    return tuple(e.fit for e in els if e.fit is not None)


# =========================================================================== step height
def step_height(
    base: Any,
    top: Any,
    *,
    method: Literal["lsq", "ransac"] = "lsq",
    threshold_mm: float | None = None,
    rng: np.random.Generator | int | None = 0,
) -> StepHeightResult:
    """The height of a step: distance from the base plane to the top region, at the top's centroid.

    Parameters
    ----------
    base, top : (N, 3) array_like or PlaneFit
        The two regions' points (mm; NaN rows are dropped) or their fitted planes.
    method, threshold_mm, rng
        Plane fits of point inputs (see :func:`lightscan.measure.fit.fit_plane`).

    Returns
    -------
    StepHeightResult
        ``value`` = ``base.normal . (top.point_mm - base.point_mm)`` (mm; positive when the
        top is nearer the camera, the normals pointing toward it), ``uncertainty`` from both
        plane fits' covariances at that point, ``angle_rad`` between the planes.

    Raises
    ------
    InputError
        Fewer than 3 finite points in a region, or a fit of another kind.
    ShapeError
        Points not of shape (N, 3).
    """
    base_in, top_in = _region_points(base, "base"), _region_points(top, "top")
    b = _fit_region(base_in, "base", method, threshold_mm, rng)
    t = _fit_region(top_in, "top", method, threshold_mm, rng)
    at = t.point_mm
    value = float(b.distance(at[None])[0])
    u = math.sqrt(_plane_height_var(b, at) + _plane_height_var(t, at))
    ang = float(np.arccos(np.clip(abs(float(b.normal @ t.normal)), 0.0, 1.0)))
    return StepHeightResult(
        quantity="step_height",
        value=value,
        uncertainty=u,
        unit="mm",
        fits=(b, t),
        angle_rad=ang,
        at_mm=at,
        base=b,
        top=t,
    )


# =========================================================================== distance and angle
def _dist_point_point(pa: np.ndarray, pb: np.ndarray) -> float:
    return float(np.linalg.norm(pa - pb))


def _dist_point_line(p: np.ndarray, q: np.ndarray, d: np.ndarray) -> float:
    w = p - q
    return float(np.linalg.norm(w - (w @ d) * d))


def _dist_line_line(p1: np.ndarray, d1: np.ndarray, p2: np.ndarray, d2: np.ndarray) -> float:
    c = np.cross(d1, d2)
    nc = float(np.linalg.norm(c))
    if nc < PARALLEL_RAD:
        return _dist_point_line(p2, p1, d1)
    return float(abs((p2 - p1) @ c) / nc)


def distance(a: Feature, b: Feature) -> DistanceResult:
    """Distance between two features, with its standard uncertainty from their fits.

    ============== ============== =====================================================
    a              b              distance
    ============== ============== =====================================================
    point          point          ``|p_a - p_b|``
    point          line           perpendicular distance to the line
    point          plane          ``|n . (p - q)|`` (``signed_mm``: signed, + toward the camera)
    line           line           closest approach (parallel lines: point to line)
    line or plane  plane          from b's reference point (line point / plane centroid)
                                  to plane a: meaningful for (near-)parallel elements
    ============== ============== =====================================================

    Points are ``(3,)`` arrays (no uncertainty), sphere centres and 3-D circle centres;
    lines are :class:`~lightscan.measure.fit.LineFit` (3-D) and cylinder axes; planes are
    :class:`~lightscan.measure.fit.PlaneFit`. The order of ``a`` and ``b`` only matters
    for two planes or a plane and a line (measured at the second one's point).

    Raises
    ------
    InputError
        A feature of another kind (2-D fits, anything else).
    """
    ea, eb = _element(a, "a", "location"), _element(b, "b", "location")
    # cases: (point, any), (line, line), (plane, line), (plane, plane)
    swapped = (eb.kind == "point" and ea.kind != "point") or (ea.kind == "line" and eb.kind == "plane")
    first, second = (eb, ea) if swapped else (ea, eb)
    signed: float | None = None
    kinds = (first.kind, second.kind)

    def fn(va: np.ndarray, vb: np.ndarray) -> float:
        pa, da = first.build(va)
        pb, db = second.build(vb)
        if kinds == ("point", "point"):
            return _dist_point_point(pa, pb)
        if kinds == ("point", "line"):
            return _dist_point_line(pa, pb, db)
        if kinds == ("point", "plane"):
            return abs(float((pa - pb) @ db))
        if kinds == ("line", "line"):
            return _dist_line_line(pa, da, pb, db)
        # (plane, line) or (plane, plane): b's point to plane a
        return abs(float((pb - pa) @ da))

    value, u = _propagate(fn, first, second)
    if kinds == ("point", "plane"):
        pa, _ = first.build(first.vector)
        pb, db = second.build(second.vector)
        signed = float((pa - pb) @ db)
    elif kinds[0] == "plane":
        pa, da = first.build(first.vector)
        pb, _ = second.build(second.vector)
        signed = float((pb - pa) @ da)
    return DistanceResult(
        quantity="distance",
        value=value,
        uncertainty=u,
        unit="mm",
        fits=_fits_of(ea, eb),
        kinds=(ea.kind, eb.kind),
        signed_mm=signed,
    )


def angle(a: Feature, b: Feature) -> AngleResult:
    """Angle between two features' directions (rad, in ``[0, pi/2]``), with its standard uncertainty.

    Plane-plane: between the normals; line-line: between the directions (cylinder axes
    count as lines); line-plane: between the line and the plane (``pi/2`` minus the angle
    to the normal). 3-D circles count as their plane.

    Raises
    ------
    InputError
        A point or sphere (no direction), a 2-D fit, anything else.
    """
    ea, eb = _element(a, "a", "direction"), _element(b, "b", "direction")
    mixed = (ea.kind == "plane") != (eb.kind == "plane")

    def fn(va: np.ndarray, vb: np.ndarray) -> float:
        _, da = ea.build(va)
        _, db = eb.build(vb)
        c = min(1.0, abs(float(da @ db)))
        ang = math.acos(c)
        return math.pi / 2 - ang if mixed else ang

    value, u = _propagate(fn, ea, eb)
    return AngleResult(
        quantity="angle", value=value, uncertainty=u, unit="rad", fits=_fits_of(ea, eb), kinds=(ea.kind, eb.kind)
    )


# =========================================================================== flatness
def flatness(
    points_mm: Any,
    *,
    exclude_fraction: float = 0.0,
    sigma_mm: Any = None,
) -> FlatnessResult:
    """Flatness: the range of signed residuals to the least-squares plane.

    With ``exclude_fraction`` > 0 (VDI/VDE 2634-2 allows 0.003 = 0.3 %,
    :data:`DEFAULT_EXCLUDE_FRACTION`) the ``ceil(fraction * N)`` points of largest
    ``|residual|`` are discarded, the plane is fitted again to the rest and the range is
    taken over the rest; how many were discarded is reported.

    The range is an extreme-value statistic: it grows with the number of points (for
    Gaussian noise ``sigma`` about 7.8 ``sigma`` on ~20 000 points); ``uncertainty`` is
    ``None``. Report it with ``n_points``.

    Parameters
    ----------
    points_mm : (N, 3) array_like
        Points of the plane (mm); NaN rows are dropped.
    exclude_fraction : float
        In ``[0, 0.5)``.
    sigma_mm : float or (N,) array, optional
        Per-point standard deviation (weights of the plane fit).

    Raises
    ------
    InputError
        Fewer than 3 points (left), or ``exclude_fraction`` out of range.
    ShapeError
        Points not of shape (N, 3).
    """
    raw = np.asarray(points_mm, dtype=np.float64)
    if raw.ndim != 2 or raw.shape[1] != 3:
        raise ShapeError(f"points_mm: expected points of shape (N, 3), got {raw.shape}")
    finite = np.all(np.isfinite(raw), axis=1)
    p = raw[finite]
    sigma: np.ndarray | None = None
    if sigma_mm is not None:
        s = np.asarray(sigma_mm, dtype=np.float64)
        if s.ndim and s.shape != (raw.shape[0],):
            raise ShapeError(f"sigma_mm: expected a scalar or shape ({raw.shape[0]},), got {s.shape}")
        sigma = s if s.ndim == 0 else s[finite]
    frac = check_range(exclude_fraction, 0.0, 0.5, "exclude_fraction")
    if frac >= 0.5:
        raise InputError(f"exclude_fraction: expected a fraction in [0, 0.5), got {exclude_fraction!r}")
    if len(p) < MIN_REGION_POINTS:
        raise InputError(f"points_mm: expected at least {MIN_REGION_POINTS} finite points, got {len(p)}")
    plane = fit_plane(p, sigma_mm=sigma)
    kept = np.ones(len(p), bool)
    n_ex = math.ceil(frac * len(p)) if frac > 0 else 0
    if n_ex:
        order = np.argsort(-np.abs(plane.residuals_mm), kind="stable")
        kept[order[:n_ex]] = False
        if kept.sum() < MIN_REGION_POINTS:
            raise InputError(f"exclude_fraction: leaves {int(kept.sum())} points, fewer than {MIN_REGION_POINTS}")
        plane = fit_plane(p[kept], sigma_mm=sigma if sigma is None or sigma.ndim == 0 else sigma[kept])
    res = plane.distance(p)
    r_kept = res[kept]
    full_res = np.full(raw.shape[0], np.nan)
    full_res[finite] = res
    full_kept = np.zeros(raw.shape[0], bool)
    full_kept[finite] = kept
    return FlatnessResult(
        quantity="flatness",
        value=float(r_kept.max() - r_kept.min()),
        uncertainty=None,
        unit="mm",
        fits=(plane,),
        n_points=len(p),
        n_excluded=int(n_ex),
        rms_mm=float(np.sqrt(np.mean(r_kept**2))),
        plane=plane,
        residuals_mm=full_res,
        kept=full_kept,
    )


# =========================================================================== volume
def _median_spacing(uv: np.ndarray) -> float:
    """Median distance of each (sub-sampled) point to its nearest neighbour, in the plane (mm)."""
    sample = uv if len(uv) <= 5000 else uv[:: max(1, len(uv) // 5000)]
    d, _ = cKDTree(uv).query(sample, k=2)
    s = float(np.median(d[:, 1]))
    return s if s > 0 else 1.0


def _in_plane_axes(n: np.ndarray) -> np.ndarray:
    e1 = _unit(np.cross(n, np.eye(3)[int(np.argmin(np.abs(n)))]))
    return np.stack([e1, np.cross(n, e1)])


def _region_mask(scan_points: Any, region: Any, valid: np.ndarray) -> np.ndarray:
    if region is None:
        return valid
    mask = np.asarray(region.select(scan_points) if isinstance(region, ROI) else region)
    if mask.dtype != np.bool_ or mask.shape != valid.shape:
        raise ShapeError(
            f"region: expected an ROI or a bool mask of shape {valid.shape}, got {mask.dtype} {mask.shape}"
        )
    return mask & valid


#: Polynomial degree of the pixel solid-angle model (a pinhole's cos^3 falloff and mild distortion).
_SOLID_ANGLE_DEGREE = 3


def _pixel_solid_angles(pts: np.ndarray, valid: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """``(H, W)`` solid angle (sr) of each pixel, from the ray directions of the valid points.

    The points of a scan lie on their pixels' camera rays, so ``(p - centre) / |p - centre|``
    is each valid pixel's ray direction whatever the surface; where a pixel and its right
    and lower neighbours are valid, the cross product of the direction steps is its solid
    angle. A polynomial in ``(u, v)`` fitted to those fills in every pixel.
    """
    d = pts - centre
    norm = np.linalg.norm(d, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        d = d / norm
    ok = valid[:-1, :-1] & valid[1:, :-1] & valid[:-1, 1:]
    if ok.sum() < 20:
        raise InputError("points: expected a scan with at least 20 pixels whose right and lower neighbours are valid")
    du = d[:-1, 1:] - d[:-1, :-1]
    dv = d[1:, :-1] - d[:-1, :-1]
    omega = np.linalg.norm(np.cross(du, dv), axis=-1)[ok]
    rows, cols = np.nonzero(ok)
    h, w = valid.shape
    # pixel centre of the cell spanned by the steps: (c + 0.5, r + 0.5)
    uu, vv = (cols + 0.5) / w - 0.5, (rows + 0.5) / h - 0.5
    step = max(1, omega.size // 50_000)

    def design(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return np.column_stack(
            [a**i * b**j for i in range(_SOLID_ANGLE_DEGREE + 1) for j in range(_SOLID_ANGLE_DEGREE + 1 - i)]
        )

    coef, *_ = np.linalg.lstsq(design(uu[::step], vv[::step]), omega[::step], rcond=None)
    gr, gc = np.mgrid[0:h, 0:w]
    return (design(gc.ravel() / w - 0.5, gr.ravel() / h - 0.5) @ coef).reshape(h, w)


def volume_above(
    points: Any,
    reference_plane: PlaneFit,
    *,
    region: Any = None,
    method: Literal["auto", "footprint", "grid"] = "auto",
    cell_mm: float | None = None,
    sigma_mm: float | None = None,
    camera_centre_mm: Any = (0.0, 0.0, 0.0),
) -> VolumeResult:
    """Volume between a reference plane and the measured surface (mm^3).

    The height of a point is its signed distance to ``reference_plane`` (positive toward
    the camera). Two ways to integrate it:

    ``"footprint"`` (scans; the default for them)
        Each valid pixel of the region contributes its height times its footprint on the
        reference plane: ``omega R^2 / |d . n|`` for a pixel of solid angle ``omega`` whose
        ray ``d`` meets the surface at distance ``R`` (exact for faces parallel to the
        plane, the usual case of steps, blocks and pins). The pixels' solid angles come
        from the ray directions of the scan itself (its points lie on the camera rays from
        ``camera_centre_mm``: the camera's centre in the scan's frame, the origin for a
        lightscan scan's camera 0). Ground hidden behind an edge has no pixels and adds
        nothing, as it should.
    ``"grid"`` (point sets; the default for them)
        The points are binned into square cells of ``cell_mm`` on the plane; each cell
        holding points contributes its mean height times the cell's area. Ground hidden
        next to a raised edge leaves the edge cells with only the upper points: the
        result is biased up by about ``perimeter x height x hidden width / 2``.

    The signed sum is the value (``above_mm3`` and ``below_mm3`` are the two parts), so
    noise on the plane averages out instead of adding up. What has no points (shadows,
    occlusions, the region's outside) adds nothing: choose the region so that what is
    missing lies on the reference plane.

    Parameters
    ----------
    points : ScanPoints or (N, 3) array_like
        A scan's point map or a region's points (mm).
    reference_plane : PlaneFit
    region : ROI or (H, W) bool, optional
        Pixels of a scan to integrate (default: every valid pixel).
    method : {"auto", "footprint", "grid"}
    cell_mm : float, optional
        Grid cell side; default twice the median point spacing (about four points a cell).
    sigma_mm : float, optional
        Standard deviation of a point's height; default the scan's per-pixel sigma, else
        the reference plane's residual RMS.
    camera_centre_mm : (3,) array_like
        Camera centre in the points' frame (footprint method).

    Returns
    -------
    VolumeResult
        ``value`` in mm^3; ``uncertainty`` from the height noise of each sample and the
        reference plane's covariance. Edge pixels mixing two heights are not in it: they
        add about ``perimeter x height x pixel footprint / 4`` of either sign.

    Raises
    ------
    InputError
        Too few points, ``reference_plane`` not a PlaneFit, a bad method or cell size,
        the footprint method for a point set.
    ShapeError
        A region of another size than the scan.
    """
    if not isinstance(reference_plane, PlaneFit):
        raise InputError(f"reference_plane: expected a PlaneFit, got {type(reference_plane).__name__}")
    check_choice(method, ("auto", "footprint", "grid"), "method")
    is_scan = isinstance(points, ScanPoints)
    how = ("footprint" if is_scan else "grid") if method == "auto" else method
    if how == "footprint" and not is_scan:
        raise InputError("method: 'footprint' needs a scan's point map (ScanPoints), got a point set; use 'grid'")
    if sigma_mm is not None:
        sigma_mm = check_positive(sigma_mm, "sigma_mm")
    if is_scan:
        pts, valid = _scan_map(points, "points")
        mask = _region_mask(points, region, valid)
        if mask.sum() < MIN_REGION_POINTS:
            raise InputError(f"region: expected at least {MIN_REGION_POINTS} valid pixels, got {int(mask.sum())}")
        sig_map = points.sigma_mm
        sig = None if sig_map is None else np.asarray(sig_map, dtype=np.float64)[mask]
        if how == "footprint":
            centre = np.asarray(camera_centre_mm, dtype=np.float64).reshape(3)
            return _volume_footprint(pts, valid, mask, sig, reference_plane, sigma_mm, centre)
        p = pts[mask]
    else:
        if region is not None:
            raise InputError("region: only for a scan's point map; select the points of a point set beforehand")
        p, sig = _points(points, "points"), None
    return _volume_grid(p, sig, reference_plane, cell_mm, sigma_mm)


def _noise_sigma(sig: np.ndarray | None, sigma_mm: float | None, plane: PlaneFit, n: int) -> np.ndarray:
    if sigma_mm is not None:
        return np.full(n, sigma_mm)
    if sig is not None:
        return np.where(np.isfinite(sig), sig, plane.rms_mm)
    return np.full(n, plane.rms_mm)


def _volume_footprint(
    pts: np.ndarray,
    valid: np.ndarray,
    mask: np.ndarray,
    sig: np.ndarray | None,
    plane: PlaneFit,
    sigma_mm: float | None,
    centre: np.ndarray,
) -> VolumeResult:
    omega = _pixel_solid_angles(pts, valid, centre)[mask]
    p = pts[mask]
    ray = p - centre
    r = np.linalg.norm(ray, axis=1)
    cos = np.abs(ray @ plane.normal) / r
    area = omega * r * r / np.maximum(cos, 1e-3)
    h = plane.distance(p)
    above = float(np.sum(np.clip(h, 0, None) * area))
    below = float(-np.sum(np.clip(h, None, 0) * area))
    s = _noise_sigma(sig, sigma_mm, plane, len(h))
    g = np.array([*(area[:, None] * p).sum(axis=0), float(area.sum())])
    u = math.sqrt(float(np.sum((area * s) ** 2)) + float(g @ _cov(plane) @ g))
    hmap = np.full(mask.shape, np.nan)
    hmap[mask] = h
    return VolumeResult(
        quantity="volume",
        value=above - below,
        uncertainty=u,
        unit="mm^3",
        fits=(plane,),
        method="footprint",
        above_mm3=above,
        below_mm3=below,
        n_samples=int(mask.sum()),
        area_mm2=float(area.sum()),
        height_map_mm=hmap,
        cell_mm=None,
        origin_mm=None,
        axes=_in_plane_axes(plane.normal),
        reference=plane,
    )


def _volume_grid(
    p: np.ndarray, sig: np.ndarray | None, plane: PlaneFit, cell_mm: float | None, sigma_mm: float | None
) -> VolumeResult:
    axes = _in_plane_axes(plane.normal)
    rel = p - plane.point_mm
    uv = rel @ axes.T
    h = rel @ plane.normal
    cell = 2.0 * _median_spacing(uv) if cell_mm is None else check_positive(cell_mm, "cell_mm")
    lo = uv.min(axis=0)
    ij = np.floor((uv - lo) / cell).astype(np.int64)
    shape = (int(ij[:, 0].max()) + 1, int(ij[:, 1].max()) + 1)
    if shape[0] * shape[1] > 50_000_000:
        raise InputError(f"cell_mm: {cell} mm gives a {shape[0]} x {shape[1]} grid; expected a coarser cell")
    flat = ij[:, 0] * shape[1] + ij[:, 1]
    size = shape[0] * shape[1]
    counts = np.bincount(flat, minlength=size)
    filled = counts > 0
    mean = np.full(size, np.nan)
    mean[filled] = np.bincount(flat, weights=h, minlength=size)[filled] / counts[filled]
    area = cell * cell
    above = float(np.sum(np.clip(mean[filled], 0, None)) * area)
    below = float(-np.sum(np.clip(mean[filled], None, 0)) * area)
    # noise: each cell's mean of its points' heights; the plane: its height at the cell centres
    s = _noise_sigma(sig, sigma_mm, plane, len(h))
    var_cells = np.bincount(flat, weights=s * s, minlength=size)[filled] / counts[filled] ** 2
    centres_uv = (np.column_stack(np.unravel_index(np.flatnonzero(filled), shape)) + 0.5) * cell + lo
    centres = plane.point_mm + centres_uv @ axes
    g = area * np.array([*centres.sum(axis=0), float(len(centres))])
    u = math.sqrt(area * area * float(var_cells.sum()) + float(g @ _cov(plane) @ g))
    return VolumeResult(
        quantity="volume",
        value=above - below,
        uncertainty=u,
        unit="mm^3",
        fits=(plane,),
        method="grid",
        above_mm3=above,
        below_mm3=below,
        n_samples=int(filled.sum()),
        area_mm2=float(filled.sum() * area),
        height_map_mm=mean.reshape(shape),
        cell_mm=float(cell),
        origin_mm=lo,
        axes=axes,
        reference=plane,
    )


# =========================================================================== pins
@dataclass(frozen=True)
class PinDetection:
    """Pins found on a scan: one pixel mask per pin top, and what they were found against.

    Attributes
    ----------
    masks : tuple of (H, W) bool
        Pin-top pixels (eroded away from the edges), ordered in rows top to bottom, each
        row left to right (camera image).
    centres_px : (N, 2) array
        ``(u, v)`` centroid of each mask.
    reference : PlaneFit
        The dominant plane the heights were measured from.
    height_map_mm : (H, W) array
        Each valid pixel's height above the local background (top-hat), NaN elsewhere.
    """

    masks: tuple[np.ndarray, ...]
    centres_px: np.ndarray
    reference: PlaneFit
    height_map_mm: np.ndarray

    @property
    def n_pins(self) -> int:
        return len(self.masks)


def _scan_map(scan_points: Any, name: str) -> tuple[np.ndarray, np.ndarray]:
    """The point map and valid mask of a ScanPoints (its own checks hold the shapes)."""
    if not isinstance(scan_points, ScanPoints):
        raise InputError(f"{name}: expected a ScanPoints (lightscan.measure.roi), got {type(scan_points).__name__}")
    return scan_points.points_mm, scan_points.valid


def _pixel_pitch_mm(pts: np.ndarray, valid: np.ndarray) -> float:
    """Median distance between horizontally adjacent valid pixels' points (mm)."""
    both = valid[:, 1:] & valid[:, :-1]
    if not both.any():
        raise InputError("scan_points: no two neighbouring valid pixels")
    d = np.linalg.norm(pts[:, 1:][both] - pts[:, :-1][both], axis=1)
    return float(np.median(d))


def _row_major(centres: np.ndarray, size_px: float) -> np.ndarray:
    """Order of ``(u, v)`` centres in rows (v within ``size_px`` of a row's first) top to bottom, then by u."""
    order = np.argsort(centres[:, 1], kind="stable")
    rows: list[list[int]] = []
    for k in order:
        if rows and abs(centres[k, 1] - centres[rows[-1][0], 1]) <= size_px:
            rows[-1].append(int(k))
        else:
            rows.append([int(k)])
    return np.array([k for row in rows for k in sorted(row, key=lambda j: centres[j, 0])], dtype=np.int64)


def detect_pins(
    scan_points: ScanPoints,
    *,
    min_height_mm: float = 0.3,
    max_pin_size_mm: float = 4.0,
    min_pixels: int = 20,
    edge_px: int = 2,
    rng: np.random.Generator | int | None = 0,
) -> PinDetection:
    """Find pin tops on a scan: regions standing above the board around them.

    Steps: the dominant plane of the scan (RANSAC) gives each valid pixel a height;
    gaps are filled from the nearest valid pixel; a morphological opening with a disc
    square wider than a pin (``max_pin_size_mm``) gives the background (the board) and the
    top-hat (height minus background) what stands on it. Connected components of
    ``top-hat > min_height_mm`` with at least ``min_pixels`` valid pixels are the pins;
    each is eroded by ``edge_px`` pixels so that the points mixed with the pin's sides
    are left out.

    Parameters
    ----------
    scan_points : ScanPoints
    min_height_mm : float
        Least height of a pin top above the board.
    max_pin_size_mm : float
        Larger than the largest pin top (diagonal), smaller than the board.
    min_pixels : int
        Components with fewer valid pixels (after erosion) are dropped.
    edge_px : int
        Erosion of each pin's mask (px).
    rng : Generator or int or None
        RANSAC draws of the dominant plane.

    Returns
    -------
    PinDetection

    Raises
    ------
    InputError
        Bad parameters, too few valid points, or no pin found.
    """
    pts, valid = _scan_map(scan_points, "scan_points")
    thr = check_positive(min_height_mm, "min_height_mm")
    size_mm = check_positive(max_pin_size_mm, "max_pin_size_mm")
    if isinstance(min_pixels, bool) or not isinstance(min_pixels, (int, np.integer)) or min_pixels < 3:
        raise InputError(f"min_pixels: expected an integer >= 3, got {min_pixels!r}")
    if isinstance(edge_px, bool) or not isinstance(edge_px, (int, np.integer)) or edge_px < 0:
        raise InputError(f"edge_px: expected an integer >= 0, got {edge_px!r}")
    if valid.sum() < 3 * min_pixels:
        raise InputError(f"scan_points: expected at least {3 * min_pixels} valid pixels, got {int(valid.sum())}")
    sample = pts[valid]
    step = max(1, len(sample) // 20_000)
    reference = fit_plane(sample[::step], method="ransac", rng=rng)
    height = np.full(valid.shape, np.nan)
    height[valid] = reference.distance(pts[valid])
    _, (ri, ci) = ndimage.distance_transform_edt(~valid, return_indices=True)
    filled = height[ri, ci]
    pitch = _pixel_pitch_mm(pts, valid)
    side = 2 * max(2, math.ceil(size_mm / pitch / 2) + 1) + 1
    # a square wider than any pin: the opening removes the pins and keeps the (larger) board
    background = ndimage.grey_opening(filled, size=(side, side))
    tophat = filled - background
    labels, n = ndimage.label(tophat > thr)
    masks: list[np.ndarray] = []
    erode = np.ones((3, 3), bool)
    for k in range(1, n + 1):
        m = labels == k
        if edge_px:
            m = ndimage.binary_erosion(m, erode, iterations=int(edge_px))
        m &= valid
        if m.sum() >= min_pixels:
            masks.append(m)
    if not masks:
        raise InputError(
            f"scan_points: no pin found (nothing stands more than min_height_mm={thr} mm above the board "
            f"over at least min_pixels={min_pixels} pixels)"
        )
    centres = np.array([[np.mean(np.nonzero(m)[1]), np.mean(np.nonzero(m)[0])] for m in masks])
    sizes = np.array([math.sqrt(m.sum()) for m in masks])
    order = _row_major(centres, float(np.median(sizes)))
    return PinDetection(tuple(masks[i] for i in order), centres[order], reference, np.where(valid, tophat, np.nan))


def _pin_points(
    scan_points: Any, pins: Any
) -> tuple[list[np.ndarray], list[np.ndarray | None], list[np.ndarray | None]]:
    """Points, sigma and pixel mask of each pin (ROIs, masks or point sets)."""
    out_p: list[np.ndarray] = []
    out_s: list[np.ndarray | None] = []
    out_m: list[np.ndarray | None] = []
    pts = valid = None
    if scan_points is not None:
        pts, valid = _scan_map(scan_points, "scan_points")
    for i, pin in enumerate(pins):
        name = f"pins[{i}]"
        if isinstance(pin, ROI) or (isinstance(pin, np.ndarray) and pin.dtype == np.bool_):
            if pts is None or valid is None:
                raise InputError(f"{name}: a region needs scan_points to select from")
            mask = np.asarray(pin.select(scan_points) if isinstance(pin, ROI) else pin, dtype=bool)
            if mask.shape != valid.shape:
                raise ShapeError(f"{name}: expected a mask of shape {valid.shape}, got {mask.shape}")
            mask = mask & valid
            sig = scan_points.sigma_mm
            out_p.append(pts[mask])
            out_s.append(None if sig is None else np.asarray(sig, dtype=np.float64)[mask])
            out_m.append(mask)
        else:
            out_p.append(_points(pin, name))
            out_s.append(None)
            out_m.append(None)
    return out_p, out_s, out_m


def pin_coplanarity(
    scan_points: ScanPoints | None,
    pins: Sequence[Any] | PinDetection | None = None,
    *,
    tolerance_mm: float,
    method: Literal["lsq", "ransac"] = "lsq",
    threshold_mm: float | None = None,
    pin_trim_sigma: float | None = 3.0,
    min_points: int = 10,
    rng: np.random.Generator | int | None = 0,
) -> CoplanarityResult:
    """Coplanarity of pin tops (e.g. the leads or pins of a component on a PCB).

    Each pin's top gets a least-squares plane (points beyond ``pin_trim_sigma`` RMS
    dropped: edge pixels mixed with the pin's side); its centre is the centroid of the
    points it kept. The common plane goes through the pin-top centres (least squares, or
    RANSAC so that a bent pin does not tilt it); each pin's deviation is its centre's
    signed distance to that plane, the coplanarity is ``max - min`` of the deviations,
    and a pin is flagged when ``|deviation| > tolerance_mm``.

    Parameters
    ----------
    scan_points : ScanPoints or None
        The scan (``None`` when every pin is given as a point set).
    pins : sequence, PinDetection or None
        Regions (ROIs with ``select``), ``(H, W)`` bool masks or ``(N, 3)`` point sets, one
        per pin; a :func:`detect_pins` result; ``None`` runs :func:`detect_pins`.
    tolerance_mm : float
    method : {"lsq", "ransac"}
        Fit of the common plane.
    threshold_mm : float, optional
        RANSAC inlier distance of the common plane (default ``tolerance_mm / 2``).
    pin_trim_sigma : float or None
        Trimming of each pin-top fit (``None``: none).
    min_points : int
        Fewest points a pin top must have.
    rng : Generator or int or None

    Returns
    -------
    CoplanarityResult
        ``uncertainty`` propagates each pin top's height uncertainty through the common
        plane's fit to ``max - min`` (the extreme pins held fixed).

    Raises
    ------
    InputError
        Fewer than 3 pins, a pin with fewer than ``min_points`` points, a bad tolerance.
    """
    tol = check_positive(tolerance_mm, "tolerance_mm")
    check_choice(method, ("lsq", "ransac"), "method")
    if pins is None:
        if scan_points is None:
            raise InputError("pins: expected regions or point sets when scan_points is None, got None")
        pins = detect_pins(scan_points, rng=rng)
    if isinstance(pins, PinDetection):
        pins = pins.masks
    pins = list(pins)
    if len(pins) < 3:
        raise InputError(f"pins: expected at least 3 pins for a common plane, got {len(pins)}")
    pts_list, sig_list, mask_list = _pin_points(scan_points, pins)
    fits: list[PlaneFit] = []
    for i, (p, s) in enumerate(zip(pts_list, sig_list, strict=True)):
        if len(p) < min_points:
            raise InputError(
                f"pins[{i}]: expected at least min_points={min_points} points on the pin top, got {len(p)}"
            )
        vp = None if s is None or scan_points is None else scan_points.viewpoint_mm
        fits.append(
            _fit_region(p, f"pins[{i}]", "lsq", None, rng, sigma_mm=s, trim_sigma=pin_trim_sigma, viewpoint_mm=vp)
        )
    centres = np.array([f.point_mm for f in fits])
    u_pins = np.array([math.sqrt(_plane_height_var(f, f.point_mm)) for f in fits])
    thr = threshold_mm if threshold_mm is not None else (tol / 2 if method == "ransac" else None)
    common = _fit_region(centres, "pins (common plane of the centres)", method, thr, rng)
    dev = common.distance(centres)
    i_max, i_min = int(np.argmax(dev)), int(np.argmin(dev))
    value = float(dev[i_max] - dev[i_min])
    u = _coplanarity_uncertainty(centres, common, u_pins, i_max, i_min)
    results = tuple(
        PinResult(
            i,
            centres[i],
            float(dev[i]),
            float(u_pins[i]),
            fits[i].n_inliers,
            bool(abs(dev[i]) > tol),
            fits[i],
            mask_list[i],
        )
        for i in range(len(fits))
    )
    return CoplanarityResult(
        quantity="coplanarity",
        value=value,
        uncertainty=u,
        unit="mm",
        fits=(common, *fits),
        pins=results,
        common=common,
        tolerance_mm=tol,
    )


def _coplanarity_uncertainty(
    centres: np.ndarray, common: PlaneFit, u_pins: np.ndarray, i_max: int, i_min: int
) -> float:
    """Propagate each pin's height uncertainty (along the common normal) through the linearized plane refit."""
    n = common.normal
    e1 = _unit(np.cross(n, np.eye(3)[int(np.argmin(np.abs(n)))]))
    e2 = np.cross(n, e1)
    rel = centres - common.point_mm
    x = np.column_stack([rel @ e1, rel @ e2, np.ones(len(centres))])
    inl = common.inliers
    xi = x[inl]
    # deviations d = z - X beta, beta from the inliers: d = M z
    sel = np.zeros((int(inl.sum()), len(centres)))
    sel[np.arange(int(inl.sum())), np.flatnonzero(inl)] = 1.0
    m = np.eye(len(centres)) - x @ np.linalg.pinv(xi.T @ xi) @ xi.T @ sel
    g = m[i_max] - m[i_min]
    return float(math.sqrt(np.sum((g * u_pins) ** 2)))
