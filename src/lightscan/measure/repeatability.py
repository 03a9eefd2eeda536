"""Repeatability: one object measured N times -> mean, spread, range and the bias against a reference.

Repeatability alone hides a bias: a scanner can repeat to a micrometre and be 20 um
off. Every table here therefore shows both the spread of the repeated values and their
bias against a reference value (a calibrated artefact's certificate, a CMM value, or the
virtual rig's exact truth) when one is known.

============ =========================================================================
figure       definition (``x_1 .. x_N`` the repeated values)
============ =========================================================================
mean         ``mean(x)``
std          sample standard deviation ``sqrt(sum((x - mean)^2) / (N - 1))``
RMS          RMS of the deviations from the mean ``sqrt(sum((x - mean)^2) / N)``
range        ``max(x) - min(x)``
bias         ``mean - reference``
RMS error    RMS of the deviations from the reference ``sqrt(bias^2 + RMS^2)``
============ =========================================================================

Sources of the N measurements:

- :func:`repeat_virtual`: N scans of a virtual test part with independent camera noise
  (the sphere of :class:`~lightscan.sim.parts.SpherePart`, the step gauge, the PCB),
  each measured as a user would (regions from the part's nominal placement), against
  the part's exact truth;
- :func:`repeat_scans`: several scan folders of one object, each measured by a given
  inspection;
- :func:`repeatability`: values measured elsewhere.

Examples
--------
>>> r = repeatability("gauge", [{"step_height": 2.001}, {"step_height": 1.999}, {"step_height": 2.003}],
...                   references={"step_height": 2.0})
>>> q = r.quantity("step_height")
>>> round(q.mean, 4), round(q.range, 4), round(q.bias, 4)
(2.001, 0.004, 0.001)
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from lightscan._core.errors import InputError
from lightscan._core.validation import as_rng, check_choice, check_positive
from lightscan.calibrate.report import ReportTable
from lightscan.measure.inspect import InspectionResult, detect_pins, pin_coplanarity, step_height

__all__ = [
    "REPEAT_SCENES",
    "QuantityRepeatability",
    "RepeatabilityResult",
    "measure_virtual_part",
    "repeat_scans",
    "repeat_virtual",
    "repeatability",
    "repeatability_table",
    "virtual_scan",
]

#: Virtual parts :func:`repeat_virtual` measures, with what it measures on each.
REPEAT_SCENES = ("sphere", "step_gauge", "pcb")
#: Points within this distance of the sphere's nominal surface are its points (mm).
SPHERE_BAND_MM = 1.0
#: Sphere fits drop points beyond this many RMS (the silhouette's mixed pixels).
SPHERE_TRIM_SIGMA = 3.0
#: The step gauge's regions keep this far from the lands' edges (mm).
LAND_INSET_MM = 2.0
#: Coplanarity tolerance the PCB is judged with (mm): half of its raised pin's 0.050 mm.
PCB_TOLERANCE_MM = 0.025
#: Format version of :meth:`RepeatabilityResult.to_dict`.
REPEATABILITY_VERSION = 1


# =========================================================================== results
@dataclass(frozen=True)
class QuantityRepeatability:
    """The N values of one quantity and their statistics (see the module docstring).

    Attributes
    ----------
    quantity : str
    unit : str
    values : tuple of float
    uncertainties : tuple of (float or None)
        Each measurement's own standard uncertainty, where it has one.
    reference : float or None
        Reference value (calibrated, CMM or virtual truth).
    """

    quantity: str
    unit: str
    values: tuple[float, ...]
    uncertainties: tuple[float | None, ...] = ()
    reference: float | None = None

    def __post_init__(self) -> None:
        vals = tuple(float(v) for v in self.values)
        if len(vals) < 2:
            raise InputError(f"values: expected at least 2 measurements of {self.quantity!r}, got {len(vals)}")
        if not all(math.isfinite(v) for v in vals):
            raise InputError(f"values: expected finite measurements of {self.quantity!r}, got {vals}")
        object.__setattr__(self, "values", vals)
        unc = tuple(None if u is None else float(u) for u in self.uncertainties) or (None,) * len(vals)
        if len(unc) != len(vals):
            raise InputError(f"uncertainties: expected {len(vals)} values (one per measurement), got {len(unc)}")
        object.__setattr__(self, "uncertainties", unc)
        if self.reference is not None:
            ref = float(self.reference)
            if not math.isfinite(ref):
                raise InputError(f"reference: expected a finite value or None, got {self.reference!r}")
            object.__setattr__(self, "reference", ref)

    @property
    def n(self) -> int:
        return len(self.values)

    @property
    def mean(self) -> float:
        return float(np.mean(self.values))

    @property
    def std(self) -> float:
        """Sample standard deviation (N - 1)."""
        return float(np.std(self.values, ddof=1))

    @property
    def rms(self) -> float:
        """RMS of the deviations from the mean (N)."""
        return float(np.std(self.values, ddof=0))

    @property
    def range(self) -> float:
        return float(max(self.values) - min(self.values))

    @property
    def bias(self) -> float | None:
        """``mean - reference``, ``None`` without a reference."""
        return None if self.reference is None else self.mean - self.reference

    @property
    def rms_error(self) -> float | None:
        """RMS of the deviations from the reference, ``None`` without one."""
        b = self.bias
        return None if b is None else math.hypot(b, self.rms)

    def to_dict(self) -> dict[str, Any]:
        return {
            "quantity": self.quantity,
            "unit": self.unit,
            "values": list(self.values),
            "uncertainties": list(self.uncertainties),
            "reference": self.reference,
            "n": self.n,
            "mean": self.mean,
            "std": self.std,
            "rms": self.rms,
            "range": self.range,
            "bias": self.bias,
            "rms_error": self.rms_error,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> QuantityRepeatability:
        return cls(
            str(data["quantity"]),
            str(data["unit"]),
            tuple(data["values"]),
            tuple(data.get("uncertainties") or ()),
            data.get("reference"),
        )


@dataclass(frozen=True)
class RepeatabilityResult:
    """Repeated measurements of one part.

    Attributes
    ----------
    part : str
        What was measured (``"20 mm sphere"``).
    quantities : tuple of QuantityRepeatability
    sources : tuple of str
        Where each measurement came from (scan folders, virtual noise streams).
    """

    part: str
    quantities: tuple[QuantityRepeatability, ...]
    sources: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        qs = tuple(self.quantities)
        if not qs:
            raise InputError("quantities: expected at least one quantity, got none")
        ns = {q.n for q in qs}
        if len(ns) != 1:
            raise InputError(f"quantities: expected the same number of measurements of each, got {sorted(ns)}")
        object.__setattr__(self, "quantities", qs)
        src = tuple(str(s) for s in self.sources)
        if src and len(src) != qs[0].n:
            raise InputError(f"sources: expected {qs[0].n} (one per measurement), got {len(src)}")
        object.__setattr__(self, "sources", src)

    @property
    def n(self) -> int:
        return self.quantities[0].n

    def quantity(self, name: str) -> QuantityRepeatability:
        """The statistics of quantity ``name``.

        Raises
        ------
        InputError
            No such quantity (the message lists those there are).
        """
        for q in self.quantities:
            if q.quantity == name:
                return q
        raise InputError(f"name: expected one of {', '.join(repr(q.quantity) for q in self.quantities)}, got {name!r}")

    def table(self) -> ReportTable:
        """The table ``part | quantity | unit | measurement 1..N | mean | range | RMS | reference | bias``."""
        return repeatability_table([self])

    def records(self) -> list[Any]:
        """Rows for the results store: each quantity's mean, RMS, range and (with a reference) bias."""
        from lightscan.measure.store import MeasurementRecord

        rows = []
        for q in self.quantities:
            extra = {"n": q.n, "values": list(q.values), "reference": q.reference}
            u_mean = q.std / math.sqrt(q.n)
            rows.append(MeasurementRecord(f"{q.quantity} mean", q.mean, q.unit, u_mean, feature=self.part, extra=extra))
            rows.append(MeasurementRecord(f"{q.quantity} RMS", q.rms, q.unit, feature=self.part))
            rows.append(MeasurementRecord(f"{q.quantity} range", q.range, q.unit, feature=self.part))
            if q.bias is not None:
                rows.append(MeasurementRecord(f"{q.quantity} bias", q.bias, q.unit, u_mean, feature=self.part))
        return rows

    def to_dict(self) -> dict[str, Any]:
        return {
            "version": REPEATABILITY_VERSION,
            "part": self.part,
            "n": self.n,
            "sources": list(self.sources),
            "quantities": [q.to_dict() for q in self.quantities],
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RepeatabilityResult:
        from lightscan._core.errors import FileFormatError

        if data.get("version") != REPEATABILITY_VERSION:
            raise FileFormatError(
                f"repeatability: expected version {REPEATABILITY_VERSION}, got {data.get('version')!r}"
            )
        return cls(
            str(data["part"]),
            tuple(QuantityRepeatability.from_dict(q) for q in data["quantities"]),
            tuple(data.get("sources") or ()),
        )


def _fmt(x: float | None, digits: int = 5) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def repeatability_table(results: Sequence[RepeatabilityResult], *, digits: int = 5) -> ReportTable:
    """One table of several parts' repeatability (all with the same number of measurements).

    Columns: part, quantity, unit, measurement 1..N, mean, range, RMS, reference, bias.

    Raises
    ------
    InputError
        No results, or different numbers of measurements.
    """
    res = list(results)
    if not res:
        raise InputError("results: expected at least one RepeatabilityResult, got none")
    n = res[0].n
    if any(r.n != n for r in res):
        raise InputError(f"results: expected the same number of measurements in each, got {[r.n for r in res]}")
    header = ("part", "quantity", "unit", *(f"measurement {i + 1}" for i in range(n)), "mean", "range", "RMS",
              "reference", "bias")  # fmt: skip
    rows = []
    for r in res:
        for q in r.quantities:
            rows.append(
                (
                    r.part,
                    q.quantity,
                    q.unit,
                    *(_fmt(v, digits) for v in q.values),
                    _fmt(q.mean, digits),
                    _fmt(q.range, digits),
                    _fmt(q.rms, digits),
                    _fmt(q.reference, digits),
                    _fmt(q.bias, digits),
                )
            )
    return ReportTable(f"Repeatability ({n} measurements each)", header, tuple(rows))


# =========================================================================== from values
def _value_and_u(x: Any, name: str) -> tuple[float, float | None, str | None]:
    if isinstance(x, InspectionResult):
        return x.value, x.uncertainty, x.unit
    try:
        return float(x), None, None
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a number or an inspection result, got {type(x).__name__}") from None


def repeatability(
    part: str,
    measurements: Sequence[Mapping[str, Any]],
    *,
    references: Mapping[str, float] | None = None,
    units: Mapping[str, str] | None = None,
    sources: Sequence[str] = (),
) -> RepeatabilityResult:
    """Statistics of repeated measurements given as one mapping per measurement.

    Parameters
    ----------
    part : str
    measurements : sequence of mapping
        One ``{quantity: value}`` per measurement; values are numbers or inspection
        results (their value, uncertainty and unit are taken). Every measurement must
        have the same quantities.
    references : mapping, optional
        Reference value per quantity (those without one get no bias).
    units : mapping, optional
        Unit per quantity (default: the inspection result's, else ``"mm"``).
    sources : sequence of str
        Where each measurement came from.

    Raises
    ------
    InputError
        Fewer than 2 measurements, quantities missing from some, a value that is not a number.
    """
    runs = list(measurements)
    if len(runs) < 2:
        raise InputError(f"measurements: expected at least 2, got {len(runs)}")
    names = list(runs[0])
    if not names:
        raise InputError("measurements: expected at least one quantity per measurement, got none")
    for i, m in enumerate(runs):
        if set(m) != set(names):
            raise InputError(f"measurements[{i}]: expected the quantities {names}, got {list(m)}")
    refs = dict(references or {})
    qs = []
    for name in names:
        parsed = [_value_and_u(m[name], f"measurements[{i}][{name!r}]") for i, m in enumerate(runs)]
        unit = (units or {}).get(name) or parsed[0][2] or "mm"
        qs.append(
            QuantityRepeatability(name, unit, tuple(p[0] for p in parsed), tuple(p[1] for p in parsed), refs.get(name))
        )
    return RepeatabilityResult(part, tuple(qs), tuple(sources))


# =========================================================================== virtual parts
def virtual_scan(scene: Any, *, model: Any, codec: str = "heterodyne", rng: Any = None) -> Any:
    """Scan a scene on a virtual rig in memory (no folder): the camera's point map and the rig.

    Parameters
    ----------
    scene : Scene
    model : RigModel
    codec : str
        A registered codec; fringe codecs get 4 steps of 16 px.
    rng : Generator or int or None
        The camera noise.

    Returns
    -------
    (PointMap, VirtualRig)
    """
    from lightscan.patterns.registry import codec_from_name
    from lightscan.rig.sequencer import Sequencer
    from lightscan.scan.workflow import captures_to_maps
    from lightscan.sim.default_rig import make_virtual_rig

    rig = make_virtual_rig(scene, model=model, rng=rng)
    params: dict[str, Any] = (
        {"n_steps": 4, "pitch_px": 16.0} if codec in ("phase", "heterodyne", "gray_phase", "phase_cue") else {}
    )
    the_codec = codec_from_name(codec, model.projector.size, **params)
    stack = Sequencer(rig.projector, rig.cameras[:1]).run(the_codec.generate()).stacks[0]
    return captures_to_maps(the_codec, stack, model, 0).pointmap, rig


def measure_virtual_part(name: str, pointmap: Any) -> tuple[dict[str, InspectionResult | float], dict[str, float]]:
    """Measure a virtual part's scan as a user would, and give its truth.

    ============ ========================= ==============================================
    name         quantity                  how
    ============ ========================= ==============================================
    sphere       ``sphere_diameter`` (mm)  points within 1 mm of the nominal surface,
                                           least-squares sphere (3-sigma trimmed)
    step_gauge   ``step_height`` (mm)      the lands inset 2 mm from their edges
    pcb          ``coplanarity`` (mm)      :func:`~lightscan.measure.inspect.detect_pins`,
                                           LSQ common plane, tolerance 0.025 mm
    ============ ========================= ==============================================

    Returns
    -------
    (dict, dict)
        The measured quantities and their true values.

    Raises
    ------
    InputError
        Unknown part, or a scan the inspection cannot measure.
    """
    from lightscan.measure.fit import fit_sphere
    from lightscan.measure.roi import ScanPoints
    from lightscan.sim.parts import DEFAULT_RAISED_PIN, PcbPart, SpherePart, StepGauge

    check_choice(name, REPEAT_SCENES, "scene")
    pts, valid = pointmap.points_mm, pointmap.valid
    if name == "sphere":
        part = SpherePart()
        c, r = np.array(part.centre_mm), part.diameter_mm / 2
        p = pts[valid]
        p = p[np.abs(np.linalg.norm(p - c, axis=1) - r) < SPHERE_BAND_MM]
        fit = fit_sphere(p, trim_sigma=SPHERE_TRIM_SIGMA)
        result = InspectionResult(
            quantity="sphere_diameter",
            value=fit.diameter_mm,
            uncertainty=2 * fit.std["radius_mm"],
            unit="mm",
            fits=(fit,),
        )
        return {"sphere_diameter": result}, {"sphere_diameter": part.diameter_mm}
    if name == "step_gauge":
        gauge = StepGauge()
        x, y = pts[..., 0], pts[..., 1]
        w, half_y = gauge.land_width_mm, gauge.depth_mm / 2 - LAND_INSET_MM
        with np.errstate(invalid="ignore"):
            in_y = np.abs(y) < half_y
            lower = valid & in_y & (x > -w + LAND_INSET_MM) & (x < -LAND_INSET_MM)
            upper = valid & in_y & (x > LAND_INSET_MM) & (x < w - LAND_INSET_MM)
        return {"step_height": step_height(pts[lower], pts[upper])}, {"step_height": gauge.step_mm}
    pcb = PcbPart.with_raised_pin(DEFAULT_RAISED_PIN, 0.050)
    scan = ScanPoints(pts, valid, source="virtual scan")
    res = pin_coplanarity(scan, detect_pins(scan), tolerance_mm=PCB_TOLERANCE_MM)
    return {"coplanarity": res}, {"coplanarity": pcb.truth().coplanarity_mm}


def _virtual_scene(name: str) -> tuple[Any, str]:
    from lightscan.sim.parts import DEFAULT_RAISED_PIN, PcbPart, SpherePart, StepGauge

    if name == "sphere":
        part = SpherePart()
        return part.scene(), f"{part.diameter_mm:g} mm sphere"
    if name == "step_gauge":
        gauge = StepGauge()
        return gauge.scene(), f"{gauge.step_mm:.2f} mm step gauge"
    return PcbPart.with_raised_pin(DEFAULT_RAISED_PIN, 0.050).scene(), "PCB, 20 pins (one raised 0.050 mm)"


def repeat_virtual(
    scene: Literal["sphere", "step_gauge", "pcb"] = "sphere",
    n: int = 5,
    *,
    scale: float = 0.5,
    codec: str = "heterodyne",
    rng: np.random.Generator | int | None = 0,
    progress: Callable[[str, int, int], None] | None = None,
) -> RepeatabilityResult:
    """Scan a virtual test part ``n`` times with independent camera noise and measure each scan.

    The part sits on the bench rig (:func:`~lightscan.sim.parts.bench_rig_model`, 150 mm);
    each scan's camera noise is an independent stream spawned from ``rng``. What is
    measured on each part: see :func:`measure_virtual_part`; the references are the parts'
    exact truth, so the bias is the rig's and the method's trueness.

    Parameters
    ----------
    scene : {"sphere", "step_gauge", "pcb"}
    n : int
        Number of scans (>= 2).
    scale : float
        Resolution scale of the bench rig.
    codec : str
        Registered codec name (fringe codecs: 4 steps of 16 px).
    rng : Generator or int or None
    progress : callable, optional
        ``progress(stage, done, total)``.

    Returns
    -------
    RepeatabilityResult

    Raises
    ------
    InputError
        Unknown scene or codec, ``n`` < 2, bad scale.
    """
    from lightscan.sim.parts import bench_rig_model

    check_choice(scene, REPEAT_SCENES, "scene")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2:
        raise InputError(f"n: expected an integer >= 2 (repeated scans), got {n!r}")
    model = bench_rig_model(check_positive(scale, "scale"))
    the_scene, part = _virtual_scene(scene)
    streams = as_rng(rng).spawn(int(n))
    runs: list[dict[str, Any]] = []
    refs: dict[str, float] = {}
    report = progress or (lambda stage, done, total: None)
    report("scan and measure", 0, int(n))
    for k, stream in enumerate(streams):
        pm, _ = virtual_scan(the_scene, model=model, codec=codec, rng=stream)
        values, refs = measure_virtual_part(scene, pm)
        runs.append(values)
        report("scan and measure", k + 1, int(n))
    sources = tuple(f"virtual scan {k + 1} (noise stream {k + 1} of {n})" for k in range(int(n)))
    return repeatability(part, runs, references=refs, sources=sources)


def repeat_scans(
    scan_dirs: Sequence[str | os.PathLike[str]],
    inspection: Callable[[Any], Mapping[str, Any]],
    *,
    part: str,
    references: Mapping[str, float] | None = None,
    camera_index: int = 0,
    progress: Callable[[str, int, int], None] | None = None,
) -> RepeatabilityResult:
    """Measure several scan folders of one object with one inspection.

    Parameters
    ----------
    scan_dirs : sequence of path
        At least two scan folders.
    inspection : callable
        ``inspection(scan_points) -> {quantity: value or InspectionResult}``, applied to
        each folder's :func:`~lightscan.measure.roi.load_scan_points`.
    part : str
    references : mapping, optional
        Reference (calibrated / CMM) value per quantity.
    camera_index : int
    progress : callable, optional

    Raises
    ------
    InputError
        Fewer than 2 folders, or what the inspection raises.
    MissingFileError, FileFormatError
        A folder that is not a readable scan.
    """
    from lightscan.measure.roi import load_scan_points

    dirs = [Path(d) for d in scan_dirs]
    if len(dirs) < 2:
        raise InputError(f"scan_dirs: expected at least 2 scan folders, got {len(dirs)}")
    report = progress or (lambda stage, done, total: None)
    runs = []
    report("measure scans", 0, len(dirs))
    for k, d in enumerate(dirs):
        runs.append(dict(inspection(load_scan_points(d, camera_index=camera_index))))
        report("measure scans", k + 1, len(dirs))
    return repeatability(part, runs, references=references, sources=tuple(str(d) for d in dirs))
