"""Self-contained HTML measurement reports with embedded figures, and their JSON results.

A :class:`MeasurementReport` is built block by block -- headings, paragraphs, tables,
measurement tables (value, standard uncertainty, limits, PASS/FAIL in colour) and
figures -- and rendered as one HTML file that needs nothing else: the CSS is inline and
every figure is a PNG embedded as base64 (drawn with matplotlib's object API on the Agg
canvas: no display, no global state). Every text is HTML-escaped.

:func:`write_measurement_report` writes ``report.html`` and ``results.json`` into a
folder, atomically, refusing to overwrite either unless asked.

Figure helpers (each returns a matplotlib ``Figure`` to pass to
:meth:`MeasurementReport.figure`):

========================== ============================================================
function                   draws
========================== ============================================================
:func:`new_figure`         an empty figure with ``n`` axes side by side
:func:`residual_map_figure` a per-pixel map (e.g. residuals in mm) over the camera image
:func:`histogram_figure`   a histogram of values (e.g. residuals in mm)
:func:`deviation_figure`   points projected on a plane, coloured by their deviation,
                           with fitted elements (:class:`Overlay`) drawn over them
:func:`cloud_view_png`     a shaded rendered view of the points (PNG bytes), the
                           measured region highlighted
========================== ============================================================

Examples
--------
>>> import numpy as np, tempfile, pathlib
>>> report = MeasurementReport("Step height")
>>> report.heading("Results")
>>> report.measurements([MeasurementRow("step height", 2.0012, "mm", 0.0008, 1.99, 2.01, True)])
>>> report.figure(histogram_figure(np.random.default_rng(0).normal(0, 0.01, 500), title="residuals"), "Residuals")
>>> out = pathlib.Path(tempfile.mkdtemp()) / "report"
>>> path = write_measurement_report(out, report, {"step_height_mm": 2.0012})
>>> sorted(p.name for p in out.iterdir())
['report.html', 'results.json']
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
import os
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Protocol

import numpy as np

from lightscan._core.errors import InputError, OutputExistsError, ShapeError
from lightscan._core.files import atomic_write_text, ensure_new_dir
from lightscan.calibrate.report import ReportTable

__all__ = [
    "HTML_NAME",
    "JSON_NAME",
    "RESULTS_VERSION",
    "MeasurementReport",
    "MeasurementRow",
    "Overlay",
    "RecordLike",
    "ReportTable",
    "cloud_view_png",
    "deviation_figure",
    "figure_png",
    "format_value",
    "histogram_figure",
    "json_ready",
    "new_figure",
    "residual_map_figure",
    "write_measurement_report",
]

HTML_NAME = "report.html"
JSON_NAME = "results.json"
#: Version of the ``results.json`` layout (added as ``"version"`` when the results have none).
RESULTS_VERSION = 1
#: Figures are rendered at this resolution (dots per inch).
FIGURE_DPI = 100

_CSS = (
    "body{font-family:sans-serif;max-width:72em;margin:auto;padding:0 1em;color:#222}"
    "table{border-collapse:collapse;margin:0.5em 0}"
    "td,th{border:1px solid #aaa;padding:2px 8px;text-align:left}"
    "td.num{text-align:right;font-variant-numeric:tabular-nums}"
    "th{background:#eee}"
    "td.pass{background:#d4f4d4;color:#0a5a0a;font-weight:bold}"
    "td.fail{background:#f8d0d0;color:#8a0000;font-weight:bold}"
    "figure{margin:1em 0}img{max-width:100%}figcaption{color:#555;font-size:90%}"
)


class RecordLike(Protocol):
    """What a measurement table shows of one result (e.g. a results-store record)."""

    @property
    def quantity(self) -> str: ...
    @property
    def value(self) -> float: ...
    @property
    def unit(self) -> str: ...
    @property
    def uncertainty(self) -> float | None: ...
    @property
    def lower_limit(self) -> float | None: ...
    @property
    def upper_limit(self) -> float | None: ...
    @property
    def passed(self) -> bool | None: ...


@dataclass(frozen=True)
class MeasurementRow:
    """One row of a measurement table.

    Attributes
    ----------
    quantity : str
        What was measured (e.g. ``"step height"``).
    value : float
        The measured value, in ``unit``.
    unit : str
    uncertainty : float or None
        Standard uncertainty (k = 1), in ``unit``.
    lower_limit, upper_limit : float or None
        Tolerance limits, in ``unit``.
    passed : bool or None
        Verdict against the limits; ``None`` when there are none.
    """

    quantity: str
    value: float
    unit: str = "mm"
    uncertainty: float | None = None
    lower_limit: float | None = None
    upper_limit: float | None = None
    passed: bool | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.quantity, str) or not self.quantity:
            raise InputError(f"MeasurementRow.quantity: expected a non-empty str, got {self.quantity!r}")
        object.__setattr__(self, "value", float(self.value))
        for name in ("uncertainty", "lower_limit", "upper_limit"):
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, float(v))
        if self.uncertainty is not None and not self.uncertainty >= 0:
            raise InputError(f"MeasurementRow.uncertainty: expected a number >= 0 or None, got {self.uncertainty!r}")
        if self.passed is not None and not isinstance(self.passed, (bool, np.bool_)):
            raise InputError(f"MeasurementRow.passed: expected True, False or None, got {self.passed!r}")

    def to_dict(self) -> dict[str, Any]:
        return {
            "quantity": self.quantity,
            "value": self.value,
            "unit": self.unit,
            "uncertainty": self.uncertainty,
            "lower_limit": self.lower_limit,
            "upper_limit": self.upper_limit,
            "passed": None if self.passed is None else bool(self.passed),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> MeasurementRow:
        return cls(
            quantity=str(data["quantity"]),
            value=float(data["value"]),
            unit=str(data.get("unit", "mm")),
            uncertainty=data.get("uncertainty"),
            lower_limit=data.get("lower_limit"),
            upper_limit=data.get("upper_limit"),
            passed=data.get("passed"),
        )


@dataclass(frozen=True)
class Overlay:
    """A fitted element drawn over a projected cloud (coordinates in the projection plane, mm).

    Attributes
    ----------
    kind : {"circle", "polyline", "point"}
        ``circle``: ``xy_mm`` is its centre (1, 2) and ``radius_mm`` its radius;
        ``polyline``: ``xy_mm`` (K, 2) vertices (K >= 2); ``point``: ``xy_mm`` (1, 2).
    xy_mm : (K, 2) array
    radius_mm : float or None
    label : str
    """

    kind: Literal["circle", "polyline", "point"]
    xy_mm: np.ndarray
    radius_mm: float | None = None
    label: str = ""

    def __post_init__(self) -> None:
        if self.kind not in ("circle", "polyline", "point"):
            raise InputError(f"Overlay.kind: expected one of 'circle', 'polyline', 'point', got {self.kind!r}")
        xy = np.asarray(self.xy_mm, dtype=np.float64).reshape(-1, 2) if np.size(self.xy_mm) % 2 == 0 else None
        if xy is None or not np.all(np.isfinite(xy)):
            raise ShapeError(f"Overlay.xy_mm: expected finite (K, 2) coordinates, got shape {np.shape(self.xy_mm)}")
        if (self.kind == "polyline" and len(xy) < 2) or (self.kind != "polyline" and len(xy) != 1):
            want = "(K >= 2, 2)" if self.kind == "polyline" else "(1, 2)"
            raise ShapeError(f"Overlay.xy_mm: expected {want} for a {self.kind}, got {xy.shape}")
        if self.kind == "circle" and (self.radius_mm is None or not float(self.radius_mm) > 0):
            raise InputError(f"Overlay.radius_mm: expected a radius > 0 for a circle, got {self.radius_mm!r}")
        object.__setattr__(self, "xy_mm", xy)


# -- formatting ----------------------------------------------------------------------------------------------------------
def format_value(value: float | None, uncertainty: float | None = None) -> str:
    """A number with as many decimals as its uncertainty's two significant digits need (else 6 significant digits).

    ``format_value(2.001234, 0.00083)`` is ``"2.00123"``; ``None`` or NaN gives ``"-"``.
    """
    if value is None or not math.isfinite(float(value)):
        return "-"
    v = float(value)
    if uncertainty is not None and math.isfinite(float(uncertainty)) and float(uncertainty) > 0:
        decimals = max(0, min(8, 1 - math.floor(math.log10(float(uncertainty)))))
        return f"{v:.{decimals}f}"
    return f"{v:.6g}"


def _limit_text(lower: float | None, upper: float | None) -> str:
    if lower is None and upper is None:
        return ""
    if lower is None:
        return f"≤ {upper:.6g}"
    if upper is None:
        return f"≥ {lower:.6g}"
    return f"[{lower:.6g}, {upper:.6g}]"


def _verdict(passed: bool | None) -> str:
    return "" if passed is None else ("PASS" if passed else "FAIL")


def _cell_text(x: Any) -> str:
    if isinstance(x, (float, np.floating)):
        return format_value(float(x))
    if isinstance(x, (bool, np.bool_)):
        return "yes" if x else "no"
    return str(x)


def json_ready(value: Any) -> Any:
    """``value`` made JSON-safe: NumPy scalars and arrays to Python, non-finite floats to ``None``, paths to str."""
    if isinstance(value, Mapping):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_ready(value.tolist())
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(float(value)) else None
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    if value is None or isinstance(value, str):
        return value
    raise InputError(f"results_json: expected JSON-compatible values, got a {type(value).__name__}")


# -- figures -------------------------------------------------------------------------------------------------------------
def new_figure(n: int = 1, *, width_in: float = 6.0, height_in: float = 4.5) -> tuple[Any, list[Any]]:
    """A matplotlib ``Figure`` on the Agg canvas with ``n`` axes side by side (inches per axes).

    Returns
    -------
    (Figure, list of Axes)
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise InputError(f"n: expected an integer >= 1, got {n!r}")
    fig = Figure(figsize=(width_in * int(n), height_in), layout="constrained")
    FigureCanvasAgg(fig)
    return fig, [fig.add_subplot(1, int(n), i + 1) for i in range(int(n))]


def figure_png(fig: Any, *, dpi: int = FIGURE_DPI) -> bytes:
    """The figure rendered as PNG bytes."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def _symmetric_limit(values: np.ndarray) -> float:
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return 1.0
    lim = float(np.percentile(np.abs(finite), 99.5))
    return lim if lim > 0 else max(float(np.abs(finite).max()), 1e-6)


def residual_map_figure(
    values: np.ndarray,
    *,
    image: np.ndarray | None = None,
    title: str = "residuals",
    unit: str = "mm",
    symmetric: bool = True,
) -> Any:
    """A per-pixel map (NaN where there is no value) over the camera image.

    Parameters
    ----------
    values : (H, W) array
        E.g. each pixel's signed residual to a fitted surface (``unit``); NaN = not used.
    image : (H, W) or (H, W, 3) array, optional
        The camera image drawn in grey underneath (its own range).
    title : str
    unit : str
        Unit of ``values`` for the colour bar.
    symmetric : bool
        A diverging colour map centred on 0 (99.5th percentile of ``|values|``) -- for
        signed residuals; else a sequential one over the values' range.

    Raises
    ------
    ShapeError
        ``values`` is not 2-D, or ``image`` has another size.
    """
    v = np.asarray(values, dtype=np.float64)
    if v.ndim != 2:
        raise ShapeError(f"values: expected an (H, W) map, got shape {v.shape}")
    fig, (ax,) = new_figure(1, width_in=7.0, height_in=5.0)
    if image is not None:
        img = np.asarray(image, dtype=np.float64)
        if img.shape[:2] != v.shape or img.ndim not in (2, 3):
            raise ShapeError(f"image: expected shape {v.shape} or {(*v.shape, 3)}, got {img.shape}")
        grey = img.mean(axis=2) if img.ndim == 3 else img
        ax.imshow(grey, cmap="gray", interpolation="nearest")
    masked = np.ma.masked_invalid(v)
    if symmetric:
        lim = _symmetric_limit(v)
        im = ax.imshow(masked, cmap="coolwarm", vmin=-lim, vmax=lim, interpolation="nearest")
    else:
        im = ax.imshow(masked, cmap="viridis", interpolation="nearest")
    fig.colorbar(im, ax=ax, label=unit, shrink=0.85)
    ax.set_title(title)
    ax.set_xlabel("u (px)")
    ax.set_ylabel("v (px)")
    return fig


def histogram_figure(
    values: np.ndarray, *, title: str = "residuals", xlabel: str = "residual (mm)", bins: int | str = "auto"
) -> Any:
    """A histogram of the finite ``values`` with their RMS and range in the title."""
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    v = v[np.isfinite(v)]
    fig, (ax,) = new_figure(1, width_in=6.0, height_in=4.0)
    if v.size:
        ax.hist(v, bins=bins, color="tab:blue", alpha=0.8)
        rms = float(np.sqrt(np.mean(v**2)))
        ax.set_title(f"{title}: n = {v.size}, RMS {rms:.4g}, range {float(v.max() - v.min()):.4g}")
    else:
        ax.set_title(f"{title}: no values")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("count")
    return fig


def deviation_figure(
    points_mm: np.ndarray,
    deviations: np.ndarray | None = None,
    *,
    overlays: Sequence[Overlay] = (),
    axes: tuple[int, int] = (0, 1),
    title: str = "deviation",
    unit: str = "mm",
    max_points: int = 50_000,
    rng: np.random.Generator | int | None = 0,
) -> Any:
    """Points projected on two coordinate axes, coloured by their deviation, with fitted elements over them.

    Parameters
    ----------
    points_mm : (N, 3) array
    deviations : (N,) array, optional
        Signed deviation of each point (``unit``); without it the points are drawn in grey.
    overlays : sequence of Overlay
        Fitted elements in the same two coordinates (mm).
    axes : (int, int)
        The coordinates to project on (0 = x, 1 = y, 2 = z); a y axis points down, as in
        the camera image (a scan's points are in camera 0's frame).
    max_points : int
        At most this many points are drawn (a random subset, ``rng``).

    Raises
    ------
    ShapeError
        ``points_mm`` is not (N, 3) or ``deviations`` not (N,).
    """
    from matplotlib.patches import Circle

    from lightscan._core.validation import as_rng

    p = np.asarray(points_mm, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ShapeError(f"points_mm: expected shape (N, 3), got {p.shape}")
    if len(axes) != 2 or any(a not in (0, 1, 2) for a in axes) or axes[0] == axes[1]:
        raise InputError(f"axes: expected two different coordinates of 0, 1, 2, got {axes!r}")
    d = None if deviations is None else np.asarray(deviations, dtype=np.float64).reshape(-1)
    if d is not None and d.shape != (p.shape[0],):
        raise ShapeError(f"deviations: expected shape ({p.shape[0]},), got {d.shape}")
    keep = np.arange(p.shape[0])
    if p.shape[0] > max_points:
        keep = np.sort(as_rng(rng).choice(p.shape[0], max_points, replace=False))
    fig, (ax,) = new_figure(1, width_in=7.0, height_in=5.5)
    names = "xyz"
    a, b = axes
    if d is None:
        ax.scatter(p[keep, a], p[keep, b], s=2, c="0.5", linewidths=0)
    else:
        lim = _symmetric_limit(d)
        sc = ax.scatter(p[keep, a], p[keep, b], s=2, c=d[keep], cmap="coolwarm", vmin=-lim, vmax=lim, linewidths=0)
        fig.colorbar(sc, ax=ax, label=f"deviation ({unit})", shrink=0.85)
    for ov in overlays:
        if not isinstance(ov, Overlay):
            raise InputError(f"overlays: expected Overlay items, got {type(ov).__name__}")
        if ov.kind == "circle":
            assert ov.radius_mm is not None
            ax.add_patch(Circle(tuple(ov.xy_mm[0]), ov.radius_mm, fill=False, color="k", lw=1.2))
        elif ov.kind == "polyline":
            ax.plot(ov.xy_mm[:, 0], ov.xy_mm[:, 1], color="k", lw=1.2)
        else:
            ax.plot(ov.xy_mm[0, 0], ov.xy_mm[0, 1], marker="+", color="k", ms=10, mew=1.5)
        if ov.label:
            ax.annotate(ov.label, tuple(ov.xy_mm[0]), fontsize=7, xytext=(3, 3), textcoords="offset points")
    ax.set_aspect("equal", adjustable="datalim")
    if b == 1:
        ax.invert_yaxis()  # y down, as the camera (whose frame a scan's points are in) sees them
    ax.set_xlabel(f"{names[a]} (mm)")
    ax.set_ylabel(f"{names[b]} (mm)")
    ax.set_title(title)
    return fig


#: Colours (RGB) of a rendered view: the points around the region, and the region measured.
VIEW_CONTEXT_RGB = (200, 200, 200)
VIEW_REGION_RGB = (240, 130, 30)
#: Share of each picture side the renderer fills (a 6 % margin each side), and the size of a
#: point's square as a multiple of the mean point spacing on the picture.
VIEW_FILL = 0.88
VIEW_SQUARE_FACTOR = 1.5


def cloud_view_png(
    points_mm: np.ndarray,
    *,
    highlight: np.ndarray | None = None,
    normals: np.ndarray | None = None,
    max_points: int = 200_000,
    width: int = 800,
    height: int = 600,
    rng: np.random.Generator | int | None = 0,
) -> bytes:
    """A shaded rendered view of points (:func:`lightscan.cloud.render.render_cloud`) as PNG bytes.

    The view looks along the z axis (a scan's camera 0), with a scale bar. Highlighted
    points are drawn in orange, the others in light grey.

    Parameters
    ----------
    points_mm : (N, 3) array
        The points (mm), N >= 1.
    highlight : (N,) bool, optional
        The points of the measured region.
    normals : (N, 3) array, optional
        Their normals (e.g. from the point map); estimated from neighbours when absent.
    max_points : int
        At most this many points are drawn (a random subset, ``rng``).
    width, height : int
        Picture size (px).
    rng : Generator or int or None
        Chooses the subset.

    Returns
    -------
    bytes
        The PNG file, for :meth:`MeasurementReport.figure`.

    Raises
    ------
    ShapeError
        ``points_mm`` not (N, 3), or ``highlight`` / ``normals`` not matching it.
    InputError
        No point, or ``max_points`` < 1.
    """
    import cv2

    from lightscan._core.validation import as_rng
    from lightscan.cloud.io import PointCloudData
    from lightscan.cloud.render import render_cloud

    p = np.asarray(points_mm, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ShapeError(f"points_mm: expected shape (N, 3), got {p.shape}")
    if p.shape[0] == 0:
        raise InputError("points_mm: expected at least one point, got none")
    if isinstance(max_points, bool) or not isinstance(max_points, (int, np.integer)) or max_points < 1:
        raise InputError(f"max_points: expected an integer >= 1, got {max_points!r}")
    mark = np.zeros(p.shape[0], bool) if highlight is None else np.asarray(highlight, dtype=bool)
    if mark.shape != (p.shape[0],):
        raise ShapeError(f"highlight: expected shape ({p.shape[0]},), got {mark.shape}")
    n = None if normals is None else np.asarray(normals, dtype=np.float64)
    if n is not None and n.shape != p.shape:
        raise ShapeError(f"normals: expected shape {p.shape}, got {n.shape}")
    if p.shape[0] > max_points:
        keep = np.sort(as_rng(rng).choice(p.shape[0], max_points, replace=False))
        p, mark = p[keep], mark[keep]
        n = None if n is None else n[keep]
    colours = np.where(mark[:, None], VIEW_REGION_RGB, VIEW_CONTEXT_RGB).astype(np.uint8)
    # squares a little larger than the mean spacing: a decoder's quantised columns leave no gaps
    spacing_px = np.sqrt(width * height * VIEW_FILL**2 / p.shape[0])
    point_px = int(np.clip(np.ceil(VIEW_SQUARE_FACTOR * spacing_px), 1, 9))
    image = render_cloud(PointCloudData(p, colours, n), mode="colour", width=width, height=height, point_px=point_px)
    ok, data = cv2.imencode(".png", np.ascontiguousarray(image[:, :, ::-1]))
    if not ok:  # pragma: no cover - OpenCV encodes any uint8 RGB array
        raise InputError("points_mm: the rendered view could not be encoded as PNG")
    return data.tobytes()


# -- the document --------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Block:
    kind: Literal["h", "p", "table", "measurements", "figure"]
    content: Any
    level: int = 2


class MeasurementReport:
    """An HTML report built block by block (headings, paragraphs, tables, measurement tables, figures).

    Parameters
    ----------
    title : str
        The page title and first heading.

    Examples
    --------
    >>> r = MeasurementReport("Flatness")
    >>> r.paragraph("Plane artefact, 1 view.")
    >>> r.table(ReportTable("Settings", ("setting", "value"), (("codec", "heterodyne"),)))
    >>> "<h3>Settings</h3>" in r.html()
    True
    """

    def __init__(self, title: str) -> None:
        if not isinstance(title, str) or not title.strip():
            raise InputError(f"title: expected a non-empty str, got {title!r}")
        self.title = title
        self._blocks: list[_Block] = []

    @property
    def n_blocks(self) -> int:
        """How many blocks the report holds (the title not counted)."""
        return len(self._blocks)

    def heading(self, text: str, level: int = 2) -> None:
        """A heading of ``level`` 2..4 (level 1 is the title)."""
        if level not in (2, 3, 4):
            raise InputError(f"level: expected 2, 3 or 4, got {level!r}")
        self._blocks.append(_Block("h", str(text), level))

    def paragraph(self, text: str) -> None:
        """A paragraph of plain text (escaped)."""
        self._blocks.append(_Block("p", str(text)))

    def table(self, table: ReportTable) -> None:
        """A table under its own heading; cells ``"PASS"`` / ``"FAIL"`` are coloured, floats get 6 digits."""
        if not isinstance(table, ReportTable):
            raise InputError(f"table: expected a ReportTable, got {type(table).__name__}")
        self._blocks.append(_Block("table", table))

    def measurements(self, records: Sequence[RecordLike], title: str | None = None) -> None:
        """A table of results: quantity, value, standard uncertainty, unit, limits, PASS/FAIL in colour.

        ``records`` are :class:`MeasurementRow` or anything with the same fields (e.g. the
        results store's records).
        """
        rows = [
            MeasurementRow(r.quantity, r.value, r.unit, r.uncertainty, r.lower_limit, r.upper_limit, r.passed)
            for r in records
        ]
        self._blocks.append(_Block("measurements", (title, rows)))

    def figure(self, fig: Any, caption: str = "") -> None:
        """A figure: a matplotlib ``Figure`` (rendered now) or PNG bytes, embedded in the page."""
        if isinstance(fig, (bytes, bytearray)):
            png = bytes(fig)
            if not png.startswith(b"\x89PNG"):
                raise InputError("fig: expected PNG bytes (they start with the PNG signature)")
        elif hasattr(fig, "savefig"):
            png = figure_png(fig)
        else:
            raise InputError(f"fig: expected a matplotlib Figure or PNG bytes, got {type(fig).__name__}")
        self._blocks.append(_Block("figure", (png, str(caption))))

    # rendering
    def html(self) -> str:
        """The whole page as one self-contained HTML string."""
        e = html.escape
        out = [
            "<!DOCTYPE html>",
            '<html lang="en"><head><meta charset="utf-8">',
            f"<title>{e(self.title)}</title>",
            f"<style>{_CSS}</style></head><body>",
            f"<h1>{e(self.title)}</h1>",
        ]
        for block in self._blocks:
            if block.kind == "h":
                out.append(f"<h{block.level}>{e(block.content)}</h{block.level}>")
            elif block.kind == "p":
                out.append(f"<p>{e(block.content)}</p>")
            elif block.kind == "table":
                t: ReportTable = block.content
                out.append(f"<h3>{e(t.title)}</h3>" if t.title else "")
                out.append(_html_table(t.header, [[_cell_text(c) for c in row] for row in t.rows]))
            elif block.kind == "measurements":
                title, rows = block.content
                if title:
                    out.append(f"<h3>{e(title)}</h3>")
                out.append(_html_table(*_measurement_cells(rows)))
            else:
                png, caption = block.content
                data = base64.b64encode(png).decode("ascii")
                out.append(
                    f'<figure><img src="data:image/png;base64,{data}" alt="{e(caption)}">'
                    f"<figcaption>{e(caption)}</figcaption></figure>"
                )
        out.append("</body></html>")
        return "\n".join(s for s in out if s) + "\n"


def _measurement_cells(rows: Sequence[MeasurementRow]) -> tuple[tuple[str, ...], list[list[str]]]:
    header = ("quantity", "value", "uncertainty (k=1)", "unit", "limits", "result")
    cells = [
        [
            r.quantity,
            format_value(r.value, r.uncertainty),
            "-" if r.uncertainty is None else f"{r.uncertainty:.2g}",
            r.unit,
            _limit_text(r.lower_limit, r.upper_limit),
            _verdict(r.passed),
        ]
        for r in rows
    ]
    return header, cells


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _html_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    e = html.escape
    out = ["<table><tr>" + "".join(f"<th>{e(str(h))}</th>" for h in header) + "</tr>"]
    for row in rows:
        cells = []
        for c in row:
            text = str(c)
            cls = {"PASS": ' class="pass"', "FAIL": ' class="fail"'}.get(
                text, ' class="num"' if _is_number(text) else ""
            )
            cells.append(f"<td{cls}>{e(text)}</td>")
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


# -- files ---------------------------------------------------------------------------------------------------------------
def write_measurement_report(
    folder: str | os.PathLike[str],
    report: MeasurementReport,
    results_json: Mapping[str, Any],
    *,
    overwrite: bool = False,
) -> Path:
    """Write ``report.html`` and ``results.json`` into ``folder`` (created if needed).

    Both files are rendered first and then each is written atomically; a folder this
    call created is removed again if writing fails, so no half-written report is left.

    Parameters
    ----------
    folder : path-like
    report : MeasurementReport
    results_json : mapping
        The machine-readable results (JSON-compatible; NumPy values are converted and
        non-finite numbers become ``null``). A ``"version"`` field is added when absent.
    overwrite : bool
        Replace existing ``report.html`` / ``results.json`` (other files are kept).

    Returns
    -------
    Path
        The ``report.html`` written.

    Raises
    ------
    InputError
        ``report`` is not a MeasurementReport, or ``results_json`` holds a value JSON cannot store.
    OutputExistsError
        One of the files exists (or ``folder`` is a file) and ``overwrite`` is false.
    """
    if not isinstance(report, MeasurementReport):
        raise InputError(f"report: expected a MeasurementReport, got {type(report).__name__}")
    if not isinstance(results_json, Mapping):
        raise InputError(f"results_json: expected a mapping, got {type(results_json).__name__}")
    results = json_ready(results_json)
    results.setdefault("version", RESULTS_VERSION)
    text_json = json.dumps(results, indent=2, allow_nan=False) + "\n"
    text_html = report.html()
    root = Path(folder)
    created = not root.exists()
    if not created:
        if not root.is_dir():
            raise OutputExistsError(f"folder: {str(root)!r} exists and is a file, not a folder")
        for name in (HTML_NAME, JSON_NAME):
            if (root / name).exists() and not overwrite:
                raise OutputExistsError(
                    f"folder: {str(root / name)!r} already exists; pass overwrite=True to replace the report"
                )
    ensure_new_dir(root, overwrite=True)
    try:
        atomic_write_text(root / JSON_NAME, text_json, overwrite=overwrite)
        atomic_write_text(root / HTML_NAME, text_html, overwrite=overwrite)
    except BaseException:
        if created:
            shutil.rmtree(root, ignore_errors=True)
        raise
    return root / HTML_NAME
