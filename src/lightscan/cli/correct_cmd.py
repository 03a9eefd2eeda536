"""``lightscan correct``: projector geometric correction — detect the boards, pre-warp images and videos, live mode."""

from __future__ import annotations

import math
import time
from contextlib import ExitStack
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from lightscan.cli._common import LightscanError, console, fail, parse_size, progress

__all__ = ["register"]

correct_app = typer.Typer(
    name="correct",
    help=(
        "Projector geometric correction: find the boards (sensor boards or a camera), then pre-warp images and "
        "videos so that they land undistorted on every board. The virtual rig (two boards) is the default."
    ),
    no_args_is_help=True,
)


class Method(StrEnum):
    sensors = "sensors"
    camera = "camera"


class Fit(StrEnum):
    letterbox = "letterbox"
    stretch = "stretch"


ProjectorSizeOpt = Annotated[str, typer.Option("--projector-size", help="Virtual projector size WIDTHxHEIGHT.")]
BitsOpt = Annotated[int, typer.Option(min=1, max=16, help="Gray-code frames per axis (8: +-4 px on 1024 px).")]
RefineOpt = Annotated[bool, typer.Option("--refine/--no-refine", help="Add phase-shift frames for sub-pixel corners.")]
SeedOpt = Annotated[int, typer.Option(help="Noise seed of the virtual sensors and camera.")]
OverwriteOpt = Annotated[bool, typer.Option(help="Replace an existing output.")]


def _virtual_model(size_text: str) -> Any:
    from lightscan._core.types import ImageSize
    from lightscan.sim import default_rig_model

    size = parse_size(size_text)
    return default_rig_model(camera_size=ImageSize(640, 512), projector_size=size)


def _camera_rig(model: Any, seed: int) -> Any:
    """The default scene's boards with markers, seen by a camera wide enough for both boards."""
    import numpy as np

    from lightscan._core.types import ImageSize
    from lightscan.correct.camera_detect import MarkerBoardObject
    from lightscan.correct.live import default_virtual_boards
    from lightscan.geometry.camera import CameraModel
    from lightscan.geometry.pose import Pose
    from lightscan.geometry.rig_model import RigModel
    from lightscan.sim import Scene, make_virtual_rig

    camera = CameraModel.from_fov(
        ImageSize(800, 600), fov_x_rad=2 * math.atan(260 / 500), distortion=(-0.05, 0, 0, 0, 0)
    )
    wide = RigModel(
        model.projector,
        (camera,),
        model.proj_from_world,
        (Pose.look_at((0.0, 0.0, 0.0), (-20.0, 0.0, 500.0)).inverse(),),
    )
    placed = default_virtual_boards(wide)
    scene = Scene(tuple(MarkerBoardObject(p.board, p.world_from_board) for p in placed))
    rig = make_virtual_rig(scene, model=wide, rng=np.random.default_rng(seed))
    return rig, placed


@correct_app.command()
def detect(
    out: Annotated[Path, typer.Option(help="Detection JSON file to write.")] = Path("detection.json"),
    method: Annotated[
        Method, typer.Option(help="sensors: light sensors in the boards' corners; camera: ArUco markers + Gray code.")
    ] = Method.sensors,
    projector_size: ProjectorSizeOpt = "1024x768",
    bits: BitsOpt = 8,
    refine: RefineOpt = False,
    seed: SeedOpt = 0,
    serial: Annotated[
        str | None,
        typer.Option(help="Real sensor boards on this serial port (/dev/ttyUSB0, COM3) instead of the virtual ones."),
    ] = None,
    boards: Annotated[
        Path | None, typer.Option(help="With --serial: JSON list of the boards (board_id, width_mm, height_mm).")
    ] = None,
    projector: Annotated[str, typer.Option(help="With --serial: the projector's display index, or 'preview'.")] = "1",
    settle: Annotated[
        float, typer.Option(min=0.0, help="With --serial: wait after each frame before sampling (s).")
    ] = 0.05,
    overwrite: OverwriteOpt = False,
) -> None:
    """Find the boards and write their corners' projector coordinates as JSON (the virtual scene's two boards by default)."""
    import numpy as np

    try:
        if out.exists() and not overwrite:
            from lightscan._core.errors import OutputExistsError

            raise OutputExistsError(f"out: {str(out)!r} already exists; pass --overwrite to replace it")
        truth: dict[int, np.ndarray] = {}
        if serial is not None:
            result = _detect_hardware(serial, boards, projector, bits, refine, settle)
            method = Method.sensors
        elif method is Method.sensors:
            model = _virtual_model(projector_size)
            from lightscan.correct.live import VirtualDetector

            detector = VirtualDetector(model, bits=bits, refine=refine, rng=seed)
            with progress() as report:
                result = detector.detect(progress=lambda done, total: report("frames", done, total))
            truth = {b.board_id: detector.true_proj_px(b.board_id) for b in detector.boards}
        else:
            from lightscan.correct.camera_detect import detect_boards_camera

            rig, placed = _camera_rig(_virtual_model(projector_size), seed)
            with console.status("showing the Gray code to the camera and decoding"):
                result = detect_boards_camera(rig.projector, rig.cameras[0], [p.board for p in placed])
            truth = {
                p.board.board_id: rig.model.projector.project(rig.model.proj_from_world.apply(p.sensors_world_mm()))
                for p in placed
            }
        result.save_json(out, overwrite=overwrite)
    except LightscanError as exc:
        fail(exc)
    table = Table(title=f"detection ({method.value}), {result.n_frames} frames", title_justify="left")
    columns = ["board", "status", "sensors ok", "retries"] + (["max error vs truth (px)"] if truth else []) + ["reason"]
    for col in columns:
        table.add_column(col)
    for b in result.boards:
        cells = [str(b.board_id), b.status, f"{int(b.ok.sum())}/{b.n_sensors}", str(b.retries)]
        if truth:
            err = np.linalg.norm(b.proj_px - truth[b.board_id], axis=1)
            cells.append(f"{np.nanmax(err):.2f}" if np.isfinite(err).any() else "-")
        table.add_row(*cells, b.reason or "")
    console.print(table)
    console.print(f"duration at a 60 Hz projector: {result.duration_s_at_60hz:.2f} s")
    console.print(f"detection written to {out}")


def _load_boards(path: Path | None) -> tuple[Any, ...]:
    import json

    from lightscan._core.errors import FileFormatError, InputError, MissingFileError
    from lightscan.correct.model import SensorBoard

    if path is None:
        raise InputError("boards: --serial needs --boards FILE (a JSON list of board_id, width_mm, height_mm)")
    if not path.is_file():
        raise MissingFileError(f"boards: the file {str(path)!r} does not exist")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise FileFormatError(f"boards: {str(path)!r} is not JSON ({exc})") from None
    items = data.get("boards") if isinstance(data, dict) else data
    if not isinstance(items, list) or not items:
        raise FileFormatError(f"boards: expected a non-empty JSON list of boards in {str(path)!r}")
    return tuple(SensorBoard.from_dict(item) for item in items)


def _detect_hardware(
    port: str, boards_file: Path | None, projector: str, bits: int, refine: bool, settle: float
) -> Any:
    """Detection with real boards on a serial port and a projector window."""
    from lightscan.correct.detect import DetectionSettings, detect_boards
    from lightscan.correct.transport import SerialTransport
    from lightscan.scan.hardware import open_projector

    boards = _load_boards(boards_file)
    transport = SerialTransport(port)
    window: Any = None
    try:
        window = open_projector(projector)
        with progress() as report:
            return detect_boards(
                boards,
                transport,
                window,
                bits=bits,
                refine=refine,
                settings=DetectionSettings(settle_s=settle),
                progress=lambda done, total: report("frames", done, total),
            )
    finally:
        if window is not None:
            window.close()
        close = getattr(transport, "close", None)
        if callable(close):
            close()


@correct_app.command()
def warp(
    source: Annotated[Path, typer.Argument(help="Image (PNG, JPEG, TIFF, BMP) or video file to pre-warp.")],
    detection: Annotated[Path, typer.Option(help="Detection JSON from 'lightscan correct detect'.")],
    out: Annotated[
        Path,
        typer.Option(help="Output: a .png for an image; for a video a .avi/.mp4 file or a folder of PNG frames."),
    ],
    fit: Annotated[
        Fit, typer.Option(help="letterbox: keep the aspect ratio; stretch: fill each board.")
    ] = Fit.letterbox,
    boards: Annotated[
        Path | None,
        typer.Option(
            help="JSON list of the boards (board_id, width_mm, height_mm): content fills each whole board "
            "(default: the rectangle of each board's sensors)."
        ),
    ] = None,
    overwrite: OverwriteOpt = False,
) -> None:
    """Pre-warp an image or a video so that it lands undistorted on every board of a detection.

    Boards whose detection failed are not warped (they stay dark).
    """
    from lightscan.correct.live import warp_file
    from lightscan.correct.model import DetectionResult

    try:
        if out.exists() and not overwrite:
            from lightscan._core.errors import OutputExistsError

            raise OutputExistsError(f"out: {str(out)!r} already exists; pass --overwrite to replace it")
        result = DetectionResult.load_json(detection)
        failed = [b.board_id for b in result.boards if b.status != "ok"]
        descriptions = _load_boards(boards) if boards is not None else None
        with ExitStack() as stack:
            bar: list[Any] = []

            def report(done: int, total: int) -> None:
                if not bar:  # the progress bar appears with the first video frame (an image needs none)
                    bar.append(stack.enter_context(progress()))
                bar[0]("frames", done, total)

            summary = warp_file(
                source, result, out, boards=descriptions, fit=fit.value, overwrite=overwrite, progress=report
            )
    except LightscanError as exc:
        fail(exc)
    console.print(f"{summary.frames} projector frame(s) for {summary.boards} board(s) written to {summary.out}")
    if failed:
        console.print(f"boards not warped (detection failed): {failed}")


@correct_app.command()
def live(
    video: Annotated[Path | None, typer.Option(help="Video file to play (default: a synthetic test clip).")] = None,
    seconds: Annotated[float, typer.Option(min=0.1, help="How long to run (s).")] = 3.0,
    fps: Annotated[float, typer.Option(min=1.0, help="The projector's frame rate (frames per second).")] = 60.0,
    redetect_every: Annotated[
        float | None, typer.Option(min=0.1, help="Re-run the detection every so many seconds (boards moved).")
    ] = None,
    window: Annotated[
        str | None,
        typer.Option(help="Also show the frames in a projector window: a display index or 'preview' (needs pygame)."),
    ] = None,
    projector_size: ProjectorSizeOpt = "1024x768",
    bits: BitsOpt = 8,
    refine: RefineOpt = False,
    seed: SeedOpt = 0,
) -> None:
    """Detect the virtual boards, then keep warping a video onto them at the projector's frame rate."""
    from lightscan.correct.live import LiveCorrector, SyntheticSource, VideoFileSource, VirtualDetector

    opened: list[Any] = []
    try:
        model = _virtual_model(projector_size)
        detector = VirtualDetector(model, bits=bits, refine=refine, rng=seed)
        source: Any = VideoFileSource(video) if video is not None else SyntheticSource()
        if video is not None:
            opened.append(source)
        target: Any = detector.projector
        if window is not None:
            from lightscan.scan.hardware import open_projector

            shown = open_projector(window, size=model.projector.size)
            opened.append(shown)
            if shown.size != model.projector.size:
                from lightscan._core.errors import InputError

                raise InputError(
                    f"window: display {window} is {shown.size}; pass --projector-size {shown.size} to match it"
                )
            target = _Tee(detector.projector, shown)
        corrector = LiveCorrector(target, detector.detect, source, fps=fps, boards=detector.boards)
        t_end = time.monotonic() + seconds
        next_detect = [time.monotonic() + redetect_every] if redetect_every else None

        def on_frame(index: int, stats: Any) -> None:
            now = time.monotonic()
            if now >= t_end:
                corrector.stop()
            elif next_detect is not None and now >= next_detect[0]:
                corrector.request_detection()
                next_detect[0] = now + (redetect_every or 0.0)

        with console.status("live: warping the video onto the boards"):
            stats = corrector.run(on_frame=on_frame)
    except LightscanError as exc:
        fail(exc)
    finally:
        for device in reversed(opened):
            close = getattr(device, "close", None)
            if callable(close):
                close()
    table = Table(title="live", show_header=False, title_justify="left")
    table.add_row("frames shown", str(stats.frames_shown))
    table.add_row("frames dropped (late)", str(stats.frames_dropped))
    table.add_row("detections", str(stats.detections))
    table.add_row("boards warped", str(stats.boards_warped))
    # the last frame stays up for one period after it was shown
    rate = stats.frames_shown / (stats.duration_s + 1.0 / stats.fps)
    table.add_row("rate", f"{rate:.1f} frames/s (asked {stats.fps:.0f})")
    console.print(table)


class _Tee:
    """Shows each frame on the virtual projector (the sensors read it) and on a window."""

    def __init__(self, first: Any, second: Any) -> None:
        self.first, self.second = first, second

    @property
    def size(self) -> Any:
        return self.first.size

    def show(self, image: Any) -> None:
        self.first.show(image)
        self.second.show(image)


def register(app: typer.Typer) -> None:
    """Add ``correct detect | warp | live`` to ``app``."""
    app.add_typer(correct_app, name="correct")
