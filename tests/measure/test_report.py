"""The HTML measurement report: self-contained, escaped, coloured verdicts, atomic files that are never clobbered."""

from __future__ import annotations

import base64
import json
import re
from pathlib import Path

import numpy as np
import pytest

from lightscan._core.errors import InputError, OutputExistsError, ShapeError
from lightscan.measure.report import (
    HTML_NAME,
    JSON_NAME,
    RESULTS_VERSION,
    MeasurementReport,
    MeasurementRow,
    Overlay,
    ReportTable,
    deviation_figure,
    format_value,
    histogram_figure,
    json_ready,
    residual_map_figure,
    write_measurement_report,
)

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _report() -> MeasurementReport:
    rng = np.random.default_rng(0)
    r = MeasurementReport("Step <gauge> & co")
    r.heading("Results")
    r.paragraph("Scan of <b>the</b> gauge")
    r.measurements(
        [
            MeasurementRow("step height", 2.00123, "mm", 0.00083, 1.99, 2.01, True),
            MeasurementRow("flatness", 0.031, "mm", None, None, 0.02, False),
            MeasurementRow("angle", 0.01, "rad"),
        ],
        title="Measured values",
    )
    r.table(ReportTable("Settings", ("setting", "value"), (("codec", "heterodyne"), ("points", 1234))))
    residuals = rng.normal(0.0, 0.01, (20, 30))
    residuals[:5] = np.nan
    r.figure(residual_map_figure(residuals, image=rng.uniform(0, 255, (20, 30))), "Residual map")
    r.figure(histogram_figure(residuals), "Histogram")
    pts = rng.normal(0, 5, (400, 3))
    r.figure(
        deviation_figure(
            pts,
            pts[:, 2] * 0.01,
            overlays=[
                Overlay("circle", [0.0, 0.0], 10.0, "sphere"),
                Overlay("polyline", [[0, 0], [5, 5]], label="axis"),
                Overlay("point", [1.0, 2.0]),
            ],
        ),
        "Deviation",
    )
    return r


def test_html_is_self_contained_escaped_and_coloured() -> None:
    page = _report().html()
    assert page.startswith("<!DOCTYPE html>")
    # escaped text, never raw markup from the content
    assert "Step &lt;gauge&gt; &amp; co" in page
    assert "<b>the</b>" not in page and "&lt;b&gt;the&lt;/b&gt;" in page
    # no external assets: every image is an embedded PNG, no links or scripts
    srcs = re.findall(r'src="([^"]+)"', page)
    assert len(srcs) == 3
    for src in srcs:
        assert src.startswith("data:image/png;base64,")
        assert base64.b64decode(src.split(",", 1)[1]).startswith(PNG_SIGNATURE)
    assert "http" not in page and "<script" not in page and "<link" not in page
    # verdicts are coloured cells
    assert '<td class="pass">PASS</td>' in page
    assert '<td class="fail">FAIL</td>' in page
    # value with the decimals its uncertainty needs, limits shown
    assert ">2.00123<" in page and "[1.99, 2.01]" in page and "≤ 0.02" in page


def test_format_value_follows_the_uncertainty() -> None:
    assert format_value(2.001234, 0.00083) == "2.00123"
    assert format_value(1234.5678, 12.0) == "1235"
    assert format_value(2.5) == "2.5"
    assert format_value(float("nan")) == "-"
    assert format_value(None) == "-"


def test_write_report_creates_both_files_and_refuses_to_overwrite(tmp_path: Path) -> None:
    out = tmp_path / "rep"
    path = write_measurement_report(
        out, _report(), {"height_mm": np.float64(2.0), "bad": float("nan"), "n": np.int64(3)}
    )
    assert path == out / HTML_NAME
    data = json.loads((out / JSON_NAME).read_text())
    assert data == {"height_mm": 2.0, "bad": None, "n": 3, "version": RESULTS_VERSION}
    assert (out / HTML_NAME).read_text().count("<h1>") == 1
    before = (out / JSON_NAME).read_text()
    with pytest.raises(OutputExistsError):
        write_measurement_report(out, _report(), {"height_mm": 3.0})
    assert (out / JSON_NAME).read_text() == before
    write_measurement_report(out, _report(), {"height_mm": 3.0}, overwrite=True)
    assert json.loads((out / JSON_NAME).read_text())["height_mm"] == 3.0
    # no temporary files left
    assert sorted(p.name for p in out.iterdir()) == [HTML_NAME, JSON_NAME]


def test_failed_write_leaves_no_folder(tmp_path: Path) -> None:
    out = tmp_path / "never"
    with pytest.raises(InputError, match="results_json"):
        write_measurement_report(out, _report(), {"x": object()})
    assert not out.exists()
    with pytest.raises(InputError, match="report"):
        write_measurement_report(out, "not a report", {})  # type: ignore[arg-type]
    assert not out.exists()


def test_folder_that_is_a_file_is_refused(tmp_path: Path) -> None:
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(OutputExistsError):
        write_measurement_report(f, _report(), {})


def test_bad_inputs_name_the_parameter() -> None:
    with pytest.raises(InputError, match="title"):
        MeasurementReport("")
    r = MeasurementReport("x")
    with pytest.raises(InputError, match="level"):
        r.heading("x", level=1)
    with pytest.raises(InputError, match="fig"):
        r.figure(b"not a png")
    with pytest.raises(InputError, match="table"):
        r.table(("a", "b"))  # type: ignore[arg-type]
    with pytest.raises(ShapeError, match="values"):
        residual_map_figure(np.zeros(5))
    with pytest.raises(ShapeError, match="points_mm"):
        deviation_figure(np.zeros((4, 2)))
    with pytest.raises(ShapeError, match="deviations"):
        deviation_figure(np.zeros((4, 3)), np.zeros(3))
    with pytest.raises(InputError, match="radius_mm"):
        Overlay("circle", [0.0, 0.0])
    with pytest.raises(ShapeError, match="xy_mm"):
        Overlay("polyline", [0.0, 0.0])
    with pytest.raises(InputError, match="uncertainty"):
        MeasurementRow("x", 1.0, uncertainty=-1.0)
    assert r.n_blocks == 0


def test_measurement_row_round_trip() -> None:
    row = MeasurementRow("diameter", 20.003, "mm", 0.002, 19.99, 20.01, True)
    assert MeasurementRow.from_dict(json.loads(json.dumps(row.to_dict()))) == row


def test_json_ready_converts_numpy() -> None:
    assert json_ready({"a": np.arange(3), "b": (np.float32(1.5), np.inf), "c": np.bool_(True)}) == {
        "a": [0, 1, 2],
        "b": [1.5, None],
        "c": True,
    }
