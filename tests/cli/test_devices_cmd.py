"""``lightscan devices`` and ``lightscan latency`` (on a typer app with only these commands registered)."""

from __future__ import annotations

import json

import pytest
import typer
from typer.testing import CliRunner

from lightscan.cli import devices_cmd

runner = CliRunner()


@pytest.fixture
def app(monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.setenv("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    pygame = pytest.importorskip("pygame")
    pygame.display.quit()
    the_app = typer.Typer(add_completion=False, pretty_exceptions_enable=False)
    devices_cmd.register(the_app)
    yield the_app
    pygame.display.quit()


def test_devices_lists_displays_and_cameras(app) -> None:
    result = runner.invoke(app, ["devices"], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    assert "displays" in result.output and "1024x768" in result.output and "dummy" in result.output
    assert "cameras" in result.output


def test_latency_on_the_virtual_rig(app, tmp_path) -> None:
    out = tmp_path / "latency.json"
    result = runner.invoke(app, ["latency", "--virtual", "--flashes", "3", "--settle", "0.01", "--json", str(out)])
    assert result.exit_code == 0, result.output
    assert "recommended wait" in result.output and "3 of 3" in result.output
    report = json.loads(out.read_text())
    assert report["format"] == "lightscan-latency" and len(report["delays_s"]) == 3


def test_latency_with_a_missing_camera_is_one_line_error(app) -> None:
    result = runner.invoke(app, ["latency", "--projector", "0", "--camera", "/nonexistent/cam"])
    assert result.exit_code == 1
    lines = result.output.strip().splitlines()
    assert lines[-1].startswith("error:") and "camera" in lines[-1]
    assert "Traceback" not in result.output


def test_help(app) -> None:
    for command in ("devices", "latency"):
        result = runner.invoke(app, [command, "--help"])
        assert result.exit_code == 0 and "Usage" in result.output
