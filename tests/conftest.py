"""Shared fixtures: where the real reference captures live."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

#: The reference data folder: ``$LIGHTSCAN_DATA``, else ``../shared/data`` beside the checkout
#: (read-only, may be absent).
SHARED_DATA = Path(os.environ.get("LIGHTSCAN_DATA") or Path(__file__).resolve().parents[1].parent / "shared" / "data")
SLSTUDIO = SHARED_DATA / "slstudio"


@pytest.fixture(scope="session")
def slstudio_dir() -> Path:
    """The SLStudio example data; the test is skipped when it is absent."""
    if not (SLSTUDIO / "skull_gray").is_dir() or not (SLSTUDIO / "calibration" / "calibration.xml").is_file():
        pytest.skip(f"real captures not found at {SLSTUDIO}")
    return SLSTUDIO
