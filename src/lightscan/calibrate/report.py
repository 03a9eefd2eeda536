"""Human-readable calibration reports: Markdown or HTML with PNG plots.

:func:`write_calibration_report` writes into a folder:

- ``report.md`` (or ``report.html``): the estimated parameters with their standard
  deviations, the RMS errors, the pose between the devices, the error of every view,
  the views and sequences that were *not* used and why, and any extra figures given
  (e.g. the comparison with the virtual rig's true parameters);
- ``residuals.png``: the reprojection residuals of every device (px), all views;
- ``coverage.png``: where the board points of all views fall in each device's image
  (a calibration is only trustworthy where there were points);
- ``view_errors.png``: the RMS error of each view, per device;
- further plots written by the caller and listed in ``images``, e.g.
  ``uncertainty.png`` (:func:`plot_uncertainty_map`): the calibration uncertainty of a
  point on depth slices of the volume the boards filled.

Plots use matplotlib's object API with the Agg canvas (no display, no global state).
"""

from __future__ import annotations

import html
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from lightscan._core.errors import InputError
from lightscan._core.files import atomic_path, atomic_write_text, ensure_new_dir
from lightscan._core.validation import check_choice
from lightscan.calibrate.camera import CameraCalibration
from lightscan.calibrate.multi import MultiCameraCalibration
from lightscan.calibrate.projector import StereoCalibration
from lightscan.geometry.camera import CameraModel
from lightscan.geometry.pose import Pose

if TYPE_CHECKING:
    from lightscan.calibrate.trust import UncertaintyMap

__all__ = [
    "PLOT_NAMES",
    "REPORT_FORMATS",
    "UNCERTAINTY_PLOT",
    "DeviceSection",
    "ReportTable",
    "coverage_fraction",
    "plot_uncertainty_map",
    "report_sections",
    "write_calibration_report",
]

REPORT_FORMATS = ("markdown", "html")
PLOT_NAMES = ("residuals.png", "coverage.png", "view_errors.png")
#: File name of :func:`plot_uncertainty_map` in a calibration folder.
UNCERTAINTY_PLOT = "uncertainty.png"


@dataclass(frozen=True, eq=False)
class DeviceSection:
    """What the report shows of one device (a camera or the projector)."""

    name: str
    model: CameraModel
    rms_px: float
    view_names: tuple[str, ...]
    view_rms_px: tuple[float, ...]
    view_counts: tuple[int, ...]
    points: tuple[np.ndarray, ...]
    residuals_px: tuple[np.ndarray, ...]
    parameter_std: dict[str, float]
    lens: str


@dataclass(frozen=True)
class ReportTable:
    """A further table of the report, under its own heading (e.g. the errors of each device against a truth).

    Attributes
    ----------
    title : str
    header : tuple of str
    rows : tuple of tuple
        Cells; floats are printed with 6 significant digits.
    """

    title: str
    header: tuple[str, ...]
    rows: tuple[tuple[Any, ...], ...]

    def __post_init__(self) -> None:
        header = tuple(str(h) for h in self.header)
        rows = tuple(tuple(r) for r in self.rows)
        for k, r in enumerate(rows):
            if len(r) != len(header):
                raise InputError(
                    f"ReportTable.rows: expected {len(header)} cells per row (one per header), got {len(r)} in row {k}"
                )
        object.__setattr__(self, "header", header)
        object.__setattr__(self, "rows", rows)


def _sections_camera(cal: CameraCalibration) -> list[DeviceSection]:
    return [
        DeviceSection(
            "camera",
            cal.camera,
            cal.rms_px,
            cal.view_names,
            cal.view_rms_px,
            tuple(len(p) for p in cal.image_points),
            cal.image_points,
            cal.residuals_px,
            dict(cal.parameter_std),
            cal.lens_model.describe(),
        )
    ]


def _sections_stereo(cal: StereoCalibration) -> list[DeviceSection]:
    names = tuple(v.name for v in cal.views)
    std = cal.parameter_std
    return [
        DeviceSection(
            "camera",
            cal.camera,
            cal.camera_rms_px,
            names,
            tuple(v.camera_rms_px for v in cal.views),
            tuple(v.n_camera_points for v in cal.views),
            cal.camera_points,
            cal.camera_residuals_px,
            dict(std.get("camera", {})),
            cal.camera_lens.describe(),
        ),
        DeviceSection(
            "projector",
            cal.projector,
            cal.projector_rms_px,
            names,
            tuple(v.projector_rms_px for v in cal.views),
            tuple(v.n_projector_points for v in cal.views),
            cal.projector_points,
            cal.projector_residuals_px,
            dict(std.get("projector", {})),
            cal.projector_lens.describe(),
        ),
    ]


def _sections_multi(cal: MultiCameraCalibration) -> list[DeviceSection]:
    out = []
    for i, errs in enumerate(cal.camera_view_errors):
        out.append(
            DeviceSection(
                f"camera {i}",
                cal.rig.cameras[i],
                cal.camera_rms_px[i],
                tuple(e.name for e in errs),
                tuple(e.camera_rms_px for e in errs),
                tuple(e.n_camera_points for e in errs),
                cal.camera_points[i],
                cal.camera_residuals_px[i],
                dict(cal.camera_parameter_std[i]) if i < len(cal.camera_parameter_std) else {},
                "",
            )
        )
    prj_pts = tuple(p for ps in cal.projector_points for p in ps)
    prj_res = tuple(r for rs in cal.projector_residuals_px for r in rs)
    names = tuple(f"cam {i} / {e.name}" for i, errs in enumerate(cal.camera_view_errors) for e in errs)
    out.append(
        DeviceSection(
            "projector",
            cal.rig.projector,
            cal.projector_rms_px,
            names,
            tuple(e.projector_rms_px for errs in cal.camera_view_errors for e in errs),
            tuple(e.n_projector_points for errs in cal.camera_view_errors for e in errs),
            prj_pts,
            prj_res,
            dict(cal.projector_parameter_std),
            "",
        )
    )
    return out


def report_sections(result: Any) -> list[DeviceSection]:
    """The device sections of a calibration result (camera, stereo pair or multi-camera rig)."""
    if isinstance(result, CameraCalibration):
        return _sections_camera(result)
    if isinstance(result, StereoCalibration):
        return _sections_stereo(result)
    if isinstance(result, MultiCameraCalibration):
        return _sections_multi(result)
    raise InputError(
        "result: expected a CameraCalibration, StereoCalibration or MultiCameraCalibration, "
        f"got {type(result).__name__}"
    )


# -- plots --------------------------------------------------------------------------------------------------------------
def _figure(n: int, width_in: float = 5.0, height_in: float = 4.2) -> tuple[Any, list[Any]]:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in * n, height_in), layout="constrained")
    FigureCanvasAgg(fig)
    axes = [fig.add_subplot(1, n, i + 1) for i in range(n)]
    return fig, axes


def _save(fig: Any, path: Path, overwrite: bool) -> None:
    with atomic_path(path, overwrite=overwrite) as tmp:
        fig.savefig(tmp, dpi=100)


def _plot_residuals(sections: list[DeviceSection], path: Path, overwrite: bool) -> None:
    fig, axes = _figure(len(sections))
    for ax, s in zip(axes, sections, strict=True):
        for name, r in zip(s.view_names, s.residuals_px, strict=True):
            if len(r):
                ax.scatter(r[:, 0], r[:, 1], s=6, alpha=0.6, label=name)
        lim = max(1e-3, max((float(np.abs(r).max()) for r in s.residuals_px if len(r)), default=1.0)) * 1.1
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
        ax.set_aspect("equal")
        ax.axhline(0, color="0.6", lw=0.5)
        ax.axvline(0, color="0.6", lw=0.5)
        ax.set_title(f"{s.name}: residuals, RMS {s.rms_px:.3f} px")
        ax.set_xlabel("du (px)")
        ax.set_ylabel("dv (px)")
        if len(s.view_names) <= 12:
            ax.legend(fontsize=6, loc="upper right")
    _save(fig, path, overwrite)


def _plot_coverage(sections: list[DeviceSection], path: Path, overwrite: bool) -> None:
    fig, axes = _figure(len(sections))
    for ax, s in zip(axes, sections, strict=True):
        w, h = s.model.size.width, s.model.size.height
        for name, p in zip(s.view_names, s.points, strict=True):
            if len(p):
                ax.scatter(p[:, 0], p[:, 1], s=4, label=name)
        ax.add_patch(_rect(w, h))
        ax.set_xlim(-0.5, w - 0.5)
        ax.set_ylim(h - 0.5, -0.5)
        ax.set_aspect("equal")
        ax.set_title(f"{s.name}: board points of {len(s.view_names)} views")
        ax.set_xlabel("u (px)")
        ax.set_ylabel("v (px)")
    _save(fig, path, overwrite)


def _rect(w: int, h: int) -> Any:
    from matplotlib.patches import Rectangle

    return Rectangle((-0.5, -0.5), w, h, fill=False, color="k", lw=1)


def _plot_view_errors(sections: list[DeviceSection], path: Path, overwrite: bool) -> None:
    fig, axes = _figure(len(sections))
    for ax, s in zip(axes, sections, strict=True):
        x = np.arange(len(s.view_names))
        ax.bar(x, s.view_rms_px, color="tab:blue")
        ax.axhline(s.rms_px, color="tab:red", lw=1, label=f"overall {s.rms_px:.3f} px")
        ax.set_xticks(x, s.view_names, rotation=60, ha="right", fontsize=7)
        ax.set_ylabel("RMS reprojection error (px)")
        ax.set_title(f"{s.name}: error per view")
        ax.legend(fontsize=7)
    _save(fig, path, overwrite)


def plot_uncertainty_map(umap: UncertaintyMap, path: str | os.PathLike[str], overwrite: bool = False) -> Path:
    """Plot the point uncertainty of each depth slice of an :class:`~lightscan.calibrate.trust.UncertaintyMap` (µm).

    Raises
    ------
    OutputExistsError
        ``path`` exists and ``overwrite`` is false.
    """
    n = len(umap.depths_mm)
    fig, axes = _figure(n, 4.0, 3.6)
    vmax = float(np.nanmax(umap.point_std_um))
    vmin = float(np.nanmin(umap.point_std_um))
    extent = (umap.x_mm[0], umap.x_mm[-1], umap.y_mm[-1], umap.y_mm[0])
    im = None
    for ax, z, std in zip(axes, umap.depths_mm, umap.point_std_um, strict=True):
        im = ax.imshow(std, extent=extent, origin="upper", vmin=vmin, vmax=vmax, cmap="viridis")
        ax.set_title(f"z = {z:.0f} mm")
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
    if im is not None:
        fig.colorbar(im, ax=axes, label="point uncertainty, sqrt(trace Cov) (µm)")
    fig.suptitle(
        f"Calibration uncertainty; worst-case length {umap.worst_length_std_um:.1f} µm ({umap.worst_length_mm:.0f} mm)"
    )
    out = Path(path)
    _save(fig, out, overwrite)
    return out


def coverage_fraction(section: DeviceSection, grid: int = 8) -> float:
    """Fraction of a ``grid x grid`` partition of the image that holds at least one board point."""
    w, h = section.model.size.width, section.model.size.height
    hit = np.zeros((grid, grid), dtype=bool)
    for p in section.points:
        ok = np.all(np.isfinite(p), axis=1)
        gx = np.clip((p[ok, 0] + 0.5) / w * grid, 0, grid - 1).astype(int)
        gy = np.clip((p[ok, 1] + 0.5) / h * grid, 0, grid - 1).astype(int)
        hit[gy, gx] = True
    return float(hit.mean())


# -- document -----------------------------------------------------------------------------------------------------------
def _fmt(x: Any) -> str:
    if isinstance(x, float):
        return f"{x:.6g}"
    return str(x)


def _intrinsics_rows(s: DeviceSection) -> list[list[str]]:
    m = s.model
    k1, k2, p1, p2, k3 = m.distortion
    values = {"fx": m.fx, "fy": m.fy, "cx": m.cx, "cy": m.cy, "k1": k1, "k2": k2, "p1": p1, "p2": p2, "k3": k3}
    rows = []
    for name, value in values.items():
        std_key = "f" if name in ("fx", "fy") and "f" in s.parameter_std else name
        std = s.parameter_std.get(std_key)
        rows.append([name, f"{value:.6g}", "" if std is None else f"{std:.3g}"])
    return rows


def _pose_rows(pose: Pose) -> list[list[str]]:
    angle = float(np.degrees(np.linalg.norm(pose.rvec)))
    t = pose.translation_mm
    return [
        ["rotation vector (rad)", ", ".join(f"{x:.6f}" for x in pose.rvec)],
        ["rotation angle (deg)", f"{angle:.4f}"],
        ["translation (mm)", ", ".join(f"{x:.4f}" for x in t)],
        ["baseline (mm)", f"{np.linalg.norm(t):.4f}"],
    ]


def _blocks(
    result: Any,
    sections: list[DeviceSection],
    title: str,
    board_text: str | None,
    not_used: Mapping[str, str],
    extra: Mapping[str, Any] | None,
    tables: Sequence[ReportTable] = (),
) -> list[tuple[str, Any]]:
    b: list[tuple[str, Any]] = [("h1", title)]
    if board_text:
        b.append(("p", f"Board: {board_text}."))
    summary = [
        [s.name, f"{s.rms_px:.4f}", str(len(s.view_names)), f"{100 * coverage_fraction(s):.0f} %"] for s in sections
    ]
    b.append(("h2", "Summary"))
    b.append(("table", (["device", "RMS error (px)", "views used", "image coverage (8x8 cells)"], summary)))
    if isinstance(result, StereoCalibration):
        b.append(
            (
                "table",
                (
                    ["figure", "separate calibrations", "after joint refinement" if result.joint else "final"],
                    [
                        ["camera RMS (px)", f"{result.initial_camera_rms_px:.4f}", f"{result.camera_rms_px:.4f}"],
                        [
                            "projector RMS (px)",
                            f"{result.initial_projector_rms_px:.4f}",
                            f"{result.projector_rms_px:.4f}",
                        ],
                        ["stereo RMS (px)", f"{result.initial_stereo_rms_px:.4f}", f"{result.stereo_rms_px:.4f}"],
                    ],
                ),
            )
        )
    for s in sections:
        b.append(("h2", f"{s.name.capitalize()} intrinsics"))
        if s.lens:
            b.append(("p", f"Estimated: {s.lens}. Image size {s.model.size}."))
        b.append(("table", (["parameter", "value", "std"], _intrinsics_rows(s))))
    if isinstance(result, StereoCalibration):
        b.append(("h2", "Projector pose relative to the camera (proj_from_cam)"))
        b.append(("table", (["", "value"], _pose_rows(result.proj_from_cam))))
    if isinstance(result, MultiCameraCalibration):
        for i in range(len(result.rig.cameras)):
            b.append(("h2", f"Projector pose relative to camera {i} (proj_from_cam)"))
            b.append(("table", (["", "value"], _pose_rows(result.rig.proj_from_cam(i)))))
    b.append(("h2", "Errors per view"))
    for s in sections:
        rows = [[n, f"{r:.4f}", str(c)] for n, r, c in zip(s.view_names, s.view_rms_px, s.view_counts, strict=True)]
        b.append(("h3", s.name))
        b.append(("table", (["view", "RMS (px)", "points"], rows)))
    b.append(("h2", "Views not used"))
    if not_used:
        b.append(("table", (["view / sequence", "reason"], [[k, v] for k, v in not_used.items()])))
    else:
        b.append(("p", "Every view was used."))
    if extra:
        b.append(("h2", "Further figures"))
        b.append(("table", (["figure", "value"], [[k, _fmt(v)] for k, v in extra.items()])))
    for t in tables:
        b.append(("h2", t.title))
        b.append(("table", (list(t.header), [[_fmt(c) for c in row] for row in t.rows])))
    b.append(("h2", "Plots"))
    for name, caption in zip(
        PLOT_NAMES, ("Reprojection residuals", "Coverage of the image by the views", "Error per view"), strict=True
    ):
        b.append(("img", (name, caption)))
    return b


def _markdown(blocks: list[tuple[str, Any]]) -> str:
    out = []
    for kind, content in blocks:
        if kind in ("h1", "h2", "h3"):
            out.append("#" * int(kind[1]) + " " + content + "\n")
        elif kind == "p":
            out.append(content + "\n")
        elif kind == "table":
            head, rows = content
            out.append("| " + " | ".join(head) + " |")
            out.append("|" + "|".join(" --- " for _ in head) + "|")
            out.extend("| " + " | ".join(str(c).replace("|", "/") for c in row) + " |" for row in rows)
            out.append("")
        elif kind == "img":
            name, caption = content
            out.append(f"![{caption}]({name})\n")
    return "\n".join(out) + "\n"


def _html(blocks: list[tuple[str, Any]], title: str) -> str:
    e = html.escape
    out = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{e(title)}</title>",
        "<style>body{font-family:sans-serif;max-width:72em;margin:auto}"
        "table{border-collapse:collapse;margin:0.5em 0}td,th{border:1px solid #aaa;padding:2px 8px}"
        "img{max-width:100%}</style></head><body>",
    ]
    for kind, content in blocks:
        if kind in ("h1", "h2", "h3"):
            out.append(f"<{kind}>{e(content)}</{kind}>")
        elif kind == "p":
            out.append(f"<p>{e(content)}</p>")
        elif kind == "table":
            head, rows = content
            out.append("<table><tr>" + "".join(f"<th>{e(h)}</th>" for h in head) + "</tr>")
            out.extend("<tr>" + "".join(f"<td>{e(str(c))}</td>" for c in row) + "</tr>" for row in rows)
            out.append("</table>")
        elif kind == "img":
            name, caption = content
            out.append(
                f'<figure><img src="{e(name)}" alt="{e(caption)}"><figcaption>{e(caption)}</figcaption></figure>'
            )
    out.append("</body></html>")
    return "\n".join(out) + "\n"


def write_calibration_report(
    folder: str | os.PathLike[str],
    result: Any,
    *,
    title: str = "Calibration report",
    board_text: str | None = None,
    not_used: Mapping[str, str] | None = None,
    extra: Mapping[str, Any] | None = None,
    fmt: Literal["markdown", "html"] = "markdown",
    overwrite: bool = False,
    tables: Sequence[ReportTable] = (),
    images: Sequence[tuple[str, str]] = (),
) -> Path:
    """Write the report and its plots into ``folder`` (created if needed).

    Parameters
    ----------
    folder : path-like
    result : CameraCalibration, StereoCalibration or MultiCameraCalibration
    title : str
    board_text : str, optional
        One line describing the board.
    not_used : mapping of str to str, optional
        Views or sequences left out before calibrating (e.g. board not found), with the
        reason; merged with those the calibration itself rejected.
    extra : mapping, optional
        Further figures to list (name to value).
    tables : sequence of ReportTable
        Further tables, each under its own heading after the further figures.
    images : sequence of (file name, caption)
        Further plots already written into ``folder``, shown after the standard plots.
    fmt : {"markdown", "html"}
    overwrite : bool
        Replace existing report files.

    Returns
    -------
    Path
        The report file (``report.md`` or ``report.html``).

    Raises
    ------
    InputError
        Unknown result type or format.
    OutputExistsError
        A report file exists and ``overwrite`` is false.
    """
    check_choice(fmt, REPORT_FORMATS, "fmt")
    sections = report_sections(result)
    root = Path(folder)
    if not root.exists():
        ensure_new_dir(root)
    missing: dict[str, str] = dict(not_used or {})
    for k, v in getattr(result, "rejected", {}).items():
        missing.setdefault(k, v)
    for t in tables:
        if not isinstance(t, ReportTable):
            raise InputError(f"tables: expected ReportTable items, got {type(t).__name__}")
    blocks = _blocks(result, sections, title, board_text, missing, extra, tables)
    blocks.extend(("img", (str(name), str(caption))) for name, caption in images)
    _plot_residuals(sections, root / PLOT_NAMES[0], overwrite)
    _plot_coverage(sections, root / PLOT_NAMES[1], overwrite)
    _plot_view_errors(sections, root / PLOT_NAMES[2], overwrite)
    if fmt == "markdown":
        path = root / "report.md"
        atomic_write_text(path, _markdown(blocks), overwrite=overwrite)
    else:
        path = root / "report.html"
        atomic_write_text(path, _html(blocks, title), overwrite=overwrite)
    return path
