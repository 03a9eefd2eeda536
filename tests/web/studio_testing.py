"""Helpers of the studio tests: test clients over a scans folder, waiting for jobs."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("fastapi")
pytest.importorskip("httpx")

with warnings.catch_warnings():
    # starlette's test client announces a future change of its HTTP client at import
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

from lightscan.web import StudioConfig, create_app

#: Resolution scale of the virtual rig in these tests: a 320 x 256 camera (a scan takes ~2 s).
TEST_RIG_SCALE = 0.25
#: Folder of screenshots and other browser-test artefacts (not committed).
ARTIFACTS = Path(__file__).parent / "artifacts"


def make_client(scans_dir: Path, **options: Any) -> TestClient:
    """A test client of a studio over ``scans_dir`` (virtual rig at :data:`TEST_RIG_SCALE`)."""
    config = StudioConfig(scans_dir=scans_dir, rig_scale=options.pop("rig_scale", TEST_RIG_SCALE), **options)
    return TestClient(create_app(config), base_url=f"http://{config.host}:{config.port}")


def run_job(client: TestClient, path: str, body: dict[str, Any]) -> dict[str, Any]:
    """POST a job, wait for it and return its final state."""
    response = client.post(path, json=body)
    assert response.status_code == 202, response.text
    client.app.state.studio.board.join(120.0)  # type: ignore[attr-defined]
    state = client.get("/api/job").json()
    assert state["status"] == "done", state
    return state
