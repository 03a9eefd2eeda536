"""``lightscan devices`` and ``lightscan latency``: what hardware there is and how fast it answers."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from lightscan.cli._common import LightscanError, console, fail

__all__ = ["register"]


def devices(
    probe: Annotated[
        int, typer.Option(help="Also try OpenCV camera indices 0..N-1 (slow; for systems without /dev/video*).")
    ] = 0,
) -> None:
    """List the displays (for --projector) and the cameras (for --camera) of this machine."""
    from lightscan.rig.cameras import list_cameras
    from lightscan.rig.projector_window import list_displays

    table = Table(title="displays (--projector INDEX)", title_justify="left")
    for col in ("index", "resolution", "position", "driver"):
        table.add_column(col)
    try:
        for d in list_displays():
            pos = "?" if d.x is None else f"{d.x}, {d.y}"
            table.add_row(str(d.index), f"{d.width}x{d.height}", pos, d.driver)
    except LightscanError as exc:
        table.add_row("-", "unavailable", str(exc), "")
    console.print(table)

    cams = Table(title="cameras (--camera ID)", title_justify="left")
    for col in ("id", "name", "kind"):
        cams.add_column(col)
    try:
        found = list_cameras(probe_indices=probe)
    except LightscanError as exc:
        cams.add_row("-", f"unavailable: {exc}", "")
        found = []
    for c in found:
        cams.add_row(c.id, c.name, c.kind)
    if not found:
        cams.add_row("-", "none found (a video file or an image folder also works as --camera)", "")
    console.print(cams)


def latency(
    projector: Annotated[str, typer.Option(help="Display index of the projector, or 'preview'.")] = "1",
    camera: Annotated[str, typer.Option(help="Camera: index, /dev/videoN, genicam:N, a video file.")] = "0",
    virtual: Annotated[
        bool, typer.Option(help="Measure the threaded virtual rig instead (no hardware; a demonstration).")
    ] = False,
    flashes: Annotated[int, typer.Option(min=1, help="Black-to-white flashes to time.")] = 10,
    timeout: Annotated[float, typer.Option(min=0.01, help="Longest wait for one frame or flash (s).")] = 2.0,
    settle: Annotated[float, typer.Option(min=0.0, help="Wait after the reference frames (s).")] = 0.1,
    json_out: Annotated[Path | None, typer.Option("--json", help="Also write the report as JSON here.")] = None,
) -> None:
    """Measure the display-to-capture delay by flashing white after black; print the wait to use.

    Point the camera at the projected area (a white wall is enough) before running it.
    """
    from lightscan.rig.latency import measure_latency

    opened: list[Any] = []
    proj: Any
    cam: Any
    try:
        if virtual:
            from lightscan.sim.default_rig import scaled_rig_model
            from lightscan.sim.threaded import make_threaded_rig

            rig = make_threaded_rig("plane", model=scaled_rig_model(0.25), rng=0)
            opened.append(rig)
            proj, cam = rig.projector, rig.cameras[0]
            where = "the threaded virtual rig"
        else:
            from lightscan.scan.hardware import open_camera, open_projector

            proj = open_projector(projector)
            opened.append(proj)
            cam = open_camera(camera)
            opened.append(cam)
            where = f"display {projector}, camera {camera}"
        report = measure_latency(proj, cam, n_flashes=flashes, timeout_s=timeout, settle_s=settle)
    except LightscanError as exc:
        fail(exc)
    finally:
        for device in reversed(opened):
            close = getattr(device, "close", None)
            if callable(close):
                close()
    table = Table(title=f"latency of {where}", show_header=False, title_justify="left")
    table.add_row("flashes seen", f"{len(report.delays_s)} of {report.n_flashes}")
    table.add_row("median delay", f"{1000 * report.median_s:.1f} ms")
    table.add_row("spread (IQR)", f"{1000 * report.spread_s:.1f} ms")
    table.add_row("min / max", f"{1000 * report.min_s:.1f} / {1000 * report.max_s:.1f} ms")
    if report.frame_interval_s is not None:
        table.add_row("camera frame interval", f"{1000 * report.frame_interval_s:.1f} ms")
    table.add_row("black / white level", f"{report.black_level_dn:.1f} / {report.white_level_dn:.1f} DN")
    table.add_row("recommended wait", f"{1000 * report.recommended_wait_s:.1f} ms (--latency for --sync software)")
    console.print(table)
    if json_out is not None:
        try:
            from lightscan._core.files import atomic_write_text

            atomic_write_text(json_out, json.dumps(report.to_dict(), indent=2) + "\n", overwrite=True)
        except (LightscanError, OSError) as exc:
            fail(exc)
        console.print(f"report written to {json_out}")


def register(app: typer.Typer) -> None:
    """Add ``devices`` and ``latency`` to ``app``."""
    app.command()(devices)
    app.command()(latency)
