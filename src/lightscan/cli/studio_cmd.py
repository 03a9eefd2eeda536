"""``lightscan studio``: the browser interface, served on this machine."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from lightscan.cli._common import LightscanError, console, fail

__all__ = ["register"]


def studio(
    scans: Annotated[Path, typer.Option(help="Scans folder: where scans are written and listed.")] = Path("scans"),
    host: Annotated[
        str, typer.Option(help="Address to listen on; any other than 127.0.0.1 / localhost needs --token.")
    ] = "127.0.0.1",
    port: Annotated[int, typer.Option(min=1, max=65535, help="TCP port.")] = 8765,
    token: Annotated[
        str | None,
        typer.Option(
            envvar="LIGHTSCAN_STUDIO_TOKEN",
            help="Access token (8+ characters) every request must carry (header X-Lightscan-Token or ?token=).",
        ),
    ] = None,
    rig_scale: Annotated[
        float,
        typer.Option(
            "--rig-scale", min=0.05, help="Resolution scale of the virtual rig (0.5: 640x512 camera; 1: 1280x1024)."
        ),
    ] = 0.5,
    max_points: Annotated[
        int, typer.Option(min=1, help="Most points sent to the 3-D view (more are decimated evenly).")
    ] = 4_000_000,
    open_browser: Annotated[bool, typer.Option("--open/--no-open", help="Open the page in the browser.")] = True,
) -> None:
    """Start the studio: scan, look at the maps, tune the contrast mask, view in 3D, measure and export in a browser."""
    try:
        from lightscan.web import StudioConfig, serve
    except ImportError as exc:  # the optional web extra is missing
        fail(LightscanError(f"the studio needs the web extra (pip install 'lightscan[web]'): {exc}"))
    try:
        config = StudioConfig(
            scans_dir=scans, host=host, port=port, token=token, rig_scale=rig_scale, max_points=max_points
        )
        serve(config, open_browser=open_browser, on_ready=lambda url: console.print(f"lightscan studio on {url}"))
    except LightscanError as exc:
        fail(exc)


def register(app: typer.Typer) -> None:
    """Add ``studio`` to the lightscan app."""
    app.command()(studio)
