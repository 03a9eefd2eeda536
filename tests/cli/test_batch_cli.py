"""``lightscan batch SPEC``: runs a spec into its store, skips what is there on a second run, one red line for bad input."""

from __future__ import annotations

import re
from pathlib import Path

from typer.testing import CliRunner

from lightscan.batch import ScanStore, load_spec
from lightscan.cli.main import app

runner = CliRunner()

SPEC = """
version = 1
[output]
store = "store"
[[virtual]]
scene = "plane"
rig_scale = 0.125
seed = 3
count = 2
[pipeline]
steps = ["decode", "reconstruct", "measure"]
measure = {inspection = "flatness", upper_limit = 1000.0}
"""


def _row(output: str, name: str) -> str | None:
    """The value of a row of the summary table."""
    m = re.search(rf"{name}\W+(\S+)", output)
    return None if m is None else m.group(1)


def _run(*args: str):
    return runner.invoke(app, list(args), catch_exceptions=False)


def test_batch_command_runs_and_resumes(tmp_path: Path) -> None:
    spec = tmp_path / "batch.toml"
    spec.write_text(SPEC)
    first = _run("batch", str(spec), "--serial")
    assert first.exit_code == 0, first.output
    assert "made now" in first.output and "scans/min" in first.output
    with ScanStore(tmp_path / "store") as store:
        assert len(store.entries()) == 2
        assert all(m.passed for m in store.results.measurements(quantity="flatness"))
    second = _run("batch", str(spec), "--serial")
    assert second.exit_code == 0, second.output
    assert _row(second.output, "made now") == "0" and _row(second.output, "already in the store") == "2"
    rebuilt = _run("batch", str(spec), "--rebuild-index")
    assert rebuilt.exit_code == 0 and "complete scans" in rebuilt.output
    assert len(load_spec(spec).items()) == 2


def test_batch_command_bad_input(tmp_path: Path) -> None:
    missing = _run("batch", str(tmp_path / "none.toml"))
    assert missing.exit_code == 1 and "no such file" in missing.output and "Traceback" not in missing.output
    bad = tmp_path / "bad.toml"
    bad.write_text("[output]\nstore = 's'\n[[virtual]]\nscene = 'moon'\n")
    result = _run("batch", str(bad))
    assert result.exit_code == 1 and "scene: expected one of" in result.output
    both = tmp_path / "ok.toml"
    both.write_text(SPEC)
    clash = _run("batch", str(both), "--serial", "--workers", "2")
    assert clash.exit_code == 1 and "workers" in clash.output
    assert not (tmp_path / "store").exists()


def test_batch_command_failed_scan_exit_code(tmp_path: Path) -> None:
    spec = tmp_path / "batch.toml"
    spec.write_text('[output]\nstore = "store"\n[[captures]]\npath = "nowhere"\n')
    result = _run("batch", str(spec), "--serial", "--retries", "0")
    assert result.exit_code == 1
    assert "failed" in result.output and "nowhere" in result.output
