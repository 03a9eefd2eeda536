"""Running the studio: uvicorn on the configured address, optionally opening the page."""

from __future__ import annotations

import threading
import webbrowser
from collections.abc import Callable

from lightscan._core.errors import InputError
from lightscan.web.app import create_app
from lightscan.web.config import StudioConfig

__all__ = ["serve", "studio_url"]


def studio_url(config: StudioConfig) -> str:
    """The page's address (with the token when one is set)."""
    host = f"[{config.host}]" if ":" in config.host else config.host
    query = "" if config.token is None else f"?token={config.token}"
    return f"http://{host}:{config.port}/{query}"


def serve(config: StudioConfig, *, open_browser: bool = False, on_ready: Callable[[str], None] | None = None) -> None:
    """Serve the studio until interrupted.

    Parameters
    ----------
    config : StudioConfig
    open_browser : bool
        Open the page in the default browser once the server listens.
    on_ready : callable, optional
        Called with the page's address before serving.

    Raises
    ------
    InputError
        ``config`` is not a :class:`StudioConfig`.
    """
    import uvicorn

    if not isinstance(config, StudioConfig):
        raise InputError(f"config: expected a StudioConfig, got {type(config).__name__}")
    config.scans_dir.mkdir(parents=True, exist_ok=True)
    app = create_app(config)
    url = studio_url(config)
    if on_ready is not None:
        on_ready(url)
    if open_browser:
        threading.Timer(1.0, webbrowser.open, args=(url,)).start()
    uvicorn.run(app, host=config.host, port=config.port, log_level="warning", ws="none")
