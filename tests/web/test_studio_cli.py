"""``lightscan studio`` on the command line: options, refusals, and the server it starts."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from lightscan.cli.main import app


def test_studio_help_names_the_options() -> None:
    result = CliRunner().invoke(app, ["studio", "--help"])
    assert result.exit_code == 0
    for option in ("--scans", "--host", "--port", "--token", "--rig-scale", "--max-points"):
        assert option in result.output


def test_an_open_address_without_token_is_refused(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["studio", "--scans", str(tmp_path), "--host", "0.0.0.0", "--no-open"])
    assert result.exit_code == 1
    assert "token" in result.output and "Traceback" not in result.output
    assert len(result.output.strip().splitlines()) == 1


def test_the_command_serves_the_configured_studio(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    seen = {}

    def fake_serve(config, *, open_browser, on_ready):  # the real one blocks until interrupted
        seen.update(config=config, open_browser=open_browser)
        on_ready("http://127.0.0.1:9999/")

    monkeypatch.setattr("lightscan.web.serve", fake_serve)
    args = ["studio", "--scans", str(tmp_path), "--port", "9999", "--rig-scale", "0.25", "--no-open"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "http://127.0.0.1:9999/" in result.output
    config = seen["config"]
    assert config.port == 9999 and config.rig_scale == 0.25 and config.host == "127.0.0.1"
    assert config.scans_dir == tmp_path and seen["open_browser"] is False
