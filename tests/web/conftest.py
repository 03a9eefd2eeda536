"""Fixtures of the studio tests."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from studio_testing import make_client, run_job


@pytest.fixture(scope="module")
def scanned(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Any, Path]]:
    """A client over a scans folder holding the Gray-code scan ``sphere1`` of the sphere scene."""
    scans = tmp_path_factory.mktemp("scans")
    with make_client(scans) as client:
        run_job(client, "/api/scans", {"name": "sphere1", "scene": "sphere", "codec": "gray"})
        yield client, scans
