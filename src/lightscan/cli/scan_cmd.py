"""``lightscan scan``, ``decode`` and ``reconstruct``: scanning on the virtual rig and from disk."""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import typer

from lightscan._core.errors import InputError as LightscanInputError
from lightscan.cli._common import LightscanError, fail, parse_size, progress, summary_table

__all__ = ["register"]


class SceneName(StrEnum):
    plane = "plane"
    sphere = "sphere"
    steps = "steps"
    dumbbell = "dumbbell"
    mesh = "mesh"
    textured = "textured"
    pcb = "pcb"
    step_gauge = "step_gauge"


class CodecName(StrEnum):
    gray = "gray"
    binary = "binary"
    phase = "phase"
    phase_cue = "phase_cue"
    heterodyne = "heterodyne"
    gray_phase = "gray_phase"
    slstudio_2p1 = "slstudio_2p1"
    slstudio_fast_ratio = "slstudio_fast_ratio"
    slstudio_micro = "slstudio_micro"
    slstudio_modulated = "slstudio_modulated"
    slstudio_descatter = "slstudio_descatter"
    nary = "nary"
    stripe_boundary = "stripe_boundary"
    ramp = "ramp"
    rainbow = "rainbow"
    debruijn = "debruijn"
    marray = "marray"
    line_sweep = "line_sweep"


#: SLStudio's further phase codecs: fixed layouts (their only option is the modulation floor).
SLSTUDIO_PHASE_CODECS = tuple(c for c in CodecName if c.value.startswith("slstudio_"))

#: Codecs with their own fixed layouts (u only; their only option here is --min-contrast).
OWN_LAYOUT_CODECS = (
    CodecName.nary,
    CodecName.stripe_boundary,
    CodecName.ramp,
    CodecName.rainbow,
    CodecName.debruijn,
    CodecName.line_sweep,
    CodecName.marray,
)

#: Codecs made of sinusoidal fringes (take --steps, --pitch, --frequencies).
FRINGE_CODECS = (CodecName.phase, CodecName.phase_cue, CodecName.heterodyne, CodecName.gray_phase)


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


class SyncName(StrEnum):
    software = "software"
    free_running = "free_running"
    hardware = "hardware"
    direct = "direct"


class Layout(StrEnum):
    lightscan = "lightscan"
    slstudio = "slstudio"
    opencv = "opencv"


@dataclass(frozen=True)
class FringeOptions:
    """The options of the phase-shifting codecs."""

    steps: int = 4
    pitch: float = 16.0
    frequencies: int = 3


def _codec_params(
    layout: Layout,
    size: Any,
    axes: Axes,
    inverse: bool,
    classify: Classify,
    min_contrast: float | None,
    codec: CodecName = CodecName.gray,
    fringe: FringeOptions | None = None,
) -> dict[str, Any]:
    """Codec parameters from the options; the slstudio layout fixes all but the contrast."""
    from lightscan.patterns.registry import slstudio_calibration_params, slstudio_gray_params

    is_fringe = codec in FRINGE_CODECS
    if layout is Layout.slstudio:
        if codec is CodecName.phase_cue:
            params: dict[str, Any] = dict(slstudio_calibration_params(size))
        elif codec in (CodecName.gray, CodecName.binary):
            params = dict(slstudio_gray_params(size))
        else:
            raise LightscanInputError(
                f"--layout slstudio: expected --codec gray (scans) or phase_cue (calibration sequences), got {codec.value}"
            )
    elif layout is Layout.opencv:
        if codec is not CodecName.gray:
            raise LightscanInputError(
                f"--layout opencv: expected --codec gray (OpenCV's Gray-code pattern), got {codec.value}"
            )
        params = {"axes": "uv", "inverse": True, "references": "last"}
    elif codec in SLSTUDIO_PHASE_CODECS:
        params = {} if min_contrast is None else {"min_modulation": min_contrast}
        if codec is CodecName.slstudio_descatter:
            params["layout"] = "static_carrier"  # SLStudio's stepped carrier shears u by the row
        return params
    elif codec in OWN_LAYOUT_CODECS:
        return {} if min_contrast is None else {"min_contrast": min_contrast}
    elif is_fringe:
        f = fringe or FringeOptions()
        params = {"axes": axes.value, "n_steps": f.steps, "pitch_px": f.pitch}
        if codec is CodecName.heterodyne:
            params["n_frequencies"] = f.frequencies
    else:
        params = {"axes": axes.value, "inverse": inverse, "classify": classify.value}
    if min_contrast is not None:
        if is_fringe:
            params["min_modulation"] = min_contrast / 2.0  # contrast = 2 B (peak to peak)
        else:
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
    fringe: FringeOptions | None = None,
) -> Any:
    from lightscan.patterns.registry import codec_from_name

    name = codec.value
    if layout is Layout.slstudio and codec is CodecName.binary:
        name = "gray"
    params = _codec_params(layout, size, axes, inverse, classify, min_contrast, codec, fringe)
    return codec_from_name(name, size, **params)


CodecOpt = Annotated[
    CodecName,
    typer.Option(
        help=(
            "Pattern code. Binary stripes: gray (robust at stripe edges, resolves 1 projector px) or binary. "
            "Sinusoidal fringes, sub-pixel (noise ~ pitch * sqrt(2/steps) / modulation): "
            "phase (fewest frames: --steps per axis; spatially unwrapped, relative, fails at depth edges), "
            "phase_cue (2 x --steps; one-period cue, coarse to fine, noise-limited pitch ratio), "
            "heterodyne (--steps x --frequencies, e.g. 4 x 3 = 12; beat hierarchy, robust to blur and edges), "
            "gray_phase (--steps + ~log2(2 width / pitch) binary frames; Gray-code periods with a complementary bit). "
            "Columns only: nary (3 frames of 4 grey levels, 64 stripes, + white, black and 2 grey references), "
            "stripe_boundary (4 frames, 111 stripes, + white and black; sparse: decoded at the stripe boundaries, "
            "sub-pixel), ramp (grey ramp + white + black; noise sensitive), rainbow (hue ramp + white, black and the "
            "3 primaries; needs --colour; noise sensitive), line_sweep (a 1 px line swept across every projector "
            "column, + white and black: one frame per column, the laser-line scanner; sub-pixel peak)."
        )
    ),
]
StepsOpt = Annotated[
    int, typer.Option(min=3, help="Phase steps per fringe (>= 3): more frames, lower noise (sigma ~ sqrt(2/steps)).")
]
PitchOpt = Annotated[
    float,
    typer.Option(
        help="Finest fringe period in projector px: smaller is more precise but needs more unwrapping robustness."
    ),
]
FrequenciesOpt = Annotated[
    int, typer.Option(min=2, help="Heterodyne: number of fringe frequencies (more: more frames, finer pitch allowed).")
]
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
LayoutOpt = Annotated[
    Layout,
    typer.Option(
        help=(
            "Frame layout: lightscan (this codec's own order), slstudio (--codec gray: white, black, bits; "
            "--codec phase_cue: SLStudio's 12-frame calibration sequence, 3-step, 16 periods + cue, u then v) or "
            "opencv (OpenCV structured_light's Gray code: pattern and inverse per bit, columns then rows, white and "
            "black last)."
        )
    ),
]
PatternOpt = Annotated[str, typer.Option(help="File name pattern of the frames.")]
FreeRunningOpt = Annotated[
    bool, typer.Option(help="Frames come from a free-running camera: re-order from the all-black frame.")
]
OverwriteOpt = Annotated[bool, typer.Option(help="Allow writing into an existing, non-empty scan folder.")]


def scan(
    out: Annotated[Path, typer.Option(help="Scan folder to create.")] = Path("scans/scan"),
    scene: Annotated[
        SceneName,
        typer.Option(help="Virtual scene to scan (textured: the sphere scene with colour patches)."),
    ] = SceneName.sphere,
    mesh: Annotated[Path | None, typer.Option(help="Triangle mesh (PLY/OBJ/STL) for --scene mesh.")] = None,
    codec: CodecOpt = CodecName.gray,
    axes: AxesOpt = Axes.u,
    inverse: InverseOpt = True,
    classify: ClassifyOpt = Classify.auto,
    min_contrast: ContrastOpt = None,
    steps: StepsOpt = 4,
    pitch: PitchOpt = 16.0,
    frequencies: FrequenciesOpt = 3,
    seed: Annotated[int, typer.Option(help="Seed of the simulated camera noise.")] = 0,
    cameras: Annotated[
        int,
        typer.Option(
            "--cameras",
            min=1,
            max=4,
            help="Virtual cameras around the projector: 2 adds a camera mirrored on the projector's other side, "
            "3 and 4 cameras above and below it (decode both axes for those: --axes uv); "
            "each is decoded and triangulated on its own (cam0/ ... cam3/), cloud.ply holds every camera's "
            "points and cloud_fused.ply their uncertainty-weighted fusion, in camera 0's frame.",
        ),
    ] = 1,
    rig_scale: Annotated[
        float,
        typer.Option(
            "--rig-scale", min=0.05, help="Resolution scale of the virtual rig (0.25: 320x256 camera, a quick scan)."
        ),
    ] = 1.0,
    camera_channels: Annotated[
        int,
        typer.Option(
            "--camera-channels",
            min=1,
            max=3,
            help="Virtual camera: 1 monochrome (grey captures and point colours) or 3 RGB (colour captures, "
            "decoded from their grey levels; each point gets its colour in the white frame).",
        ),
    ] = 1,
    colour: Annotated[
        bool, typer.Option("--colour", help="Short for --camera-channels 3 (an RGB virtual camera).")
    ] = False,
    overwrite: OverwriteOpt = False,
    projector: Annotated[
        str | None,
        typer.Option(
            help="Real projector: a display index (see 'lightscan devices') or 'preview' for a window. "
            "Without it the virtual rig is used.",
            rich_help_panel="Hardware",
        ),
    ] = None,
    camera: Annotated[
        list[str] | None,
        typer.Option(
            help="Real camera: an index, /dev/videoN, genicam:N, a video file or a folder of frames. Repeat it "
            "for several cameras sharing the projector, in the calibration's camera order (cam0/, cam1/ ... and "
            "the fused cloud).",
            rich_help_panel="Hardware",
        ),
    ] = None,
    calibration: Annotated[
        Path | None,
        typer.Option(
            help="Rig calibration of the real devices (from 'lightscan calibrate').", rich_help_panel="Hardware"
        ),
    ] = None,
    sync: Annotated[
        SyncName,
        typer.Option(
            help="software: show, wait the latency, grab; free_running: continuous capture re-ordered from the "
            "black frame; hardware: the projector's sync output triggers the camera; direct: no wait.",
            rich_help_panel="Hardware",
        ),
    ] = SyncName.software,
    latency: Annotated[
        float | None,
        typer.Option(
            help="Display-to-capture wait in s for --sync software (default: measure first).",
            rich_help_panel="Hardware",
        ),
    ] = None,
    period: Annotated[
        float, typer.Option(help="Seconds each pattern is shown for --sync free_running.", rich_help_panel="Hardware")
    ] = 0.1,
    auto_exposure: Annotated[
        bool, typer.Option(help="Choose the exposure from a white/black pair first.", rich_help_panel="Hardware")
    ] = False,
    retries: Annotated[int, typer.Option(help="Capture attempts after a failure.", rich_help_panel="Hardware")] = 1,
    partial_dir: Annotated[
        Path | None,
        typer.Option(help="Where the frames of a failed capture are kept.", rich_help_panel="Hardware"),
    ] = None,
) -> None:
    """Scan a scene on the built-in virtual rig (no hardware needed), or with a real projector and camera.

    The folder holds the captures (PNG, grey or RGB), the decoded maps (NPZ), the point
    cloud (binary PLY with a colour per point, and ASCII XYZ), a colour-mapped depth
    picture and a manifest (on the virtual rig with the error against its ground truth).
    """
    from lightscan.scan.workflow import scan_virtual

    if scene is SceneName.mesh and mesh is None:
        raise typer.BadParameter("--scene mesh needs --mesh PATH", param_hint="--mesh")
    hardware = projector is not None or bool(camera)
    if camera_channels == 2:
        raise typer.BadParameter("expected 1 (monochrome) or 3 (RGB), got 2", param_hint="--camera-channels")
    channels = 3 if colour else camera_channels
    if hardware and (cameras != 1 or rig_scale != 1.0 or channels != 1):
        raise typer.BadParameter(
            "--cameras, --rig-scale, --camera-channels and --colour are options of the virtual rig; "
            "a real scan lists its cameras with --camera (repeat it for several)",
            param_hint="--cameras",
        )
    if hardware and (projector is None or not camera or calibration is None):
        raise typer.BadParameter(
            "scanning with real devices needs --projector, --camera and --calibration together",
            param_hint="--projector",
        )
    try:
        params = _codec_params(
            Layout.lightscan,
            None,
            axes,
            inverse,
            classify,
            min_contrast,
            codec,
            FringeOptions(steps, pitch, frequencies),
        )
        with progress() as report:
            if hardware:
                from lightscan.scan.hardware import scan_with_devices

                assert projector is not None and camera and calibration is not None
                summary = scan_with_devices(
                    out,
                    projector=projector,
                    camera=camera[0] if len(camera) == 1 else list(camera),
                    codec=codec.value,
                    codec_params=params,
                    calibration=calibration,
                    sync=sync.value,
                    sync_params={"period_s": period} if sync is SyncName.free_running else None,
                    latency_s=latency,
                    auto_expose=auto_exposure,
                    retries=retries,
                    partial_dir=partial_dir,
                    overwrite=overwrite,
                    progress=report,
                )
            else:
                summary = scan_virtual(
                    out,
                    scene=scene.value,  # type: ignore[arg-type]
                    codec=codec.value,
                    codec_params=params,
                    mesh_path=mesh,
                    rng=seed,
                    overwrite=overwrite,
                    progress=report,
                    n_cameras=cameras,
                    rig_scale=rig_scale,
                    camera_channels=channels,
                )
    except LightscanError as exc:
        fail(exc)
    title = (
        f"scan with projector {projector} and camera{'s' if len(camera or ()) > 1 else ''} {', '.join(camera or ())}"
        if hardware
        else f"scan of the virtual {scene.value!r} scene"
    )
    if summary.per_camera:
        n_cams = len(summary.per_camera)
        title += (" " if hardware else f" with {n_cams} cameras ") + "(points: all cameras' cloud.ply)"
    summary_table(summary, title)
    if summary.per_camera:
        camera_table(summary)


def camera_table(summary: Any) -> None:
    """Per-camera points and ground-truth errors of a multi-camera scan, all cameras' points and the fused cloud."""
    from rich.table import Table

    from lightscan.cli._common import console

    table = Table(
        title="per camera",
        title_justify="left",
        caption="all cameras: cloud.ply, every camera's points; fused: cloud_fused.ply, merged by uncertainty",
        caption_justify="left",
    )
    for col in ("camera", "points", "truth RMS mm", "truth median mm", "truth p99 mm"):
        table.add_column(col, justify="right")

    def fmt(stats: dict[str, Any], key: str) -> str:
        return f"{stats[key]:.4f}" if stats.get(key) is not None else "-"

    keys = ("truth_rms_error_mm", "truth_median_error_mm", "truth_p99_error_mm")
    for i, stats in enumerate(summary.per_camera):
        table.add_row(f"camera {i}", f"{stats.get('valid_pixels', 0):,}", *(fmt(stats, k) for k in keys))
    table.add_row("all cameras", f"{summary.n_points:,}", *(fmt(summary.stats, k) for k in keys))
    fusion = summary.stats.get("fusion") or {}
    if "n_points" in fusion:
        table.add_row("fused", f"{fusion['n_points']:,}", *(fmt(fusion, k) for k in keys))
    console.print(table)
    if "n_points" in fusion:
        sigma = fusion.get("median_sigma_mm")
        console.print(
            f"fused cloud: {fusion.get('n_merged', 0):,} points merged from several cameras, "
            f"{fusion.get('duplicates_removed', 0):,} duplicates removed"
            + (f", median uncertainty {sigma:.4f} mm" if sigma is not None else "")
        )
    gain = summary.stats.get("coverage_gain")
    if gain is not None:
        console.print(
            f"coverage gain over camera 0: {100 * gain:.1f} % "
            f"({summary.stats.get('points_new_vs_camera0', 0):,} points where camera 0 reconstructed nothing)"
        )


def reconstruct(
    captures: Annotated[
        Path,
        typer.Argument(
            help="Folder of captured frames (PNG/TIFF/BMP), in projection order; or a scan folder (with "
            "manifest.json): every camera it lists is reconstructed with the scan's codec (the codec options are "
            "ignored) and, unless --calibration is given, its rig.json."
        ),
    ],
    calibration: Annotated[
        Path | None,
        typer.Option(
            "--calibration",
            "-c",
            help="Rig calibration: lightscan JSON or OpenCV XML/YAML (e.g. SLStudio). Needed unless CAPTURES is a "
            "scan folder.",
        ),
    ] = None,
    out: Annotated[Path, typer.Option(help="Scan folder to create.")] = Path("scans/reconstruction"),
    layout: LayoutOpt = Layout.lightscan,
    codec: CodecOpt = CodecName.gray,
    axes: AxesOpt = Axes.u,
    inverse: InverseOpt = True,
    classify: ClassifyOpt = Classify.auto,
    min_contrast: ContrastOpt = None,
    steps: StepsOpt = 4,
    pitch: PitchOpt = 16.0,
    frequencies: FrequenciesOpt = 3,
    pattern: PatternOpt = "*.png",
    free_running: FreeRunningOpt = False,
    overwrite: OverwriteOpt = False,
    colour: Annotated[
        bool,
        typer.Option(
            "--colour/--grey",
            help="Keep colour frames as RGB (decoded from their grey levels; each point gets its colour in the "
            "white frame) or read them as grey. Scan folders keep what they hold.",
        ),
    ] = False,
    stereo_calibration: Annotated[
        list[Path] | None,
        typer.Option(
            "--stereo-calibration",
            help="Stereo mode: a two-camera calibration (OpenCV FileStorage YAML/XML with M1, D1, M2, D2, R, T, "
            "or a stereo.json; repeat for OpenCV's intrinsics.yml and extrinsics.yml). CAPTURES then holds cam0/ "
            "and cam1/; their pixels are matched through the decoded projector coordinates (--axes uv: both; u or "
            "v: one, along the epipolar line; --layout opencv: both) and triangulated camera to camera, so the "
            "projector needs no calibration.",
            rich_help_panel="Stereo mode",
        ),
    ] = None,
    projector_size: Annotated[
        str | None,
        typer.Option(
            "--projector-size",
            help="Stereo mode: the projector's resolution WIDTHxHEIGHT (e.g. 1280x800).",
            rich_help_panel="Stereo mode",
        ),
    ] = None,
    image_size: Annotated[
        str | None,
        typer.Option(
            "--image-size",
            help="Stereo mode: the cameras' resolution WIDTHxHEIGHT, for calibration files that do not store it.",
            rich_help_panel="Stereo mode",
        ),
    ] = None,
) -> None:
    """Reconstruct a point cloud from captures on disk with a calibration file, or a whole scan folder again.

    Stereo mode (--stereo-calibration): CAPTURES holds one folder of frames per camera (cam0/, cam1/);
    the output is a scan folder whose cloud.ply carries each point's ray residual and predicted sigma (mm).
    """
    from lightscan.calibrate.rig_file import load_rig_calibration
    from lightscan.scan.folder import MANIFEST_NAME
    from lightscan.scan.workflow import reconstruct_captures, reconstruct_scan

    if stereo_calibration:
        _reconstruct_stereo(
            captures,
            stereo_calibration,
            out,
            projector_size=projector_size,
            image_size=image_size,
            layout=layout,
            codec=codec,
            axes=axes,
            min_contrast=min_contrast,
            pattern=pattern,
            overwrite=overwrite,
        )
        return
    if (captures / MANIFEST_NAME).is_file():
        try:
            with progress() as report:
                summary = reconstruct_scan(
                    captures,
                    out,
                    calibration=calibration,
                    free_running=free_running,
                    overwrite=overwrite,
                    progress=report,
                )
        except LightscanError as exc:
            fail(exc)
        summary_table(summary, f"reconstruction of the scan {captures}")
        if summary.per_camera:
            camera_table(summary)
        return
    if not captures.is_dir():
        from lightscan._core.errors import MissingFileError

        what = "is a file" if captures.exists() else "does not exist"
        fail(MissingFileError(f"captures: expected a folder of frames or a scan folder, got {captures}, which {what}"))
    if calibration is None:
        raise typer.BadParameter(
            "a folder of frames needs --calibration (only a scan folder brings its own rig.json)",
            param_hint="--calibration",
        )
    try:
        calib = load_rig_calibration(calibration)
        size = calib.model.projector.size
        the_codec = _make_codec(
            layout, codec, size, axes, inverse, classify, min_contrast, FringeOptions(steps, pitch, frequencies)
        )
        with progress() as report:
            summary = reconstruct_captures(
                captures,
                calib,
                the_codec,
                out,
                pattern=pattern,
                free_running=free_running,
                overwrite=overwrite,
                colour=colour,
                progress=report,
            )
    except LightscanError as exc:
        fail(exc)
    summary_table(summary, f"reconstruction of {captures}")


def _reconstruct_stereo(
    captures: Path,
    calibration: list[Path],
    out: Path,
    *,
    projector_size: str | None,
    image_size: str | None,
    layout: Layout,
    codec: CodecName,
    axes: Axes,
    min_contrast: float | None,
    pattern: str,
    overwrite: bool,
) -> None:
    """``reconstruct --stereo-calibration``: parse, call :func:`lightscan.scan.stereo.reconstruct_stereo`, print."""
    from lightscan.scan.stereo import load_stereo_calibration, opencv_gray_codec, reconstruct_stereo

    if projector_size is None:
        raise typer.BadParameter(
            "stereo mode needs --projector-size WIDTHxHEIGHT (the projector is not calibrated)",
            param_hint="--projector-size",
        )
    size = parse_size(projector_size)
    cam_size = parse_size(image_size) if image_size is not None else None
    if layout is Layout.slstudio:
        raise typer.BadParameter(
            "stereo mode: expected --layout lightscan or opencv, got slstudio", param_hint="--layout"
        )
    try:
        if codec is not CodecName.gray:
            raise LightscanInputError(f"stereo mode: expected --codec gray, got {codec.value}")
        the_codec: Any
        if layout is Layout.opencv:
            the_codec = opencv_gray_codec(size, min_contrast=min_contrast)
        else:
            from lightscan.patterns.registry import codec_from_name

            extra = {} if min_contrast is None else {"min_contrast": min_contrast}
            the_codec = codec_from_name("gray", size, axes=axes.value, inverse=True, **extra)
        rig = load_stereo_calibration(calibration, image_size=cam_size)
        with progress() as report:
            summary = reconstruct_stereo(
                captures,
                rig,
                out,
                codec=the_codec,
                layout=layout.value,  # type: ignore[arg-type]
                pattern=pattern,
                overwrite=overwrite,
                progress=report,
            )
    except LightscanError as exc:
        fail(exc)
    summary_table(summary, f"stereo reconstruction of {captures}")
    from lightscan.cli._common import console

    stats = summary.stats
    if "median_ray_residual_mm" in stats:
        line = (
            f"ray residual: median {stats['median_ray_residual_mm']:.4f} mm, p99 {stats['p99_ray_residual_mm']:.4f} mm"
        )
        if "predicted_rms_sigma_mm" in stats:
            line += f"; predicted point sigma (RMS) {stats['predicted_rms_sigma_mm']:.4f} mm"
        console.print(line)


def decode(
    captures: Annotated[Path, typer.Argument(help="Folder of captured frames (PNG/TIFF/BMP), in projection order.")],
    projector_size: Annotated[
        str, typer.Option("--projector-size", help="Projector resolution WIDTHxHEIGHT, e.g. 1824x1140.")
    ],
    out: Annotated[Path, typer.Option(help="Folder to write the decoded maps into.")] = Path("scans/decoded"),
    layout: LayoutOpt = Layout.lightscan,
    codec: CodecOpt = CodecName.gray,
    axes: AxesOpt = Axes.u,
    inverse: InverseOpt = True,
    classify: ClassifyOpt = Classify.auto,
    min_contrast: ContrastOpt = None,
    steps: StepsOpt = 4,
    pitch: PitchOpt = 16.0,
    frequencies: FrequenciesOpt = 3,
    pattern: PatternOpt = "*.png",
    free_running: FreeRunningOpt = False,
    overwrite: OverwriteOpt = False,
) -> None:
    """Decode captures on disk to projector coordinates per camera pixel (no calibration needed)."""
    from lightscan.scan.workflow import decode_captures

    size = parse_size(projector_size)
    try:
        the_codec = _make_codec(
            layout, codec, size, axes, inverse, classify, min_contrast, FringeOptions(steps, pitch, frequencies)
        )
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
