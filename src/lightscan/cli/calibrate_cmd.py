"""``lightscan calibrate``: camera, projector and rig calibration from folders on disk or the virtual rig."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from lightscan.cli._common import LightscanError, console, fail, parse_size, progress

__all__ = ["register"]

calibrate_app = typer.Typer(
    name="calibrate",
    help="Calibrate a camera, a projector (with its camera) or a whole rig; write rig.json and a report.",
    no_args_is_help=True,
)


class BoardKind(StrEnum):
    checkerboard = "checkerboard"
    circles = "circles"
    asymmetric_circles = "asymmetric_circles"
    charuco = "charuco"


class LensPreset(StrEnum):
    standard = "standard"
    full = "full"
    slstudio = "slstudio"
    simple = "simple"


class Refinement(StrEnum):
    joint = "joint"
    separate = "separate"


class ReportFormat(StrEnum):
    markdown = "markdown"
    html = "html"


BoardOpt = Annotated[BoardKind, typer.Option(help="Board type.")]
ColumnsOpt = Annotated[
    int, typer.Option(help="Features per row: inner corners (checkerboard), circles, or squares (ChArUco).")
]
RowsOpt = Annotated[int, typer.Option(help="Features per column (same meaning as --columns).")]
PitchOpt = Annotated[float, typer.Option("--pitch-mm", help="Square side or circle spacing in mm.")]
MarkerOpt = Annotated[float | None, typer.Option("--marker-mm", help="ChArUco marker side in mm.")]
OutOpt = Annotated[Path, typer.Option(help="Output folder for the calibration file and the report.")]
CameraLensOpt = Annotated[LensPreset, typer.Option(help="Camera lens parameters to estimate.")]
ProjectorLensOpt = Annotated[LensPreset, typer.Option(help="Projector lens parameters to estimate.")]
RefineOpt = Annotated[Refinement, typer.Option(help="joint: bundle adjustment of both devices; separate: no.")]
FormatOpt = Annotated[ReportFormat, typer.Option("--report-format", help="Report as Markdown or HTML.")]
MinViewsOpt = Annotated[int, typer.Option(help="Fewest board views a calibration may use.")]
PatternOpt = Annotated[str, typer.Option(help="File name pattern of the images or frames.")]
OverwriteOpt = Annotated[bool, typer.Option(help="Allow writing into an existing, non-empty output folder.")]


def _options(
    board: BoardKind,
    columns: int,
    rows: int,
    pitch_mm: float,
    marker_mm: float | None,
    camera_lens: LensPreset,
    projector_lens: LensPreset,
    refine: Refinement,
    min_views: int,
) -> Any:
    from lightscan.calibrate.boards import Board
    from lightscan.calibrate.camera import LensModel
    from lightscan.calibrate.workflow import CalibrationOptions

    return CalibrationOptions(
        board=Board(board.value, columns, rows, pitch_mm, marker_mm),  # type: ignore[arg-type]
        camera_lens=LensModel.preset(camera_lens.value),
        projector_lens=LensModel.preset(projector_lens.value),
        refinement=refine.value,  # type: ignore[arg-type]
        min_views=min_views,
    )


def _print_run(run: Any, title: str) -> None:
    from lightscan.calibrate.camera import CameraCalibration

    table = Table(title=title, show_header=False, title_justify="left")
    res = run.result
    if isinstance(res, CameraCalibration):
        table.add_row("camera RMS", f"{res.rms_px:.4f} px")
        table.add_row("fx, fy", f"{res.camera.fx:.3f}, {res.camera.fy:.3f} px")
        table.add_row("cx, cy", f"{res.camera.cx:.3f}, {res.camera.cy:.3f} px")
        table.add_row("views used", ", ".join(res.view_names))
    else:
        table.add_row("camera RMS", f"{res.camera_rms_px:.4f} px")
        table.add_row("projector RMS", f"{res.projector_rms_px:.4f} px")
        table.add_row("stereo RMS", f"{res.stereo_rms_px:.4f} px")
        table.add_row("camera fx, fy", f"{res.camera.fx:.3f}, {res.camera.fy:.3f} px")
        table.add_row("projector fx, fy", f"{res.projector.fx:.3f}, {res.projector.fy:.3f} px")
        table.add_row("baseline", f"{res.baseline_mm:.3f} mm")
        table.add_row("views used", ", ".join(v.name for v in res.views))
    for name, why in run.not_used.items():
        table.add_row(f"not used: {name}", why)
    for key, value in run.extra.items():
        table.add_row(key.replace("_", " "), f"{value:.6g}" if isinstance(value, float) else str(value))
    if run.calibration_path is not None:
        table.add_row("calibration file", str(run.calibration_path))
    if run.report_path is not None:
        table.add_row("report", str(run.report_path))
    console.print(table)


@calibrate_app.command("camera")
def camera_cmd(
    folder: Annotated[Path, typer.Argument(help="Folder of board images (one per pose) or of sequence sub-folders.")],
    out: OutOpt = Path("calibration/camera"),
    board: BoardOpt = BoardKind.checkerboard,
    columns: ColumnsOpt = 13,
    rows: RowsOpt = 9,
    pitch_mm: PitchOpt = 10.0,
    marker_mm: MarkerOpt = None,
    camera_lens: CameraLensOpt = LensPreset.standard,
    min_views: MinViewsOpt = 3,
    pattern: PatternOpt = "*.png",
    report_format: FormatOpt = ReportFormat.markdown,
    overwrite: OverwriteOpt = False,
) -> None:
    """Calibrate a camera's intrinsics (Zhang's method) from board images."""
    from lightscan.calibrate.workflow import calibrate_camera_folder

    try:
        options = _options(
            board, columns, rows, pitch_mm, marker_mm, camera_lens, LensPreset.standard, Refinement.joint, min_views
        )
        with progress() as report:
            run = calibrate_camera_folder(
                folder,
                out,
                options=options,
                pattern=pattern,
                report_format=report_format.value,  # type: ignore[arg-type]
                overwrite=overwrite,
                progress=report,
            )
    except LightscanError as exc:
        fail(exc)
    _print_run(run, f"camera calibration from {folder}")


def _rig(
    folder: Path,
    projector_size: str,
    out: Path,
    board: BoardKind,
    columns: int,
    rows: int,
    pitch_mm: float,
    marker_mm: float | None,
    camera_lens: LensPreset,
    projector_lens: LensPreset,
    refine: Refinement,
    min_views: int,
    pattern: str,
    report_format: ReportFormat,
    overwrite: bool,
) -> None:
    from lightscan.calibrate.workflow import calibrate_rig_folder

    size = parse_size(projector_size)
    try:
        options = _options(board, columns, rows, pitch_mm, marker_mm, camera_lens, projector_lens, refine, min_views)
        with progress() as report:
            run = calibrate_rig_folder(
                folder,
                out,
                projector_size=size,
                options=options,
                pattern=pattern,
                report_format=report_format.value,  # type: ignore[arg-type]
                overwrite=overwrite,
                progress=report,
            )
    except LightscanError as exc:
        fail(exc)
    _print_run(run, f"rig calibration from {folder}")


ProjectorSizeOpt = Annotated[
    str, typer.Option("--projector-size", help="Projector resolution WIDTHxHEIGHT, e.g. 1824x1140.")
]
FolderArg = Annotated[
    Path, typer.Argument(help="Folder with one sub-folder of pattern frames per board pose (SLStudio's calseq*).")
]


@calibrate_app.command("rig")
def rig_cmd(
    folder: FolderArg,
    projector_size: ProjectorSizeOpt = "1824x1140",
    out: OutOpt = Path("calibration/rig"),
    board: BoardOpt = BoardKind.checkerboard,
    columns: ColumnsOpt = 13,
    rows: RowsOpt = 9,
    pitch_mm: PitchOpt = 10.0,
    marker_mm: MarkerOpt = None,
    camera_lens: CameraLensOpt = LensPreset.standard,
    projector_lens: ProjectorLensOpt = LensPreset.standard,
    refine: RefineOpt = Refinement.joint,
    min_views: MinViewsOpt = 3,
    pattern: PatternOpt = "*.png",
    report_format: FormatOpt = ReportFormat.markdown,
    overwrite: OverwriteOpt = False,
) -> None:
    """Calibrate the camera, the projector and their pose from phase-shift sequences (SLStudio layout)."""
    _rig(folder, projector_size, out, board, columns, rows, pitch_mm, marker_mm, camera_lens, projector_lens,
         refine, min_views, pattern, report_format, overwrite)  # fmt: skip


# The projector is calibrated as an inverse camera together with the camera that watched
# it, so "projector" is the same command as "rig" under the name a user looks for.
calibrate_app.command(
    "projector",
    help="Calibrate the projector as an inverse camera (with the camera that watched it; writes the rig file).",
)(rig_cmd)


@calibrate_app.command("virtual")
def virtual_cmd(
    out: OutOpt = Path("calibration/virtual"),
    views: Annotated[int, typer.Option(help="Number of board poses to render.")] = 10,
    scale: Annotated[float, typer.Option(help="Resolution scale of the default virtual rig (0.5: 640x512).")] = 0.5,
    refine: RefineOpt = Refinement.joint,
    seed: Annotated[int, typer.Option(help="Seed of the poses and the camera noise.")] = 0,
    report_format: FormatOpt = ReportFormat.markdown,
    overwrite: OverwriteOpt = False,
) -> None:
    """Calibrate the built-in virtual rig live (a 9x7 checkerboard under Gray codes) and compare with the truth."""
    from lightscan.calibrate.boards import Board
    from lightscan.calibrate.workflow import CalibrationOptions, calibrate_virtual
    from lightscan.sim.default_rig import scaled_rig_model

    try:
        options = CalibrationOptions(board=Board("checkerboard", 9, 7, 12.0), refinement=refine.value)  # type: ignore[arg-type]
        with progress() as report:
            run = calibrate_virtual(
                out,
                rig=scaled_rig_model(scale),
                n_views=views,
                options=options,
                rng=seed,
                report_format=report_format.value,  # type: ignore[arg-type]
                overwrite=overwrite,
                progress=report,
            )
    except LightscanError as exc:
        fail(exc)
    _print_run(run, "virtual rig calibration")


def register(app: typer.Typer) -> None:
    """Add ``lightscan calibrate`` (camera, projector, rig, virtual) to ``app``."""
    app.add_typer(calibrate_app, name="calibrate")
