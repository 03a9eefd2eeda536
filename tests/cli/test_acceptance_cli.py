"""``lightscan acceptance`` on a small virtual rig: the table, the report files, the store, no overwrite, errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from lightscan.cli.main import app

runner = CliRunner()


def _run(*args: str):
    return runner.invoke(app, list(args), catch_exceptions=False)


@pytest.mark.slow
def test_acceptance_command(tmp_path: Path) -> None:
    out = tmp_path / "acc"
    db = f"sqlite:///{tmp_path / 'results.sqlite'}"
    args = ["acceptance", "--out", str(out), "--rig-scale", "0.125", "--seed", "3", "--mpe-pf", "5", "--mpe-sd", "1e-5"]
    result = _run(*args, "--db", db)
    assert result.exit_code == 0, result.output
    for text in ("P_F", "P_S", "SD", "F", "ratio to", "used/removed", "FAIL", "PASS", "noise floor", "largest at"):
        assert text in result.output, text
    assert "recorded as run" in result.output
    data = json.loads((out / "results.json").read_text())
    assert data["version"] == 1 and data["passed"] is False
    by = {p["name"]: p for p in data["parameters"]}
    assert by["P_F"]["passed"] is True and by["SD"]["passed"] is False and by["P_S"]["passed"] is None
    assert len(data["poses"]) == 24 and data["settings"]["codec"]["name"] == "gray_phase"
    assert (out / "report.html").read_text().count("<img") >= 1

    from lightscan.measure.store import ResultsStore

    store = ResultsStore(db)
    try:
        quantities = sorted(m.quantity for m in store.measurements())
    finally:
        store.close()
    assert quantities == ["F", "P_F", "P_S", "SD"]

    again = _run(*args, "--no-db")
    assert again.exit_code == 1 and "exists" in again.output and "Traceback" not in again.output


def test_acceptance_command_errors(tmp_path: Path) -> None:
    both = _run("acceptance", "--out", str(tmp_path / "a"), "--db", "sqlite://", "--no-db")
    assert both.exit_code != 0 and "--no-db" in both.output
    negative = _run("acceptance", "--out", str(tmp_path / "b"), "--mpe-pf", "-1")
    assert negative.exit_code != 0
    bad_db = _run("acceptance", "--out", str(tmp_path / "c"), "--rig-scale", "0.125", "--db", "nosuchdb://x")
    assert bad_db.exit_code == 1 and "Traceback" not in bad_db.output
