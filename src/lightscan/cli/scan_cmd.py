"""``lightscan scan``, ``decode`` and ``reconstruct``: scanning on the virtual rig and from disk."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import typer

from lightscan.cli._common import LightscanError, fail, parse_size, progress, summary_table

__all__ = ["register"]


class SceneName(StrEnum):
    plane = "plane"
    sphere = "sphere"
    steps = "steps"
    dumbbell = "dumbbell"
    mesh = "mesh"


class CodecName(StrEnum):
    gray = "gray"
    binary = "binary"


class Axes(StrEnum):
    u = "u"
    v = "v"
    uv = "uv"


class Classify(StrEnum):
    auto = "auto"
    global_ = "global"
    per_pixel = "per_pixel"
    inverse = "inverse"
    bounds = "bounds"


class Layout(StrEnum):
    lightscan = "lightscan"
    slstudio = "slstudio"


def _codec_params(
    layout: Layout, size: Any, axes: Axes, inverse: bool, classify: Classify, min_contrast: float | None
) -> dict[str, Any]:
    """Codec parameters from the options; the slstudio layout fixes all but the contrast."""
    from lightscan.patterns.registry import slstudio_gray_params

    if layout is Layout.slstudio:
        params: dict[str, Any] = dict(slstudio_gray_params(size))
    else:
        params = {"axes": axes.value, "inverse": inverse, "classify": classify.value}
    if min_contrast is not None:
        params["min_contrast"] = min_contrast
    return params


def _make_codec(
    layout: Layout,
    codec: CodecName,
    size: Any,
    axes: Axes,
    inverse: bool,
    classify: Classify,
    min_contrast: float | None,
) -> Any:
    from lightscan.patterns.registry import codec_from_name

    name = "gray" if layout is Layout.slstudio else codec.value
    return codec_from_name(name, size, **_codec_params(layout, size, axes, inverse, classify, min_contrast))


CodecOpt = Annotated[CodecName, typer.Option(help="Pattern code: Gray code (robust at stripe edges) or plain binary.")]
AxesOpt = Annotated[Axes, typer.Option(help="Projector coordinates to encode: columns (u), rows (v) or both (uv).")]
InverseOpt = Annotated[
    bool, typer.Option("--inverse/--no-inverse", help="Project an inverse after every bit frame (2x frames, robust).")
]
ClassifyOpt = Annotated[
    Classify,
    typer.Option(
        help="Pixel classification: auto (inverse if present, else per-pixel), global, per_pixel, inverse, bounds."
    ),
]
ContrastOpt = Annotated[
    float | None, typer.Option(help="Minimum white-black contrast in camera DN (default 4 % of full scale).")
]
OverwriteOpt = Annotated[bool, typer.Option(help="Allow writing into an existing, non-empty scan folder.")]


def scan(
    out: Annotated[Path, typer.Option(help="Scan folder to create.")] = Path("scans/scan"),
    scene: Annotated[SceneName, typer.Option(help="Virtual scene to scan.")] = SceneName.sphere,
    mesh: Annotated[Path | None, typer.Option(help="Triangle mesh (PLY/OBJ/STL) for --scene mesh.")] = None,
    codec: CodecOpt = CodecName.gray,
    axes: AxesOpt = Axes.u,
    inverse: InverseOpt = True,
    classify: ClassifyOpt = Classify.auto,
    min_contrast: ContrastOpt = None,
    seed: Annotated[int, typer.Option(help="Seed of the simulated camera noise.")] = 0,
    overwrite: OverwriteOpt = False,
) -> None:
    """Scan a scene on the built-in virtual rig (no hardware needed) and write a scan folder.

    The folder holds the captures (PNG), the decoded maps (NPZ), the point cloud
    (binary PLY and ASCII XYZ), a colour-mapped depth picture and a manifest with the
    error against the virtual rig's ground truth.
    """
    from lightscan.scan.workflow import scan_virtual

    if scene is SceneName.mesh and mesh is None:
        raise typer.BadParameter("--scene mesh needs --mesh PATH", param_hint="--mesh")
    params = _codec_params(Layout.lightscan, None, axes, inverse, classify, min_contrast)
    try:
        with progress() as report:
            summary = scan_virtual(
                out,
                scene=scene.value,  # type: ignore[arg-type]
                codec=codec.value,
                codec_params=params,
                mesh_path=mesh,
                rng=seed,
                overwrite=overwrite,
                progress=report,
            )
    except LightscanError as exc:
        fail(exc)
    summary_table(summary, f"scan of the virtual {scene.value!r} scene")


def reconstruct(
    captures: Annotated[Path, typer.Argument(help="Folder of captured frames (PNG/TIFF/BMP), in projection order.")],
    calibration: Annotated[
        Path,
        typer.Option("--calibration", "-c", help="Rig calibration: lightscan JSON or OpenCV XML/YAML (e.g. SLStudio)."),
    ],
    out: Annotated[Path, typer.Option(help="Scan folder to create.")] = Path("scans/reconstruction"),
    layout: Annotated[
        Layout,
        typer.Option(
            help="Frame layout: lightscan (bits+inverses, then white, black) or slstudio (white, black, bits)."
        ),
    ] = Layout.lightscan,
    codec: CodecOpt = CodecName.gray,
    axes: AxesOpt = Axes.u,
    inverse: InverseOpt = True,
    classify: ClassifyOpt = Classify.auto,
    min_contrast: ContrastOpt = None,
    pattern: Annotated[str, typer.Option(help="File name pattern of the frames.")] = "*.png",
    free_running: Annotated[
        bool, typer.Option(help="Frames come from a free-running camera: re-order from the all-black frame.")
    ] = False,
    overwrite: OverwriteOpt = False,
) -> None:
    """Reconstruct a point cloud from captures on disk with a calibration file."""
    from lightscan.calibrate.rig_file import load_rig_calibration
    from lightscan.scan.workflow import reconstruct_captures

    try:
        calib = load_rig_calibration(calibration)
        size = calib.model.projector.size
        the_codec = _make_codec(layout, codec, size, axes, inverse, classify, min_contrast)
        with progress() as report:
            summary = reconstruct_captures(
                captures,
                calib,
                the_codec,
                out,
                pattern=pattern,
                free_running=free_running,
                overwrite=overwrite,
                progress=report,
            )
    except LightscanError as exc:
        fail(exc)
    summary_table(summary, f"reconstruction of {captures}")


def decode(
    captures: Annotated[Path, typer.Argument(help="Folder of captured frames (PNG/TIFF/BMP), in projection order.")],
    projector_size: Annotated[
        str, typer.Option("--projector-size", help="Projector resolution WIDTHxHEIGHT, e.g. 1824x1140.")
    ],
    out: Annotated[Path, typer.Option(help="Folder to write the decoded maps into.")] = Path("scans/decoded"),
    layout: Annotated[
        Layout,
        typer.Option(
            help="Frame layout: lightscan (bits+inverses, then white, black) or slstudio (white, black, bits)."
        ),
    ] = Layout.lightscan,
    codec: CodecOpt = CodecName.gray,
    axes: AxesOpt = Axes.u,
    inverse: InverseOpt = True,
    classify: ClassifyOpt = Classify.auto,
    min_contrast: ContrastOpt = None,
    pattern: Annotated[str, typer.Option(help="File name pattern of the frames.")] = "*.png",
    free_running: Annotated[
        bool, typer.Option(help="Frames come from a free-running camera: re-order from the all-black frame.")
    ] = False,
    overwrite: OverwriteOpt = False,
) -> None:
    """Decode captures on disk to projector coordinates per camera pixel (no calibration needed)."""
    from lightscan.scan.workflow import decode_captures

    size = parse_size(projector_size)
    try:
        the_codec = _make_codec(layout, codec, size, axes, inverse, classify, min_contrast)
        with progress() as report:
            summary = decode_captures(
                captures,
                the_codec,
                out,
                pattern=pattern,
                free_running=free_running,
                overwrite=overwrite,
                progress=report,
            )
    except LightscanError as exc:
        fail(exc)
    summary_table(summary, f"decoded {captures}")


def register(app: typer.Typer) -> None:
    """Add this module's commands to ``app``."""
    app.command()(scan)
    app.command()(decode)
    app.command()(reconstruct)
