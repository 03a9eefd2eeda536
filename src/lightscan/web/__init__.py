"""The studio: a browser interface to scan, look, tune, measure and export, served on localhost.

:func:`create_app` builds the FastAPI application over a scans folder and the virtual rig;
:func:`serve` runs it with uvicorn (``lightscan studio`` on the command line). Needs the
``web`` extra (``pip install lightscan[web]``).
"""

from lightscan.web.app import create_app
from lightscan.web.config import StudioConfig
from lightscan.web.server import serve, studio_url

__all__ = ["StudioConfig", "create_app", "serve", "studio_url"]
