"""``lightscan measure``: fits, step heights, flatness, volume, pin coplanarity, distances and repeatability of scans."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer
from rich.table import Table

from lightscan._core.errors import InputError, OutputExistsError
from lightscan.cli._common import LightscanError, console, fail, progress

__all__ = ["register"]

measure_app = typer.Typer(
    help="Measure scans: fit planes, spheres, cylinders, circles and lines; step height, flatness, volume, "
    "pin coplanarity, distances; repeatability of repeated scans. Prints values with standard uncertainties, "
    "writes an HTML/JSON report with --out and records every run in the results database.",
    no_args_is_help=True,
)

ROI_HELP = (
    "Region of interest: pixels:u0,v0,u1,v1 | box:x0,y0,z0,x1,y1,z1 (mm) | polygon:u0,v0,u1,v1,... | mask:PNG | "
    "distance:FIT.json:MAX; join parts with & (all must hold). Default: every valid point."
)


class Method(StrEnum):
    lsq = "lsq"
    ransac = "ransac"


class FeatureKind(StrEnum):
    plane = "plane"
    sphere = "sphere"
    cylinder = "cylinder"
    circle = "circle"
    line = "line"
    point = "point"


class RepeatScene(StrEnum):
    sphere = "sphere"
    step_gauge = "step_gauge"
    pcb = "pcb"


class RepeatInspection(StrEnum):
    sphere = "sphere"
    step = "step"
    plane = "plane"
    flatness = "flatness"
    cylinder = "cylinder"
    circle = "circle"


class VolumeMethod(StrEnum):
    footprint = "footprint"
    grid = "grid"


ScanArg = Annotated[Path, typer.Argument(help="Scan folder (from 'lightscan scan' or 'lightscan reconstruct').")]
RoiOpt = Annotated[str | None, typer.Option("--roi", help=ROI_HELP)]
MethodOpt = Annotated[Method, typer.Option(help="Fit: lsq (least squares) or ransac (robust to outliers).")]
ThresholdOpt = Annotated[
    float | None, typer.Option("--threshold", help="RANSAC inlier distance in mm (default: from the points' noise).")
]
OutOpt = Annotated[Path | None, typer.Option("--out", help="Folder to write report.html and results.json into.")]
DbOpt = Annotated[
    str | None,
    typer.Option(
        "--db",
        help="Results database URL (default: $LIGHTSCAN_RESULTS_URL, else lightscan-results.sqlite in the current "
        "folder).",
    ),
]
NoDbOpt = Annotated[bool, typer.Option("--no-db", help="Do not record the run in the results database.")]
OverwriteOpt = Annotated[bool, typer.Option(help="Replace a report already in --out.")]
CameraOpt = Annotated[int, typer.Option("--camera", min=0, help="Camera of the scan whose points are measured.")]

#: Points each fit needs at least.
MIN_POINTS = {"plane": 3, "sphere": 4, "cylinder": 5, "circle": 4, "line": 2}


# =========================================================================== the common run
@dataclass
class Outcome:
    """What a sub-command measured: the records (table, report, store) and what the report shows besides."""

    title: str
    records: list[Any]
    details: list[tuple[str, str]] = field(default_factory=list)
    results: dict[str, Any] = field(default_factory=dict)
    figures: Callable[[], list[tuple[Any, str]]] = field(default=lambda: [])
    extra_tables: list[Any] = field(default_factory=list)
    terminal_tables: list[Any] = field(default_factory=list)


@dataclass(frozen=True)
class Output:
    """Where a run goes: the report folder, the results database."""

    out: Path | None
    db: str | None
    no_db: bool
    overwrite: bool


def _check_output(o: Output) -> None:
    from lightscan.measure.report import HTML_NAME, JSON_NAME

    if o.db is not None and o.no_db:
        raise typer.BadParameter("give either --db URL or --no-db, not both", param_hint="--db")
    if o.out is None or o.overwrite:
        return
    if o.out.exists() and not o.out.is_dir():
        raise OutputExistsError(f"--out: {str(o.out)!r} exists and is a file, not a folder")
    for name in (HTML_NAME, JSON_NAME):
        if (o.out / name).exists():
            raise OutputExistsError(f"--out: {str(o.out / name)!r} already exists; pass --overwrite to replace it")


def _open_store(o: Output) -> Any:
    if o.no_db:
        return None
    from lightscan.measure.store import ResultsStore

    return ResultsStore(o.db)


def _scan_info(scan_dir: Path) -> dict[str, Any]:
    """Rig, calibration and codec of a scan folder, from its manifest."""
    from lightscan.scan.folder import ScanFolder

    manifest = ScanFolder.open(scan_dir).read_manifest()
    calib = scan_dir / "rig.json"
    return {
        "rig": manifest.rig_source or "unknown",
        "calibration": str(calib) if calib.is_file() else None,
        "codec": str(manifest.codec.get("name")) if manifest.codec.get("name") else None,
    }


def _camera_image(scan_dir: Path, camera: int) -> np.ndarray | None:
    """The mean of the camera's frames (an evenly lit picture), or None when the captures cannot be read."""
    from lightscan.scan.folder import ScanFolder

    try:
        stack = ScanFolder.open(scan_dir).read_captures(camera)
    except LightscanError:
        return None
    return np.asarray(stack, dtype=np.float64).mean(axis=0)


def _run(
    inspection: str,
    scan_dir: Path | None,
    camera: int,
    output: Output,
    compute: Callable[[Any], Outcome],
    *,
    info: dict[str, Any] | None = None,
) -> None:
    """Check the outputs, load the scan, measure, print, write the report, record the run; errors: one line, exit 1."""
    store = None
    try:
        _check_output(output)
        scan = None
        if scan_dir is not None:
            from lightscan.measure.roi import load_scan_points

            scan = load_scan_points(scan_dir, camera_index=camera)
            info = _scan_info(scan_dir)
        store = _open_store(output)  # before the work: a bad URL fails at once
        with progress() as report:
            report("measure", 0, 1)
            outcome = compute(scan)
            report("measure", 1, 1)
        _print(outcome)
        if output.out is not None:
            path = _write_report(outcome, inspection, scan_dir, output)
            console.print(f"report: {path}")
        if store is not None:
            run_id = _record(store, inspection, scan_dir, info or {}, outcome)
            console.print(f"recorded as run {run_id} in {store.url}")
    except LightscanError as exc:
        fail(exc)
    finally:
        if store is not None:
            store.close()


def _fmt_value(value: float, u: float | None) -> str:
    from lightscan.measure.report import format_value

    return format_value(value, u)


def _print(outcome: Outcome) -> None:
    """The records as a table (a record's feature shown where it differs from the first one's), then the details."""
    common = outcome.records[0].feature if outcome.records else None
    title = outcome.title + (f" [{common}]" if common else "")
    table = Table(title=title, title_justify="left")
    for col in ("quantity", "value", "u (k=1)", "unit", "limits", "result"):
        table.add_column(col, justify="right" if col in ("value", "u (k=1)") else "left", overflow="fold")
    for r in outcome.records:
        limits = ""
        if r.lower_limit is not None or r.upper_limit is not None:
            lo = "-inf" if r.lower_limit is None else f"{r.lower_limit:g}"
            hi = "inf" if r.upper_limit is None else f"{r.upper_limit:g}"
            limits = f"[{lo}, {hi}]"
        verdict = {True: "[green]PASS[/]", False: "[bold red]FAIL[/]", None: ""}[r.passed]
        name = r.quantity if r.feature in (None, common) else f"{r.quantity} ({r.feature})"
        table.add_row(
            name,
            _fmt_value(r.value, r.uncertainty),
            "-" if r.uncertainty is None else f"{r.uncertainty:.2g}",
            r.unit,
            limits,
            verdict,
        )
    console.print(table)
    for t in outcome.terminal_tables:
        console.print(t)
    for key, value in outcome.details:
        console.print(f"{key}: {value}", highlight=False)


def _write_report(outcome: Outcome, inspection: str, scan_dir: Path | None, output: Output) -> Path:
    from lightscan.measure.report import MeasurementReport, ReportTable, write_measurement_report

    assert output.out is not None
    report = MeasurementReport(outcome.title)
    report.paragraph(f"Scan: {scan_dir}." if scan_dir is not None else "Virtual scans on the bench rig.")
    report.heading("Results")
    report.measurements(outcome.records)
    if outcome.details:
        report.table(ReportTable("Details", ("item", "value"), tuple(outcome.details)))
    for t in outcome.extra_tables:
        report.table(t)
    figures = outcome.figures()
    if figures:
        report.heading("Figures")
        for fig, caption in figures:
            report.figure(fig, caption)
    results = {
        "inspection": inspection,
        "scan": None if scan_dir is None else str(scan_dir),
        "records": [r.to_dict() for r in outcome.records],
        **outcome.results,
    }
    return write_measurement_report(output.out, report, results, overwrite=output.overwrite)


def _record(store: Any, inspection: str, scan_dir: Path | None, info: dict[str, Any], outcome: Outcome) -> int:
    from lightscan.measure.store import MeasurementRun

    run = MeasurementRun(
        inspection=inspection,
        scan=None if scan_dir is None else str(scan_dir),
        rig=str(info.get("rig") or "unknown"),
        calibration=info.get("calibration"),
        codec=info.get("codec"),
        records=tuple(outcome.records),
    )
    return int(store.add(run))


# =========================================================================== selecting points
def _roi(text: str | None, option: str) -> Any:
    if text is None:
        return None
    from lightscan.measure.roi import roi_from_string

    try:
        return roi_from_string(text)
    except InputError as exc:
        text_exc = str(exc)
        raise InputError(f"{option}: {text_exc.removeprefix('roi: ')}") from None


def _select(scan: Any, text: str | None, option: str, need: int, what: str) -> tuple[np.ndarray, np.ndarray]:
    """The points (N, 3) and pixel mask of an ROI option, with at least ``need`` points."""
    mask = scan.mask(_roi(text, option))
    n = int(mask.sum())
    if n < need:
        where = f"{text!r}" if text else "the scan"
        raise InputError(f"{option}: {where} selects {n} valid points; a {what} needs at least {need}")
    return scan.points_mm[mask], mask


def _residual_figures(
    scan_dir: Path | None,
    camera: int,
    mask: np.ndarray,
    pts: np.ndarray,
    res: np.ndarray,
    overlays: list[Any],
    what: str,
) -> list[tuple[Any, str]]:
    from lightscan.measure.report import deviation_figure, histogram_figure, residual_map_figure

    rmap = np.full(mask.shape, np.nan)
    rmap[mask] = res
    image = None if scan_dir is None else _camera_image(scan_dir, camera)
    if image is not None and image.shape[:2] != mask.shape:
        image = None
    return [
        (residual_map_figure(rmap, image=image, title=f"{what}: residuals (mm)"), f"Residuals of the {what} per pixel"),
        (histogram_figure(res, title=f"{what} residuals"), f"Histogram of the {what} residuals"),
        (
            deviation_figure(pts, res, overlays=overlays, title=f"{what}: deviation, fitted element in black"),
            f"Points seen from the camera (x, y), coloured by their deviation from the {what}",
        ),
        _view_figure(scan_dir, camera, mask, pts),
    ]


def _view_figure(scan_dir: Path | None, camera: int, mask: np.ndarray, pts: np.ndarray) -> tuple[bytes, str]:
    """A rendered view of the scan with the measured points in orange (of the points alone without a scan)."""
    from lightscan.geometry.pointmap import PointMap
    from lightscan.measure.report import cloud_view_png
    from lightscan.scan.picture import pointmap_normals

    scan = None
    if scan_dir is not None:
        from lightscan.measure.roi import load_scan_points

        try:
            scan = load_scan_points(scan_dir, camera_index=camera)
        except LightscanError:
            scan = None
    if scan is None or scan.valid.shape != mask.shape:
        return cloud_view_png(pts, highlight=np.ones(len(pts), bool)), "Rendered view of the measured points"
    pmap = PointMap(np.where(scan.valid[..., None], scan.points_mm, np.nan), scan.valid, scan.frame)
    png = cloud_view_png(pmap.points(), highlight=mask[scan.valid], normals=pointmap_normals(pmap, span_px=3))
    return png, "Rendered view of the scan, the measured points in orange"


def _vec(v: np.ndarray, digits: int = 4) -> str:
    return "(" + ", ".join(f"{x:.{digits}f}" for x in np.asarray(v)) + ")"


def _fit_details(fit: Any) -> list[tuple[str, str]]:
    rows = [
        ("points / inliers", f"{fit.n_points} / {fit.n_inliers}"),
        ("fit", f"{fit.method}" + ("" if fit.threshold_mm is None else f", threshold {fit.threshold_mm:.4g} mm")),
        ("residual RMS (mm)", f"{fit.rms_mm:.5f}"),
    ]
    std = fit.std
    for name, value in fit.parameters.items():
        rows.append((name, f"{value:.6f} ± {std[name]:.2g}"))
    return rows


def _form_range(fit: Any) -> float:
    """Range of the inliers' signed residuals; for a 3-D line (unsigned distances) the largest distance."""
    r = fit.residuals_mm[fit.inliers]
    if fit.kind == "line" and np.asarray(fit.point_mm).shape == (3,):
        return float(r.max())
    return float(r.max() - r.min())


def _record_of(quantity: str, value: float, unit: str = "mm", u: float | None = None, **kw: Any) -> Any:
    from lightscan.measure.store import MeasurementRecord

    return MeasurementRecord(quantity, value, unit, u, **kw)


# =========================================================================== fits
def _fit(
    kind: str,
    pts: np.ndarray,
    sigma: np.ndarray | None,
    method: Method,
    threshold: float | None,
    viewpoint: np.ndarray | None = None,
) -> Any:
    """The fit of ``kind``; surface fits project an along-ray sigma onto the normals from the camera's ``viewpoint``."""
    from lightscan.measure import fit as fits

    kw: dict[str, Any] = {"sigma_mm": sigma, "method": method.value, "threshold_mm": threshold}
    if kind == "plane":
        return fits.fit_plane(pts, viewpoint_mm=viewpoint if sigma is not None else None, **kw)
    if kind == "sphere":
        return fits.fit_sphere(pts, viewpoint_mm=viewpoint if sigma is not None else None, **kw)
    if kind == "cylinder":
        return fits.fit_cylinder(pts, viewpoint_mm=viewpoint if sigma is not None else None, **kw)
    if kind == "circle":
        return fits.fit_circle(pts, **kw)
    return fits.fit_line(pts, **kw)


def _sigma_of(scan: Any, mask: np.ndarray) -> np.ndarray | None:
    """Per-point sigma of the selection when every selected point has a finite one, else None."""
    if scan.sigma_mm is None:
        return None
    s = np.asarray(scan.sigma_mm, dtype=np.float64)[mask]
    return s if s.size and np.all(np.isfinite(s) & (s > 0)) else None


def _overlays(kind: str, fit: Any, pts: np.ndarray) -> list[Any]:
    from lightscan.measure.report import Overlay

    if kind == "sphere":
        return [Overlay("circle", fit.centre_mm[:2], fit.radius_mm, "sphere")]
    if kind == "circle":
        return [Overlay("circle", fit.centre_mm[:2], fit.radius_mm, "circle")]
    if kind in ("cylinder", "line"):
        p0, d = (fit.axis_point_mm, fit.axis_direction) if kind == "cylinder" else (fit.point_mm, fit.direction)
        t = (pts - p0) @ d
        ends = np.array([p0 + t.min() * d, p0 + t.max() * d])
        if np.linalg.norm(ends[1, :2] - ends[0, :2]) < 1e-9:
            return [Overlay("point", ends[0, :2], label=kind)]
        return [Overlay("polyline", ends[:, :2], label="axis" if kind == "cylinder" else "line")]
    return [Overlay("point", fit.point_mm[:2], label="centroid")]


def _fit_outcome(kind: str, scan_dir: Path, camera: int, roi: str | None, method: Method, threshold: float | None):
    def compute(scan: Any) -> Outcome:
        pts, mask = _select(scan, roi, "--roi", MIN_POINTS[kind], f"{kind} fit")
        fit = _fit(kind, pts, _sigma_of(scan, mask), method, threshold, scan.viewpoint_mm)
        std = fit.std
        feature = roi or "all points"
        form = _form_range(fit)
        records = []
        if kind == "plane":
            records.append(_record_of("plane_offset", fit.offset_mm, "mm", std["offset_mm"], feature=feature))
            tilt = math.acos(min(1.0, abs(float(fit.normal[2]))))
            records.append(_record_of("plane_tilt", tilt, "rad", feature=feature))
        elif kind in ("sphere", "cylinder", "circle"):
            records.append(_record_of(f"{kind}_diameter", fit.diameter_mm, "mm", 2 * std["radius_mm"], feature=feature))
        records.append(_record_of(f"{kind}_form", form, "mm", feature=feature))
        records.append(_record_of(f"{kind}_rms", fit.rms_mm, "mm", feature=feature))
        res = fit.residuals_mm
        return Outcome(
            title=f"{kind} fit of {scan_dir}",
            records=records,
            details=_fit_details(fit),
            results={"fit": fit.to_dict()},
            figures=lambda: _residual_figures(scan_dir, camera, mask, pts, res, _overlays(kind, fit, pts), kind),
        )

    return compute


def _fit_command(kind: str) -> Callable[..., None]:
    def command(
        scan_dir: ScanArg,
        roi: RoiOpt = None,
        method: MethodOpt = Method.lsq,
        threshold: ThresholdOpt = None,
        out: OutOpt = None,
        db: DbOpt = None,
        no_db: NoDbOpt = False,
        overwrite: OverwriteOpt = False,
        camera: CameraOpt = 0,
    ) -> None:
        output = Output(out, db, no_db, overwrite)
        _run(kind, scan_dir, camera, output, _fit_outcome(kind, scan_dir, camera, roi, method, threshold))

    command.__name__ = kind
    command.__doc__ = {
        "plane": "Fit a plane: offset, tilt, form (range of residuals) and RMS, with the fit's uncertainties.",
        "sphere": "Fit a sphere: diameter with its uncertainty, form (range of radial residuals), RMS, centre.",
        "cylinder": "Fit a cylinder: diameter, form, RMS, axis.",
        "circle": "Fit a circle to 3-D points (in their plane): diameter, form, RMS, centre and normal.",
        "line": "Fit a straight line to 3-D points (e.g. an edge): form (largest distance) and RMS, point, direction.",
    }[kind]
    return command


# =========================================================================== inspections
def step(
    scan_dir: ScanArg,
    base: Annotated[str, typer.Option("--base", help="ROI of the base (reference) surface. " + ROI_HELP)],
    top: Annotated[str, typer.Option("--top", help="ROI of the top surface, measured at its centroid.")],
    method: MethodOpt = Method.lsq,
    threshold: ThresholdOpt = None,
    lower_limit: Annotated[float | None, typer.Option(help="Lowest accepted step height (mm).")] = None,
    upper_limit: Annotated[float | None, typer.Option(help="Highest accepted step height (mm).")] = None,
    out: OutOpt = None,
    db: DbOpt = None,
    no_db: NoDbOpt = False,
    overwrite: OverwriteOpt = False,
    camera: CameraOpt = 0,
) -> None:
    """Step height: distance from the base plane to the top surface's centroid (positive: top nearer the camera)."""

    def compute(scan: Any) -> Outcome:
        from lightscan.measure.inspect import step_height

        pb, mb = _select(scan, base, "--base", 3, "plane fit")
        pt, mt = _select(scan, top, "--top", 3, "plane fit")
        r = step_height(pb, pt, method=method.value, threshold_mm=threshold)  # type: ignore[arg-type]
        records = r.records(lower_limit=lower_limit, upper_limit=upper_limit, feature=f"{top} above {base}")
        both = mb | mt
        pts = scan.points_mm[both]
        height = r.base.distance(pts)
        return Outcome(
            title=f"step height of {scan_dir}",
            records=records,
            details=[
                ("measured at (mm)", _vec(r.at_mm)),
                ("base points / RMS (mm)", f"{r.base.n_inliers} / {r.base.rms_mm:.5f}"),
                ("top points / RMS (mm)", f"{r.top.n_inliers} / {r.top.rms_mm:.5f}"),
                ("angle between the planes (mrad)", f"{r.angle_rad * 1e3:.3f}"),
            ],
            results={"step": r.to_dict()},
            figures=lambda: _height_figures(scan_dir, camera, both, pts, height, "height above the base plane"),
        )

    _run("step", scan_dir, camera, Output(out, db, no_db, overwrite), compute)


def _height_figures(
    scan_dir: Path | None, camera: int, mask: np.ndarray, pts: np.ndarray, h: np.ndarray, what: str
) -> list[tuple[Any, str]]:
    from lightscan.measure.report import deviation_figure, residual_map_figure

    hmap = np.full(mask.shape, np.nan)
    hmap[mask] = h
    image = None if scan_dir is None else _camera_image(scan_dir, camera)
    if image is not None and image.shape[:2] != mask.shape:
        image = None
    return [
        (residual_map_figure(hmap, image=image, title=f"{what} (mm)", symmetric=False), f"The {what} per pixel"),
        (deviation_figure(pts, h, title=what), f"Points seen from the camera (x, y), coloured by the {what}"),
        _view_figure(scan_dir, camera, mask, pts),
    ]


def flatness_cmd(
    scan_dir: ScanArg,
    roi: RoiOpt = None,
    exclude: Annotated[
        float, typer.Option(min=0.0, max=0.49, help="Fraction of points of largest residual discarded (VDI: 0.003).")
    ] = 0.003,
    upper_limit: Annotated[float | None, typer.Option(help="Largest accepted flatness (mm).")] = None,
    out: OutOpt = None,
    db: DbOpt = None,
    no_db: NoDbOpt = False,
    overwrite: OverwriteOpt = False,
    camera: CameraOpt = 0,
) -> None:
    """Flatness: range of the residuals to the least-squares plane, after the outlier exclusion; with n points."""

    def compute(scan: Any) -> Outcome:
        from lightscan.measure.inspect import flatness

        pts, mask = _select(scan, roi, "--roi", 3, "flatness")
        r = flatness(pts, exclude_fraction=exclude)
        records = r.records(upper_limit=upper_limit, feature=roi or "all points")
        return Outcome(
            title=f"flatness of {scan_dir}",
            records=records,
            details=[
                ("points / excluded", f"{r.n_points} / {r.n_excluded}"),
                ("RMS (mm)", f"{r.rms_mm:.5f}"),
                ("note", "the range of residuals grows with the number of points (an extreme-value statistic)"),
            ],
            results={"flatness": r.to_dict()},
            figures=lambda: _residual_figures(scan_dir, camera, mask, pts, r.residuals_mm, [], "plane"),
        )

    _run("flatness", scan_dir, camera, Output(out, db, no_db, overwrite), compute)


def volume(
    scan_dir: ScanArg,
    roi: RoiOpt = None,
    reference: Annotated[
        str, typer.Option("--reference", help="ROI of the reference plane's points (e.g. the table around the part).")
    ] = "",
    how: Annotated[
        VolumeMethod,
        typer.Option("--integrate", help="footprint: each pixel's footprint on the plane; grid: a gridded height map."),
    ] = VolumeMethod.footprint,
    method: MethodOpt = Method.lsq,
    out: OutOpt = None,
    db: DbOpt = None,
    no_db: NoDbOpt = False,
    overwrite: OverwriteOpt = False,
    camera: CameraOpt = 0,
) -> None:
    """Volume above a reference plane (mm^3), integrated over the pixels of --roi."""

    def compute(scan: Any) -> Outcome:
        from lightscan.measure.inspect import volume_above

        if not reference:
            raise InputError("--reference: expected the ROI of the reference plane's points, got none")
        ref_pts, _ = _select(scan, reference, "--reference", 3, "plane fit")
        plane = _fit("plane", ref_pts, None, method, None)
        _, mask = _select(scan, roi, "--roi", 3, "volume")
        r = volume_above(scan, plane, region=mask, method=how.value)  # type: ignore[arg-type]
        records = r.records(feature=roi or "all points")
        pts = scan.points_mm[mask]
        return Outcome(
            title=f"volume of {scan_dir}",
            records=records,
            details=[
                ("integration", r.method),
                ("above / below the plane (mm^3)", f"{r.above_mm3:.4f} / {r.below_mm3:.4f}"),
                ("area covered (mm^2)", f"{r.area_mm2:.3f}"),
                ("reference plane points / RMS (mm)", f"{plane.n_inliers} / {plane.rms_mm:.5f}"),
            ],
            results={"volume": r.to_dict()},
            figures=lambda: _height_figures(scan_dir, camera, mask, pts, plane.distance(pts), "height above the plane"),
        )

    _run("volume", scan_dir, camera, Output(out, db, no_db, overwrite), compute)


def coplanarity(
    scan_dir: ScanArg,
    tolerance: Annotated[float, typer.Option(help="A pin deviating more than this from the common plane fails (mm).")],
    roi: RoiOpt = None,
    pin: Annotated[
        list[str] | None, typer.Option("--pin", help="ROI of one pin top (repeat per pin); default: detect the pins.")
    ] = None,
    min_height: Annotated[float, typer.Option(help="Detection: least height of a pin top above the board (mm).")] = 0.3,
    max_pin_size: Annotated[float, typer.Option(help="Detection: larger than a pin top's diagonal (mm).")] = 4.0,
    method: MethodOpt = Method.lsq,
    upper_limit: Annotated[float | None, typer.Option(help="Largest accepted coplanarity (mm).")] = None,
    out: OutOpt = None,
    db: DbOpt = None,
    no_db: NoDbOpt = False,
    overwrite: OverwriteOpt = False,
    camera: CameraOpt = 0,
) -> None:
    """Pin coplanarity: plane per pin top, common plane through their centres, max - min of the deviations."""

    def compute(scan: Any) -> Outcome:
        from lightscan.measure.inspect import detect_pins, pin_coplanarity
        from lightscan.measure.roi import ScanPoints

        area = scan
        if roi is not None:
            mask = scan.mask(_roi(roi, "--roi"))
            area = ScanPoints(scan.points_mm, mask, scan.sigma_mm, scan.frame, scan.source)
        if pin:
            pins: Any = [area.mask(_roi(p, f"--pin {p!r}")) for p in pin]
        else:
            pins = detect_pins(area, min_height_mm=min_height, max_pin_size_mm=max_pin_size)
        r = pin_coplanarity(area, pins, tolerance_mm=tolerance, method=method.value)  # type: ignore[arg-type]
        records = r.records(upper_limit=upper_limit, feature=f"{len(r.pins)} pins")
        from lightscan.measure.report import ReportTable

        pin_rows = tuple(
            (
                p.index,
                _vec(p.centre_mm, 3),
                f"{p.deviation_mm:+.4f}",
                f"{p.uncertainty_mm:.2g}",
                p.n_points,
                "FAIL" if p.flagged else "PASS",
            )
            for p in r.pins
        )
        header = ("pin", "centre (mm)", "deviation (mm)", "uncertainty (mm)", "points", "result")
        pin_table = ReportTable("Pins", header, pin_rows)
        flagged = ", ".join(str(i) for i in r.flagged) or "none"
        return Outcome(
            title=f"pin coplanarity of {scan_dir}",
            records=records,
            details=[
                ("pins", f"{len(r.pins)} ({'given' if pin else 'detected'})"),
                ("flagged pins (|deviation| > tolerance)", flagged),
                ("common plane", f"{r.common.method}, normal {_vec(r.common.normal)}"),
            ],
            results={"coplanarity": r.to_dict()},
            figures=lambda: _pin_figures(r, area.valid.shape),
            extra_tables=[pin_table],
        )

    _run("coplanarity", scan_dir, camera, Output(out, db, no_db, overwrite), compute)


def _pin_figures(r: Any, shape: tuple[int, int]) -> list[tuple[Any, str]]:
    from lightscan.measure.report import new_figure, residual_map_figure

    fig, (ax,) = new_figure(1)
    dev = r.deviations_mm
    colours = ["tab:red" if p.flagged else "tab:blue" for p in r.pins]
    ax.bar(np.arange(len(dev)), dev * 1e3, color=colours)
    for s in (-1, 1):
        ax.axhline(s * r.tolerance_mm * 1e3, color="k", lw=0.8, ls="--")
    ax.set_xlabel("pin")
    ax.set_ylabel("deviation from the common plane (um)")
    ax.set_title(f"coplanarity {r.value * 1e3:.1f} um, tolerance ±{r.tolerance_mm * 1e3:.0f} um")
    ax.set_xticks(np.arange(len(dev)))
    dmap = np.full(shape, np.nan)
    for p in r.pins:
        if p.pixel_mask is not None:
            dmap[p.pixel_mask] = p.deviation_mm
    return [
        (fig, "Deviation of each pin top from the common plane (flagged pins in red)"),
        (residual_map_figure(dmap, title="pin deviations (mm)"), "The pins' pixels coloured by their deviation"),
    ]


def _feature(scan: Any, kind: FeatureKind, roi: str | None, point: str | None, option: str, method: Method) -> Any:
    if kind is FeatureKind.point:
        if point is None:
            raise InputError(f"--point-{option}: expected x,y,z in mm for a point feature, got none")
        try:
            xyz = np.array([float(x) for x in point.split(",")])
        except ValueError:
            xyz = np.zeros(0)
        if xyz.shape != (3,):
            raise InputError(f"--point-{option}: expected x,y,z in mm, got {point!r}")
        return xyz
    pts, mask = _select(scan, roi, f"--roi-{option}", MIN_POINTS[kind.value], f"{kind.value} fit")
    return _fit(kind.value, pts, _sigma_of(scan, mask), method, None, scan.viewpoint_mm)


def distance(
    scan_dir: ScanArg,
    a: Annotated[FeatureKind, typer.Option("--a", help="First feature: plane, sphere (centre), cylinder (axis), ...")],
    b: Annotated[FeatureKind, typer.Option("--b", help="Second feature.")],
    roi_a: Annotated[str | None, typer.Option("--roi-a", help="ROI of the first feature's points.")] = None,
    roi_b: Annotated[str | None, typer.Option("--roi-b", help="ROI of the second feature's points.")] = None,
    point_a: Annotated[str | None, typer.Option("--point-a", help="x,y,z (mm) when --a point.")] = None,
    point_b: Annotated[str | None, typer.Option("--point-b", help="x,y,z (mm) when --b point.")] = None,
    method: MethodOpt = Method.lsq,
    lower_limit: Annotated[float | None, typer.Option(help="Lowest accepted distance (mm).")] = None,
    upper_limit: Annotated[float | None, typer.Option(help="Highest accepted distance (mm).")] = None,
    out: OutOpt = None,
    db: DbOpt = None,
    no_db: NoDbOpt = False,
    overwrite: OverwriteOpt = False,
    camera: CameraOpt = 0,
) -> None:
    """Distance between two features (and their angle when both have a direction)."""

    def compute(scan: Any) -> Outcome:
        from lightscan.measure import inspect

        fa = _feature(scan, a, roi_a, point_a, "a", method)
        fb = _feature(scan, b, roi_b, point_b, "b", method)
        r = inspect.distance(fa, fb)
        feature = f"{a.value} {roi_a or point_a or ''} to {b.value} {roi_b or point_b or ''}".strip()
        records = r.records(lower_limit=lower_limit, upper_limit=upper_limit, feature=feature)
        details = [("kinds", f"{r.kinds[0]} to {r.kinds[1]}")]
        if r.signed_mm is not None:
            details.append(("signed distance (mm)", f"{r.signed_mm:+.5f}"))
        directional = (FeatureKind.plane, FeatureKind.line, FeatureKind.cylinder, FeatureKind.circle)
        if a in directional and b in directional:
            ang = inspect.angle(fa, fb)
            records.extend(ang.records(feature=feature))
            details.append(("angle (deg)", f"{math.degrees(ang.value):.4f}"))
        return Outcome(
            title=f"distance in {scan_dir}", records=records, details=details, results={"distance": r.to_dict()}
        )

    _run("distance", scan_dir, camera, Output(out, db, no_db, overwrite), compute)


# =========================================================================== repeatability
#: The quantity ``repeat --scans`` measures with each inspection.
_REPEAT_QUANTITY = {
    RepeatInspection.sphere: "sphere_diameter",
    RepeatInspection.step: "step_height",
    RepeatInspection.plane: "plane_offset",
    RepeatInspection.flatness: "flatness",
    RepeatInspection.cylinder: "cylinder_diameter",
    RepeatInspection.circle: "circle_diameter",
}


def _scan_inspection(
    kind: RepeatInspection, roi: str | None, base: str | None, top: str | None, method: Method
) -> Callable[[Any], dict[str, Any]]:
    """The measurement ``repeat --scans`` applies to each folder."""
    from lightscan.measure.inspect import InspectionResult, flatness, step_height

    def measure(scan: Any) -> dict[str, Any]:
        if kind is RepeatInspection.step:
            if not base or not top:
                raise InputError("--base, --top: expected both ROIs for --inspection step")
            pb, _ = _select(scan, base, "--base", 3, "plane fit")
            pt, _ = _select(scan, top, "--top", 3, "plane fit")
            return {"step_height": step_height(pb, pt, method=method.value)}  # type: ignore[arg-type]
        if kind is RepeatInspection.flatness:
            pts, _ = _select(scan, roi, "--roi", 3, "flatness")
            return {"flatness": flatness(pts, exclude_fraction=0.003)}
        name = kind.value
        pts, mask = _select(scan, roi, "--roi", MIN_POINTS[name], f"{name} fit")
        fit = _fit(name, pts, _sigma_of(scan, mask), method, None, scan.viewpoint_mm)
        if name == "plane":
            return {"plane_offset": InspectionResult(
                quantity="plane_offset", value=fit.offset_mm, uncertainty=fit.std["offset_mm"], unit="mm", fits=(fit,)
            )}  # fmt: skip
        return {f"{name}_diameter": InspectionResult(
            quantity=f"{name}_diameter", value=fit.diameter_mm, uncertainty=2 * fit.std["radius_mm"], unit="mm",
            fits=(fit,),
        )}  # fmt: skip

    return measure


def repeat(
    scene: Annotated[RepeatScene, typer.Option(help="Virtual part scanned --n times (without --scans).")] = (
        RepeatScene.sphere
    ),
    n: Annotated[int, typer.Option("--n", min=2, help="Number of virtual scans.")] = 5,
    rig_scale: Annotated[float, typer.Option("--rig-scale", min=0.05, help="Resolution scale of the bench rig.")] = 0.5,
    seed: Annotated[int, typer.Option(help="Seed of the virtual scans' noise streams.")] = 0,
    scans: Annotated[
        list[Path] | None, typer.Option("--scans", help="Scan folders of one object (repeat the option per folder).")
    ] = None,
    inspection: Annotated[
        RepeatInspection, typer.Option(help="What --scans measures on each folder.")
    ] = RepeatInspection.sphere,
    roi: RoiOpt = None,
    base: Annotated[str | None, typer.Option("--base", help="--inspection step: ROI of the base.")] = None,
    top: Annotated[str | None, typer.Option("--top", help="--inspection step: ROI of the top.")] = None,
    reference: Annotated[
        float | None, typer.Option(help="Reference (calibrated / CMM) value of the quantity, for the bias.")
    ] = None,
    part: Annotated[str, typer.Option(help="Name of the part in the table (with --scans).")] = "part",
    method: MethodOpt = Method.lsq,
    out: OutOpt = None,
    db: DbOpt = None,
    no_db: NoDbOpt = False,
    overwrite: OverwriteOpt = False,
    camera: CameraOpt = 0,
) -> None:
    """Repeatability: mean, range, RMS and the bias against a reference of repeated measurements of one part.

    Without --scans: --n virtual scans of a test part with independent camera noise, against
    its exact truth. With --scans: each folder measured by --inspection.
    """
    from lightscan.measure import repeatability as rep

    def compute(_: Any) -> Outcome:
        if scans:
            measure = _scan_inspection(inspection, roi, base, top, method)
            refs = None if reference is None else {_REPEAT_QUANTITY[inspection]: reference}
            result = rep.repeat_scans(scans, measure, part=part, references=refs, camera_index=camera)
        else:
            if reference is not None:
                raise InputError("--reference: only with --scans (a virtual part is judged against its truth)")
            result = rep.repeat_virtual(scene.value, n, scale=rig_scale, rng=seed)  # type: ignore[arg-type]
        table = result.table()
        details = [(f"measurement {k + 1}", s) for k, s in enumerate(result.sources)]
        return Outcome(
            title=f"repeatability of {result.part} ({result.n} measurements)",
            records=result.records(),
            details=details,
            results={"repeatability": result.to_dict()},
            extra_tables=[table],
            terminal_tables=[_transposed(table)],
            figures=lambda: [_repeat_figure(result)],
        )

    if scans and len(scans) < 2:
        fail(InputError(f"--scans: expected at least 2 scan folders, got {len(scans)}"))
    info = {"rig": "virtual bench rig", "calibration": None, "codec": "heterodyne"}
    if scans:
        try:
            info = _scan_info(scans[0])
        except LightscanError as exc:
            fail(exc)
    _run("repeatability", None, camera, Output(out, db, no_db, overwrite), compute, info=info)


def _transposed(t: Any) -> Table:
    """A report table with rows and columns swapped (one column per part and quantity): fits a terminal."""
    table = Table(title=t.title, title_justify="left")
    table.add_column("")
    for row in t.rows:
        table.add_column(f"{row[0]}\n{row[1]} ({row[2]})", justify="right")
    for i, name in enumerate(t.header[3:], start=3):
        table.add_row(name, *(str(row[i]) for row in t.rows))
    return table


def _repeat_figure(result: Any) -> tuple[Any, str]:
    from lightscan.measure.report import new_figure

    qs = result.quantities
    fig, axes = new_figure(len(qs), width_in=5.0, height_in=4.0)
    for ax, q in zip(axes, qs, strict=True):
        k = np.arange(1, q.n + 1)
        ax.plot(k, q.values, "o-", color="tab:blue", label="measured")
        ax.axhline(q.mean, color="tab:blue", lw=0.8, ls="--", label=f"mean {q.mean:.5f}")
        if q.reference is not None:
            ax.axhline(q.reference, color="k", lw=1.0, label=f"reference {q.reference:.5f}")
        ax.set_xticks(k)
        ax.set_xlabel("measurement")
        ax.set_ylabel(f"{q.quantity} ({q.unit})")
        ax.legend(fontsize=7)
    return fig, "Each measurement against the mean and the reference"


def register(app: typer.Typer) -> None:
    """Add ``measure`` and its sub-commands to ``app``."""
    for kind in ("plane", "sphere", "cylinder", "circle", "line"):
        measure_app.command(name=kind)(_fit_command(kind))
    measure_app.command(name="step")(step)
    measure_app.command(name="flatness")(flatness_cmd)
    measure_app.command(name="volume")(volume)
    measure_app.command(name="coplanarity")(coplanarity)
    measure_app.command(name="distance")(distance)
    measure_app.command(name="repeat")(repeat)
    app.add_typer(measure_app, name="measure")
