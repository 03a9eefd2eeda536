"""The VDI/VDE 2634 Part 2 acceptance test of a single-view structured-light system.

Every artefact pose of :func:`lightscan.sim.artefacts.acceptance_poses` (a sphere at 11
positions, a dumbbell in 7 orientations, a plate in 6 poses, all in the rig's measuring
volume) is scanned through the product path -- the :class:`~lightscan.rig.sequencer.Sequencer`
on the rig's devices, then :func:`~lightscan.scan.workflow.captures_to_maps` -- and evaluated
as a user's measuring software would:

1. **Region of interest** from the artefact's nominal placement (as an operator selects it):
   points within 1.25 radii of a nominal sphere centre; points over the nominal plate face
   (its outline shrunk by :data:`EDGE_MARGIN_FRACTION` of the plate width) within
   :data:`PLANE_ROI_MM` of the face.
2. **Segmentation** by a robust element: a RANSAC sphere (free radius) or plane on the ROI
   (least median of squares, :func:`lightscan.measure.fit.fit_sphere` / ``fit_plane``), and
   the points within :data:`BAND_SIGMAS` robust standard deviations of it. On a dumbbell
   the bar and its junction are left out: points within the bar radius plus the band of the
   line joining the two RANSAC centres, between them. The band is wide (no genuine point
   of Gaussian noise is that far out); what it removes (stray edge points, the bar) is
   reported as *segmented out*, not as outliers.
3. **Least-squares fit** of the segmented points, removal of the ``floor(0.003 n)`` points
   with the largest ``|residual|`` (the guideline's maximum of 0.3 %, reported as
   *removed*), and a least-squares refit of the rest.
4. **The parameters** of the pose, from the refit:

   ====== ======== ================================================================
   symbol artefact definition (mm)
   ====== ======== ================================================================
   P_F    sphere   range of the radial residuals (max - min), free radius
   P_S    sphere   measured diameter - calibrated diameter (signed)
   SD     dumbbell measured centre distance - calibrated distance (signed)
   F      plane    range of the signed distances to the least-squares plane
   ====== ======== ================================================================

The largest ``|value|`` of each parameter over its poses is compared with its maximum
permissible error (:class:`AcceptanceLimits`; a ``None`` limit only reports). Each is also
given as a multiple of the rig's **noise floor** sigma: each point's standard deviation along
the surface normal, from the scan's sigma map (the decoder's per-pixel uncertainty carried
through the triangulation by :func:`~lightscan.geometry.uncertainty.point_sigma_mm`), as the
RMS over the plate poses' points; without sigma maps, the RMS of the plane fits' residuals.
Every sphere and plate pose also states the range that noise alone gives on its points
(:func:`expected_range_mm`, Monte Carlo of their sigmas): P_F or F well above it means form
errors. For equal sigmas that range is ``2 z(1 - 0.0015) = 5.9`` sigma after the 0.3 %
exclusion; noise that varies over the surface gives more.

:func:`write_acceptance_report` writes ``report.html`` and ``results.json``;
:func:`record_acceptance` adds the run to a results store.

Examples
--------
>>> report = run_acceptance(rig_scale=0.125, rng=0)  # doctest: +SKIP
>>> [p.name for p in report.parameters]  # doctest: +SKIP
['P_F', 'P_S', 'SD', 'F']
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lightscan import __version__
from lightscan._core.errors import FileFormatError, InputError, ShapeError
from lightscan._core.validation import as_rng, check_positive
from lightscan.cloud.fusion import pointmap_in_world
from lightscan.geometry.pointmap import PointMap
from lightscan.geometry.rig_model import RigModel
from lightscan.geometry.uncertainty import point_sigma_mm
from lightscan.measure.fit import PlaneFit, SphereFit, fit_plane, fit_sphere
from lightscan.patterns._base import Codec
from lightscan.patterns.registry import codec_from_name
from lightscan.rig.sequencer import Sequencer
from lightscan.scan.workflow import ProgressCallback, captures_to_maps
from lightscan.sim.artefacts import ArtefactPose, Artefacts, MeasuringVolume, acceptance_poses, measuring_volume
from lightscan.sim.default_rig import default_rig_model, make_virtual_rig, scaled_rig_model
from lightscan.sim.renderer import RenderSettings

__all__ = [
    "ACCEPTANCE_VERSION",
    "AcceptanceLimits",
    "AcceptanceReport",
    "BAND_SIGMAS",
    "DEFAULT_CODEC",
    "DEFAULT_CODEC_PARAMS",
    "EDGE_MARGIN_FRACTION",
    "FRINGE_CODECS",
    "OUTLIER_FRACTION",
    "PARAMETERS",
    "PLANE_ROI_MM",
    "RANGE_TRIALS",
    "TABLE_HEADER",
    "ParameterResult",
    "PoseResult",
    "PoseScan",
    "camera_noise_params",
    "expected_range_mm",
    "evaluate_pose",
    "record_acceptance",
    "scan_pose",
    "run_acceptance",
    "write_acceptance_report",
]

#: Version of the ``results.json`` layout of an acceptance report.
ACCEPTANCE_VERSION = 1
#: The guideline's parameters, in report order, and the artefact each comes from.
PARAMETERS = {"P_F": "sphere", "P_S": "sphere", "SD": "dumbbell", "F": "plane"}
#: Largest fraction of an artefact's points that may be discarded as outliers (the guideline's 0.3 %).
OUTLIER_FRACTION = 0.003
#: Half width of the segmentation band around the RANSAC element, in robust standard deviations.
BAND_SIGMAS = 10.0
#: The sphere ROI: points within (1 + this) nominal radii of the nominal centre.
SPHERE_ROI_FRACTION = 0.25
#: The plate ROI: points within this distance (mm) of the nominal face.
PLANE_ROI_MM = 5.0
#: The plate ROI leaves out this fraction of the plate width along its outline (edges, sides).
EDGE_MARGIN_FRACTION = 0.03
#: The codec of the acceptance scans: Gray-code period order + 8-step phase shift (see the docs of run_acceptance).
DEFAULT_CODEC = "gray_phase"
#: Its parameters besides the projector size.
DEFAULT_CODEC_PARAMS: Mapping[str, Any] = {"n_steps": 8}
#: Columns of :meth:`AcceptanceReport.table_rows`.
TABLE_HEADER = (
    "parameter",
    "max |value| (mm)",
    "limit (mm)",
    "result",
    "points used/removed",
    "ratio to noise",
    "noise alone (mm)",
    "pose",
)
#: Codecs whose decoders take a camera noise model (``read_noise_dn``, ``electrons_per_dn``).
FRINGE_CODECS = ("phase", "phase_cue", "heterodyne", "gray_phase")
#: Fewer points than this on an element make its pose fail with a clear message.
MIN_POINTS = 50
#: Monte Carlo draws of :func:`expected_range_mm`.
RANGE_TRIALS = 200
_MAD_TO_SIGMA = 1.4826


# -- limits -------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class AcceptanceLimits:
    """Maximum permissible errors (mm) of the four parameters; ``None`` = report only.

    Attributes
    ----------
    p_f_mm, p_s_mm, sd_mm, f_mm : float or None
        MPE of P_F (probing error, form), P_S (probing error, size), SD (sphere-spacing
        error) and F (flatness measurement error), each > 0. P_S and SD are signed: a value
        passes when ``|value| <= MPE``.
    """

    p_f_mm: float | None = None
    p_s_mm: float | None = None
    sd_mm: float | None = None
    f_mm: float | None = None

    def __post_init__(self) -> None:
        for name in ("p_f_mm", "p_s_mm", "sd_mm", "f_mm"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, check_positive(value, f"AcceptanceLimits.{name}"))

    def limit(self, parameter: str) -> float | None:
        """The MPE of ``parameter`` (``"P_F"``, ``"P_S"``, ``"SD"``, ``"F"``), or None."""
        key = {"P_F": "p_f_mm", "P_S": "p_s_mm", "SD": "sd_mm", "F": "f_mm"}.get(parameter)
        if key is None:
            raise InputError(f"parameter: expected one of {list(PARAMETERS)}, got {parameter!r}")
        return getattr(self, key)  # type: ignore[no-any-return]

    def to_dict(self) -> dict[str, Any]:
        return {"p_f_mm": self.p_f_mm, "p_s_mm": self.p_s_mm, "sd_mm": self.sd_mm, "f_mm": self.f_mm}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> AcceptanceLimits:
        """Inverse of :meth:`to_dict` (missing keys are None).

        Raises
        ------
        FileFormatError
            Unknown keys.
        """
        known = {"p_f_mm", "p_s_mm", "sd_mm", "f_mm"}
        unknown = set(data) - known
        if unknown:
            raise FileFormatError(f"AcceptanceLimits: unknown keys {sorted(unknown)}, expected some of {sorted(known)}")
        return cls(**{k: (None if v is None else float(v)) for k, v in data.items()})


# -- results ------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PoseResult:
    """What one artefact pose measured.

    Attributes
    ----------
    kind : {"sphere", "dumbbell", "plane"}
    label : str
    values_mm : dict
        The pose's parameters: ``P_F`` and ``P_S`` (sphere), ``SD`` (dumbbell), ``F`` (plane), mm.
    uncertainties_mm : dict
        Standard uncertainty (k = 1) of the signed ones from the fit covariance (``P_S``, ``SD``), mm.
    n_roi : int
        Points in the region of interest.
    n_used : int
        Points of the final fit (all elements of the pose together).
    n_removed : int
        Points removed as outliers (largest residuals; at most 0.3 % of each element's points).
    n_segmented_out : int
        ROI points outside the segmentation band (or on the dumbbell's bar).
    rms_mm : float
        RMS residual of the final fit(s).
    measured : dict
        Measured dimensions (``diameter_mm``, ``distance_mm``, ``diameters_mm``, ``normal`` ...) and
        ``nominal``: the artefact pose's calibrated geometry (:meth:`ArtefactPose.to_dict`).
    noise_sigma_mm : float or None
        RMS of the points' predicted standard deviation along the surface normal (from the
        scan's per-point sigma), when known.
    predicted_range_mm : float or None
        The P_F (sphere) or F (plate) that this noise alone gives for the points used
        (:func:`expected_range_mm`), when known.
    """

    kind: str
    label: str
    values_mm: dict[str, float]
    uncertainties_mm: dict[str, float]
    n_roi: int
    n_used: int
    n_removed: int
    n_segmented_out: int
    rms_mm: float
    measured: dict[str, Any] = field(default_factory=dict)
    noise_sigma_mm: float | None = None
    predicted_range_mm: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in ("sphere", "dumbbell", "plane"):
            raise InputError(f"PoseResult.kind: expected sphere, dumbbell or plane, got {self.kind!r}")
        object.__setattr__(self, "values_mm", {str(k): float(v) for k, v in self.values_mm.items()})
        object.__setattr__(self, "uncertainties_mm", {str(k): float(v) for k, v in self.uncertainties_mm.items()})
        for name in ("n_roi", "n_used", "n_removed", "n_segmented_out"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
                raise InputError(f"PoseResult.{name}: expected an integer >= 0, got {value!r}")
            object.__setattr__(self, name, int(value))

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "label": self.label,
            "values_mm": dict(self.values_mm),
            "uncertainties_mm": dict(self.uncertainties_mm),
            "n_roi": self.n_roi,
            "n_used": self.n_used,
            "n_removed": self.n_removed,
            "n_segmented_out": self.n_segmented_out,
            "rms_mm": self.rms_mm,
            "measured": _plain(self.measured),
            "noise_sigma_mm": self.noise_sigma_mm,
            "predicted_range_mm": self.predicted_range_mm,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> PoseResult:
        try:
            return cls(
                str(data["kind"]),
                str(data["label"]),
                dict(data["values_mm"]),
                dict(data["uncertainties_mm"]),
                int(data["n_roi"]),
                int(data["n_used"]),
                int(data["n_removed"]),
                int(data["n_segmented_out"]),
                float(data["rms_mm"]),
                dict(data.get("measured", {})),
                _opt_float(data.get("noise_sigma_mm")),
                _opt_float(data.get("predicted_range_mm")),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise FileFormatError(f"PoseResult: malformed entry ({exc!r})") from None


@dataclass(frozen=True)
class ParameterResult:
    """One parameter over its poses: the largest ``|value|`` against its MPE.

    Attributes
    ----------
    name : {"P_F", "P_S", "SD", "F"}
    value_mm : float
        The value (signed for P_S and SD) of the pose with the largest ``|value|`` (mm).
    max_abs_mm : float
        ``|value_mm|``.
    pose : str
        The label of that pose.
    limit_mm : float or None
        The MPE, or None (report only).
    passed : bool or None
        ``max_abs_mm <= limit_mm``; None without a limit.
    n_poses : int
    n_used, n_removed : int
        Points of that pose's fit, and points removed from it as outliers.
    uncertainty_mm : float or None
        Standard uncertainty of ``value_mm`` from the fit (P_S, SD), else None.
    ratio_to_noise : float or None
        ``max_abs_mm`` / the noise floor sigma.
    predicted_mm : float or None
        For P_F and F: what noise alone gives on that pose (:attr:`PoseResult.predicted_range_mm`).
    """

    name: str
    value_mm: float
    max_abs_mm: float
    pose: str
    limit_mm: float | None
    passed: bool | None
    n_poses: int
    n_used: int
    n_removed: int
    uncertainty_mm: float | None
    ratio_to_noise: float | None
    predicted_mm: float | None = None

    def __post_init__(self) -> None:
        if self.name not in PARAMETERS:
            raise InputError(f"ParameterResult.name: expected one of {list(PARAMETERS)}, got {self.name!r}")

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "value_mm": self.value_mm,
            "max_abs_mm": self.max_abs_mm,
            "pose": self.pose,
            "limit_mm": self.limit_mm,
            "passed": self.passed,
            "n_poses": self.n_poses,
            "n_used": self.n_used,
            "n_removed": self.n_removed,
            "uncertainty_mm": self.uncertainty_mm,
            "ratio_to_noise": self.ratio_to_noise,
            "predicted_mm": self.predicted_mm,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ParameterResult:
        try:
            return cls(
                str(data["name"]),
                float(data["value_mm"]),
                float(data["max_abs_mm"]),
                str(data["pose"]),
                None if data["limit_mm"] is None else float(data["limit_mm"]),
                None if data["passed"] is None else bool(data["passed"]),
                int(data["n_poses"]),
                int(data["n_used"]),
                int(data["n_removed"]),
                None if data["uncertainty_mm"] is None else float(data["uncertainty_mm"]),
                None if data["ratio_to_noise"] is None else float(data["ratio_to_noise"]),
                _opt_float(data.get("predicted_mm")),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise FileFormatError(f"ParameterResult: malformed entry ({exc!r})") from None


@dataclass(frozen=True)
class AcceptanceReport:
    """The outcome of an acceptance test.

    Attributes
    ----------
    parameters : tuple of ParameterResult
        P_F, P_S, SD, F (those with at least one pose).
    poses : tuple of PoseResult
        Every pose, in scan order.
    noise_sigma_mm : float or None
        The noise floor: per-point standard deviation (mm).
    noise_source : str
        How it was obtained.
    volume : MeasuringVolume
    artefacts : Artefacts
    limits : AcceptanceLimits
    settings : dict
        Codec, rig, seed, segmentation and outlier settings (JSON-ready).
    passed : bool or None
        All judged parameters passed; None when no limit was given.
    """

    parameters: tuple[ParameterResult, ...]
    poses: tuple[PoseResult, ...]
    noise_sigma_mm: float | None
    noise_source: str
    volume: MeasuringVolume
    artefacts: Artefacts
    limits: AcceptanceLimits
    settings: dict[str, Any]
    passed: bool | None

    def __post_init__(self) -> None:
        object.__setattr__(self, "parameters", tuple(self.parameters))
        object.__setattr__(self, "poses", tuple(self.poses))
        for name, cls in (("volume", MeasuringVolume), ("artefacts", Artefacts), ("limits", AcceptanceLimits)):
            if not isinstance(getattr(self, name), cls):
                raise InputError(
                    f"AcceptanceReport.{name}: expected {cls.__name__}, got {type(getattr(self, name)).__name__}"
                )

    def parameter(self, name: str) -> ParameterResult:
        """The result of parameter ``name``.

        Raises
        ------
        InputError
            No such parameter in the report.
        """
        for p in self.parameters:
            if p.name == name:
                return p
        raise InputError(f"name: expected one of {[p.name for p in self.parameters]}, got {name!r}")

    def table_rows(self) -> list[tuple[str, ...]]:
        """Rows of the summary table (:data:`TABLE_HEADER`).

        ``noise alone``: for P_F and F the range noise alone gives on that pose's points
        (Monte Carlo from the per-point sigmas), for P_S and SD the value's standard uncertainty.
        """
        rows: list[tuple[str, ...]] = []
        for p in self.parameters:
            signed = p.name in ("P_S", "SD")
            if signed:
                alone = "-" if p.uncertainty_mm is None else f"±{p.uncertainty_mm:.4f}"
            else:
                alone = "-" if p.predicted_mm is None else f"{p.predicted_mm:.4f}"
            rows.append(
                (
                    p.name,
                    f"{p.value_mm:+.4f}" if signed else f"{p.max_abs_mm:.4f}",
                    "-" if p.limit_mm is None else f"{p.limit_mm:.4f}",
                    {True: "PASS", False: "FAIL", None: "-"}[p.passed],
                    f"{p.n_used}/{p.n_removed}",
                    "-" if p.ratio_to_noise is None else f"{p.ratio_to_noise:.2f}",
                    alone,
                    p.pose,
                )
            )
        return rows

    def to_dict(self) -> dict[str, Any]:
        return {
            "version": ACCEPTANCE_VERSION,
            "guideline": "VDI/VDE 2634 Part 2",
            "passed": self.passed,
            "parameters": [p.to_dict() for p in self.parameters],
            "poses": [p.to_dict() for p in self.poses],
            "noise_sigma_mm": self.noise_sigma_mm,
            "noise_source": self.noise_source,
            "volume": self.volume.to_dict(),
            "artefacts": self.artefacts.to_dict(),
            "limits": self.limits.to_dict(),
            "settings": _plain(self.settings),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> AcceptanceReport:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        FileFormatError
            Another version, or a malformed entry.
        """
        version = data.get("version")
        if version != ACCEPTANCE_VERSION:
            raise FileFormatError(f"acceptance results: expected version {ACCEPTANCE_VERSION}, got {version!r}")
        try:
            return cls(
                tuple(ParameterResult.from_dict(p) for p in data["parameters"]),
                tuple(PoseResult.from_dict(p) for p in data["poses"]),
                None if data["noise_sigma_mm"] is None else float(data["noise_sigma_mm"]),
                str(data["noise_source"]),
                MeasuringVolume.from_dict(data["volume"]),
                Artefacts.from_dict(data["artefacts"]),
                AcceptanceLimits.from_dict(data["limits"]),
                dict(data["settings"]),
                None if data["passed"] is None else bool(data["passed"]),
            )
        except (KeyError, TypeError) as exc:
            raise FileFormatError(f"acceptance results: malformed ({exc!r})") from None


def _opt_float(value: Any) -> float | None:
    return None if value is None else float(value)


def _plain(value: Any) -> Any:
    """JSON-ready copy: arrays and NumPy scalars to lists and Python numbers."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


# -- evaluation of one pose ---------------------------------------------------------------------------------------------
def _n_outliers(n: int) -> int:
    """Points that may be removed from ``n``: ``floor(0.003 n)``."""
    return math.floor(OUTLIER_FRACTION * n + 1e-9)


def _robust_sigma(residuals: np.ndarray) -> float:
    return float(_MAD_TO_SIGMA * np.median(np.abs(residuals - np.median(residuals))))


def _check_count(n: int, what: str, label: str) -> None:
    if n < MIN_POINTS:
        raise InputError(
            f"pose {label!r}: expected at least {MIN_POINTS} points on the {what}, got {n} (is the artefact in view and lit?)"
        )


def expected_range_mm(
    sigma_mm: np.ndarray,
    *,
    outlier_fraction: float = OUTLIER_FRACTION,
    trials: int = RANGE_TRIALS,
    rng: np.random.Generator | int | None = 0,
) -> float:
    """Mean range of independent Gaussian residuals ``N(0, sigma_i)`` after removing the largest ``|r|``.

    What pure noise gives for P_F or F: ``n = len(sigma_mm)`` draws, the ``floor(outlier_fraction n)``
    largest in magnitude removed, ``max - min`` of the rest, averaged over ``trials`` Monte Carlo
    draws. For equal sigmas and large ``n`` this approaches ``2 z(1 - outlier_fraction / 2) sigma``
    (5.9 sigma for 0.3 %).

    Parameters
    ----------
    sigma_mm : (n,) array_like
        Standard deviation of each residual (mm), finite and >= 0; n >= 2.
    outlier_fraction : float
        In [0, 0.5).
    trials : int
        Monte Carlo draws, >= 1.
    rng : Generator or int or None

    Returns
    -------
    float
        The expected range (mm).

    Raises
    ------
    InputError
        Bad sigmas, fraction or trial count.

    Examples
    --------
    >>> round(expected_range_mm([1.0] * 10, outlier_fraction=0.0, trials=4000) / 3.078, 1)  # d2(10) = 3.078
    1.0
    >>> round(expected_range_mm([0.01] * 20_000, trials=20) / 0.01, 1)  # 2 z(0.9985) = 5.94
    5.9
    """
    s = np.asarray(sigma_mm, dtype=np.float64).reshape(-1)
    if s.size < 2 or not np.all(np.isfinite(s)) or np.any(s < 0):
        raise InputError(f"sigma_mm: expected at least 2 finite values >= 0, got {s.size} values")
    if not 0.0 <= outlier_fraction < 0.5:
        raise InputError(f"outlier_fraction: expected a value in [0, 0.5), got {outlier_fraction!r}")
    if isinstance(trials, bool) or not isinstance(trials, (int, np.integer)) or trials < 1:
        raise InputError(f"trials: expected an integer >= 1, got {trials!r}")
    gen = as_rng(rng)
    n = s.size
    k = math.floor(outlier_fraction * n + 1e-9)
    total = 0.0
    for _ in range(int(trials)):
        z = gen.standard_normal(n) * s
        if k:
            z = z[np.argpartition(np.abs(z), n - k - 1)[: n - k]]
        total += float(z.max() - z.min())
    return total / int(trials)


@dataclass(frozen=True)
class _ElementFit:
    """The final least-squares fit of one element, the indices of its points, and how many were removed."""

    fit: Any
    index: np.ndarray
    n_removed: int


def _final_fit(points: np.ndarray, index: np.ndarray, kind: str, rng: np.random.Generator) -> _ElementFit:
    """LSQ fit of ``points[index]``, removal of the ``floor(0.003 n)`` largest ``|residuals|``, LSQ refit of the rest."""
    fitter: Callable[..., Any] = fit_sphere if kind == "sphere" else fit_plane
    fit = fitter(points[index], method="lsq", rng=rng)
    k = _n_outliers(index.size)
    if k:
        order = np.argsort(np.abs(fit.residuals_mm))
        index = index[np.sort(order[: index.size - k])]
        fit = fitter(points[index], method="lsq", rng=rng)
    return _ElementFit(fit, index, k)


def _band_sigma(fit: Any) -> float:
    return _robust_sigma(np.asarray(fit.residuals_mm)[np.asarray(fit.inliers, dtype=bool)])


def _segment_spheres(
    pose: ArtefactPose, points: np.ndarray, rng: np.random.Generator
) -> tuple[list[np.ndarray], int, int]:
    """Indices of each sphere's segmented points, the ROI count and the segmented-out count."""
    assert pose.radius_mm is not None
    rois, ransacs = [], []
    for k, centre in enumerate(pose.centres_mm):
        roi = np.flatnonzero(np.linalg.norm(points - centre, axis=1) < pose.radius_mm * (1 + SPHERE_ROI_FRACTION))
        _check_count(roi.size, _sphere_name(pose, k), pose.label)
        rois.append(roi)
        ransacs.append(fit_sphere(points[roi], method="ransac", rng=rng))
    segments, n_roi, n_out = [], 0, 0
    for k, (roi, ransac) in enumerate(zip(rois, ransacs, strict=True)):
        band = BAND_SIGMAS * _band_sigma(ransac)
        keep = np.abs(ransac.distance(points[roi])) <= band
        if pose.kind == "dumbbell":
            keep &= ~_near_bar(
                points[roi], ransacs[0].centre_mm, ransacs[1].centre_mm, float(pose.bar_radius_mm or 0.0) + band
            )
        _check_count(int(keep.sum()), _sphere_name(pose, k), pose.label)
        segments.append(roi[keep])
        n_roi += roi.size
        n_out += int((~keep).sum())
    return segments, n_roi, n_out


def _sphere_name(pose: ArtefactPose, k: int) -> str:
    return "sphere" if pose.kind == "sphere" else f"dumbbell's sphere {k + 1}"


def _near_bar(points: np.ndarray, a: np.ndarray, b: np.ndarray, reach_mm: float) -> np.ndarray:
    """Points within ``reach_mm`` of the segment between the two sphere centres (the bar and its junctions)."""
    axis = b - a
    length = float(np.linalg.norm(axis))
    u = axis / length
    t = (points - a) @ u
    radial = np.linalg.norm((points - a) - t[:, None] * u, axis=1)
    return np.asarray((t > 0) & (t < length) & (radial <= reach_mm))


def _normal_sigma(
    fit: Any, points: np.ndarray, sigma_ray: np.ndarray | None, camera_centre: np.ndarray | None
) -> np.ndarray | None:
    """Per-point sigma along the fitted surface's normal: the sigma along the camera ray times |cos|."""
    if sigma_ray is None or camera_centre is None:
        return None
    rays = points - camera_centre
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    if isinstance(fit, SphereFit):
        normals = points - fit.centre_mm
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    else:
        normals = np.broadcast_to(fit.normal, points.shape)
    return np.asarray(sigma_ray * np.abs(np.einsum("ij,ij->i", rays, normals)))


def evaluate_pose(
    pose: ArtefactPose,
    points_mm: np.ndarray,
    *,
    sigma_mm: np.ndarray | None = None,
    camera_centre_mm: np.ndarray | None = None,
    rng: np.random.Generator | int | None = 0,
) -> PoseResult:
    """Segment an artefact's points from a scan and compute the pose's parameters.

    Parameters
    ----------
    pose : ArtefactPose
        The artefact, its calibrated dimensions and nominal placement (world frame).
    points_mm : (N, 3) array_like
        The scan's valid points in the world frame (mm), e.g. ``PointMap.points()``.
    sigma_mm : (N,) array_like, optional
        Each point's standard deviation along its camera ray (mm), e.g. from
        :func:`~lightscan.geometry.uncertainty.point_sigma_mm`; with ``camera_centre_mm`` it
        gives the pose's noise sigma along the surface normal and, for a sphere or a plate,
        the range pure noise would give (:func:`expected_range_mm`).
    camera_centre_mm : (3,) array_like, optional
        The camera's centre in the world frame (mm).
    rng : Generator or int or None
        Randomness of the RANSAC segmentation and the Monte Carlo prediction.

    Returns
    -------
    PoseResult

    Raises
    ------
    InputError
        Fewer than :data:`MIN_POINTS` points on an element of the artefact, or ``sigma_mm``
        without ``camera_centre_mm``.
    ShapeError
        ``points_mm`` is not (N, 3), or ``sigma_mm`` not (N,).
    """
    if not isinstance(pose, ArtefactPose):
        raise InputError(f"pose: expected an ArtefactPose, got {type(pose).__name__}")
    p = np.asarray(points_mm, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ShapeError(f"points_mm: expected shape (N, 3), got {p.shape}")
    sig: np.ndarray | None = None
    centre: np.ndarray | None = None
    if sigma_mm is not None:
        sig = np.asarray(sigma_mm, dtype=np.float64)
        if sig.shape != (p.shape[0],):
            raise ShapeError(f"sigma_mm: expected shape ({p.shape[0]},) (one per point), got {sig.shape}")
        if camera_centre_mm is None:
            raise InputError("camera_centre_mm: expected the camera centre (3,) with sigma_mm, got None")
        centre = np.asarray(camera_centre_mm, dtype=np.float64).reshape(3)
    finite = np.all(np.isfinite(p), axis=1) & (np.isfinite(sig) if sig is not None else True)
    p = p[finite]
    sig = None if sig is None else sig[finite]
    gen = as_rng(rng)
    if pose.kind == "plane":
        return _evaluate_plane(pose, p, sig, centre, gen)
    segments, n_roi, n_out = _segment_spheres(pose, p, gen)
    fits = [_final_fit(p, seg, "sphere", gen) for seg in segments]
    spheres: list[SphereFit] = [f.fit for f in fits]
    n_used = sum(s.n_points for s in spheres)
    n_removed = sum(f.n_removed for f in fits)
    rms = float(np.sqrt(sum(s.rms_mm**2 * s.n_points for s in spheres) / n_used))
    normal_sigmas = [_normal_sigma(f.fit, p[f.index], None if sig is None else sig[f.index], centre) for f in fits]
    noise = None if normal_sigmas[0] is None else float(np.sqrt(np.mean(np.concatenate(normal_sigmas) ** 2)))  # type: ignore[arg-type]
    assert pose.radius_mm is not None
    if pose.kind == "sphere":
        s = spheres[0]
        predicted = None
        if normal_sigmas[0] is not None:
            # what noise alone gives on the points before the exclusion (those removed had the largest residuals)
            before = _normal_sigma(s, p[segments[0]], None if sig is None else sig[segments[0]], centre)
            predicted = expected_range_mm(before, rng=gen)  # type: ignore[arg-type]
        return PoseResult(
            "sphere",
            pose.label,
            {
                "P_F": float(np.max(s.residuals_mm) - np.min(s.residuals_mm)),
                "P_S": 2.0 * (s.radius_mm - pose.radius_mm),
            },
            {"P_S": 2.0 * float(s.std["radius_mm"])},
            n_roi,
            n_used,
            n_removed,
            n_out,
            rms,
            {
                "diameter_mm": 2.0 * s.radius_mm,
                "centre_mm": s.centre_mm.tolist(),
                "calibrated_diameter_mm": 2.0 * pose.radius_mm,
                "nominal": pose.to_dict(),
            },
            noise,
            predicted,
        )
    a, b = spheres
    axis = b.centre_mm - a.centre_mm
    distance = float(np.linalg.norm(axis))
    u = axis / distance
    var = sum(float(u @ _centre_cov(s) @ u) for s in spheres)
    assert pose.distance_mm is not None
    return PoseResult(
        "dumbbell",
        pose.label,
        {"SD": distance - pose.distance_mm},
        {"SD": float(np.sqrt(var))},
        n_roi,
        n_used,
        n_removed,
        n_out,
        rms,
        {
            "distance_mm": distance,
            "nominal": pose.to_dict(),
            "calibrated_distance_mm": pose.distance_mm,
            "diameters_mm": [2.0 * s.radius_mm for s in spheres],
            "form_mm": [float(np.ptp(s.residuals_mm)) for s in spheres],
        },
        noise,
        None,
    )


def _centre_cov(fit: SphereFit) -> np.ndarray:
    names = list(fit.parameter_names)
    idx = [names.index(n) for n in ("centre_x_mm", "centre_y_mm", "centre_z_mm")]
    cov = np.asarray(fit.covariance)
    return np.asarray(cov[np.ix_(idx, idx)])


def _evaluate_plane(
    pose: ArtefactPose, p: np.ndarray, sig: np.ndarray | None, centre: np.ndarray | None, gen: np.random.Generator
) -> PoseResult:
    assert pose.plane_point_mm is not None and pose.plane_normal is not None
    assert pose.plane_axes is not None and pose.plane_size_mm is not None
    rel = p - pose.plane_point_mm
    margin = EDGE_MARGIN_FRACTION * pose.plane_size_mm[1]
    half = np.array(pose.plane_size_mm) / 2 - margin
    roi = np.flatnonzero(
        (np.abs(rel @ pose.plane_normal) <= PLANE_ROI_MM)
        & (np.abs(rel @ pose.plane_axes[0]) <= half[0])
        & (np.abs(rel @ pose.plane_axes[1]) <= half[1])
    )
    _check_count(roi.size, "plane", pose.label)
    ransac: PlaneFit = fit_plane(p[roi], method="ransac", rng=gen)
    keep = np.abs(ransac.distance(p[roi])) <= BAND_SIGMAS * _band_sigma(ransac)
    _check_count(int(keep.sum()), "plane", pose.label)
    segment = roi[keep]
    final = _final_fit(p, segment, "plane", gen)
    plane: PlaneFit = final.fit
    flatness = float(np.max(plane.residuals_mm) - np.min(plane.residuals_mm))
    angle = float(np.degrees(np.arccos(min(1.0, abs(float(plane.normal @ pose.plane_normal))))))
    used_sigma = _normal_sigma(plane, p[final.index], None if sig is None else sig[final.index], centre)
    noise = None if used_sigma is None else float(np.sqrt(np.mean(used_sigma**2)))
    predicted = None
    if used_sigma is not None:
        before = _normal_sigma(plane, p[segment], None if sig is None else sig[segment], centre)
        predicted = expected_range_mm(before, rng=gen)  # type: ignore[arg-type]
    return PoseResult(
        "plane",
        pose.label,
        {"F": flatness},
        {},
        roi.size,
        plane.n_points,
        final.n_removed,
        int((~keep).sum()),
        plane.rms_mm,
        {"normal": plane.normal.tolist(), "angle_to_nominal_deg": angle, "nominal": pose.to_dict()},
        noise,
        predicted,
    )


# -- the whole test -----------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PoseScan:
    """One scan of an artefact pose.

    Attributes
    ----------
    pointmap : PointMap
        Camera 0's points in the world frame (mm).
    sigma_mm : (H, W) float array or None
        Each point's standard deviation along its camera ray (mm,
        :func:`~lightscan.geometry.uncertainty.point_sigma_mm`), NaN where invalid; None when the
        codec states no uncertainty.
    camera_centre_mm : (3,) float64
        Camera 0's centre in the world frame (mm).
    """

    pointmap: PointMap
    sigma_mm: np.ndarray | None
    camera_centre_mm: np.ndarray

    def points(self) -> np.ndarray:
        """The valid points ``(N, 3)`` (world, mm)."""
        return self.pointmap.points()

    def sigmas(self) -> np.ndarray | None:
        """The valid points' sigma along the ray ``(N,)`` (mm), or None."""
        return None if self.sigma_mm is None else np.asarray(self.sigma_mm[self.pointmap.valid], dtype=np.float64)


def scan_pose(
    pose: ArtefactPose,
    model: RigModel,
    codec: Codec,
    *,
    settings: RenderSettings | None = None,
    rng: np.random.Generator | int | None = 0,
) -> PoseScan:
    """Scan one artefact pose on a virtual rig of ``model`` through the product path.

    The pose's scene alone in front of the rig; the :class:`~lightscan.rig.sequencer.Sequencer`
    shows the codec's frames on the virtual projector and grabs camera 0;
    :func:`~lightscan.scan.workflow.captures_to_maps` decodes and triangulates, and
    :func:`~lightscan.geometry.uncertainty.point_sigma_mm` carries the decoder's per-pixel
    uncertainty into each point's sigma.

    Returns
    -------
    PoseScan

    Raises
    ------
    InputError
        The codec was made for another projector size.
    """
    if codec.projector_size != model.projector.size:
        raise InputError(
            f"codec: made for a {codec.projector_size} projector, the rig's projector is {model.projector.size}"
        )
    vrig = make_virtual_rig(pose.scene, model=model, settings=settings, rng=rng)
    capture = Sequencer(vrig.projector, vrig.cameras[:1]).run(codec.generate(), labels=codec.frame_labels())
    view = captures_to_maps(codec, capture.stacks[0], model, 0)
    corr = view.correspondence
    sigma = None
    if corr.uncertainty_px is not None:
        sigma = np.where(view.pointmap.valid, point_sigma_mm(corr, model, 0), np.nan)
    centre = model.cams_from_world[0].inverse().translation_mm
    return PoseScan(pointmap_in_world(view.pointmap, model, 0), sigma, centre)


def camera_noise_params(settings: RenderSettings | None = None) -> dict[str, float]:
    """A fringe codec's camera noise model (``read_noise_dn``, ``electrons_per_dn``) for a virtual camera.

    The read noise and the gain (shot noise) of the simulated camera; the decoder adds the rounding
    to integer DN itself. With them the decoder's ``uncertainty_px`` -- and so each point's sigma --
    is that of the camera the rig simulates (a real camera's come from its EMVA 1288 data sheet).
    """
    s = settings or RenderSettings()
    return {"read_noise_dn": s.read_noise_dn, "electrons_per_dn": s.electrons_per_dn}


def _summarize(
    poses: Sequence[PoseResult], limits: AcceptanceLimits, sigma: float | None
) -> tuple[tuple[ParameterResult, ...], bool | None]:
    results = []
    for name, kind in PARAMETERS.items():
        mine = [p for p in poses if p.kind == kind and name in p.values_mm]
        if not mine:
            continue
        worst = max(mine, key=lambda p: abs(p.values_mm[name]))
        value = worst.values_mm[name]
        limit = limits.limit(name)
        results.append(
            ParameterResult(
                name,
                value,
                abs(value),
                worst.label,
                limit,
                None if limit is None else bool(abs(value) <= limit),
                len(mine),
                worst.n_used,
                worst.n_removed,
                worst.uncertainties_mm.get(name),
                None if not sigma else abs(value) / sigma,
                worst.predicted_range_mm if name in ("P_F", "F") else None,
            )
        )
    verdicts = [r.passed for r in results if r.passed is not None]
    return tuple(results), (None if not verdicts else all(verdicts))


def _noise_floor(poses: Sequence[PoseResult]) -> tuple[float | None, str]:
    """The per-point noise sigma of the plate poses: from the scans' sigma maps, else the plane fits' RMS."""
    planes = [p for p in poses if p.kind == "plane"]
    if not planes:
        return None, "none (no plate poses)"
    n = np.array([p.n_used for p in planes], dtype=np.float64)
    if all(p.noise_sigma_mm is not None for p in planes):
        var = np.array([p.noise_sigma_mm for p in planes], dtype=np.float64) ** 2
        return float(np.sqrt(np.sum(n * var) / np.sum(n))), (
            f"per-point sigma along the normal from the scans' sigma maps, RMS over the {len(planes)} plate poses"
        )
    var = np.array([p.rms_mm for p in planes]) ** 2
    return float(np.sqrt(np.sum(n * var) / np.sum(n))), f"RMS residual of the {len(planes)} plane fits"


def run_acceptance(
    rig: RigModel | None = None,
    *,
    codec: str = DEFAULT_CODEC,
    codec_params: Mapping[str, Any] | None = None,
    limits: AcceptanceLimits | None = None,
    rig_scale: float = 1.0,
    settings: RenderSettings | None = None,
    near_mm: float | None = None,
    far_mm: float | None = None,
    artefacts: Artefacts | None = None,
    kinds: Sequence[str] = ("sphere", "dumbbell", "plane"),
    rng: np.random.Generator | int | None = 0,
    progress: ProgressCallback | None = None,
) -> AcceptanceReport:
    """Run the VDI/VDE 2634-2 acceptance test on a virtual rig.

    Every pose (11 spheres, 7 dumbbells, 6 plates; see :func:`~lightscan.sim.artefacts.acceptance_poses`)
    is placed in front of the rig alone, captured by the :class:`~lightscan.rig.sequencer.Sequencer`
    through the rig's virtual projector and camera 0, decoded and triangulated by
    :func:`~lightscan.scan.workflow.captures_to_maps` (the path of ``lightscan scan``) and evaluated by
    :func:`evaluate_pose`.

    The default codec is Gray code + 8-step phase shift. Measured on the virtual rig at half resolution
    (same geometry): the single-fringe ``phase`` codec guesses the absolute period from the scene's
    median and puts off-centre spheres whole periods away (no point near the corner spheres or one
    dumbbell's sphere); ``heterodyne`` and ``gray_phase`` give the same point noise at the same number
    of steps -- the finest fringe carries the coordinate: plate sigma 0.071 mm with 4 steps, 0.050 mm
    with 8 (sqrt(2) less), P_F and F alike -- and ``gray_phase`` needs 16 frames for 8 steps where
    ``heterodyne`` needs 24.

    Parameters
    ----------
    rig : RigModel, optional
        The rig's geometry (e.g. a calibration's model): its projector and camera 0 are simulated.
        Default: the default virtual rig (:func:`~lightscan.sim.default_rig.default_rig_model`).
    codec : str
        Registered codec name.
    codec_params : mapping, optional
        Its parameters besides the projector size; default :data:`DEFAULT_CODEC_PARAMS` for the
        default codec, the registry's defaults for another. The phase codecs also get the virtual
        camera's noise model (:func:`camera_noise_params`) unless given, so that their per-pixel
        uncertainty -- and the sigma maps and noise floor built on it -- is the camera's.
    limits : AcceptanceLimits, optional
        MPEs; default: report only.
    rig_scale : float
        Resolution scale of the default rig (:func:`~lightscan.sim.default_rig.scaled_rig_model`),
        e.g. 0.25 for a quick run; 1.0 with a given ``rig``.
    settings : RenderSettings, optional
        Photometric model of the virtual camera and projector.
    near_mm, far_mm : float, optional
        Depth range of the measuring volume (default: 20 % of the working distance around it).
    artefacts : Artefacts, optional
        Calibrated artefact dimensions (default: the guideline's proportions of L0).
    kinds : sequence of str
        Which artefacts to run (default all three).
    rng : Generator or int or None
        Camera noise and RANSAC draws; each pose gets its own stream.
    progress : callable ``(stage, done, total)``, optional
        Called after each pose (stage ``"acceptance"``).

    Returns
    -------
    AcceptanceReport

    Raises
    ------
    InputError
        Bad options, an artefact that does not fit in the volume, or a pose with too few points.
    """
    if rig is not None and not isinstance(rig, RigModel):
        raise InputError(f"rig: expected a RigModel or None, got {type(rig).__name__}")
    if isinstance(rig_scale, bool) or not isinstance(rig_scale, (int, float)) or not rig_scale > 0:
        raise InputError(f"rig_scale: expected a number > 0, got {rig_scale!r}")
    if rig is not None and rig_scale != 1.0:
        raise InputError(f"rig_scale: expected 1.0 with a given rig (it has its own resolution), got {rig_scale!r}")
    bad = [k for k in kinds if k not in PARAMETERS.values()]
    if bad or not kinds:
        raise InputError(f"kinds: expected some of ['sphere', 'dumbbell', 'plane'], got {list(kinds)!r}")
    if limits is None:
        limits = AcceptanceLimits()
    if not isinstance(limits, AcceptanceLimits):
        raise InputError(f"limits: expected AcceptanceLimits, got {type(limits).__name__}")
    model = rig if rig is not None else (default_rig_model() if rig_scale == 1.0 else scaled_rig_model(rig_scale))
    params = dict(DEFAULT_CODEC_PARAMS if codec_params is None and codec == DEFAULT_CODEC else (codec_params or {}))
    if codec in FRINGE_CODECS:
        params = {**camera_noise_params(settings), **params}
    the_codec = codec_from_name(codec, model.projector.size, **params)
    volume = measuring_volume(model, near_mm=near_mm, far_mm=far_mm)
    art = Artefacts.for_volume(volume) if artefacts is None else artefacts
    poses = [p for p in acceptance_poses(volume, art) if p.kind in kinds]
    report = progress or (lambda stage, done, total: None)
    gen = as_rng(rng)
    streams = gen.spawn(len(poses))
    results: list[PoseResult] = []
    report("acceptance", 0, len(poses))
    for i, (pose, stream) in enumerate(zip(poses, streams, strict=True)):
        scan = scan_pose(pose, model, the_codec, settings=settings, rng=stream)
        results.append(
            evaluate_pose(
                pose, scan.points(), sigma_mm=scan.sigmas(), camera_centre_mm=scan.camera_centre_mm, rng=stream
            )
        )
        report("acceptance", i + 1, len(poses))
    sigma, source = _noise_floor(results)
    parameters, passed = _summarize(results, limits, sigma)
    cam = model.cameras[0]
    settings_dict = {
        "codec": the_codec.to_dict(),
        "rig": "default virtual rig" if rig is None else "given rig model (virtual devices)",
        "rig_scale": float(rig_scale),
        "camera_size": [cam.size.width, cam.size.height],
        "projector_size": [model.projector.size.width, model.projector.size.height],
        "render_settings": (settings or RenderSettings()).to_dict(),
        "rng": rng if isinstance(rng, int) else None,
        "outlier_fraction": OUTLIER_FRACTION,
        "band_sigmas": BAND_SIGMAS,
        "sphere_roi_fraction": SPHERE_ROI_FRACTION,
        "plane_roi_mm": PLANE_ROI_MM,
        "edge_margin_fraction": EDGE_MARGIN_FRACTION,
        "guideline_departures": art.check_guideline(volume),
    }
    return AcceptanceReport(parameters, tuple(results), sigma, source, volume, art, limits, settings_dict, passed)


# -- outputs ------------------------------------------------------------------------------------------------------------
def _records(report: AcceptanceReport) -> list[Any]:
    from lightscan.measure.report import MeasurementRow

    rows = []
    for p in report.parameters:
        limit = p.limit_mm
        signed = p.name in ("P_S", "SD")
        rows.append(
            MeasurementRow(
                f"{p.name} (max |value|, {p.pose})",
                p.value_mm if signed else p.max_abs_mm,
                "mm",
                p.uncertainty_mm,
                None if limit is None else (-limit if signed else None),
                limit,
                p.passed,
            )
        )
    return rows


def _values_figure(report: AcceptanceReport) -> Any:
    """One panel per parameter: its value per pose (bars), what noise alone gives (P_F, F: black ticks;
    P_S, SD: 3-sigma error bars), the limits (red)."""
    from lightscan.measure.report import new_figure

    names = [p.name for p in report.parameters]
    fig, axes = new_figure(len(names), width_in=3.4, height_in=3.0)
    for ax, name in zip(axes, names, strict=True):
        kind = PARAMETERS[name]
        mine = [p for p in report.poses if p.kind == kind]
        x = np.arange(1, len(mine) + 1)
        values = np.array([p.values_mm[name] for p in mine])
        if name in ("P_S", "SD"):
            err = np.array([3.0 * p.uncertainties_mm.get(name, np.nan) for p in mine])
            ax.bar(x, values, color="#4a7ab0", yerr=err, capsize=2, label="value, 3 sigma")
        else:
            ax.bar(x, values, color="#4a7ab0", label="value")
            alone = np.array([np.nan if p.predicted_range_mm is None else p.predicted_range_mm for p in mine])
            if np.any(np.isfinite(alone)):
                ax.plot(x, alone, "k_", markersize=12, mew=2, label="noise alone")
        limit = report.limits.limit(name)
        if limit is not None:
            ax.axhline(limit, color="#b00", lw=1, label="limit")
            if name in ("P_S", "SD"):
                ax.axhline(-limit, color="#b00", lw=1)
        ax.axhline(0.0, color="#444", lw=0.5)
        ax.set_title(f"{name} per {kind} pose")
        ax.set_xlabel("pose")
        ax.set_ylabel("mm")
        ax.legend(fontsize=7, loc="lower right")
    return fig


def write_acceptance_report(report: AcceptanceReport, folder: str | Path, *, overwrite: bool = False) -> Path:
    """Write ``report.html`` (tables, a figure) and ``results.json`` (:meth:`AcceptanceReport.to_dict`).

    Raises
    ------
    OutputExistsError
        A report exists in ``folder`` and ``overwrite`` is false.
    """
    from lightscan.measure.report import MeasurementReport, ReportTable, write_measurement_report

    if not isinstance(report, AcceptanceReport):
        raise InputError(f"report: expected an AcceptanceReport, got {type(report).__name__}")
    doc = MeasurementReport("Acceptance test (VDI/VDE 2634 Part 2)")
    verdict = {True: "PASS", False: "FAIL", None: "not judged (no limits given)"}[report.passed]
    size = report.volume.size_mm
    doc.paragraph(
        f"Result: {verdict}. Measuring volume {size[0]:.1f} x {size[1]:.1f} x {size[2]:.1f} mm "
        f"(depth {report.volume.near_mm:.1f} to {report.volume.far_mm:.1f} mm), L0 = {report.volume.diagonal_mm:.1f} mm; "
        f"{len(report.poses)} single-view poses."
    )
    doc.heading("Parameters")
    doc.measurements(_records(report))
    doc.table(
        ReportTable(
            "Summary",
            TABLE_HEADER,
            tuple(report.table_rows()),
        )
    )
    sigma = "-" if report.noise_sigma_mm is None else f"{report.noise_sigma_mm:.5f} mm"
    doc.paragraph(f"Noise floor sigma: {sigma} ({report.noise_source}).")
    doc.heading("Poses")
    pose_rows = tuple(
        (
            p.label,
            ", ".join(f"{k} {v:+.4f}" for k, v in p.values_mm.items()),
            p.n_roi,
            p.n_used,
            p.n_removed,
            p.n_segmented_out,
            p.rms_mm,
            "-" if p.noise_sigma_mm is None else f"{p.noise_sigma_mm:.5f}",
            "-" if p.predicted_range_mm is None else f"{p.predicted_range_mm:.4f}",
        )
        for p in report.poses
    )
    doc.table(
        ReportTable(
            "Every pose",
            (
                "pose",
                "values (mm)",
                "ROI points",
                "used",
                "removed (outliers)",
                "segmented out",
                "fit RMS (mm)",
                "point sigma (mm)",
                "range from noise alone (mm)",
            ),
            pose_rows,
        )
    )
    doc.figure(_values_figure(report), "Each parameter per pose, with its limits")
    doc.heading("Artefacts and settings")
    doc.table(ReportTable("Artefacts (calibrated)", ("dimension", "value"), tuple(report.artefacts.to_dict().items())))
    settings_rows = tuple((k, str(v)) for k, v in report.settings.items() if k != "render_settings")
    doc.table(ReportTable("Settings", ("setting", "value"), settings_rows))
    return write_measurement_report(folder, doc, report.to_dict(), overwrite=overwrite)


def record_acceptance(report: AcceptanceReport, store: Any = None, *, scan: str | None = None) -> int:
    """Add the report to a results store (``lightscan[db]``): one record per parameter.

    Parameters
    ----------
    report : AcceptanceReport
    store : ResultsStore or str or None
        An open :class:`~lightscan.measure.store.ResultsStore` (left open), or a database URL
        (``None``: the store's default), opened and closed here.
    scan : str, optional
        Where the report was written.

    Returns
    -------
    int
        The id of the stored run.

    Raises
    ------
    InputError
        A bad database URL or a record the store refuses.
    """
    from lightscan.measure.store import MeasurementRecord, MeasurementRun, ResultsStore

    if not isinstance(report, AcceptanceReport):
        raise InputError(f"report: expected an AcceptanceReport, got {type(report).__name__}")
    records = []
    for p in report.parameters:
        signed = p.name in ("P_S", "SD")
        limit = p.limit_mm
        records.append(
            MeasurementRecord(
                p.name,
                p.value_mm if signed else p.max_abs_mm,
                "mm",
                uncertainty=p.uncertainty_mm,
                lower_limit=None if limit is None else (-limit if signed else None),
                upper_limit=limit,
                passed=p.passed,
                feature=p.pose,
                extra={
                    "n_used": p.n_used,
                    "n_removed": p.n_removed,
                    "ratio_to_noise": p.ratio_to_noise,
                    "noise_alone_mm": p.predicted_mm,
                },
            )
        )
    codec = report.settings.get("codec", {})
    run = MeasurementRun(
        inspection="acceptance VDI/VDE 2634-2",
        scan=scan,
        rig=str(report.settings.get("rig", "virtual rig")),
        codec=str(codec.get("name")) if isinstance(codec, Mapping) else None,
        lightscan_version=__version__,
        records=tuple(records),
        extra={
            "noise_sigma_mm": report.noise_sigma_mm,
            "passed": report.passed,
            "volume": report.volume.to_dict(),
            "n_poses": len(report.poses),
        },
    )
    if isinstance(store, ResultsStore):
        return store.add(run)
    if store is not None and not isinstance(store, str):
        raise InputError(f"store: expected a ResultsStore, a database URL or None, got {type(store).__name__}")
    opened = ResultsStore(store)
    try:
        return opened.add(run)
    finally:
        opened.close()
