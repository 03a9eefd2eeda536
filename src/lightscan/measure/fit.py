"""Geometric fits of planes, spheres, cylinders, circles and lines, with uncertainties.

Every fit minimizes the sum of squared **orthogonal** (geometric) distances of the points to
the element, weighted by ``1 / sigma_mm**2`` when per-point standard deviations are given.
Closed forms (weighted SVD) solve the plane and the line; the sphere, cylinder and circle
start from an algebraic or minimal-sample solution and are refined by
:func:`scipy.optimize.least_squares` (Levenberg-Marquardt).

==================== ================================== ================================================
function             residual of a point ``p``          parameters (``std`` / ``covariance`` names)
==================== ================================== ================================================
:func:`fit_plane`    ``normal . (p - point_mm)``        ``normal_{x,y,z}, offset_mm``
:func:`fit_sphere`   ``|p - c| - R``                    ``centre_{x,y,z}_mm, radius_mm``
:func:`fit_cylinder` distance to the axis ``- R``       ``axis_point_{x,y,z}_mm, axis_direction_{x,y,z},
                                                        radius_mm``
:func:`fit_circle`   in-plane radial distance ``- R``   ``centre_{x,y[,z]}_mm[, normal_{x,y,z}], radius_mm``
:func:`fit_line`     perpendicular distance (signed     ``point_{x,y[,z]}_mm, direction_{x,y[,z]}``
                     in 2-D)
==================== ================================== ================================================

Uncertainty
-----------
The fit linearizes the residuals in a minimal set of local parameters (two tilts and a
shift for a plane, the centre and radius for a sphere, ...) and propagates their
covariance to the reported parameters above (so the reported covariance of a unit vector is
singular along the vector: it has one constraint).

* ``sigma_mm`` **not given** (a-posteriori): ``covariance = s**2 (J^T J)^-1`` with
  ``s**2 = sum(r**2) / (m - k)`` the residual variance of the inliers (``m`` residuals,
  ``k`` free parameters); ``chi2_reduced`` is ``None``.
* ``sigma_mm`` **given** (a-priori): ``covariance = (J^T W J)^-1`` with
  ``W = diag(1 / sigma_mm**2)``, and ``chi2_reduced = sum((r / sigma_mm)**2) / (m - k)``.
  A ``chi2_reduced`` well above 1 says the stated sigma is too small (or the shape does not
  fit); multiply the covariance by it for the a-posteriori figure.

Both assume independent residuals and describe the noise only. Noise correlated between
neighbouring points would make the true scatter larger than this covariance says (on the
virtual rig the camera noise is white and the covariance matches the scatter of repeated
scans); systematic errors (calibration, triangulation tables, decoding bias on curved or
blurred surfaces) are not in it: add them for trueness.

``sigma_mm`` is the standard deviation along the measurement direction (the camera ray). By
default it is used as the standard deviation of each point's geometric residual: exact for a
surface seen head-on, an overestimate (conservative, ``chi2_reduced < 1``) where the surface
is seen obliquely. Give the plane, sphere and cylinder fits the camera centre
``viewpoint_mm`` (``(0, 0, 0)`` for camera 0's points in a scan's world frame) and they use
``sigma_i |cos theta_i|`` instead, ``theta_i`` the angle between point i's ray and the
fitted element's normal there (floored at :data:`MIN_OBLIQUITY_COS`), reweighting twice.

Robust fitting
--------------
``method="ransac"`` draws minimal samples (plane 3 points, sphere 4, cylinder 2 points with
their surface normals, circle 3, line 2), scores each candidate and refits the consensus by
the least squares above; the inliers are then re-evaluated on the refit (until stable, at
most :data:`MAX_CONSENSUS_ROUNDS` rounds). Inlier rule:

* ``threshold_mm`` given: ``|r| <= threshold_mm`` (MSAC scoring);
* else ``sigma_mm`` given: ``|r_i| <= 3 sigma_i`` per point (MSAC scoring);
* else: the candidate with the least median squared residual (LMedS, up to 50 % outliers)
  gives a robust scale ``s0 = 1.4826 (1 + 5 / (N - n_min)) sqrt(median r**2)`` over all N
  points and the threshold ``3 s0``; each refit re-estimates ``s0`` from its own residuals.

``trim_sigma`` (both methods, off by default) then removes, round by round, the inliers
whose ``|r_i|`` exceeds ``trim_sigma`` standard deviations (``sigma_i sqrt(max(chi2_reduced,
1))`` with ``sigma_mm``, the inlier RMS without) and refits, until no point is removed.

Examples
--------
>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> d = rng.normal(size=(500, 3)); d /= np.linalg.norm(d, axis=1, keepdims=True)
>>> pts = np.array([1.0, 2.0, 300.0]) + 12.5 * d + rng.normal(0, 0.01, (500, 3))
>>> fit = fit_sphere(pts)
>>> round(fit.radius_mm, 2), bool(fit.std["radius_mm"] < 0.002)
(12.5, True)
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial import cKDTree

from lightscan._core.errors import FileFormatError, InputError, ShapeError
from lightscan._core.validation import as_rng, check_choice, check_positive

__all__ = [
    "CircleFit",
    "CylinderFit",
    "FitResult",
    "LineFit",
    "PlaneFit",
    "SphereFit",
    "fit_circle",
    "fit_cylinder",
    "fit_from_dict",
    "fit_line",
    "fit_plane",
    "fit_sphere",
]

Method = Literal["lsq", "ransac"]
METHODS: tuple[str, ...] = ("lsq", "ransac")
#: ``method`` of a result: a fit's method, or ``"nominal"`` for an element given, not fitted.
RESULT_METHODS: tuple[str, ...] = (*METHODS, "nominal")

#: Result format version written by ``to_dict``.
FIT_FORMAT_VERSION = 1
#: RANSAC success probability used to size the number of draws.
RANSAC_CONFIDENCE = 0.999
#: Most RANSAC draws of one fit.
RANSAC_MAX_DRAWS = 2000
#: Outlier fraction the LMedS mode (no threshold, no sigma) is sized for.
LMEDS_OUTLIER_FRACTION = 0.5
#: Inlier threshold in standard deviations (sigma given, or the LMedS robust scale).
INLIER_SIGMAS = 3.0
#: Rounds of "refit, re-evaluate the inliers" after RANSAC.
MAX_CONSENSUS_ROUNDS = 5
#: Rounds of ``trim_sigma`` re-trimming.
MAX_TRIM_ROUNDS = 10
#: Relative singular value below which a point set is degenerate (collinear, coplanar ...).
DEGENERATE_RTOL = 1e-9
#: Condition number of J^T W J above which the parameters are not determined by the points.
MAX_CONDITION = 1e14
#: Floor of ``|cos theta|`` when ``viewpoint_mm`` projects sigma onto the residual direction: rays
#: within ~84 degrees of grazing count as 84 degrees (the decoded point also moves across its ray
#: there: blur and the pixel footprint, which the along-ray sigma does not describe).
MIN_OBLIQUITY_COS = 0.1
#: Reweighting rounds with ``viewpoint_mm`` (the normals of the first fit are close enough).
OBLIQUITY_ROUNDS = 2
#: Neighbours for the local surface normals of the cylinder's seeds.
NORMAL_NEIGHBOURS = 12


# =========================================================================== results


def _as_tuple_names(names: Any) -> tuple[str, ...]:
    return tuple(str(n) for n in names)


@dataclass(frozen=True, eq=False)
class FitResult:
    """Fields every fit result carries (see the module docstring for the uncertainty model).

    Attributes
    ----------
    residuals_mm : (N,) float64
        Signed geometric residual of every input point (mm), inliers and outliers.
    inliers : (N,) bool
        Points the final least-squares fit used.
    covariance : (k, k) float64
        Covariance of the parameters named by ``parameter_names`` (their units squared).
    parameter_names : tuple of str
        Names of the parameters, in the order of ``covariance``.
    chi2_reduced : float or None
        ``sum((r / sigma)**2) / dof`` over the inliers when ``sigma_mm`` was given, else ``None``.
    method : {"lsq", "ransac", "nominal"}
        ``"nominal"``: an element given by its parameters (e.g. :meth:`PlaneFit.nominal`), no
        points (``n_points`` 0) and zero covariance; use it as a reference.
    threshold_mm : float or None
        Scalar RANSAC inlier distance used (mm); ``None`` for ``"lsq"`` and for the per-point
        ``3 sigma_i`` rule.
    dof : int
        Degrees of freedom of the inlier fit (residuals minus free parameters).
    viewpoint_mm : (3,) float64 or None
        The camera centre ``sigma_mm`` was projected from (plane, sphere, cylinder fits), if given.
    """

    residuals_mm: np.ndarray
    inliers: np.ndarray
    covariance: np.ndarray
    parameter_names: tuple[str, ...]
    chi2_reduced: float | None
    method: str
    threshold_mm: float | None
    dof: int
    viewpoint_mm: np.ndarray | None = None

    kind: ClassVar[str] = ""

    def _check_common(self) -> None:
        r = np.asarray(self.residuals_mm, dtype=np.float64)
        inl = np.asarray(self.inliers, dtype=bool)
        if r.ndim != 1 or inl.shape != r.shape:
            raise ShapeError(
                f"{type(self).__name__}: expected residuals_mm and inliers of shape (N,), got {r.shape} and {inl.shape}"
            )
        k = len(self.parameter_names)
        cov = np.asarray(self.covariance, dtype=np.float64)
        if cov.shape != (k, k):
            raise ShapeError(f"{type(self).__name__}.covariance: expected shape ({k}, {k}), got {cov.shape}")
        check_choice(self.method, RESULT_METHODS, "method")
        object.__setattr__(self, "residuals_mm", r)
        object.__setattr__(self, "inliers", inl)
        object.__setattr__(self, "covariance", cov)
        object.__setattr__(self, "parameter_names", _as_tuple_names(self.parameter_names))
        if self.viewpoint_mm is not None:
            object.__setattr__(self, "viewpoint_mm", _vector3(self.viewpoint_mm, "viewpoint_mm"))

    @property
    def n_points(self) -> int:
        """Number of input points."""
        return int(self.residuals_mm.shape[0])

    @property
    def n_inliers(self) -> int:
        """Number of points the final fit used."""
        return int(np.count_nonzero(self.inliers))

    @property
    def rms_mm(self) -> float:
        """Root mean square residual over the inliers (mm)."""
        r = self.residuals_mm[self.inliers]
        return float(np.sqrt(np.mean(r * r))) if r.size else float("nan")

    @property
    def std(self) -> Mapping[str, float]:
        """Standard uncertainty of every parameter by name (square roots of the covariance diagonal)."""
        d = np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))
        return {n: float(s) for n, s in zip(self.parameter_names, d, strict=True)}

    @property
    def parameters(self) -> Mapping[str, float]:
        """Value of every parameter by name (same names and order as ``covariance``)."""
        return {n: float(v) for n, v in zip(self.parameter_names, self._vector(), strict=True)}

    def _vector(self) -> np.ndarray:
        raise NotImplementedError

    def distance(self, points_mm: np.ndarray) -> np.ndarray:
        """Signed geometric residual of new points (mm), as ``residuals_mm`` is for the fitted ones.

        Parameters
        ----------
        points_mm : (N, d) array_like
            Points in the frame of the fit (``d`` the fit's dimension).

        Returns
        -------
        (N,) float64

        Raises
        ------
        ShapeError
            For points of another shape.
        """
        return self._distance(_points_array(points_mm, (self._dim(),), "points_mm", allow_nan=True))

    def _dim(self) -> int:
        return 3

    def _distance(self, p: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary: the element, its uncertainties, the fit statistics and every residual."""
        out: dict[str, Any] = {"kind": self.kind, "version": FIT_FORMAT_VERSION}
        out.update(self._element_dict())
        out.update(
            {
                "method": self.method,
                "threshold_mm": self.threshold_mm,
                "n_points": self.n_points,
                "n_inliers": self.n_inliers,
                "rms_mm": self.rms_mm if self.n_inliers else None,
                "dof": self.dof,
                "chi2_reduced": _finite_or_none(self.chi2_reduced),
                "viewpoint_mm": None if self.viewpoint_mm is None else self.viewpoint_mm.tolist(),
                "parameter_names": list(self.parameter_names),
                "std": dict(self.std),
                "covariance": self.covariance.tolist(),
                "residuals_mm": self.residuals_mm.tolist(),
                "inliers": self.inliers.astype(int).tolist(),
            }
        )
        return out

    def _element_dict(self) -> dict[str, Any]:
        raise NotImplementedError

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> FitResult:
        """Rebuild a result from :meth:`to_dict` output.

        Raises
        ------
        FileFormatError
            For a dictionary of another kind, version or with fields missing.
        """
        if data.get("kind") != cls.kind:
            raise FileFormatError(f"{cls.__name__}.from_dict: expected kind {cls.kind!r}, got {data.get('kind')!r}")
        return _from_dict_common(cls, data)


def _finite_or_none(x: float | None) -> float | None:
    return x if x is not None and math.isfinite(x) else None


def _common_kwargs(data: Mapping[str, Any]) -> dict[str, Any]:
    if data.get("version") != FIT_FORMAT_VERSION:
        raise FileFormatError(f"fit result: expected version {FIT_FORMAT_VERSION}, got {data.get('version')!r}")
    try:
        return {
            "residuals_mm": np.asarray(data["residuals_mm"], dtype=np.float64),
            "inliers": np.asarray(data["inliers"], dtype=bool),
            "covariance": np.asarray(data["covariance"], dtype=np.float64),
            "parameter_names": _as_tuple_names(data["parameter_names"]),
            "chi2_reduced": None if data.get("chi2_reduced") is None else float(data["chi2_reduced"]),
            "method": str(data["method"]),
            "threshold_mm": None if data.get("threshold_mm") is None else float(data["threshold_mm"]),
            "dof": int(data["dof"]),
            "viewpoint_mm": None if data.get("viewpoint_mm") is None else np.asarray(data["viewpoint_mm"], np.float64),
        }
    except KeyError as exc:
        raise FileFormatError(f"fit result: missing field {exc.args[0]!r}") from None


def _element_value(value: Any) -> Any:
    if value is None or isinstance(value, bool):
        return value
    if isinstance(value, int | float):
        return float(value)
    return np.asarray(value, dtype=np.float64)


def _from_dict_common(cls: type[FitResult], data: Mapping[str, Any]) -> FitResult:
    kwargs = _common_kwargs(data)
    names: tuple[str, ...] = cls._element_fields  # type: ignore[attr-defined]
    missing = [n for n in names if n not in data]
    if missing:
        raise FileFormatError(f"{cls.__name__}.from_dict: missing field {missing[0]!r}")
    element = {n: _element_value(data[n]) for n in names}
    try:
        return cls(**element, **kwargs)
    except (InputError, TypeError) as exc:
        raise FileFormatError(f"{cls.__name__}.from_dict: {exc}") from None


def _nominal_common(names: tuple[str, ...]) -> dict[str, Any]:
    k = len(names)
    return {
        "residuals_mm": np.zeros(0),
        "inliers": np.zeros(0, bool),
        "covariance": np.zeros((k, k)),
        "parameter_names": names,
        "chi2_reduced": None,
        "method": "nominal",
        "threshold_mm": None,
        "dof": 0,
    }


def _unit(v: np.ndarray, name: str) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    n = float(np.linalg.norm(v))
    if not np.isfinite(n) or abs(n - 1.0) > 1e-6:
        raise InputError(f"{name}: expected a unit vector, got {v.tolist()} (norm {n})")
    return v


@dataclass(frozen=True, kw_only=True, eq=False)
class PlaneFit(FitResult):
    """A fitted plane ``normal . (p - point_mm) = 0``.

    Attributes
    ----------
    point_mm : (3,) float64
        Centroid of the inliers (weighted by ``1 / sigma**2`` when sigma is given), mm.
    normal : (3,) float64
        Unit normal, oriented toward the camera: ``normal[2] < 0`` (camera at the origin
        looking along +z).

    Parameters ``normal_x, normal_y, normal_z`` and ``offset_mm = -normal . point_mm`` (the
    distance of the plane from the origin, positive when the origin is on the normal's side).
    """

    point_mm: np.ndarray
    normal: np.ndarray

    kind: ClassVar[str] = "plane"
    _element_fields: ClassVar[tuple[str, ...]] = ("point_mm", "normal")

    def __post_init__(self) -> None:
        self._check_common()
        object.__setattr__(self, "point_mm", np.asarray(self.point_mm, dtype=np.float64).reshape(3))
        object.__setattr__(self, "normal", _unit(np.asarray(self.normal).reshape(3), "PlaneFit.normal"))

    @classmethod
    def nominal(cls, point_mm: Any, normal: Any) -> PlaneFit:
        """A given plane (a reference, not fitted): through ``point_mm`` (mm) with ``normal`` (normalized here)."""
        n = _toward_camera(_normalized(normal, "normal"))
        return cls(**_nominal_common(_Plane.names), point_mm=_vector3(point_mm, "point_mm"), normal=n)

    @property
    def offset_mm(self) -> float:
        """``-normal . point_mm``: the plane is ``normal . p + offset_mm = 0`` (mm)."""
        return float(-self.normal @ self.point_mm)

    def _vector(self) -> np.ndarray:
        return np.array([*self.normal, self.offset_mm])

    def _distance(self, p: np.ndarray) -> np.ndarray:
        return (p - self.point_mm) @ self.normal

    def _element_dict(self) -> dict[str, Any]:
        return {"point_mm": self.point_mm.tolist(), "normal": self.normal.tolist(), "offset_mm": self.offset_mm}


@dataclass(frozen=True, kw_only=True, eq=False)
class SphereFit(FitResult):
    """A fitted sphere.

    Attributes
    ----------
    centre_mm : (3,) float64
    radius_mm : float
        Free by default; the given value when the fit was asked for a fixed radius
        (its standard uncertainty is then 0).
    radius_fixed : bool
    """

    centre_mm: np.ndarray
    radius_mm: float
    radius_fixed: bool = False

    kind: ClassVar[str] = "sphere"
    _element_fields: ClassVar[tuple[str, ...]] = ("centre_mm", "radius_mm", "radius_fixed")

    def __post_init__(self) -> None:
        self._check_common()
        object.__setattr__(self, "centre_mm", np.asarray(self.centre_mm, dtype=np.float64).reshape(3))
        object.__setattr__(self, "radius_mm", check_positive(self.radius_mm, "SphereFit.radius_mm"))
        object.__setattr__(self, "radius_fixed", bool(self.radius_fixed))

    @classmethod
    def nominal(cls, centre_mm: Any, radius_mm: float) -> SphereFit:
        """A given sphere (a reference, not fitted)."""
        return cls(
            **_nominal_common(_Sphere.names),
            centre_mm=_vector3(centre_mm, "centre_mm"),
            radius_mm=radius_mm,
            radius_fixed=True,
        )

    @property
    def diameter_mm(self) -> float:
        return 2.0 * self.radius_mm

    def _vector(self) -> np.ndarray:
        return np.array([*self.centre_mm, self.radius_mm])

    def _distance(self, p: np.ndarray) -> np.ndarray:
        return np.linalg.norm(p - self.centre_mm, axis=1) - self.radius_mm

    def _element_dict(self) -> dict[str, Any]:
        return {"centre_mm": self.centre_mm.tolist(), "radius_mm": self.radius_mm, "radius_fixed": self.radius_fixed}


@dataclass(frozen=True, kw_only=True, eq=False)
class CylinderFit(FitResult):
    """A fitted (infinite) cylinder.

    Attributes
    ----------
    axis_point_mm : (3,) float64
        The point of the axis closest to the inliers' centroid (mm).
    axis_direction : (3,) float64
        Unit axis direction, its largest-magnitude component positive.
    radius_mm : float
    """

    axis_point_mm: np.ndarray
    axis_direction: np.ndarray
    radius_mm: float

    kind: ClassVar[str] = "cylinder"
    _element_fields: ClassVar[tuple[str, ...]] = ("axis_point_mm", "axis_direction", "radius_mm")

    def __post_init__(self) -> None:
        self._check_common()
        object.__setattr__(self, "axis_point_mm", np.asarray(self.axis_point_mm, dtype=np.float64).reshape(3))
        d = _unit(np.asarray(self.axis_direction).reshape(3), "CylinderFit.axis_direction")
        object.__setattr__(self, "axis_direction", d)
        object.__setattr__(self, "radius_mm", check_positive(self.radius_mm, "CylinderFit.radius_mm"))

    @classmethod
    def nominal(cls, axis_point_mm: Any, axis_direction: Any, radius_mm: float) -> CylinderFit:
        """A given cylinder (a reference, not fitted); the direction is normalized here."""
        return cls(
            **_nominal_common(_Cylinder.names),
            axis_point_mm=_vector3(axis_point_mm, "axis_point_mm"),
            axis_direction=_orient(_normalized(axis_direction, "axis_direction")),
            radius_mm=radius_mm,
        )

    @property
    def diameter_mm(self) -> float:
        return 2.0 * self.radius_mm

    def _vector(self) -> np.ndarray:
        return np.array([*self.axis_point_mm, *self.axis_direction, self.radius_mm])

    def _distance(self, p: np.ndarray) -> np.ndarray:
        return _axis_distance(p, self.axis_point_mm, self.axis_direction) - self.radius_mm

    def _element_dict(self) -> dict[str, Any]:
        return {
            "axis_point_mm": self.axis_point_mm.tolist(),
            "axis_direction": self.axis_direction.tolist(),
            "radius_mm": self.radius_mm,
        }


@dataclass(frozen=True, kw_only=True, eq=False)
class CircleFit(FitResult):
    """A fitted circle: in a plane (3-D input) or in 2-D.

    Attributes
    ----------
    centre_mm : (3,) or (2,) float64
    normal : (3,) float64 or None
        Unit normal of the circle's plane (``normal[2] < 0``, as :class:`PlaneFit`); ``None``
        for 2-D input.
    radius_mm : float

    The residual of a point is its in-plane radial residual: the distance of its projection
    onto the circle's plane from the centre, minus the radius.
    """

    centre_mm: np.ndarray
    normal: np.ndarray | None
    radius_mm: float

    kind: ClassVar[str] = "circle"
    _element_fields: ClassVar[tuple[str, ...]] = ("centre_mm", "normal", "radius_mm")

    def __post_init__(self) -> None:
        self._check_common()
        c = np.asarray(self.centre_mm, dtype=np.float64).ravel()
        if self.normal is None:
            if c.shape != (2,):
                raise ShapeError(f"CircleFit.centre_mm: expected shape (2,) without a normal, got {c.shape}")
        else:
            if c.shape != (3,):
                raise ShapeError(f"CircleFit.centre_mm: expected shape (3,) with a normal, got {c.shape}")
            object.__setattr__(self, "normal", _unit(np.asarray(self.normal).reshape(3), "CircleFit.normal"))
        object.__setattr__(self, "centre_mm", c)
        object.__setattr__(self, "radius_mm", check_positive(self.radius_mm, "CircleFit.radius_mm"))

    @property
    def diameter_mm(self) -> float:
        return 2.0 * self.radius_mm

    @classmethod
    def nominal(cls, centre_mm: Any, radius_mm: float, normal: Any = None) -> CircleFit:
        """A given circle (a reference, not fitted): 2-D without ``normal``, else in the plane of ``normal``."""
        c = np.asarray(centre_mm, dtype=np.float64).ravel()
        if normal is None:
            return cls(**_nominal_common(_Circle2D.names), centre_mm=c, normal=None, radius_mm=radius_mm)
        n = _toward_camera(_normalized(normal, "normal"))
        return cls(**_nominal_common(_Circle3D.names), centre_mm=c, normal=n, radius_mm=radius_mm)

    def _dim(self) -> int:
        return 2 if self.normal is None else 3

    def _vector(self) -> np.ndarray:
        if self.normal is None:
            return np.array([*self.centre_mm, self.radius_mm])
        return np.array([*self.centre_mm, *self.normal, self.radius_mm])

    def _distance(self, p: np.ndarray) -> np.ndarray:
        d = p - self.centre_mm
        if self.normal is not None:
            d = d - np.outer(d @ self.normal, self.normal)
        return np.linalg.norm(d, axis=1) - self.radius_mm

    def _element_dict(self) -> dict[str, Any]:
        return {
            "centre_mm": self.centre_mm.tolist(),
            "normal": None if self.normal is None else self.normal.tolist(),
            "radius_mm": self.radius_mm,
        }


@dataclass(frozen=True, kw_only=True, eq=False)
class LineFit(FitResult):
    """A fitted straight line ``point_mm + t direction``.

    Attributes
    ----------
    point_mm : (3,) or (2,) float64
        The point of the line closest to the inliers' centroid (mm).
    direction : (3,) or (2,) float64
        Unit direction, its largest-magnitude component positive.

    The residual is the perpendicular distance: unsigned in 3-D; in 2-D signed, positive to
    the left of ``direction`` (``direction x (p - point_mm) > 0``).
    """

    point_mm: np.ndarray
    direction: np.ndarray

    kind: ClassVar[str] = "line"
    _element_fields: ClassVar[tuple[str, ...]] = ("point_mm", "direction")

    def __post_init__(self) -> None:
        self._check_common()
        p = np.asarray(self.point_mm, dtype=np.float64).ravel()
        d = np.asarray(self.direction, dtype=np.float64).ravel()
        if p.shape not in ((2,), (3,)) or d.shape != p.shape:
            raise ShapeError(
                f"LineFit: expected point_mm and direction of shape (2,) or (3,), got {p.shape}, {d.shape}"
            )
        object.__setattr__(self, "point_mm", p)
        object.__setattr__(self, "direction", _unit(d, "LineFit.direction"))

    @classmethod
    def nominal(cls, point_mm: Any, direction: Any) -> LineFit:
        """A given line (a reference, not fitted), 2-D or 3-D; the direction is normalized here."""
        p = np.asarray(point_mm, dtype=np.float64).ravel()
        d = _orient(_normalized(direction, "direction"))
        names = _Line(p.shape[0]).names if p.shape[0] in (2, 3) else ()
        return cls(**_nominal_common(names), point_mm=p, direction=d)

    def _dim(self) -> int:
        return int(self.point_mm.shape[0])

    def _vector(self) -> np.ndarray:
        return np.array([*self.point_mm, *self.direction])

    def _distance(self, p: np.ndarray) -> np.ndarray:
        w = p - self.point_mm
        if self._dim() == 2:
            return self.direction[0] * w[:, 1] - self.direction[1] * w[:, 0]
        return np.linalg.norm(w - np.outer(w @ self.direction, self.direction), axis=1)

    def _element_dict(self) -> dict[str, Any]:
        return {"point_mm": self.point_mm.tolist(), "direction": self.direction.tolist()}


_RESULT_TYPES: dict[str, type[FitResult]] = {
    cls.kind: cls for cls in (PlaneFit, SphereFit, CylinderFit, CircleFit, LineFit)
}


def fit_from_dict(data: Mapping[str, Any]) -> FitResult:
    """Rebuild any fit result from its ``to_dict`` output (dispatch on ``"kind"``).

    Raises
    ------
    FileFormatError
        For an unknown kind, another version or missing fields.
    """
    kind = data.get("kind") if isinstance(data, Mapping) else None
    if kind not in _RESULT_TYPES:
        raise FileFormatError(f"fit result: expected kind one of {sorted(_RESULT_TYPES)}, got {kind!r}")
    return _RESULT_TYPES[str(kind)].from_dict(data)


# =========================================================================== input checks


def _points_array(points_mm: Any, dims: tuple[int, ...], name: str, *, allow_nan: bool = False) -> np.ndarray:
    try:
        p = np.asarray(points_mm, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected an (N, 3) array of numbers, got {type(points_mm).__name__}") from None
    if p.ndim != 2 or p.shape[1] not in dims:
        want = " or ".join(f"(N, {d})" for d in dims)
        raise ShapeError(f"{name}: expected shape {want}, got {p.shape}")
    if not allow_nan:
        bad = ~np.isfinite(p).all(axis=1)
        if bad.any():
            raise InputError(
                f"{name}: expected finite coordinates, got {int(bad.sum())} of {p.shape[0]} points with NaN or inf "
                "(select the valid points first)"
            )
    return p


def _sigma_array(sigma_mm: Any, n: int) -> np.ndarray | None:
    if sigma_mm is None:
        return None
    s = np.asarray(sigma_mm, dtype=np.float64)
    if s.ndim == 0:
        s = np.full(n, float(s))
    if s.shape != (n,):
        raise ShapeError(f"sigma_mm: expected a scalar or shape ({n},), got {s.shape}")
    if not (np.isfinite(s).all() and (s > 0).all()):
        bad = int((~(np.isfinite(s) & (s > 0))).sum())
        raise InputError(f"sigma_mm: expected finite values > 0, got {bad} of {n} that are not (NaN, inf or <= 0)")
    return s


def _viewpoint(viewpoint_mm: Any) -> np.ndarray | None:
    if viewpoint_mm is None:
        return None
    return _vector3(viewpoint_mm, "viewpoint_mm")


def _check_count(n: int, need: int, what: str) -> None:
    if n < need:
        raise InputError(f"points_mm: a {what} fit needs at least {need} points, got {n}")


def _orient(v: np.ndarray) -> np.ndarray:
    """Sign convention of directions: the largest-magnitude component positive."""
    return v if v[int(np.argmax(np.abs(v)))] >= 0 else -v


def _normalized(v: Any, name: str) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64).ravel()
    n = float(np.linalg.norm(a)) if a.size else 0.0
    if a.shape not in ((2,), (3,)) or not np.isfinite(n) or n == 0:
        raise InputError(f"{name}: expected a non-zero finite 2- or 3-vector, got {np.asarray(v).tolist()!r}")
    return a / n


def _vector3(v: Any, name: str) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64).ravel()
    if a.shape != (3,) or not np.isfinite(a).all():
        raise InputError(f"{name}: expected a finite 3-vector (mm), got {np.asarray(v).tolist()!r}")
    return a


def _toward_camera(n: np.ndarray) -> np.ndarray:
    """Sign convention of normals: ``n[2] < 0`` (camera at the origin looking along +z)."""
    return -n if n[2] > 0 else n


def _perp_basis(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors completing the unit vector ``d`` to an orthonormal basis."""
    a = np.eye(3)[int(np.argmin(np.abs(d)))]
    e1 = np.cross(d, a)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(d, e1)


def _axis_distance(p: np.ndarray, point: np.ndarray, direction: np.ndarray) -> np.ndarray:
    w = p - point
    return np.linalg.norm(w - np.outer(w @ direction, direction), axis=1)


def _weighted_pca(p: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Weighted centroid, singular values (descending) and principal axes (rows) of ``p``."""
    c = (w[:, None] * p).sum(axis=0) / w.sum()
    q = (p - c) * np.sqrt(w / w.mean())[:, None]
    _, s, vt = np.linalg.svd(q, full_matrices=False)
    return c, s, vt


# =========================================================================== shapes
#
# Each shape is a small object: a least-squares solver (``solve``), a minimal-sample solver
# (``minimal``), the residuals of a model, and a local linearization (``local``) in which
# the covariance is computed: ``theta -> residual rows`` around the model (theta = 0) and
# ``theta -> reported parameter vector``.


@dataclass
class _Local:
    residuals: Callable[[np.ndarray], np.ndarray]  # theta -> (m,) rows; rows_per_point rows per point
    report: Callable[[np.ndarray], np.ndarray]  # theta -> reported parameter vector
    steps: np.ndarray  # central-difference step per theta component
    rows_per_point: int = 1
    free: np.ndarray | None = None  # mask of free theta components (None: all)


class _Shape:
    name = ""
    n_min = 1
    n_min_fit = 1
    names: tuple[str, ...] = ()

    def solve(self, p: np.ndarray, w: np.ndarray) -> Any:
        raise NotImplementedError

    def minimal(self, p: np.ndarray, idx: np.ndarray) -> Any | None:
        raise NotImplementedError

    def residuals(self, model: Any, p: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def consensus_distance(self, model: Any, p: np.ndarray) -> np.ndarray:
        return np.abs(self.residuals(model, p))

    def local(self, model: Any, p: np.ndarray) -> _Local:
        raise NotImplementedError

    def prepare(self, p: np.ndarray) -> None:
        """Per-fit precomputation on all the points (the cylinder's normals)."""


def _scale(p: np.ndarray) -> float:
    s = float(np.sqrt(np.mean(np.sum((p - p.mean(axis=0)) ** 2, axis=1))))
    return s if s > 0 else 1.0


class _Plane(_Shape):
    name = "plane"
    n_min = 3
    n_min_fit = 3
    names = ("normal_x", "normal_y", "normal_z", "offset_mm")

    def solve(self, p: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        c, s, vt = _weighted_pca(p, w)
        if s[0] == 0 or s[1] <= DEGENERATE_RTOL * s[0]:
            raise InputError(
                f"points_mm: a plane fit needs points spanning a plane, got {p.shape[0]} points that are "
                "collinear or identical"
            )
        return c, _toward_camera(vt[2])

    def minimal(self, p: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        a, b, c = p[idx]
        n = np.cross(b - a, c - a)
        nn = np.linalg.norm(n)
        if nn <= DEGENERATE_RTOL * max(np.linalg.norm(b - a), np.linalg.norm(c - a)) ** 2 or nn == 0:
            return None
        return a, n / nn

    def residuals(self, model: tuple[np.ndarray, np.ndarray], p: np.ndarray) -> np.ndarray:
        c, n = model
        return (p - c) @ n

    def local(self, model: tuple[np.ndarray, np.ndarray], p: np.ndarray) -> _Local:
        c, n0 = model
        e1, e2 = _perp_basis(n0)
        q = p - c

        def normal(t: np.ndarray) -> np.ndarray:
            n = n0 + t[0] * e1 + t[1] * e2
            return n / np.linalg.norm(n)

        def res(t: np.ndarray) -> np.ndarray:
            return (q - t[2] * n0) @ normal(t)

        def report(t: np.ndarray) -> np.ndarray:
            n = normal(t)
            return np.array([*n, -n @ (c + t[2] * n0)])

        return _Local(res, report, np.array([1e-6, 1e-6, 1e-6 * _scale(p)]))


def _algebraic_sphere(p: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Least squares of ``|p|^2 = 2 c . p + k``: centre, radius and the relative smallest singular value."""
    m = p.mean(axis=0)
    q = p - m
    a = np.column_stack([2 * q, np.ones(len(q))]) * np.sqrt(w)[:, None]
    b = np.sum(q * q, axis=1) * np.sqrt(w)
    sol, *_ = np.linalg.lstsq(a, b, rcond=None)
    sv = np.linalg.svd(a, compute_uv=False)
    c = sol[:3]
    r2 = sol[3] + c @ c
    return c + m, float(np.sqrt(max(r2, 0.0))), float(sv[-1] / sv[0]) if sv[0] > 0 else 0.0


class _Sphere(_Shape):
    name = "sphere"
    n_min = 4
    n_min_fit = 4
    names = ("centre_x_mm", "centre_y_mm", "centre_z_mm", "radius_mm")

    def __init__(self, radius_mm: float | None) -> None:
        self.fixed = radius_mm
        if radius_mm is not None:
            self.n_min_fit = 3

    def _check_spread(self, p: np.ndarray) -> None:
        _, s, _ = _weighted_pca(p, np.ones(len(p)))
        need = 2 if self.fixed is not None else 3
        if s[0] == 0 or s[need - 1] <= DEGENERATE_RTOL * s[0]:
            what = "not all collinear" if self.fixed is not None else "not all in one plane"
            raise InputError(
                f"points_mm: a sphere fit needs points {what}, got {p.shape[0]} points that are "
                f"{'collinear' if need == 2 else 'coplanar'}"
            )

    def solve(self, p: np.ndarray, w: np.ndarray, start: Any | None = None) -> tuple[np.ndarray, float]:
        self._check_spread(p)
        if start is None:
            c0, r0, _ = _algebraic_sphere(p, w)
            if self.fixed is not None:
                r0 = self.fixed
        else:
            c0, r0 = start
        sw = np.sqrt(w)
        if self.fixed is None:

            def fun(x: np.ndarray) -> np.ndarray:
                return (np.linalg.norm(p - x[:3], axis=1) - x[3]) * sw

            def jac(x: np.ndarray) -> np.ndarray:
                d = p - x[:3]
                dist = np.maximum(np.linalg.norm(d, axis=1), 1e-300)
                return np.column_stack([-d / dist[:, None], -np.ones(len(p))]) * sw[:, None]

            x0 = np.array([*c0, r0])
        else:
            fixed = float(self.fixed)

            def fun(x: np.ndarray) -> np.ndarray:
                return (np.linalg.norm(p - x, axis=1) - fixed) * sw

            def jac(x: np.ndarray) -> np.ndarray:
                d = p - x
                dist = np.maximum(np.linalg.norm(d, axis=1), 1e-300)
                return -d / dist[:, None] * sw[:, None]

            x0 = np.asarray(c0, dtype=np.float64)
        sol = least_squares(fun, x0, jac=jac, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
        x = sol.x
        if self.fixed is None:
            return x[:3], float(abs(x[3]))
        return x, float(self.fixed)

    def minimal(self, p: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, float] | None:
        s = p[idx]
        a = np.column_stack([2 * (s[1:] - s[0])])
        b = np.sum(s[1:] ** 2 - s[0] ** 2, axis=1)
        if abs(np.linalg.det(a)) <= DEGENERATE_RTOL * np.prod(np.linalg.norm(a, axis=1)) or not np.isfinite(a).all():
            return None
        c = np.linalg.solve(a, b)
        r = float(np.linalg.norm(s[0] - c)) if self.fixed is None else float(self.fixed)
        return c, r

    def residuals(self, model: tuple[np.ndarray, float], p: np.ndarray) -> np.ndarray:
        c, r = model
        return np.linalg.norm(p - c, axis=1) - r

    def local(self, model: tuple[np.ndarray, float], p: np.ndarray) -> _Local:
        c, r = model

        def res(t: np.ndarray) -> np.ndarray:
            return np.linalg.norm(p - (c + t[:3]), axis=1) - (r + t[3])

        def report(t: np.ndarray) -> np.ndarray:
            return np.array([*(c + t[:3]), r + t[3]])

        free = None if self.fixed is None else np.array([True, True, True, False])
        return _Local(res, report, np.full(4, 1e-6 * max(r, _scale(p))), free=free)


def _kasa_circle(q: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, float]:
    m = q.mean(axis=0)
    d = q - m
    a = np.column_stack([2 * d, np.ones(len(d))]) * np.sqrt(w)[:, None]
    b = np.sum(d * d, axis=1) * np.sqrt(w)
    sol, *_ = np.linalg.lstsq(a, b, rcond=None)
    c = sol[:2]
    return c + m, float(np.sqrt(max(sol[2] + c @ c, 0.0)))


def _circle_lm(q: np.ndarray, w: np.ndarray, c0: np.ndarray, r0: float) -> tuple[np.ndarray, float]:
    sw = np.sqrt(w)

    def fun(x: np.ndarray) -> np.ndarray:
        return (np.linalg.norm(q - x[:2], axis=1) - x[2]) * sw

    def jac(x: np.ndarray) -> np.ndarray:
        d = q - x[:2]
        dist = np.maximum(np.linalg.norm(d, axis=1), 1e-300)
        return np.column_stack([-d / dist[:, None], -np.ones(len(q))]) * sw[:, None]

    sol = least_squares(fun, np.array([*c0, r0]), jac=jac, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    return sol.x[:2], float(abs(sol.x[2]))


def _circumcircle_2d(s: np.ndarray) -> tuple[np.ndarray, float] | None:
    a = 2 * (s[1:] - s[0])
    if abs(np.linalg.det(a)) <= DEGENERATE_RTOL * np.prod(np.linalg.norm(a, axis=1)):
        return None
    b = np.sum(s[1:] ** 2 - s[0] ** 2, axis=1)
    c = np.linalg.solve(a, b)
    return c, float(np.linalg.norm(s[0] - c))


class _Circle2D(_Shape):
    name = "circle"
    n_min = 3
    n_min_fit = 3
    names = ("centre_x_mm", "centre_y_mm", "radius_mm")

    def solve(self, q: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, float]:
        _, s, _ = _weighted_pca(q, np.ones(len(q)))
        if s[0] == 0 or s[1] <= DEGENERATE_RTOL * s[0]:
            raise InputError(
                f"points_mm: a circle fit needs points not all on one line, got {q.shape[0]} collinear points"
            )
        c0, r0 = _kasa_circle(q, w)
        return _circle_lm(q, w, c0, r0)

    def minimal(self, q: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, float] | None:
        return _circumcircle_2d(q[idx])

    def residuals(self, model: tuple[np.ndarray, float], q: np.ndarray) -> np.ndarray:
        c, r = model
        return np.linalg.norm(q - c, axis=1) - r

    def local(self, model: tuple[np.ndarray, float], q: np.ndarray) -> _Local:
        c, r = model

        def res(t: np.ndarray) -> np.ndarray:
            return np.linalg.norm(q - (c + t[:2]), axis=1) - (r + t[2])

        def report(t: np.ndarray) -> np.ndarray:
            return np.array([*(c + t[:2]), r + t[2]])

        return _Local(res, report, np.full(3, 1e-6 * max(r, _scale(q))))


class _Circle3D(_Shape):
    """Plane fit, then the circle of the points projected into the plane.

    The model is ``(plane centroid, normal, centre (3,), radius)``; the covariance treats the
    plane (out-of-plane residuals) and the in-plane circle (radial residuals) as independent
    blocks, which they are to first order for points spread around the circle.
    """

    name = "circle"
    n_min = 3
    n_min_fit = 4
    names = ("centre_x_mm", "centre_y_mm", "centre_z_mm", "normal_x", "normal_y", "normal_z", "radius_mm")

    def solve(self, p: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        c, s, vt = _weighted_pca(p, w)
        if s[0] == 0 or s[1] <= DEGENERATE_RTOL * s[0]:
            raise InputError(
                f"points_mm: a circle fit needs points not all on one line, got {p.shape[0]} collinear points"
            )
        n = _toward_camera(vt[2])
        e1, e2 = _perp_basis(n)
        q = np.column_stack([(p - c) @ e1, (p - c) @ e2])
        c0, r0 = _kasa_circle(q, w)
        cc, r = _circle_lm(q, w, c0, r0)
        return c, n, c + cc[0] * e1 + cc[1] * e2, r

    def minimal(self, p: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float] | None:
        a, b, c = p[idx]
        n = np.cross(b - a, c - a)
        nn = np.linalg.norm(n)
        if nn == 0 or nn <= DEGENERATE_RTOL * max(np.linalg.norm(b - a), np.linalg.norm(c - a)) ** 2:
            return None
        n = _toward_camera(n / nn)
        e1, e2 = _perp_basis(n)
        q = np.array([[0.0, 0.0], [(b - a) @ e1, (b - a) @ e2], [(c - a) @ e1, (c - a) @ e2]])
        cc = _circumcircle_2d(q)
        if cc is None:
            return None
        return a, n, a + cc[0][0] * e1 + cc[0][1] * e2, cc[1]

    def residuals(self, model: tuple[np.ndarray, np.ndarray, np.ndarray, float], p: np.ndarray) -> np.ndarray:
        _, n, centre, r = model
        d = p - centre
        return np.linalg.norm(d - np.outer(d @ n, n), axis=1) - r

    def consensus_distance(self, model: tuple[np.ndarray, np.ndarray, np.ndarray, float], p: np.ndarray) -> np.ndarray:
        """Full 3-D distance to the circle (radial and out-of-plane)."""
        _, n, centre, _ = model
        return np.hypot(self.residuals(model, p), (p - centre) @ n)

    def local(self, model: tuple[np.ndarray, np.ndarray, np.ndarray, float], p: np.ndarray) -> _Local:
        c, n0, centre, r = model
        e1, e2 = _perp_basis(n0)
        cc0 = np.array([(centre - c) @ e1, (centre - c) @ e2])

        def frame(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
            n = n0 + t[0] * e1 + t[1] * e2
            n /= np.linalg.norm(n)
            f1 = e1 - (e1 @ n) * n
            f1 /= np.linalg.norm(f1)
            f2 = np.cross(n, f1)
            return n, f1, f2, c + t[2] * n0

        def res(t: np.ndarray) -> np.ndarray:
            n, f1, f2, origin = frame(t)
            d = p - origin
            out_of_plane = d @ n
            uv = np.column_stack([d @ f1, d @ f2])
            radial = np.linalg.norm(uv - (cc0 + t[3:5]), axis=1) - (r + t[5])
            return np.concatenate([out_of_plane, radial])

        def report(t: np.ndarray) -> np.ndarray:
            n, f1, f2, origin = frame(t)
            ctr = origin + (cc0[0] + t[3]) * f1 + (cc0[1] + t[4]) * f2
            return np.array([*ctr, *n, r + t[5]])

        sc = 1e-6 * max(r, _scale(p))
        return _Local(res, report, np.array([1e-6, 1e-6, sc, sc, sc, sc]), rows_per_point=2)


class _Line(_Shape):
    name = "line"
    n_min = 2
    n_min_fit = 2

    def __init__(self, dim: int) -> None:
        self.dim = dim
        axes = "xyz"[:dim]
        self.names = tuple(f"point_{a}_mm" for a in axes) + tuple(f"direction_{a}" for a in axes)

    def solve(self, p: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        c, s, vt = _weighted_pca(p, w)
        if s[0] == 0:
            raise InputError(f"points_mm: a line fit needs at least 2 distinct points, got {p.shape[0]} identical")
        return c, _orient(vt[0])

    def minimal(self, p: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        a, b = p[idx]
        d = b - a
        nd = np.linalg.norm(d)
        if nd == 0:
            return None
        return a, _orient(d / nd)

    def residuals(self, model: tuple[np.ndarray, np.ndarray], p: np.ndarray) -> np.ndarray:
        c, d = model
        w = p - c
        if self.dim == 2:
            return d[0] * w[:, 1] - d[1] * w[:, 0]
        return np.linalg.norm(w - np.outer(w @ d, d), axis=1)

    def local(self, model: tuple[np.ndarray, np.ndarray], p: np.ndarray) -> _Local:
        c, d0 = model
        sc = 1e-6 * _scale(p)
        if self.dim == 2:
            n0 = np.array([-d0[1], d0[0]])

            def direction2(t: np.ndarray) -> np.ndarray:
                ca, sa = math.cos(t[0]), math.sin(t[0])
                return np.array([ca * d0[0] - sa * d0[1], sa * d0[0] + ca * d0[1]])

            def res2(t: np.ndarray) -> np.ndarray:
                d = direction2(t)
                w = p - (c + t[1] * n0)
                return d[0] * w[:, 1] - d[1] * w[:, 0]

            def report2(t: np.ndarray) -> np.ndarray:
                return np.array([*(c + t[1] * n0), *direction2(t)])

            return _Local(res2, report2, np.array([1e-6, sc]))

        e1, e2 = _perp_basis(d0)

        def direction3(t: np.ndarray) -> np.ndarray:
            d = d0 + t[0] * e1 + t[1] * e2
            return d / np.linalg.norm(d)

        def res3(t: np.ndarray) -> np.ndarray:
            d = direction3(t)
            w = p - (c + t[2] * e1 + t[3] * e2)
            w = w - np.outer(w @ d, d)
            return np.concatenate([w @ e1, w @ e2])

        def report3(t: np.ndarray) -> np.ndarray:
            d = direction3(t)
            origin = c + t[2] * e1 + t[3] * e2
            return np.array([*(origin + ((c - origin) @ d) * d), *d])

        return _Local(res3, report3, np.array([1e-6, 1e-6, sc, sc]), rows_per_point=2)


def _local_normals(p: np.ndarray) -> np.ndarray:
    """Unit surface normal of every point from the PCA of its nearest neighbours."""
    k = min(NORMAL_NEIGHBOURS, len(p))
    _, idx = cKDTree(p).query(p, k=k)
    nb = p[idx]  # (N, k, 3)
    nb = nb - nb.mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", nb, nb)
    _, vecs = np.linalg.eigh(cov)
    return vecs[:, :, 0]


class _Cylinder(_Shape):
    name = "cylinder"
    n_min = 2
    n_min_fit = 5
    names = (
        "axis_point_x_mm",
        "axis_point_y_mm",
        "axis_point_z_mm",
        "axis_direction_x",
        "axis_direction_y",
        "axis_direction_z",
        "radius_mm",
    )

    def __init__(self) -> None:
        self.normals: np.ndarray | None = None

    def prepare(self, p: np.ndarray) -> None:
        self.normals = _local_normals(p)

    def _initial(self, p: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        normals = _local_normals(p)
        m = np.einsum("n,ni,nj->ij", w, normals, normals)
        _, vecs = np.linalg.eigh(m)
        d = _orient(vecs[:, 0])
        e1, e2 = _perp_basis(d)
        c = (w[:, None] * p).sum(axis=0) / w.sum()
        q = np.column_stack([(p - c) @ e1, (p - c) @ e2])
        cc, r = _kasa_circle(q, w)
        return c + cc[0] * e1 + cc[1] * e2, d, r

    def solve(
        self, p: np.ndarray, w: np.ndarray, start: Any | None = None
    ) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
        _, s, _ = _weighted_pca(p, np.ones(len(p)))
        if s[0] == 0 or s[2] <= DEGENERATE_RTOL * s[0]:
            raise InputError(
                f"points_mm: a cylinder fit needs points not all in one plane, got {p.shape[0]} coplanar points"
            )
        point, d, r = self._initial(p, w) if start is None else start[:3]
        sw = np.sqrt(w)
        for _ in range(3):  # re-base the local parameters so they stay small
            e1, e2 = _perp_basis(d)

            def fun(t: np.ndarray, point: np.ndarray = point, d: np.ndarray = d, e1=e1, e2=e2) -> np.ndarray:
                dd = d + t[0] * e1 + t[1] * e2
                dd = dd / np.linalg.norm(dd)
                return (_axis_distance(p, point + t[2] * e1 + t[3] * e2, dd) - t[4]) * sw

            sol = least_squares(
                fun, np.array([0.0, 0.0, 0.0, 0.0, r]), method="lm", x_scale="jac", xtol=1e-15, ftol=1e-15, gtol=1e-15
            )
            t = sol.x
            point = point + t[2] * e1 + t[3] * e2
            d = d + t[0] * e1 + t[1] * e2
            d = _orient(d / np.linalg.norm(d))
            r = float(abs(t[4]))
            if np.linalg.norm(t[:4]) < 1e-13 * max(1.0, r):
                break
        c = (w[:, None] * p).sum(axis=0) / w.sum()
        return point + ((c - point) @ d) * d, d, r, c

    def minimal(self, p: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, np.ndarray] | None:
        assert self.normals is not None
        (p1, p2), (n1, n2) = p[idx], self.normals[idx]
        d = np.cross(n1, n2)
        nd = np.linalg.norm(d)
        if nd < 1e-3:
            return None
        d /= nd
        e1, e2 = _perp_basis(d)
        a = np.array([[n1 @ e1, -(n2 @ e1)], [n1 @ e2, -(n2 @ e2)]])
        b = np.array([(p2 - p1) @ e1, (p2 - p1) @ e2])
        if abs(np.linalg.det(a)) < 1e-9:
            return None
        s, t = np.linalg.solve(a, b)
        c1 = p1 + s * n1
        c2 = p2 + t * n2
        centre = 0.5 * (c1 + c2)
        r = 0.5 * (abs(s) + abs(t))
        return centre, _orient(d), float(r), centre

    def residuals(self, model: tuple[np.ndarray, np.ndarray, float, np.ndarray], p: np.ndarray) -> np.ndarray:
        point, d, r, _ = model
        return _axis_distance(p, point, d) - r

    def local(self, model: tuple[np.ndarray, np.ndarray, float, np.ndarray], p: np.ndarray) -> _Local:
        point, d0, r, c = model  # c: the inliers' centroid; the reported axis point is the closest to it
        e1, e2 = _perp_basis(d0)

        def geom(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            d = d0 + t[0] * e1 + t[1] * e2
            return point + t[2] * e1 + t[3] * e2, d / np.linalg.norm(d)

        def res(t: np.ndarray) -> np.ndarray:
            o, d = geom(t)
            return _axis_distance(p, o, d) - (r + t[4])

        def report(t: np.ndarray) -> np.ndarray:
            o, d = geom(t)
            return np.array([*(o + ((c - o) @ d) * d), *d, r + t[4]])

        sc = 1e-6 * max(r, _scale(p))
        return _Local(res, report, np.array([1e-6, 1e-6, sc, sc, sc]))


# =========================================================================== the engine


def _central_jacobian(fun: Callable[[np.ndarray], np.ndarray], k: int, steps: np.ndarray) -> np.ndarray:
    cols = []
    for j in range(k):
        h = np.zeros(k)
        h[j] = steps[j]
        cols.append((fun(h) - fun(-h)) / (2 * steps[j]))
    return np.column_stack(cols)


def _covariance(
    shape: _Shape, model: Any, p: np.ndarray, sigma: np.ndarray | None
) -> tuple[np.ndarray, float | None, int]:
    """Covariance of the reported parameters, chi2_reduced (sigma given) and degrees of freedom."""
    loc = shape.local(model, p)
    k = len(loc.steps)
    free = np.ones(k, bool) if loc.free is None else loc.free
    jr = _central_jacobian(loc.residuals, k, loc.steps)[:, free]
    r = loc.residuals(np.zeros(k))
    s_rows = np.ones(len(r)) if sigma is None else np.tile(sigma, loc.rows_per_point)
    jw = jr / s_rows[:, None]
    rw = r / s_rows
    dof = int(len(r) - free.sum())
    normal = jw.T @ jw
    scale = np.sqrt(np.diag(normal))
    if not np.all(scale > 0):
        raise InputError(
            f"points_mm: the {shape.name} is not determined by the {len(p)} points given (degenerate configuration)"
        )
    ns = normal / np.outer(scale, scale)
    if np.linalg.cond(ns) > MAX_CONDITION:
        raise InputError(
            f"points_mm: the {shape.name} is not determined by the {len(p)} points given (degenerate configuration)"
        )
    cov_t = np.linalg.inv(ns) / np.outer(scale, scale)
    chi2 = float(rw @ rw / dof) if dof > 0 else float("nan")
    if sigma is None:
        cov_t = cov_t * (chi2 if dof > 0 else np.nan)
    g = _central_jacobian(loc.report, k, loc.steps)[:, free]
    cov = g @ cov_t @ g.T
    return 0.5 * (cov + cov.T), (chi2 if sigma is not None else None), dof


def _n_draws(sample: int, outlier_fraction: float, n_points: int) -> int:
    good = (1.0 - outlier_fraction) ** sample
    if good <= 0:
        return RANSAC_MAX_DRAWS
    if good >= 1:
        return 1
    n = math.log(1.0 - RANSAC_CONFIDENCE) / math.log(1.0 - good)
    return int(min(RANSAC_MAX_DRAWS, max(1, math.ceil(n))))


def _ransac(
    shape: _Shape, p: np.ndarray, sigma: np.ndarray | None, threshold: float | None, rng: np.random.Generator
) -> tuple[np.ndarray, float | np.ndarray]:
    """Inlier mask of the best minimal-sample candidate, and the inlier distance (scalar or per point)."""
    n = len(p)
    shape.prepare(p)
    lmeds = threshold is None and sigma is None
    limit: float | np.ndarray
    if threshold is not None:
        limit = float(threshold)
    elif sigma is not None:
        limit = INLIER_SIGMAS * sigma
    else:
        limit = np.inf
    draws = _n_draws(shape.n_min, LMEDS_OUTLIER_FRACTION, n) if lmeds else RANSAC_MAX_DRAWS
    best_score, best_dist = np.inf, None
    done = 0
    tries = 0
    while done < draws and tries < 10 * RANSAC_MAX_DRAWS:
        tries += 1
        idx = rng.choice(n, size=shape.n_min, replace=False)
        model = shape.minimal(p, idx)
        if model is None:
            continue
        done += 1
        dist = shape.consensus_distance(model, p)
        if not np.isfinite(dist).all():
            continue
        if lmeds:
            score = float(np.median(dist * dist))
        else:
            score = float(np.sum(np.minimum(dist * dist, limit * limit)))
        if score < best_score:
            best_score, best_dist = score, dist
            if not lmeds:
                inlier_fraction = float(np.mean(dist <= limit))
                draws = min(draws, _n_draws(shape.n_min, 1.0 - max(inlier_fraction, 1e-9), n))
    if best_dist is None:
        raise InputError(
            f"points_mm: RANSAC found no non-degenerate {shape.n_min}-point sample for the {shape.name} "
            f"among {n} points (collinear, coplanar or repeated points)"
        )
    if lmeds:
        limit = _lmeds_limit(shape, best_dist, p)
    return best_dist <= limit, limit


def _lmeds_limit(shape: _Shape, dist: np.ndarray, p: np.ndarray) -> float:
    """``3 s0`` with the LMedS robust scale ``s0`` of the distances of all points to a candidate."""
    n = len(dist)
    s0 = 1.4826 * (1.0 + 5.0 / max(n - shape.n_min, 1)) * math.sqrt(float(np.median(dist * dist)))
    return INLIER_SIGMAS * s0 if s0 > 0 else 1e-12 * _scale(p)


def _obliquity(shape: _Shape, model: Any, p: np.ndarray, viewpoint: np.ndarray) -> np.ndarray:
    """``max(|cos theta_i|, MIN_OBLIQUITY_COS)``: theta_i between point i's ray and its residual's gradient."""
    h = 1e-6 * _scale(p)
    grad = np.empty_like(p)
    for k in range(3):
        dp = np.zeros(3)
        dp[k] = h
        grad[:, k] = (shape.residuals(model, p + dp) - shape.residuals(model, p - dp)) / (2 * h)
    ray = p - viewpoint
    norm = np.linalg.norm(ray, axis=1) * np.linalg.norm(grad, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.abs(np.sum(ray * grad, axis=1)) / norm
    return np.maximum(np.nan_to_num(cos, nan=1.0), MIN_OBLIQUITY_COS)


def _run(
    shape: _Shape,
    p: np.ndarray,
    sigma: np.ndarray | None,
    method: str,
    threshold_mm: float | None,
    trim_sigma: float | None,
    rng: Any,
    viewpoint: np.ndarray | None = None,
) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray, float | None, int, float | None]:
    """Fit; returns (model, residuals of every point, inliers, covariance, chi2, dof, threshold used)."""
    check_choice(method, METHODS, "method")
    if viewpoint is not None and sigma is None:
        raise InputError("viewpoint_mm: projects sigma_mm onto the residual direction; give sigma_mm too")
    if threshold_mm is not None:
        threshold_mm = check_positive(threshold_mm, "threshold_mm")
    if trim_sigma is not None:
        trim_sigma = check_positive(trim_sigma, "trim_sigma")
    n = len(p)
    _check_count(n, shape.n_min_fit, shape.name)
    w = np.ones(n) if sigma is None else 1.0 / sigma**2
    inliers = np.ones(n, bool)
    used_threshold: float | None = None
    if method == "ransac" and n > shape.n_min_fit:
        inliers, limit = _ransac(shape, p, sigma, threshold_mm, as_rng(rng))
        used_threshold = float(limit) if np.ndim(limit) == 0 else None
        for _ in range(MAX_CONSENSUS_ROUNDS):
            if inliers.sum() < shape.n_min_fit:
                raise InputError(
                    f"points_mm: RANSAC kept {int(inliers.sum())} inliers of {n}, fewer than the "
                    f"{shape.n_min_fit} a {shape.name} fit needs (threshold too small?)"
                )
            model = shape.solve(p[inliers], w[inliers])
            dist = shape.consensus_distance(model, p)
            if threshold_mm is None and sigma is None:
                limit = _lmeds_limit(shape, dist, p)  # the robust scale of the refit
                used_threshold = float(limit)
            new = dist <= limit
            if np.array_equal(new, inliers) or new.sum() < shape.n_min_fit:
                break
            inliers = new
    model = shape.solve(p[inliers], w[inliers])
    if viewpoint is not None:
        assert sigma is not None
        ray_sigma = sigma
        for _ in range(OBLIQUITY_ROUNDS):  # the weights depend (weakly) on the fitted element's normals
            sigma = ray_sigma * _obliquity(shape, model, p, viewpoint)
            w = 1.0 / sigma**2
            model = shape.solve(p[inliers], w[inliers])
    if trim_sigma is not None:
        for _ in range(MAX_TRIM_ROUNDS):
            r_in = shape.residuals(model, p[inliers])
            if sigma is None:
                bound = trim_sigma * float(np.sqrt(np.mean(r_in**2)))
                keep = np.abs(r_in) <= bound
            else:
                chi2_trim = float(np.sum((r_in / sigma[inliers]) ** 2) / max(len(r_in) - len(shape.names), 1))
                keep = np.abs(r_in) <= trim_sigma * sigma[inliers] * math.sqrt(max(chi2_trim, 1.0))
            if keep.all() or keep.sum() < shape.n_min_fit:
                break
            idx = np.flatnonzero(inliers)
            inliers = inliers.copy()
            inliers[idx[~keep]] = False
            model = shape.solve(p[inliers], w[inliers])
    cov, chi2, dof = _covariance(shape, model, p[inliers], None if sigma is None else sigma[inliers])
    return model, shape.residuals(model, p), inliers, cov, chi2, dof, used_threshold


def fit_plane(
    points_mm: Any,
    *,
    sigma_mm: Any = None,
    method: Method = "lsq",
    threshold_mm: float | None = None,
    trim_sigma: float | None = None,
    rng: np.random.Generator | int | None = 0,
    viewpoint_mm: Any = None,
) -> PlaneFit:
    """Least-squares plane through 3-D points (closed form: weighted SVD).

    Parameters
    ----------
    points_mm : (N, 3) array_like
        Points (mm), finite; N >= 3.
    sigma_mm, method, threshold_mm, trim_sigma, rng, viewpoint_mm
        See the module docstring: weights and a-priori covariance, RANSAC, re-trimming, the
        projection of the along-ray sigma.

    Returns
    -------
    PlaneFit
        ``normal`` oriented toward the camera (``normal[2] < 0``); parameters ``normal_x``,
        ``normal_y``, ``normal_z``, ``offset_mm``.

    Raises
    ------
    InputError
        Fewer than 3 points, NaN/inf coordinates, collinear points, a bad ``sigma_mm``,
        ``method`` or ``threshold_mm``.
    ShapeError
        For points not of shape (N, 3) or sigma not of shape (N,).

    Examples
    --------
    >>> import numpy as np
    >>> xy = np.random.default_rng(1).uniform(-50, 50, (200, 2))
    >>> fit = fit_plane(np.column_stack([xy, 400 + 0.1 * xy[:, 0]]))
    >>> bool(np.allclose(fit.normal * np.sqrt(1.01), [0.1, 0.0, -1.0])), round(fit.rms_mm, 9)
    (True, 0.0)
    """
    p = _points_array(points_mm, (3,), "points_mm")
    sigma = _sigma_array(sigma_mm, len(p))
    view = _viewpoint(viewpoint_mm)
    model, r, inl, cov, chi2, dof, thr = _run(_Plane(), p, sigma, method, threshold_mm, trim_sigma, rng, view)
    c, n = model
    return PlaneFit(r, inl, cov, _Plane.names, chi2, method, thr, dof, view, point_mm=c, normal=n)


def fit_sphere(
    points_mm: Any,
    *,
    radius_mm: float | None = None,
    sigma_mm: Any = None,
    method: Method = "lsq",
    threshold_mm: float | None = None,
    trim_sigma: float | None = None,
    rng: np.random.Generator | int | None = 0,
    viewpoint_mm: Any = None,
) -> SphereFit:
    """Least-squares sphere (geometric residuals ``|p - c| - R``), free or fixed radius.

    Parameters
    ----------
    points_mm : (N, 3) array_like
        Points (mm), finite; N >= 4 (3 with a fixed radius).
    radius_mm : float, optional
        Fix the radius (mm) and fit the centre only; free by default.
    sigma_mm, method, threshold_mm, trim_sigma, rng, viewpoint_mm
        See the module docstring.

    Returns
    -------
    SphereFit
        Parameters ``centre_x_mm``, ``centre_y_mm``, ``centre_z_mm``, ``radius_mm`` (the last
        with zero uncertainty when fixed).

    Raises
    ------
    InputError
        Too few points, NaN/inf, coplanar points (collinear with a fixed radius), a radius
        that is not > 0, bad options.
    ShapeError
        For points not of shape (N, 3).
    """
    p = _points_array(points_mm, (3,), "points_mm")
    sigma = _sigma_array(sigma_mm, len(p))
    if radius_mm is not None:
        radius_mm = check_positive(radius_mm, "radius_mm")
    shape = _Sphere(radius_mm)
    view = _viewpoint(viewpoint_mm)
    model, r, inl, cov, chi2, dof, thr = _run(shape, p, sigma, method, threshold_mm, trim_sigma, rng, view)
    c, rad = model
    return SphereFit(
        r,
        inl,
        cov,
        _Sphere.names,
        chi2,
        method,
        thr,
        dof,
        view,
        centre_mm=c,
        radius_mm=rad,
        radius_fixed=radius_mm is not None,
    )


def fit_cylinder(
    points_mm: Any,
    *,
    sigma_mm: Any = None,
    method: Method = "lsq",
    threshold_mm: float | None = None,
    trim_sigma: float | None = None,
    rng: np.random.Generator | int | None = 0,
    viewpoint_mm: Any = None,
) -> CylinderFit:
    """Least-squares cylinder (residual: distance to the axis minus the radius).

    The start is found from the surface normals (PCA of each point's nearest neighbours):
    the axis is the direction most perpendicular to all of them, the circle of the points
    projected along it gives the axis position and radius; Levenberg-Marquardt refines all
    five parameters. RANSAC's minimal sample is two points with their normals.

    Parameters
    ----------
    points_mm : (N, 3) array_like
        Points (mm), finite; N >= 5, not coplanar, covering enough of the circumference to
        fix the radius (a few tens of degrees at least).
    sigma_mm, method, threshold_mm, trim_sigma, rng, viewpoint_mm
        See the module docstring.

    Returns
    -------
    CylinderFit
        Parameters ``axis_point_{x,y,z}_mm``, ``axis_direction_{x,y,z}``, ``radius_mm``.

    Raises
    ------
    InputError
        Too few points, NaN/inf, coplanar points, a cylinder the points do not determine,
        bad options.
    ShapeError
        For points not of shape (N, 3).
    """
    p = _points_array(points_mm, (3,), "points_mm")
    sigma = _sigma_array(sigma_mm, len(p))
    view = _viewpoint(viewpoint_mm)
    model, r, inl, cov, chi2, dof, thr = _run(_Cylinder(), p, sigma, method, threshold_mm, trim_sigma, rng, view)
    point, d, rad, _ = model
    return CylinderFit(
        r, inl, cov, _Cylinder.names, chi2, method, thr, dof, view, axis_point_mm=point, axis_direction=d, radius_mm=rad
    )


def fit_circle(
    points_mm: Any,
    *,
    sigma_mm: Any = None,
    method: Method = "lsq",
    threshold_mm: float | None = None,
    trim_sigma: float | None = None,
    rng: np.random.Generator | int | None = 0,
) -> CircleFit:
    """Least-squares circle: 2-D points directly, 3-D points in their fitted plane.

    Parameters
    ----------
    points_mm : (N, 3) or (N, 2) array_like
        Points (mm), finite; N >= 3 (2-D) or 4 (3-D), not collinear.
    sigma_mm, method, threshold_mm, trim_sigma, rng
        See the module docstring (RANSAC with 3-D points counts the full distance to the
        circle, in-plane and out-of-plane, against the threshold).

    Returns
    -------
    CircleFit
        2-D: parameters ``centre_x_mm``, ``centre_y_mm``, ``radius_mm``; 3-D: ``centre_{x,y,z}_mm``,
        ``normal_{x,y,z}``, ``radius_mm``. The residuals are in-plane radial residuals.

    Raises
    ------
    InputError
        Too few points, NaN/inf, collinear points, bad options.
    ShapeError
        For points not of shape (N, 2) or (N, 3).
    """
    p = _points_array(points_mm, (2, 3), "points_mm")
    sigma = _sigma_array(sigma_mm, len(p))
    shape: _Shape = _Circle2D() if p.shape[1] == 2 else _Circle3D()
    model, r, inl, cov, chi2, dof, thr = _run(shape, p, sigma, method, threshold_mm, trim_sigma, rng)
    if p.shape[1] == 2:
        c, rad = model
        return CircleFit(r, inl, cov, shape.names, chi2, method, thr, dof, centre_mm=c, normal=None, radius_mm=rad)
    _, n, c, rad = model
    return CircleFit(r, inl, cov, shape.names, chi2, method, thr, dof, centre_mm=c, normal=n, radius_mm=rad)


def fit_line(
    points_mm: Any,
    *,
    sigma_mm: Any = None,
    method: Method = "lsq",
    threshold_mm: float | None = None,
    trim_sigma: float | None = None,
    rng: np.random.Generator | int | None = 0,
) -> LineFit:
    """Least-squares straight line (orthogonal distances; closed form: weighted SVD).

    Parameters
    ----------
    points_mm : (N, 3) or (N, 2) array_like
        Points (mm), finite; N >= 2, not all identical.
    sigma_mm, method, threshold_mm, trim_sigma, rng
        See the module docstring.

    Returns
    -------
    LineFit
        Parameters ``point_{x,y[,z]}_mm`` (the line's point closest to the inliers' centroid)
        and ``direction_{x,y[,z]}``. Residuals signed in 2-D, unsigned in 3-D.

    Raises
    ------
    InputError
        Too few points, NaN/inf, identical points, bad options.
    ShapeError
        For points not of shape (N, 2) or (N, 3).
    """
    p = _points_array(points_mm, (2, 3), "points_mm")
    sigma = _sigma_array(sigma_mm, len(p))
    shape = _Line(p.shape[1])
    model, r, inl, cov, chi2, dof, thr = _run(shape, p, sigma, method, threshold_mm, trim_sigma, rng)
    c, d = model
    return LineFit(r, inl, cov, shape.names, chi2, method, thr, dof, point_mm=c, direction=d)
