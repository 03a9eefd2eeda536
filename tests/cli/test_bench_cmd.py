"""``lightscan bench`` on a local typer app, in a tiny quick mode (no timing assertions)."""

from __future__ import annotations

import typer
from typer.testing import CliRunner

from lightscan.cli import bench_cmd


def _app() -> typer.Typer:
    app = typer.Typer()
    bench_cmd.register(app)

    @app.command()
    def noop() -> None:  # a second command keeps "bench" a sub-command, as on the real app
        pass

    return app


def test_bench_prints_the_table_and_targets():
    result = CliRunner().invoke(
        _app(), ["bench", "--size", "64x48", "--repeat", "1", "--no-peers"], env={"COLUMNS": "200"}
    )
    assert result.exit_code == 0, result.output
    out = result.output
    assert "lightscan decode benchmark, 64x48, best of 1" in out
    for text in (
        "memory floor",
        "lightscan kernel",
        "NumPy reference",
        "targets",
        "point maps/s",
        "product path",
        "peak memory",
    ):
        assert text in out, text
    assert "skipped (--no-peers)" in out
    assert "issue" not in out.lower() and "seed" not in out.lower()


def test_bench_rejects_a_bad_size():
    result = CliRunner().invoke(_app(), ["bench", "--size", "64by48"])
    assert result.exit_code != 0
    assert "WIDTHxHEIGHT" in result.output


def test_suite_loads_from_the_checkout():
    suite = bench_cmd.load_suite()
    assert callable(suite.run_suite) and callable(suite.render)
