"""Every registered codec on the same virtual scenes: one comparison table, claims checked against it.

:func:`compare_codecs` scans each codec family of
:data:`~lightscan.patterns.registry.CODEC_FAMILIES` (parameters from :data:`FAMILY_SETTINGS`,
the family's defaults where absent) on the virtual rig and measures against the ground truth:

========================= ==================================================================
column                    meaning
========================= ==================================================================
frames                    frames per sequence (``codec.n_frames``)
one_shot                  one frame per sequence
category                  ``time`` (time multiplexing), ``spatial`` (spatial neighbourhood)
                          or ``direct`` (direct codification)
plane_rms_mm              RMS distance to the true surface, plane at the working distance
plane_flatness_mm         spread of the points about their best-fit plane (99th minus 1st
                          percentile of the signed distances)
plane_coverage            decoded fraction of the lit plane pixels
edge_rms_mm               RMS error within ``EDGE_BAND_PX`` of the depth edges of the step block
edge_outliers             fraction of those points more than ``OUTLIER_MM`` off the surface
edge_good_ratio           fraction of the edge band's lit pixels reconstructed within
                          ``OUTLIER_MM``, over the same fraction away from the edges (1: the
                          edges cost nothing; lower: points missing or wrong at the edges)
coloured_rms_mm/_coverage the colour-patch sphere scene
dark_rms_mm/_coverage     a plane of albedo ``DARK_ALBEDO``
noisy_rms_mm              the plane with read noise ``NOISY_READ_NOISE_DN``
gi_rms_mm/_coverage       a concave corner with two bounces of interreflection (grey cameras)
moving_rms_mm/_coverage   a sphere (r = 40 mm, back plane 60 mm behind) moving sideways (+x) at
                          ``speed_mm_per_frame``, passing the view's centre at the sequence's
                          middle frame ``(T - 1) // 2``, against the truth of that frame
moving_good               fraction of the sphere's lit pixels reconstructed within
                          ``OUTLIER_MM`` of that truth
break_speed_mm_per_frame  the slowest speed of the sweep at which ``moving_good`` falls below
                          ``BROKEN_GOOD_RATIO`` times its value at speed 0 (``inf``: not
                          within the sweep; needs speed 0 in the sweep)
========================= ==================================================================

Decodes skip the codecs' sequence checks (``check=False``): the table measures the decode
itself. Colour codecs are scanned with RGB cameras, the others with grey cameras.
:func:`evaluate_claims` checks the textbook claims about the three categories against a
table; :meth:`ComparisonTable.save` writes CSV, Markdown, JSON and a figure.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from lightscan._core.errors import InputError
from lightscan._core.files import atomic_path, atomic_write_text, ensure_new_dir
from lightscan._core.validation import as_rng, check_positive
from lightscan.geometry.grid_triangulate import triangulate_fast
from lightscan.geometry.rig_model import RigModel
from lightscan.patterns._base import Codec
from lightscan.patterns.registry import CODEC_FAMILIES
from lightscan.sim.colour import CameraColour
from lightscan.sim.default_rig import DEFAULT_WORKING_DISTANCE_MM, scaled_rig_model
from lightscan.sim.global_light import GlobalLight, GlobalLightRenderer, concave_corner_scene
from lightscan.sim.motion import SceneMotion
from lightscan.sim.renderer import GroundTruth, Renderer, RenderSettings
from lightscan.sim.scene import Plane, Scene, make_scene

__all__ = [
    "CATEGORIES",
    "COMPARISON_FORMAT_VERSION",
    "ClaimVerdict",
    "CodecResult",
    "ComparisonTable",
    "FAMILY_SETTINGS",
    "FamilySetting",
    "SCENARIOS",
    "compare_codecs",
    "evaluate_claims",
    "claims_markdown",
    "family_setting",
    "plot_comparison",
]

COMPARISON_FORMAT_VERSION = 1
Category = Literal["time", "spatial", "direct"]
#: The three families of coded light: time multiplexing, spatial neighbourhood, direct codification.
CATEGORIES: tuple[str, ...] = ("time", "spatial", "direct")
#: Scenes of one comparison, in order (the moving sphere also runs the speed sweep).
SCENARIOS: tuple[str, ...] = ("plane", "steps", "coloured", "dark", "noisy", "gi", "moving")

#: A depth edge: neighbouring pixels whose true depths differ by more than this (mm); the
#: step block's smallest step is 5 mm, the depth change between neighbours on its faces < 1 mm.
EDGE_JUMP_MM = 2.0
#: Half-width of the band around depth edges, in pixels of the quarter-scale rig (0.8 mm at 500 mm);
#: scaled with the rig so the band keeps its width in mm.
EDGE_BAND_PX = 2.0
#: A point is an outlier when it lies this far from the true surface (mm): more than 10x the
#: plane RMS of the time-multiplexed codes on the quarter-scale rig.
OUTLIER_MM = 2.0
#: Albedo of the dark plane (the bright plane has 0.9).
DARK_ALBEDO = 0.1
#: Read noise of the noisy plane (DN; the default camera has 0.5 DN).
NOISY_READ_NOISE_DN = 6.0
#: Speed of the moving sphere in the table (mm per frame: 30 mm/s at 60 frames/s).
DEFAULT_SPEED_MM_PER_FRAME = 0.5
#: Speeds of the motion sweep (mm per frame).
DEFAULT_SPEEDS_MM_PER_FRAME: tuple[float, ...] = (0.0, 0.25, 0.5, 1.0, 2.0, 4.0)
#: A codec is broken on the moving sphere when its fraction of good points (within ``OUTLIER_MM``)
#: falls below this fraction of what it reconstructs of the sphere standing still.
BROKEN_GOOD_RATIO = 0.5


@dataclass(frozen=True)
class FamilySetting:
    """How the comparison runs one codec family: its category and parameters.

    Parameters
    ----------
    category : {"time", "spatial", "direct"}
    params : dict
        Keyword parameters for ``codec_from_name`` besides the projector size.
    prepare : callable ``(rig_model, rig_scale) -> dict``, optional
        Further keyword parameters that depend on the rig (e.g. a reference capture).
    """

    category: str
    params: Mapping[str, Any] = field(default_factory=dict)
    prepare: Callable[[RigModel, float], dict[str, Any]] | None = None

    def __post_init__(self) -> None:
        if self.category not in CATEGORIES:
            raise InputError(f"FamilySetting.category: expected one of {CATEGORIES}, got {self.category!r}")
        object.__setattr__(self, "params", dict(self.params))


#: Distance of the speckle codec's reference plane (mm): behind the working distance, so that no
#: test surface coincides with it (the scenes span about 460..560 mm).
SPECKLE_REFERENCE_MM = 530.0
#: The speckle search range (camera px) on the quarter-scale rig, scaled with the rig: the scenes'
#: disparities against the reference plane are about -10..+27 px there (f b (1/z - 1/Z0)).
SPECKLE_DISPARITY_PX = 32


def _speckle_reference(model: RigModel, scale: float) -> dict[str, Any]:
    """A reference-plane capture of the speckle pattern on the virtual rig (grey camera, fixed noise seed)."""
    from lightscan.geometry.light_plane import Plane as GeometryPlane
    from lightscan.patterns.speckle import SpeckleReference

    span = max(4, round(SPECKLE_DISPARITY_PX * scale / 0.25))
    codec = CODEC_FAMILIES["speckle"].build(model.projector.size)
    plane = Plane(np.array([0.0, 0.0, SPECKLE_REFERENCE_MM]), np.array([0.0, 0.0, -1.0]), albedo=0.9)
    image = Renderer(Scene((plane,)), model, 0, _settings(False)).render(codec.generate()[0], 12345)
    reference = SpeckleReference.from_plane(image, model, GeometryPlane((0.0, 0.0, 1.0), SPECKLE_REFERENCE_MM))
    return {"reference": reference, "min_disparity_px": -span, "max_disparity_px": span}


_TIME = FamilySetting("time")
#: The one table of per-family settings; a family missing here runs with its default parameters,
#: one-shot families as ``spatial`` and the others as ``time`` (see :func:`family_setting`).
FAMILY_SETTINGS: dict[str, FamilySetting] = {
    **{
        name: _TIME
        for name in (
            "gray",
            "binary",
            "phase",
            "phase_cue",
            "heterodyne",
            "gray_phase",
            "xor02",
            "xor04",
            "maxminsw",
            "ensemble",
            "nary",
            "stripe_boundary",
            "slstudio_2p1",
            "slstudio_fast_ratio",
            "slstudio_micro",
            "slstudio_modulated",
            "line_sweep",
        )
    },
    # SLStudio's own descattering layout decodes to a sheared coordinate; the fixed-carrier one measures
    "slstudio_descatter": FamilySetting("time", params={"layout": "static_carrier"}),
    "ramp": FamilySetting("direct"),
    "rainbow": FamilySetting("direct"),
    "debruijn": FamilySetting("spatial"),
    "marray": FamilySetting("spatial"),
    "speckle": FamilySetting("spatial", prepare=_speckle_reference),
}


def family_setting(name: str, codec: Codec | None = None) -> FamilySetting:
    """The setting of family ``name``: :data:`FAMILY_SETTINGS`, else by frame count (1: spatial, more: time)."""
    if name in FAMILY_SETTINGS:
        return FAMILY_SETTINGS[name]
    one_shot = codec is not None and codec.n_frames == 1
    return FamilySetting("spatial" if one_shot else "time")


@dataclass(frozen=True)
class CodecResult:
    """One row of the comparison (NaN: not measured, e.g. no points or not applicable)."""

    codec: str
    category: str
    frames: int
    one_shot: bool
    colour: bool
    plane_rms_mm: float = math.nan
    plane_flatness_mm: float = math.nan
    plane_coverage: float = math.nan
    edge_rms_mm: float = math.nan
    edge_outliers: float = math.nan
    edge_good_ratio: float = math.nan
    coloured_rms_mm: float = math.nan
    coloured_coverage: float = math.nan
    dark_rms_mm: float = math.nan
    dark_coverage: float = math.nan
    noisy_rms_mm: float = math.nan
    gi_rms_mm: float = math.nan
    gi_coverage: float = math.nan
    moving_rms_mm: float = math.nan
    moving_coverage: float = math.nan
    moving_good: float = math.nan
    break_speed_mm_per_frame: float = math.nan
    speed_rms_mm: tuple[float, ...] = ()
    speed_coverage: tuple[float, ...] = ()
    speed_good: tuple[float, ...] = ()
    failures: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.codec, str) or not self.codec:
            raise InputError(f"CodecResult.codec: expected a codec name, got {self.codec!r}")
        if self.category not in CATEGORIES:
            raise InputError(f"CodecResult.category: expected one of {CATEGORIES}, got {self.category!r}")
        if not len(self.speed_rms_mm) == len(self.speed_coverage) == len(self.speed_good):
            raise InputError(
                "CodecResult.speed_rms_mm / speed_coverage / speed_good: expected one value per speed in each"
            )
        for name in ("speed_rms_mm", "speed_coverage", "speed_good", "failures"):
            object.__setattr__(self, name, tuple(getattr(self, name)))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (NaN as ``None``)."""
        out = asdict(self)
        for key, value in out.items():
            if isinstance(value, float) and math.isnan(value):
                out[key] = None
            elif isinstance(value, float) and math.isinf(value):
                out[key] = "inf"
            elif isinstance(value, tuple):
                out[key] = [None if isinstance(x, float) and math.isnan(x) else x for x in value]
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> CodecResult:
        """Inverse of :meth:`to_dict`."""
        values: dict[str, Any] = {
            k: (math.nan if v is None else math.inf if v == "inf" else v) for k, v in data.items()
        }
        for key in ("speed_rms_mm", "speed_coverage", "speed_good"):
            values[key] = tuple(math.nan if x is None else float(x) for x in data.get(key, ()))
        values["failures"] = tuple(data.get("failures", ()))
        return cls(**values)


#: Table columns (CSV and Markdown), in order.
TABLE_COLUMNS: tuple[str, ...] = (
    "codec",
    "category",
    "frames",
    "one_shot",
    "plane_rms_mm",
    "plane_flatness_mm",
    "plane_coverage",
    "edge_rms_mm",
    "edge_outliers",
    "edge_good_ratio",
    "coloured_rms_mm",
    "coloured_coverage",
    "dark_rms_mm",
    "dark_coverage",
    "noisy_rms_mm",
    "gi_rms_mm",
    "gi_coverage",
    "moving_rms_mm",
    "moving_coverage",
    "moving_good",
    "break_speed_mm_per_frame",
)


def _fmt(value: Any) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        if math.isnan(value):
            return "-"
        return f"{value:.3g}" if abs(value) < 1000 else f"{value:.0f}"
    return str(value)


@dataclass(frozen=True)
class ComparisonTable:
    """The comparison: one :class:`CodecResult` per codec and how it was run.

    Attributes
    ----------
    rows : tuple of CodecResult
    rig_scale : float
        Resolution scale of the default virtual rig.
    speed_mm_per_frame : float
        Speed of the moving sphere in the table's ``moving_*`` columns.
    speeds_mm_per_frame : tuple of float
        Speeds of the sweep (``speed_rms_mm`` / ``speed_coverage``).
    seed : int
    """

    rows: tuple[CodecResult, ...]
    rig_scale: float
    speed_mm_per_frame: float
    speeds_mm_per_frame: tuple[float, ...]
    seed: int = 0

    def __post_init__(self) -> None:
        rows = tuple(self.rows)
        if not all(isinstance(r, CodecResult) for r in rows):
            raise InputError("ComparisonTable.rows: expected CodecResult rows")
        object.__setattr__(self, "rows", rows)
        object.__setattr__(self, "speeds_mm_per_frame", tuple(float(s) for s in self.speeds_mm_per_frame))

    def row(self, codec: str) -> CodecResult:
        """The row of ``codec``.

        Raises
        ------
        InputError
            If the table has no such codec.
        """
        for r in self.rows:
            if r.codec == codec:
                return r
        raise InputError(f"codec: expected one of {[r.codec for r in self.rows]}, got {codec!r}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready, with ``"version"``."""
        return {
            "version": COMPARISON_FORMAT_VERSION,
            "rig_scale": self.rig_scale,
            "speed_mm_per_frame": self.speed_mm_per_frame,
            "speeds_mm_per_frame": list(self.speeds_mm_per_frame),
            "seed": self.seed,
            "rows": [r.to_dict() for r in self.rows],
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ComparisonTable:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        InputError
            For another version.
        """
        if not isinstance(data, Mapping) or data.get("version") != COMPARISON_FORMAT_VERSION:
            raise InputError(f"data: expected a comparison of version {COMPARISON_FORMAT_VERSION}")
        return cls(
            tuple(CodecResult.from_dict(r) for r in data["rows"]),
            float(data["rig_scale"]),
            float(data["speed_mm_per_frame"]),
            tuple(data["speeds_mm_per_frame"]),
            int(data.get("seed", 0)),
        )

    def to_csv(self) -> str:
        """The table as CSV (full precision, empty cells for NaN)."""
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        writer.writerow(TABLE_COLUMNS)
        for r in self.rows:
            values = [getattr(r, c) for c in TABLE_COLUMNS]
            writer.writerow(["" if isinstance(v, float) and math.isnan(v) else v for v in values])
        return buf.getvalue()

    def to_markdown(self) -> str:
        """The table as a Markdown table (3 significant digits, ``-`` for not measured)."""
        lines = ["| " + " | ".join(TABLE_COLUMNS) + " |", "|" + "---|" * len(TABLE_COLUMNS)]
        for r in self.rows:
            lines.append("| " + " | ".join(_fmt(getattr(r, c)) for c in TABLE_COLUMNS) + " |")
        return "\n".join(lines) + "\n"

    def save(self, folder: str | Path, *, overwrite: bool = False) -> dict[str, Path]:
        """Write ``comparison.csv``, ``comparison.md`` (table and claims), ``comparison.json`` and ``comparison.png``.

        Raises
        ------
        OutputExistsError
            If ``folder`` exists and is not empty and ``overwrite`` is false.
        """
        out = ensure_new_dir(folder, overwrite=overwrite)
        claims = evaluate_claims(self)
        paths = {
            "csv": atomic_write_text(out / "comparison.csv", self.to_csv(), overwrite=overwrite),
            "markdown": atomic_write_text(
                out / "comparison.md", self.to_markdown() + "\n" + claims_markdown(claims), overwrite=overwrite
            ),
            "json": atomic_write_text(
                out / "comparison.json",
                json.dumps({**self.to_dict(), "claims": [c.to_dict() for c in claims]}, indent=2),
                overwrite=overwrite,
            ),
        }
        paths["figure"] = plot_comparison(self, out / "comparison.png", overwrite=overwrite)
        return paths


# -- claims ---------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ClaimVerdict:
    """A claim checked against the table: ``confirmed``, ``contradicted`` or ``untested`` (no codec to test it)."""

    claim: str
    verdict: Literal["confirmed", "contradicted", "untested"]
    numbers: Mapping[str, Any]
    explanation: str

    def to_dict(self) -> dict[str, Any]:
        return {
            "claim": self.claim,
            "verdict": self.verdict,
            "numbers": dict(self.numbers),
            "explanation": self.explanation,
        }


def _finite(values: Sequence[float]) -> list[float]:
    return [float(v) for v in values if v is not None and np.isfinite(v)]


def _median(values: Sequence[float]) -> float:
    good = _finite(values)
    return float(np.median(good)) if good else math.nan


def _by_category(table: ComparisonTable) -> dict[str, list[CodecResult]]:
    return {c: [r for r in table.rows if r.category == c] for c in CATEGORIES}


def _verdict(conditions: Mapping[str, bool]) -> Literal["confirmed", "contradicted"]:
    return "confirmed" if all(conditions.values()) else "contradicted"


def evaluate_claims(table: ComparisonTable) -> tuple[ClaimVerdict, ...]:
    """Check the textbook claims about coded light against ``table``.

    1. *Time multiplexing is the most accurate*: the best plane RMS of the time-multiplexed
       codecs is below the best of every other category present.
    2. *Spatial codification is one shot but has trouble at discontinuities and on coloured
       surfaces*: every spatial codec is one-shot; their median ``edge_good_ratio`` is below
       the time codecs' median; their median coloured-scene RMS relative to their plane RMS is
       above the time codecs' median ratio.
    3. *Direct codification is the least accurate and sensitive to noise*: the median plane RMS
       of the direct codecs is above the median of every other category present; their median
       ``noisy_rms_mm / plane_rms_mm`` is above every other category's median.
    4. *On a moving object the one-shot codecs reconstruct where the multi-frame codecs break*:
       the median break speed of the multi-frame codecs (``break_speed_mm_per_frame``) lies
       within the sweep and every one-shot codec's break speed is above it.

    A claim whose categories have no codec in the table is ``untested``.

    Returns
    -------
    tuple of ClaimVerdict
    """
    cats = _by_category(table)
    out: list[ClaimVerdict] = []

    def best(rows: list[CodecResult], key: str) -> float:
        vals = _finite([getattr(r, key) for r in rows])
        return min(vals) if vals else math.nan

    # 1 -- time multiplexing most accurate
    claim = "time multiplexing is the most accurate"
    others = [c for c in CATEGORIES if c != "time" and _finite([r.plane_rms_mm for r in cats[c]])]
    best_time = best(cats["time"], "plane_rms_mm")
    if not np.isfinite(best_time) or not others:
        out.append(ClaimVerdict(claim, "untested", {}, "needs time-multiplexed codecs and another category"))
    else:
        numbers: dict[str, Any] = {f"best_plane_rms_mm_{c}": best(cats[c], "plane_rms_mm") for c in ("time", *others)}
        numbers["best_time_codec"] = min(
            (r for r in cats["time"] if np.isfinite(r.plane_rms_mm)), key=lambda r: r.plane_rms_mm
        ).codec
        conds = {c: best_time < numbers[f"best_plane_rms_mm_{c}"] for c in others}
        text = "; ".join(
            f"best time {best_time:.3g} mm vs best {c} {numbers[f'best_plane_rms_mm_{c}']:.3g} mm" for c in others
        )
        out.append(ClaimVerdict(claim, _verdict(conds), numbers, text))

    # 2 -- spatial: one shot, trouble at edges and on colour
    claim = "spatial codification is one shot but has trouble at discontinuities and on coloured surfaces"
    spatial = cats["spatial"]
    if not spatial or not cats["time"]:
        out.append(ClaimVerdict(claim, "untested", {"spatial_codecs": len(spatial)}, "no spatial codec in the table"))
    else:

        def colour_ratio(rows: list[CodecResult]) -> float:
            return _median([r.coloured_rms_mm / r.plane_rms_mm for r in rows if r.plane_rms_mm > 0])

        numbers = {
            "spatial_all_one_shot": all(r.one_shot for r in spatial),
            "spatial_frames": [r.frames for r in spatial],
            "median_edge_good_ratio_spatial": _median([r.edge_good_ratio for r in spatial]),
            "median_edge_good_ratio_time": _median([r.edge_good_ratio for r in cats["time"]]),
            "median_coloured_over_plane_rms_spatial": colour_ratio(spatial),
            "median_coloured_over_plane_rms_time": colour_ratio(cats["time"]),
        }
        conds = {
            "one shot": bool(numbers["spatial_all_one_shot"]),
            "edges": numbers["median_edge_good_ratio_spatial"] < numbers["median_edge_good_ratio_time"],
            "colour": numbers["median_coloured_over_plane_rms_spatial"]
            > numbers["median_coloured_over_plane_rms_time"],
        }
        text = (
            f"one shot: {conds['one shot']} (frames {numbers['spatial_frames']}); good points at edges / away "
            f"{numbers['median_edge_good_ratio_spatial']:.3g} vs time {numbers['median_edge_good_ratio_time']:.3g}; "
            f"coloured/plane RMS {numbers['median_coloured_over_plane_rms_spatial']:.3g} vs time "
            f"{numbers['median_coloured_over_plane_rms_time']:.3g}"
        )
        out.append(ClaimVerdict(claim, _verdict(conds), numbers, text))

    # 3 -- direct: least accurate, noise sensitive
    claim = "direct codification is the least accurate and sensitive to noise"
    direct = cats["direct"]
    others = [c for c in CATEGORIES if c != "direct" and cats[c]]
    if not direct or not others:
        out.append(ClaimVerdict(claim, "untested", {}, "needs direct codecs and another category"))
    else:

        def noise_ratio(rows: list[CodecResult]) -> float:
            return _median([r.noisy_rms_mm / r.plane_rms_mm for r in rows if r.plane_rms_mm > 0])

        numbers = {f"median_plane_rms_mm_{c}": _median([r.plane_rms_mm for r in cats[c]]) for c in ("direct", *others)}
        numbers.update({f"median_noisy_over_plane_rms_{c}": noise_ratio(cats[c]) for c in ("direct", *others)})
        conds = {}
        for c in others:
            conds[f"rms {c}"] = numbers["median_plane_rms_mm_direct"] > numbers[f"median_plane_rms_mm_{c}"]
            conds[f"noise {c}"] = (
                numbers["median_noisy_over_plane_rms_direct"] > numbers[f"median_noisy_over_plane_rms_{c}"]
            )
        text = "; ".join(
            f"plane RMS direct {numbers['median_plane_rms_mm_direct']:.3g} vs {c} {numbers[f'median_plane_rms_mm_{c}']:.3g} mm, "
            f"noisy/plane direct {numbers['median_noisy_over_plane_rms_direct']:.3g} vs {c} "
            f"{numbers[f'median_noisy_over_plane_rms_{c}']:.3g}"
            for c in others
        )
        out.append(ClaimVerdict(claim, _verdict(conds), numbers, text))

    # 4 -- moving object
    claim = "on a moving object the one-shot codecs reconstruct where the multi-frame codecs break"
    one = [r for r in table.rows if r.one_shot and not math.isnan(r.break_speed_mm_per_frame)]
    multi = [r for r in table.rows if not r.one_shot and not math.isnan(r.break_speed_mm_per_frame)]

    if not one or not multi or 0.0 not in table.speeds_mm_per_frame:
        out.append(
            ClaimVerdict(
                claim,
                "untested",
                {"one_shot_codecs": len(one)},
                "needs one-shot and multi-frame codecs and speed 0 in the sweep",
            )
        )
    else:
        multi_break = float(np.median([r.break_speed_mm_per_frame for r in multi]))
        numbers = {
            "speeds_mm_per_frame": list(table.speeds_mm_per_frame),
            "break_speed_one_shot": {r.codec: r.break_speed_mm_per_frame for r in one},
            "median_break_speed_multi_frame": multi_break,
            "multi_frame_broken_within_sweep": sum(math.isfinite(r.break_speed_mm_per_frame) for r in multi),
            "multi_frame_codecs": len(multi),
        }
        conds = {
            "multi break": math.isfinite(multi_break),
            "one-shot hold": all(r.break_speed_mm_per_frame > multi_break for r in one),
        }
        text = (
            f"break speed (mm/frame; inf: holds over the sweep up to {max(table.speeds_mm_per_frame):g}): one-shot "
            + ", ".join(f"{r.codec} {r.break_speed_mm_per_frame:g}" for r in one)
            + f"; multi-frame median {multi_break:g} ({numbers['multi_frame_broken_within_sweep']} of {len(multi)} break)"
        )
        out.append(ClaimVerdict(claim, _verdict(conds), numbers, text))
    return tuple(out)


def claims_markdown(claims: Sequence[ClaimVerdict]) -> str:
    """The claims as a Markdown list."""
    return "\n".join(f"- **{c.verdict}**: {c.claim} ({c.explanation})" for c in claims) + "\n"


# -- scenes and measurements ----------------------------------------------------------------------------------------------
def _settings(colour: bool, *, read_noise_dn: float | None = None) -> RenderSettings:
    kwargs: dict[str, Any] = {}
    if colour:
        kwargs["colour"] = CameraColour()
    if read_noise_dn is not None:
        kwargs["read_noise_dn"] = read_noise_dn
    return RenderSettings(**kwargs)


def _errors(points: np.ndarray, valid: np.ndarray, truth: GroundTruth, region: np.ndarray) -> tuple[np.ndarray, float]:
    """Errors (mm) of the valid points in ``region`` (lit pixels) and the decoded fraction of the region."""
    region = region & truth.lit
    both = valid & region
    err = np.linalg.norm(points[both] - truth.points_mm[both], axis=-1)
    return err, float(both.sum() / max(int(region.sum()), 1))


def _rms(err: np.ndarray) -> float:
    return float(np.sqrt(np.mean(err**2))) if err.size else math.nan


def _flatness(points: np.ndarray) -> float:
    if points.shape[0] < 3:
        return math.nan
    centred = points - points.mean(axis=0)
    normal = np.linalg.svd(centred, full_matrices=False)[2][2]
    d = centred @ normal
    return float(np.percentile(d, 99) - np.percentile(d, 1))


def _edge_mask(truth: GroundTruth, band_px: int) -> np.ndarray:
    import cv2

    z = np.where(truth.hit, truth.depth_mm, 1e9)
    jump = np.zeros(z.shape, bool)
    dx = np.abs(np.diff(z, axis=1)) > EDGE_JUMP_MM
    dy = np.abs(np.diff(z, axis=0)) > EDGE_JUMP_MM
    jump[:, 1:] |= dx
    jump[:, :-1] |= dx
    jump[1:, :] |= dy
    jump[:-1, :] |= dy
    kernel = np.ones((2 * band_px + 1, 2 * band_px + 1), np.uint8)
    return cv2.dilate(jump.astype(np.uint8), kernel).astype(bool)


class _Scenes:
    """The scenes and their renderers, built once per camera kind and shared by every codec."""

    def __init__(self, model: RigModel, scale: float) -> None:
        self.model = model
        self.d = DEFAULT_WORKING_DISTANCE_MM
        self.band_px = max(1, round(EDGE_BAND_PX * scale / 0.25))
        toward = np.array([0.0, 0.0, -1.0])
        self.scenes: dict[str, Scene] = {
            "plane": make_scene("plane", working_distance_mm=self.d),
            "steps": make_scene("steps", working_distance_mm=self.d),
            "coloured": make_scene("textured", working_distance_mm=self.d),
            "dark": Scene((Plane(np.array([0.0, 0.0, self.d]), toward, albedo=DARK_ALBEDO),)),
            "gi": concave_corner_scene(working_distance_mm=self.d),
        }
        self.scenes["noisy"] = self.scenes["plane"]
        self._renderers: dict[tuple[str, bool], Any] = {}
        self.moving = make_scene("sphere", working_distance_mm=self.d)

    def renderer(self, name: str, colour: bool) -> Any:
        key = (name, colour)
        if key not in self._renderers:
            noise = NOISY_READ_NOISE_DN if name == "noisy" else None
            base = Renderer(self.scenes[name], self.model, 0, _settings(colour, read_noise_dn=noise))
            self._renderers[key] = GlobalLightRenderer(base, GlobalLight(bounces=2)) if name == "gi" else base
        return self._renderers[key]


def _decode_points(codec: Codec, stack: np.ndarray, model: RigModel) -> tuple[np.ndarray, np.ndarray]:
    corr = codec.decode(stack, check=False)
    pmap = triangulate_fast(corr, model, 0)
    return pmap.points_mm, pmap.valid


def _scan(codec: Codec, renderer: Any, frames: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    return np.stack([renderer.render(f, rng) for f in frames])


def _measure_codec(
    name: str,
    codec: Codec,
    scenes: _Scenes,
    rng: np.random.Generator,
    tick: Callable[[str], None],
    scenarios: Sequence[str] = SCENARIOS,
) -> tuple[dict[str, Any], list[str]]:
    model = scenes.model
    colour = codec.capture_channels == 3 or codec.frame_channels == 3
    frames = codec.generate()
    values: dict[str, Any] = {}
    failures: list[str] = []

    def run(label: str, fn: Callable[[], None]) -> None:
        try:
            fn()
        except Exception as exc:  # a codec that cannot decode a scene gets NaN there, the reason is kept
            failures.append(f"{label}: {type(exc).__name__}: {exc}")
        tick(label)

    def static(label: str) -> tuple[np.ndarray, float, np.ndarray, GroundTruth]:
        r = scenes.renderer(label, colour)
        pts, valid = _decode_points(codec, _scan(codec, r, frames, rng), model)
        truth = r.truth
        err, cov = _errors(pts, valid, truth, truth.hit)
        return err, cov, pts[valid & truth.lit], truth

    def plane() -> None:
        err, cov, pts, _ = static("plane")
        values.update(plane_rms_mm=_rms(err), plane_coverage=cov, plane_flatness_mm=_flatness(pts))

    def steps() -> None:
        r = scenes.renderer("steps", colour)
        pts, valid = _decode_points(codec, _scan(codec, r, frames, rng), model)
        band = _edge_mask(r.truth, scenes.band_px)
        err, _ = _errors(pts, valid, r.truth, band)
        inner, _ = _errors(pts, valid, r.truth, ~band & r.truth.hit)
        edge_good = np.sum(err <= OUTLIER_MM) / max(int((band & r.truth.lit).sum()), 1)
        inner_good = np.sum(inner <= OUTLIER_MM) / max(int((~band & r.truth.lit).sum()), 1)
        values.update(
            edge_rms_mm=_rms(err),
            edge_outliers=float(np.mean(err > OUTLIER_MM)) if err.size else math.nan,
            edge_good_ratio=float(edge_good / inner_good) if inner_good > 0 else math.nan,
        )

    def simple(label: str, prefix: str, with_coverage: bool = True) -> Callable[[], None]:
        def fn() -> None:
            err, cov, _, _ = static(label)
            values[f"{prefix}_rms_mm"] = _rms(err)
            if with_coverage:
                values[f"{prefix}_coverage"] = cov

        return fn

    def gi() -> None:
        if colour:
            raise InputError("the global-light renderer models grey cameras only")
        simple("gi", "gi")()

    jobs: dict[str, Callable[[], None]] = {
        "plane": plane,
        "steps": steps,
        "coloured": simple("coloured", "coloured"),
        "dark": simple("dark", "dark"),
        "noisy": simple("noisy", "noisy", with_coverage=False),
        "gi": gi,
    }
    for label, job in jobs.items():
        if label in scenarios:
            run(label, job)
    return values, failures


def _moving_values(
    scenes: _Scenes,
    entries: Sequence[tuple[str, Codec, np.random.Generator]],
    speed: float,
    speeds: Sequence[float],
    tick: Callable[[str], None],
) -> dict[str, tuple[dict[str, Any], list[str]]]:
    """The ``moving_*`` and ``speed_*`` values of every codec, one speed at a time.

    Frame ``k`` of a codec of ``T`` frames sees the sphere moved ``v (k - (T - 1) // 2)`` along
    +x; the renderer of each displacement is built once per speed and shared by every codec.
    """
    model = scenes.model
    truth = Renderer(scenes.moving, model, 0, _settings(False)).truth
    region = truth.object_index == 0
    n_region = max(int((truth.lit & region).sum()), 1)
    out: dict[str, tuple[dict[str, Any], list[str]]] = {name: ({}, []) for name, _, _ in entries}
    series: dict[str, tuple[list[float], list[float], list[float]]] = {name: ([], [], []) for name, _, _ in entries}
    kinds = {name: codec.capture_channels == 3 or codec.frame_channels == 3 for name, codec, _ in entries}
    frames = {name: codec.generate() for name, codec, _ in entries}
    unique = list(dict.fromkeys((*speeds, speed)))  # the table's speed is run once if it is in the sweep
    for v in unique:
        needs: dict[int, list[tuple[str, int]]] = {}
        for name, codec, _ in entries:
            mid = (codec.n_frames - 1) // 2  # the sphere passes the view's centre at this frame
            for k in range(codec.n_frames):
                needs.setdefault(k - mid, []).append((name, k))
        stacks: dict[str, list[np.ndarray]] = {name: [] for name, _, _ in entries}
        gens = {name: gen for name, _, gen in entries}
        cache: dict[tuple[float, bool], Renderer] = {}
        for j in sorted(needs):
            for name, k in needs[j]:
                key = (round(v * j, 6), kinds[name])
                if key not in cache:
                    if len(cache) > 1:
                        cache.clear()  # keep the memory small: displacements are visited in order
                    scene = SceneMotion.per_frame({0: (key[0], 0.0, 0.0)}).scene_at(scenes.moving, 1)
                    cache[key] = Renderer(scene, model, 0, _settings(key[1]))
                stacks[name].append(cache[key].render(frames[name][k], gens[name]))
        for name, codec, _ in entries:
            rms, cov, good = series[name]
            try:
                pts, valid = _decode_points(codec, np.stack(stacks[name]), model)
                err, c = _errors(pts, valid, truth, region)
                rms.append(_rms(err))
                cov.append(c)
                good.append(float(np.sum(err <= OUTLIER_MM) / n_region))
            except Exception as exc:  # recorded, as for the static scenes
                out[name][1].append(f"moving at {v:g} mm/frame: {type(exc).__name__}: {exc}")
                rms.append(math.nan)
                cov.append(math.nan)
                good.append(math.nan)
            tick(name)
    order = [unique.index(v) for v in (*speeds, speed)]
    for name, _, _ in entries:
        rms, cov, good = ([values[i] for i in order] for values in series[name])
        sweep = list(speeds)
        still = good[sweep.index(0.0)] if 0.0 in sweep else math.nan
        broken = [s for s, g in zip(sweep, good[:-1], strict=True) if s > 0 and g < BROKEN_GOOD_RATIO * still]
        out[name][0].update(
            break_speed_mm_per_frame=(min(broken) if broken else math.inf) if np.isfinite(still) else math.nan,
            moving_rms_mm=rms[-1],
            moving_coverage=cov[-1],
            moving_good=good[-1],
            speed_rms_mm=tuple(rms[:-1]),
            speed_coverage=tuple(cov[:-1]),
            speed_good=tuple(good[:-1]),
        )
    return out


def compare_codecs(
    codecs: Sequence[str] | None = None,
    *,
    rig_scale: float = 0.25,
    speed_mm_per_frame: float = DEFAULT_SPEED_MM_PER_FRAME,
    speeds_mm_per_frame: Sequence[float] = DEFAULT_SPEEDS_MM_PER_FRAME,
    rng: int = 0,
    progress: Callable[[str, int, int], None] | None = None,
    scenarios: Sequence[str] | None = None,
) -> ComparisonTable:
    """Scan every codec on the same virtual scenes and measure it against the ground truth.

    Parameters
    ----------
    codecs : sequence of str, optional
        Registry names (default: every family of ``CODEC_FAMILIES``, in registry order).
    rig_scale : float
        Resolution scale of the default virtual rig (0.25: 320x256 camera; 1: 1280x1024).
    speed_mm_per_frame : float
        Speed of the moving sphere for the table's ``moving_*`` columns (mm per frame, >= 0).
    speeds_mm_per_frame : sequence of float
        Speeds of the motion sweep (mm per frame, each >= 0).
    rng : int
        Seed of the camera noise (each codec gets its own stream spawned from it).
    progress : callable ``(codec, done, total)``, optional
        Called after each scene of each codec.
    scenarios : sequence of str, optional
        A subset of :data:`SCENARIOS` (default all); the columns of the others are NaN.

    Returns
    -------
    ComparisonTable

    Raises
    ------
    InputError
        For an unknown codec name (the message lists the registered ones), a bad scale or speed.
    """
    names = list(CODEC_FAMILIES) if codecs is None else list(codecs)
    if not names:
        raise InputError("codecs: expected at least one codec name, got none")
    unknown = [n for n in names if n not in CODEC_FAMILIES]
    if unknown:
        raise InputError(f"codecs: expected registered codecs ({', '.join(CODEC_FAMILIES)}), got unknown {unknown}")
    scale = check_positive(rig_scale, "rig_scale")
    speed = check_positive(speed_mm_per_frame, "speed_mm_per_frame", allow_zero=True)
    speeds = tuple(check_positive(s, "speeds_mm_per_frame", allow_zero=True) for s in speeds_mm_per_frame)
    chosen = tuple(SCENARIOS) if scenarios is None else tuple(scenarios)
    if not chosen or any(sc not in SCENARIOS for sc in chosen):
        raise InputError(f"scenarios: expected some of {SCENARIOS}, got {scenarios!r}")
    if isinstance(rng, bool) or not isinstance(rng, (int, np.integer)):
        raise InputError(f"rng: expected an integer seed, got {rng!r}")
    model = scaled_rig_model(scale)
    scenes = _Scenes(model, scale)
    static = [sc for sc in chosen if sc != "moving"]
    n_moving = len(set((*speeds, speed))) if "moving" in chosen else 0
    total = len(names) * (len(static) + n_moving)
    done = 0

    def tick(name: str) -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(name, done, total)

    built: list[tuple[str, Codec, np.random.Generator]] = []
    measured: dict[str, tuple[dict[str, Any], list[str]]] = {}
    rows: dict[str, CodecResult] = {}
    for name, gen in zip(names, as_rng(int(rng)).spawn(len(names)), strict=True):
        setting = FAMILY_SETTINGS.get(name)
        try:
            kwargs = dict(setting.params) if setting else {}
            if setting is not None and setting.prepare is not None:
                kwargs.update(setting.prepare(model, scale))
            codec = CODEC_FAMILIES[name].build(model.projector.size, **kwargs)
        except Exception as exc:  # a family that cannot be built for this rig gets an empty row with the reason
            nan = (math.nan,) * len(speeds)
            failure = f"build: {type(exc).__name__}: {exc}"
            rows[name] = CodecResult(
                name,
                family_setting(name).category,
                0,
                False,
                False,
                speed_rms_mm=nan,
                speed_coverage=nan,
                speed_good=nan,
                failures=(failure,),
            )
            for _ in range(len(static) + n_moving):
                tick(name)
            continue
        built.append((name, codec, gen))

        def tick_scene(label: str, name: str = name) -> None:
            tick(name)

        measured[name] = _measure_codec(name, codec, scenes, gen, tick_scene, chosen)
    if "moving" in chosen:
        moving = _moving_values(scenes, built, speed, speeds, tick)
    else:
        nan = (math.nan,) * len(speeds)
        no_motion: dict[str, Any] = {"speed_rms_mm": nan, "speed_coverage": nan, "speed_good": nan}
        moving = {name: (dict(no_motion), []) for name, _, _ in built}
    for name, codec, _ in built:
        values, failures = measured[name]
        values.update(moving[name][0])
        rows[name] = CodecResult(
            codec=name,
            category=family_setting(name, codec).category,
            frames=codec.n_frames,
            one_shot=codec.n_frames == 1,
            colour=codec.capture_channels == 3 or codec.frame_channels == 3,
            failures=tuple(failures + moving[name][1]),
            **values,
        )
    rows_in_order = tuple(rows[n] for n in names)
    return ComparisonTable(rows_in_order, scale, speed, speeds, int(rng))


# -- figure ---------------------------------------------------------------------------------------------------------------
_CATEGORY_COLOURS = {"time": "tab:blue", "spatial": "tab:orange", "direct": "tab:green"}


def plot_comparison(table: ComparisonTable, path: str | Path, *, overwrite: bool = False) -> Path:
    """The comparison figure (PNG): plane RMS, coverage per scene, and RMS / coverage against speed.

    Raises
    ------
    OutputExistsError
        If ``path`` exists and ``overwrite`` is false.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.patches
    import matplotlib.pyplot as plt

    rows = table.rows
    names = [r.codec for r in rows]
    colours = [_CATEGORY_COLOURS[r.category] for r in rows]
    fig, axes = plt.subplots(2, 2, figsize=(14, 9))
    x = np.arange(len(rows))

    ax = axes[0, 0]
    ax.bar(x, [r.plane_rms_mm for r in rows], color=colours)
    ax.set_yscale("log")
    ax.set_xticks(x, names, rotation=70, fontsize=7)
    ax.set_ylabel("plane RMS (mm)")
    ax.set_title("accuracy on a plane (colour: time / spatial / direct)")

    ax = axes[0, 1]
    columns = ("plane_coverage", "coloured_coverage", "dark_coverage", "gi_coverage", "moving_coverage")
    width = 0.8 / len(columns)
    for i, col in enumerate(columns):
        ax.bar(x + (i - len(columns) / 2 + 0.5) * width, [getattr(r, col) for r in rows], width, label=col[:-9])
    ax.set_xticks(x, names, rotation=70, fontsize=7)
    ax.set_ylabel("valid coverage")
    ax.set_ylim(0, 1.05)
    ax.legend(fontsize=7)
    ax.set_title("coverage per scene")

    speeds = table.speeds_mm_per_frame
    palette = plt.get_cmap("tab20")
    still = speeds.index(0.0) if 0.0 in speeds else None
    for i, r in enumerate(rows):
        style = "-o" if r.one_shot else "--."
        colour = palette(i % 20)
        axes[1, 0].plot(speeds, r.speed_rms_mm, style, color=colour, label=r.codec, lw=1.2)
        good = np.asarray(r.speed_good, dtype=float)
        if still is not None and good[still] > 0:
            good = good / good[still]
        axes[1, 1].plot(speeds, good, style, color=colour, label=r.codec, lw=1.2)
    axes[1, 0].set_yscale("log")
    axes[1, 0].set_ylabel("RMS on the moving sphere (mm)")
    what = f"points within {OUTLIER_MM:g} mm"
    axes[1, 1].set_ylabel(f"{what}, relative to speed 0" if still is not None else what)
    axes[1, 1].axhline(BROKEN_GOOD_RATIO, color="grey", lw=0.8, ls=":")
    for ax in axes[1]:
        ax.set_xlabel("speed of the sphere (mm per frame)")
    handles = [matplotlib.patches.Patch(color=c, label=k) for k, c in _CATEGORY_COLOURS.items()]
    axes[0, 0].legend(handles=handles, fontsize=7)
    axes[1, 1].legend(fontsize=6, ncol=2, loc="lower left")
    fig.suptitle(
        f"codec comparison on the virtual rig (scale {table.rig_scale:g}); solid: one-shot, dashed: multi-frame"
    )
    fig.tight_layout()
    with atomic_path(path, overwrite=overwrite) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
    return Path(path)
