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
CircleCorrectionOpt = Annotated[
    bool,
    typer.Option(
        "--circle-correction/--no-circle-correction",
        help="Circle grids: correct the perspective bias of the circle centres and recalibrate.",
    ),
]


AdviseOpt = Annotated[
    bool,
    typer.Option(
        "--advise",
        help="Print the 3 board poses that would most reduce the worst-case length uncertainty "
        "(always shown when the calibration is weakly constrained).",
    ),
]


def _cross_validate_opt(default_text: str) -> Any:
    return typer.Option(
        "--cross-validate/--no-cross-validate",
        help=f"Hold out each view in turn and measure it with the calibration of the others ({default_text}).",
    )


def _print_trust(run: Any) -> None:
    """The self-check per view, the cross-validation verdict and the advised poses."""
    trust = getattr(run, "trust", None)
    if trust is None:
        return
    table = Table(
        title="3-D self-check (corner RMS, scale error, flatness RMS; held-out: measured without the view)",
        title_justify="left",
    )
    for h in ("view", "corner µm", "scale ppm", "flat µm", "held-out µm", "held-out ppm"):
        table.add_column(h, no_wrap=True)
    held: dict[str, Any] = (
        {} if trust.cross_validation is None else {v.name: v.board for v in trust.cross_validation.views}
    )
    for b in trust.self_check.views:
        out_b = held.get(b.name)
        table.add_row(
            b.name,
            f"{b.corner_rms_um:.1f}",
            f"{b.scale_error_ppm:+.0f}",
            f"{b.flatness_rms_um:.1f}",
            "" if out_b is None else f"{out_b.corner_rms_um:.1f}",
            "" if out_b is None else f"{out_b.scale_error_ppm:+.0f}",
        )
    console.print(table)
    cv = trust.cross_validation
    if cv is not None:
        if cv.weakly_constrained:
            from rich.text import Text

            console.print(Text.assemble(("weakly constrained: ", "yellow"), "; ".join(cv.reasons)))
        else:
            console.print(f"cross-validation ({cv.n_folds} folds): well constrained")
    if trust.advice is not None:
        adv = Table(
            title=f"board poses to add (worst-case length uncertainty now "
            f"{trust.advice.current_worst_length_std_um:.1f} µm)",
            title_justify="left",
        )
        for h in ("rank", "pose", "then (µm)"):
            adv.add_column(h)
        for k, c in enumerate(trust.advice.advised):
            adv.add_row(str(k + 1), c.describe(), f"{c.predicted_worst_length_std_um:.1f}")
        console.print(adv)
    for note in trust.notes:
        console.print(note)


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
    circle_correction: bool = True,
) -> Any:
    from lightscan._core.boards import Board
    from lightscan.calibrate.camera import LensModel
    from lightscan.calibrate.workflow import CalibrationOptions

    return CalibrationOptions(
        board=Board(board.value, columns, rows, pitch_mm, marker_mm),  # type: ignore[arg-type]
        camera_lens=LensModel.preset(camera_lens.value),
        projector_lens=LensModel.preset(projector_lens.value),
        refinement=refine.value,  # type: ignore[arg-type]
        min_views=min_views,
        circle_correction=circle_correction,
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


def _print_multi_run(run: Any, title: str) -> None:
    """A table of the devices (RMS, intrinsics, views), one of their errors against the truth (virtual rig), the rest."""
    import numpy as np

    res = run.result
    table = Table(title=title, title_justify="left")
    for h in ("device", "RMS (px)", "fx (px)", "fy (px)", "cx (px)", "cy (px)", "views used"):
        table.add_column(h, no_wrap=True)
    proj_views = "+".join(str(sum(1 for e in errs if e.n_projector_points)) for errs in res.camera_view_errors)
    devices = [(f"camera {i}", cam, res.camera_rms_px[i], str(len(res.camera_view_errors[i])))
               for i, cam in enumerate(res.rig.cameras)]  # fmt: skip
    devices.append(("projector", res.rig.projector, res.projector_rms_px, proj_views))
    for name, m, rms, n_views in devices:
        table.add_row(name, f"{rms:.4f}", f"{m.fx:.3f}", f"{m.fy:.3f}", f"{m.cx:.3f}", f"{m.cy:.3f}", n_views)
    console.print(table)
    if run.truth:
        truth = Table(title="errors against the true rig (pos., rot.: in camera 0's frame)", title_justify="left")
        for h in ("device", "fx (%)", "fy (%)", "cx (px)", "cy (px)", "pos. (mm)", "rot. (deg)"):
            truth.add_column(h, no_wrap=True)
        for t in run.truth:
            truth.add_row(t.device, f"{t.fx_error_pct:+.4f}", f"{t.fy_error_pct:+.4f}", f"{t.cx_error_px:+.3f}",
                          f"{t.cy_error_px:+.3f}", f"{t.position_error_mm:.4f}", f"{t.rotation_error_deg:.4f}")  # fmt: skip
        console.print(truth)
    rest = Table(show_header=False)
    rest.add_row("stereo RMS", f"{res.stereo_rms_px:.4f} px")
    for i in range(len(res.rig.cameras)):
        rest.add_row(f"camera {i} to projector", f"{np.linalg.norm(res.rig.proj_from_cam(i).translation_mm):.3f} mm")
    for name, why in run.not_used.items():
        rest.add_row(f"not used: {name}", why)
    for key, value in run.extra.items():
        rest.add_row(key.replace("_", " "), f"{value:.6g}" if isinstance(value, float) else str(value))
    if run.calibration_path is not None:
        rest.add_row("calibration file", str(run.calibration_path))
    if run.report_path is not None:
        rest.add_row("report", str(run.report_path))
    console.print(rest)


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
    circle_correction: CircleCorrectionOpt = True,
) -> None:
    """Calibrate a camera's intrinsics (Zhang's method) from board images."""
    from lightscan.calibrate.workflow import calibrate_camera_folder

    try:
        options = _options(
            board, columns, rows, pitch_mm, marker_mm, camera_lens, LensPreset.standard, Refinement.joint, min_views,
            circle_correction,
        )  # fmt: skip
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
    cameras: int | None = None,
    circle_correction: bool = True,
    cross_validate: bool = True,
    advise: bool = False,
) -> None:
    from lightscan.calibrate.multi_workflow import calibrate_multi_rig_folder, find_camera_folders
    from lightscan.calibrate.workflow import calibrate_rig_folder

    size = parse_size(projector_size)
    try:
        options = _options(
            board, columns, rows, pitch_mm, marker_mm, camera_lens, projector_lens, refine, min_views, circle_correction
        )
        multi = bool(find_camera_folders(folder, cameras))
        calibrate = calibrate_multi_rig_folder if multi else calibrate_rig_folder
        kwargs: dict[str, Any] = (
            {"n_cameras": cameras} if multi else {"cross_validate": cross_validate, "advise": advise}
        )
        with progress() as report:
            run = calibrate(
                folder,
                out,
                projector_size=size,
                options=options,
                pattern=pattern,
                report_format=report_format.value,  # type: ignore[arg-type]
                overwrite=overwrite,
                progress=report,
                **kwargs,
            )
    except LightscanError as exc:
        fail(exc)
    if multi:
        _print_multi_run(run, f"multi-camera rig calibration from {folder}")
    else:
        _print_run(run, f"rig calibration from {folder}")
        _print_trust(run)


ProjectorSizeOpt = Annotated[
    str, typer.Option("--projector-size", help="Projector resolution WIDTHxHEIGHT, e.g. 1824x1140.")
]
FolderArg = Annotated[
    Path,
    typer.Argument(
        help="Folder with one sub-folder of pattern frames per board pose (SLStudio's calseq*), "
        "or with one such folder per camera: cam0/, cam1/, ..."
    ),
]
RigCamerasOpt = Annotated[
    int | None,
    typer.Option(
        "--cameras",
        min=1,
        help="Cameras of a multi-camera folder (cam0/, cam1/, ...); default: the cam* folders found.",
    ),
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
    cameras: RigCamerasOpt = None,
    circle_correction: CircleCorrectionOpt = True,
    cross_validate: Annotated[bool, _cross_validate_opt("default: on")] = True,
    advise: AdviseOpt = False,
) -> None:
    """Calibrate the camera(s), the projector and their poses from phase-shift sequences (SLStudio layout).

    A folder with cam0/, cam1/, ... sub-folders (the same sequence names in each) is calibrated
    as one rig: every camera and the projector in camera 0's frame. A single-camera rig is
    checked in 3-D: every board triangulated and compared with the board, each view measured
    by the calibration of the others, the uncertainty over the volume (trust.json, report).
    """
    _rig(folder, projector_size, out, board, columns, rows, pitch_mm, marker_mm, camera_lens, projector_lens,
         refine, min_views, pattern, report_format, overwrite, cameras, circle_correction, cross_validate,
         advise)  # fmt: skip


# The projector is calibrated as an inverse camera together with the camera that watched
# it, so "projector" is the same command as "rig" under the name a user looks for.
calibrate_app.command(
    "projector",
    help="Calibrate the projector as an inverse camera (with the camera that watched it; writes the rig file).",
)(rig_cmd)


class VirtualBoard(StrEnum):
    checkerboard = "checkerboard"
    circles = "circles"
    asymmetric_circles = "asymmetric_circles"


_METHOD_TEXT = {
    "corners": "corners",
    "circles_as_corners": "circles as corners",
    "circles": "circles, ring",
    "circles_corrected": "circles, ring+corr.",
}


def _compare_boards(scale: float, views: int, refine: Refinement, seed: int) -> None:
    from lightscan.calibrate.workflow import CalibrationOptions, compare_boards
    from lightscan.sim.default_rig import scaled_rig_model

    try:
        with progress() as report:
            cmp = compare_boards(
                rig=scaled_rig_model(scale),
                n_views=views,
                options=CalibrationOptions(refinement=refine.value),  # type: ignore[arg-type]
                rng=seed,
                progress=report,
            )
    except LightscanError as exc:
        fail(exc)
    features = Table(
        title=f"feature errors against the truth, px ({cmp.n_views} poses, same noise for both boards)",
        title_justify="left",
    )
    calib = Table(
        title="the calibrations (camera / projector): reprojection RMS, focal and principal point errors",
        title_justify="left",
    )
    for h in ("codec", "features", "cam. RMS", "cam. p95", "proj. RMS", "proj. p95"):
        features.add_column(h, no_wrap=True)
    for h in ("codec", "features", "RMS (px)", "focal (%)", "pr. pt (px)"):
        calib.add_column(h, no_wrap=True)
    for r in cmp.rows:
        what = _METHOD_TEXT[r.method]
        features.add_row(r.codec, what, f"{r.camera_feature_rms_px:.4f}", f"{r.camera_feature_p95_px:.4f}",
                         f"{r.projector_feature_rms_px:.4f}", f"{r.projector_feature_p95_px:.4f}")  # fmt: skip
        calib.add_row(
            r.codec,
            what,
            f"{r.camera_rms_px:.4f}/{r.projector_rms_px:.4f}",
            f"{100 * r.camera_focal_rel_error:.4f}/{100 * r.projector_focal_rel_error:.4f}",
            f"{r.camera_principal_error_px:.3f}/{r.projector_principal_error_px:.3f}",
        )
    console.print(features)
    console.print(calib)


@calibrate_app.command("virtual")
def virtual_cmd(
    out: OutOpt = Path("calibration/virtual"),
    views: Annotated[int, typer.Option(help="Number of board poses to render.")] = 10,
    scale: Annotated[float, typer.Option(help="Resolution scale of the default virtual rig (0.5: 640x512).")] = 0.5,
    refine: RefineOpt = Refinement.joint,
    seed: Annotated[int, typer.Option(help="Seed of the poses and the camera noise.")] = 0,
    report_format: FormatOpt = ReportFormat.markdown,
    overwrite: OverwriteOpt = False,
    cameras: Annotated[
        int,
        typer.Option(
            min=1,
            max=4,
            help="Cameras of the virtual rig (2: the second mirrors the first about the projector; "
            "3 and 4: cameras above and below the projector).",
        ),
    ] = 1,
    board: Annotated[
        VirtualBoard, typer.Option(help="Board type (rendered under the codes).")
    ] = VirtualBoard.checkerboard,
    columns: Annotated[int, typer.Option(help="Features per row: inner corners or circles.")] = 9,
    rows: Annotated[int, typer.Option(help="Features per column (asymmetric grids: the number of rows).")] = 7,
    pitch_mm: PitchOpt = 12.0,
    circle_correction: CircleCorrectionOpt = True,
    compare_boards: Annotated[
        bool,
        typer.Option(
            "--compare-boards",
            help="Instead of one calibration: checkerboard corners vs circle-grid centres under the phase "
            "calibration codec and the Gray code (same poses, same noise), against the truth; writes nothing.",
        ),
    ] = False,
    cross_validate: Annotated[bool, _cross_validate_opt("default: off")] = False,
    advise: AdviseOpt = False,
) -> None:
    """Calibrate the built-in virtual rig live (a board under Gray codes) and compare with the truth."""
    from lightscan._core.boards import Board
    from lightscan.calibrate.multi_workflow import calibrate_virtual_multi
    from lightscan.calibrate.workflow import CalibrationOptions, calibrate_virtual
    from lightscan.sim.default_rig import scaled_rig_model

    if compare_boards:
        _compare_boards(scale, views, refine, seed)
        return
    try:
        options = CalibrationOptions(
            board=Board(board.value, columns, rows, pitch_mm),  # type: ignore[arg-type]
            refinement=refine.value,  # type: ignore[arg-type]
            circle_correction=circle_correction,
        )
        calibrate = calibrate_virtual if cameras == 1 else calibrate_virtual_multi
        kwargs: dict[str, Any] = {"cross_validate": cross_validate, "advise": advise} if cameras == 1 else {}
        with progress() as report:
            run = calibrate(
                out,
                rig=scaled_rig_model(scale, n_cameras=cameras),
                n_views=views,
                options=options,
                rng=seed,
                report_format=report_format.value,  # type: ignore[arg-type]
                overwrite=overwrite,
                progress=report,
                **kwargs,
            )
    except LightscanError as exc:
        fail(exc)
    if cameras == 1:
        _print_run(run, "virtual rig calibration")
        _print_trust(run)
    else:
        _print_multi_run(run, f"virtual {cameras}-camera rig calibration")


def register(app: typer.Typer) -> None:
    """Add ``lightscan calibrate`` (camera, projector, rig, virtual) to ``app``."""
    app.add_typer(calibrate_app, name="calibrate")
