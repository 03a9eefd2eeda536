"""``lightscan results list / export / trend`` on a SQLite results database."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest
from matplotlib.image import imread
from typer.testing import CliRunner

from lightscan.cli import _common
from lightscan.cli.main import app
from lightscan.measure.store import MeasurementRecord, MeasurementRun, ResultsStore

runner = CliRunner()
T0 = datetime(2026, 3, 1, 8, 0, 0, tzinfo=UTC)
#: Size of the trend figure (px): 9 x 4.5 in at 100 dpi.
TREND_SHAPE = (450, 900)


def _run(*args: str):
    return runner.invoke(app, list(args), catch_exceptions=False)


@pytest.fixture
def db(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> str:
    """A database with 5 coplanarity runs (P_F of two pins, 3 of 10 failing) and one flatness run."""
    monkeypatch.setattr(_common.console, "width", 250)  # whole table rows in the captured output
    url = f"sqlite:///{tmp_path / 'results.sqlite'}"
    with ResultsStore(url) as store:
        for i in range(5):
            records = tuple(
                MeasurementRecord("P_F", 0.010 + 0.001 * i + 0.0003 * p, uncertainty=0.0008, upper_limit=0.0135,
                                  passed=0.010 + 0.001 * i + 0.0003 * p <= 0.0135, feature=f"pin {p}")
                for p in (1, 2)
            )  # fmt: skip
            store.add(MeasurementRun("coplanarity", f"scans/board-{i}", "virtual", measured_at=T0 + timedelta(days=i),
                                     records=records))  # fmt: skip
        store.add(MeasurementRun("flatness", "scans/plate", "virtual", measured_at=T0 + timedelta(days=10),
                                 records=(MeasurementRecord("F", 0.0421, lower_limit=0.0, upper_limit=0.05,
                                                            passed=True),)))  # fmt: skip
    return url


def test_list_with_filters(db: str) -> None:
    everything = _run("results", "list", "--db", db)
    assert everything.exit_code == 0, everything.output
    assert "11 measurements" in everything.output
    assert "scans/plate" in everything.output and "0.0421" in everything.output
    assert everything.output.count("FAIL") == 3  # > 0.0135: board 3 pin 2 (0.0136), board 4 pins 1 and 2
    pf = _run("results", "list", "--db", db, "--quantity", "P_F", "--since", "2026-03-02", "--until", "2026-03-04")
    assert pf.exit_code == 0, pf.output
    assert "4 measurements" in pf.output and "scans/board-1" in pf.output and "scans/board-3" not in pf.output
    latest = _run("results", "list", "--db", db, "--inspection", "coplanarity", "--limit", "3")
    assert "3 measurements" in latest.output and "--limit shows more" in latest.output
    assert "scans/board-4" in latest.output and "scans/board-2" not in latest.output
    one = _run("results", "list", "--db", db, "--scan", "scans/board-0")
    assert "2 measurements" in one.output and "pin 1" in one.output and "pin 2" in one.output
    none = _run("results", "list", "--db", db, "--quantity", "SD")
    assert none.exit_code == 0 and "no measurements match" in none.output


def test_export_is_the_library_export_and_never_overwrites(db: str, tmp_path: Path) -> None:
    out = tmp_path / "pf.csv"
    result = _run("results", "export", str(out), "--db", db, "--quantity", "P_F", "--scan", "scans/board-4")
    assert result.exit_code == 0, result.output
    assert "wrote 2 measurements" in result.output
    with ResultsStore(db) as store:
        store.export_csv(tmp_path / "lib.csv", quantity="P_F", scan="scans/board-4")
    assert out.read_bytes() == (tmp_path / "lib.csv").read_bytes()
    before = out.read_bytes()
    again = _run("results", "export", str(out), "--db", db)
    assert again.exit_code == 1 and "--overwrite" in again.output and out.read_bytes() == before
    replaced = _run("results", "export", str(out), "--db", db, "--overwrite")
    assert replaced.exit_code == 0 and "wrote 11 measurements" in replaced.output
    assert len(out.read_text().splitlines()) == 1 + 11


def test_trend_plot(db: str, tmp_path: Path) -> None:
    out = tmp_path / "trend.png"
    result = _run("results", "trend", "P_F", "--out", str(out), "--db", db)
    assert result.exit_code == 0, result.output
    assert "plotted 10 values of P_F (3 failed)" in result.output
    assert imread(out).shape[:2] == TREND_SHAPE
    again = _run("results", "trend", "P_F", "--out", str(out), "--db", db)
    assert again.exit_code == 1 and "--overwrite" in again.output
    empty = _run("results", "trend", "SD", "--out", str(tmp_path / "sd.png"), "--db", db)
    assert empty.exit_code == 1 and "no measurements of 'SD'" in empty.output and not (tmp_path / "sd.png").exists()


def test_errors_are_one_line(db: str, tmp_path: Path) -> None:
    bad_time = _run("results", "list", "--db", db, "--since", "last tuesday")
    assert bad_time.exit_code == 2 and "ISO 8601" in bad_time.output
    bad_url = _run("results", "list", "--db", "mysql://host/db")
    assert bad_url.exit_code == 1 and "error:" in bad_url.output and "Traceback" not in bad_url.output
    missing = _run("results", "list", "--db", f"sqlite:///{tmp_path / 'nope' / 'r.sqlite'}")
    assert missing.exit_code == 1 and "does not exist" in missing.output
