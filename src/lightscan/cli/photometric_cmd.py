"""``lightscan photometric calibrate | measure | live``: two-colour LED depth, the virtual LED rig by default."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from lightscan.cli._common import LightscanError, console, fail, progress

__all__ = ["register"]

photometric_app = typer.Typer(
    help="Two-colour LED depth: road relief from the red/blue ratio of one RGB camera.", no_args_is_help=True
)

_RIG_FILE = "led_rig.json"


def _load(cal_dir: Path):
    from lightscan._core.errors import FileFormatError, MissingFileError
    from lightscan.photometric.calibrate import load_calibration
    from lightscan.sim.led_rig import LedRig

    cal = load_calibration(cal_dir)
    rig_path = cal_dir / _RIG_FILE
    if not rig_path.is_file():
        raise MissingFileError(f"calibration: expected {_RIG_FILE} in {str(cal_dir)!r} (written by calibrate)")
    try:
        rig = LedRig.from_dict(json.loads(rig_path.read_text()))
    except ValueError as exc:
        raise FileFormatError(f"{rig_path}: not a LED rig file ({exc})") from exc
    return rig, cal


@photometric_app.command("calibrate")
def calibrate_cmd(
    out: Annotated[Path, typer.Argument(help="New folder for the calibration (calibration.json, normalization.npz).")],
    size: Annotated[str, typer.Option(help="Resolution: 800x600, 1360x768, 1920x1080 or 1920x1200.")] = "800x600",
    seed: Annotated[int, typer.Option(help="Noise and road patch of the calibration frames.")] = 0,
    overwrite: Annotated[bool, typer.Option(help="Write into an existing non-empty folder.")] = False,
) -> None:
    """Balance the LEDs on a white plate, fit the ratio -> slope curve on tilted plates, normalize on the empty road."""
    from lightscan._core.files import atomic_write_text, ensure_new_dir
    from lightscan.photometric.calibrate import save_calibration
    from lightscan.photometric.virtual import balance_virtual_rig, virtual_calibration, virtual_slope_curve
    from lightscan.sim.led_rig import LedRig

    try:
        folder = ensure_new_dir(out, overwrite=overwrite)
        rig, balance = balance_virtual_rig(LedRig.preset(size), rng=seed)
        with progress() as report:
            curve = virtual_slope_curve(rig, rng=seed + 1, on_progress=lambda d, t: report("tilted plates", d, t))
        cal = virtual_calibration(rig, rng=seed + 2, curve=curve)
        save_calibration(folder, cal, overwrite=True)
        atomic_write_text(folder / _RIG_FILE, json.dumps(rig.to_dict(), indent=2), overwrite=overwrite)
    except LightscanError as exc:
        fail(exc)
    table = Table(title=f"LED calibration {size}", show_header=False, title_justify="left")
    table.add_row("white reference red / blue", f"{balance.red_level_dn:.1f} / {balance.blue_level_dn:.1f} DN")
    table.add_row("blue array power", f"x {rig.blue.power / rig.red.power:.3f} of the red one")
    table.add_row("pixel size", f"{cal.pixel_mm:.4f} mm")
    table.add_row("slope curve", f"{len(curve.slopes)} tilts x {len(curve.heights_mm)} heights x {curve.n_bins} bands")
    table.add_row("published slope gain", f"{cal.rowwise_gain:.4f} per unit of blue/red")
    table.add_row("paint tolerance", f"{cal.paint_log_tolerance:.3f} (ln of brightness)")
    table.add_row("written", str(folder))
    console.print(table)


@photometric_app.command("measure")
def measure_cmd(
    calibration: Annotated[Path, typer.Argument(help="Folder written by 'lightscan photometric calibrate'.")],
    out: Annotated[Path, typer.Option(help="New folder for height.npz, level_map.png, height_mesh.ply, summary.json.")],
    scene: Annotated[
        str, typer.Option(help="Virtual scene: flat, block, gutter, bump, potholes, cracks, paint, wet.")
    ] = "block",
    frame: Annotated[Path | None, typer.Option(help="An RGB image to measure instead of a virtual scene.")] = None,
    algorithm: Annotated[str, typer.Option(help="improved or rowwise (the published row-by-row method).")] = "improved",
    seed: Annotated[int, typer.Option(help="Road patch and noise of the virtual frame.")] = 1,
    overwrite: Annotated[bool, typer.Option(help="Write into an existing non-empty folder.")] = False,
) -> None:
    """Measure one frame: the height map, the colour map (green = reference level, blue below), a 3-D mesh."""
    import cv2
    import numpy as np

    from lightscan._core.errors import FileFormatError, InputError, MissingFileError
    from lightscan._core.files import atomic_path, atomic_write_text, ensure_new_dir
    from lightscan._core.validation import check_choice
    from lightscan.photometric.depth import measure_height
    from lightscan.photometric.evaluate import measured_object_height
    from lightscan.photometric.output import save_level_map, write_height_mesh
    from lightscan.photometric.rowwise import RowwiseParams, rowwise_height
    from lightscan.photometric.virtual import virtual_frame
    from lightscan.sim.led_scenes import led_scene

    try:
        check_choice(algorithm, ("improved", "rowwise"), "algorithm")
        rig, cal = _load(calibration)
        truth = None
        if frame is not None:
            if not frame.is_file():
                raise MissingFileError(f"frame: {str(frame)!r} does not exist")
            bgr = cv2.imread(str(frame), cv2.IMREAD_COLOR)
            if bgr is None:
                raise FileFormatError(f"frame: OpenCV cannot read {str(frame)!r} as an image")
            image = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
            source = str(frame)
        else:
            sc = led_scene(scene, rig, rng=seed)
            image = virtual_frame(rig, sc, rng=seed)
            truth = sc.height_mm
            source = f"virtual {scene} (seed {seed})"
        if image.shape[:2] != cal.shape:
            raise InputError(
                f"frame: expected the calibration's size {cal.shape[1]}x{cal.shape[0]}, got {image.shape[1]}x{image.shape[0]}"
            )
        if algorithm == "improved":
            res = measure_height(image, cal)
            height, valid = res.height_mm, res.valid
        else:
            th = rowwise_height(
                image, cal.rowwise_normalization, RowwiseParams(pixel_mm=cal.pixel_mm, slope_gain=cal.rowwise_gain)
            )
            height, valid = th.height_mm.astype(np.float32), np.ones(cal.shape, bool)
        folder = ensure_new_dir(out, overwrite=overwrite)
        with atomic_path(folder / "height.npz", overwrite=overwrite) as tmp:
            np.savez_compressed(tmp, height_mm=height, valid=valid)
        save_level_map(folder / "level_map.png", height, valid, overwrite=overwrite)
        write_height_mesh(folder / "height_mesh.ply", height, cal.pixel_mm, valid, step_px=2, overwrite=overwrite)
        summary: dict[str, object] = {
            "version": 1,
            "source": source,
            "algorithm": algorithm,
            "min_height_mm": float(np.min(height[valid])) if valid.any() else None,
            "max_height_mm": float(np.max(height[valid])) if valid.any() else None,
            "masked_fraction": float(1 - valid.mean()),
        }
        if truth is not None and float(np.abs(truth).max()) > 1.0:
            summary["object_height_mm"] = measured_object_height(height, truth)
            summary["object_real_mm"] = float(truth.flat[np.argmax(np.abs(truth))])
        if truth is not None:
            summary["mean_abs_error_mm"] = float(np.mean(np.abs(height - truth)[valid]))
        atomic_write_text(folder / "summary.json", json.dumps(summary, indent=2), overwrite=overwrite)
    except LightscanError as exc:
        fail(exc)
    table = Table(title=f"photometric measure ({algorithm})", show_header=False, title_justify="left")
    table.add_row("frame", source)
    for key in ("min_height_mm", "max_height_mm", "object_height_mm", "object_real_mm", "mean_abs_error_mm"):
        if summary.get(key) is not None:
            table.add_row(key.replace("_", " "), f"{summary[key]:.2f}")
    table.add_row("masked (paint, glare)", f"{100 * float(summary['masked_fraction']):.2f} %")  # type: ignore[arg-type]
    table.add_row("written", str(folder))
    console.print(table)


def _open_live_camera(spec: str, width: int, height: int):
    """A real camera for ``live``: an index, /dev/videoN, genicam:N or a device name from ``lightscan devices``."""
    import cv2

    from lightscan._core.types import ImageSize
    from lightscan.rig.cameras import list_cameras
    from lightscan.scan import hardware

    text = spec.strip()
    if text and not text.isdigit() and not text.startswith(("genicam:", "/dev/")):
        named = [c for c in list_cameras() if c.name.strip().lower() == text.lower()]
        if named:
            text = named[0].id
    level = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)  # the red line says it; no backend chatter
    try:
        if text.startswith("genicam:"):
            return hardware.open_camera(text)
        if text.isdigit() or text.startswith("/dev/"):  # a device: ask for the calibration's resolution
            return hardware.open_camera(text, grey=False, size=ImageSize(width, height))
        return hardware.open_camera(text, grey=False)  # a video file or an image folder, read as fast as it goes
    finally:
        cv2.utils.logging.setLogLevel(level)


@photometric_app.command("live")
def live_cmd(
    calibration: Annotated[Path, typer.Argument(help="Folder written by 'lightscan photometric calibrate'.")],
    camera: Annotated[
        str | None,
        typer.Option(
            help="A real camera, measured in real time: an index (0), /dev/videoN, genicam:N or its name "
            "(see 'lightscan devices'). Default: the virtual rig."
        ),
    ] = None,
    video: Annotated[
        Path | None, typer.Option(help="A video file to play as the camera on the camera's clock.")
    ] = None,
    frames: Annotated[
        int | None,
        typer.Option(help="Frames to stream (virtual rig and video: default 90; a camera: until Ctrl-C)."),
    ] = None,
    seconds: Annotated[float | None, typer.Option(help="With --camera: stop after this many seconds.")] = None,
    source_fps: Annotated[
        float | None,
        typer.Option(help="The camera's frame rate (1/s); default 30, or measured from a real camera's frames."),
    ] = None,
    frame_length_m: Annotated[
        float, typer.Option(help="Field length along the travel (m) for the platform speed.")
    ] = 1.0,
    scenes: Annotated[
        str, typer.Option(help="Virtual scenes the platform drives over, comma-separated.")
    ] = "flat,block,gutter,potholes",
    report: Annotated[Path | None, typer.Option(help="Write the stream report as JSON here.")] = None,
    overwrite: Annotated[bool, typer.Option(help="Replace an existing report.")] = False,
) -> None:
    """Measure a stream frame by frame: FPS readout, dropped frames, platform speed (Ctrl-C stops a camera)."""
    import itertools

    from rich.progress import BarColumn, Progress, TextColumn

    from lightscan._core.errors import InputError, OutputExistsError
    from lightscan._core.files import atomic_write_text
    from lightscan.photometric.depth import measure_height
    from lightscan.photometric.video import run_live, run_stream, video_frames
    from lightscan.photometric.virtual import virtual_frame

    cam = None
    try:
        if frames is not None and frames < 1:
            raise InputError(f"frames: expected at least 1, got {frames}")
        if camera is not None and video is not None:
            raise InputError("camera, video: expected one source, got both --camera and --video")
        if seconds is not None and camera is None:
            raise InputError("seconds: expected together with --camera (a virtual or video stream counts --frames)")
        if report is not None and report.exists() and not overwrite:
            raise OutputExistsError(f"report: {str(report)!r} exists (pass --overwrite to replace it)")
        rig, cal = _load(calibration)
        height, width = cal.shape
        if camera is not None:
            cam = _open_live_camera(camera, width, height)
            if (cam.size.width, cam.size.height) != (width, height):
                raise InputError(
                    f"camera: expected the calibration's size {width}x{height}, the camera delivers "
                    f"{cam.size.width}x{cam.size.height}"
                )
            if "auto_exposure" in getattr(cam, "refused", ()):
                console.print(
                    "[yellow]warning: the camera refused to switch auto exposure off; heights drift when it "
                    "re-adjusts[/yellow]"
                )
            total = frames
        else:
            total = frames if frames is not None else 90
            if video is not None:
                stream = video_frames(str(video), limit=total)
            else:
                names = [s.strip() for s in scenes.split(",") if s.strip()]
                if not names:
                    raise InputError(f"scenes: expected at least one scene name, got {scenes!r}")
                pool = [virtual_frame(rig, n, rng=k) for k, n in enumerate(names)]
                stream = itertools.islice(itertools.cycle(pool), total)
        measure_height(virtual_frame(rig, "flat", rng=0), cal)  # compile and build the tables before the clock runs
        with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                      TextColumn("{task.fields[fps]}"), console=console) as bar:  # fmt: skip
            task = bar.add_task("live" if cam is None else "live (Ctrl-C stops)", total=total, fps="")

            def readout(i: int, _result: object, fps: float) -> None:
                bar.update(task, completed=i + 1, fps=f"{fps:6.1f} FPS")

            if cam is not None:
                rep = run_live(cam, cal, frames=frames, seconds=seconds, source_fps=source_fps,
                               frame_length_m=frame_length_m, on_result=readout)  # fmt: skip
            else:
                rep = run_stream(stream, cal, source_fps=30.0 if source_fps is None else source_fps,
                                 frame_length_m=frame_length_m, on_result=readout)  # fmt: skip
            bar.update(task, completed=rep.frames_in)
        if report is not None:
            atomic_write_text(report, json.dumps(rep.to_dict(), indent=2), overwrite=overwrite)
    except LightscanError as exc:
        fail(exc)
    finally:
        if cam is not None and hasattr(cam, "close"):
            cam.close()
    table = Table(title="photometric live", show_header=False, title_justify="left")
    if rep.interrupted:
        table.add_row("stopped", "by Ctrl-C")
    table.add_row("frames in / measured / dropped", f"{rep.frames_in} / {rep.frames_measured} / {rep.frames_dropped}")
    table.add_row("measuring", f"{rep.measure_fps:.1f} FPS")
    table.add_row("output", f"{rep.output_fps:.1f} FPS of a {rep.source_fps:.3g} FPS camera")
    table.add_row("mean latency", f"{rep.mean_latency_ms:.1f} ms")
    table.add_row(
        "platform speed",
        f"{rep.platform_speed_kmh:.1f} km/h ({rep.frame_length_m:g} m frame, two frames per frame length)",
    )
    console.print(table)


def register(app: typer.Typer) -> None:
    """Add ``photometric`` to the lightscan app."""
    app.add_typer(photometric_app, name="photometric")
