"""``lightscan compare``: the table, the claims and the files; one-line errors before any work."""

from __future__ import annotations

import csv
import io
import json

from typer.testing import CliRunner

from lightscan.cli.main import app

runner = CliRunner()


def _run(*args: str):
    return runner.invoke(app, list(args), catch_exceptions=False)


def _assert_one_line_error(result, needle: str) -> None:
    assert result.exit_code == 1, result.output
    text = result.output.strip()
    assert "Traceback" not in text
    last = text.splitlines()[-1]
    assert last.startswith("error:") and text.count("error:") == 1, text
    assert needle in text, text


def test_compare_writes_the_table_claims_json_and_figure(tmp_path) -> None:
    out = tmp_path / "cmp"
    result = _run(
        "compare", str(out), "--codecs", "ramp,slstudio_2p1", "--rig-scale", "0.25", "--speeds", "0", "--speed", "0"
    )
    print(result.output)
    assert result.exit_code == 0, result.output
    rows = list(csv.DictReader(io.StringIO((out / "comparison.csv").read_text())))
    assert [r["codec"] for r in rows] == ["ramp", "slstudio_2p1"]
    assert [r["category"] for r in rows] == ["direct", "time"]
    assert rows[0]["frames"] == "3" and rows[0]["one_shot"] == "False"
    data = json.loads((out / "comparison.json").read_text())
    assert data["speeds_mm_per_frame"] == [0.0] and len(data["claims"]) == 4
    # the claim the two codecs can test is printed with its verdict and numbers
    (direct,) = [c for c in data["claims"] if c["claim"].startswith("direct")]
    assert f"{direct['verdict']}: direct codification" in result.output
    assert (out / "comparison.md").read_text().count("| ramp |") == 1
    assert (out / "comparison.png").stat().st_size > 10_000
    assert "figure:" in result.output


def test_unknown_codec_is_one_line(tmp_path) -> None:
    result = _run("compare", str(tmp_path / "x"), "--codecs", "gray,nope")
    _assert_one_line_error(result, "nope")


def test_a_non_empty_folder_is_refused_before_any_work(tmp_path) -> None:
    out = tmp_path / "cmp"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    result = _run("compare", str(out), "--codecs", "gray")
    _assert_one_line_error(result, "not empty")
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]


def test_unknown_scene_is_one_line(tmp_path) -> None:
    result = _run("compare", str(tmp_path / "x"), "--codecs", "gray", "--scenes", "plane,underwater")
    _assert_one_line_error(result, "scenarios")


def test_help_lists_the_options() -> None:
    result = _run("compare", "--help")
    assert result.exit_code == 0
    for option in ("--codecs", "--rig-scale", "--speeds", "--scenes"):
        assert option in result.output
