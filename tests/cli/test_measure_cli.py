"""``lightscan measure`` on small virtual scan folders: every sub-command's table, report and record; bad input.

Two scan folders on the bench rig (``bench_rig_model(0.5)``, 0.12 mm pixels at 150 mm), 4-step
heterodyne: a composite scene (a 2.00 mm step gauge, a 12 mm sphere and a 10 mm cylinder lying
on a table at 155 mm) and the ``pcb`` scene (20 pins, one raised by 0.050 mm).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from lightscan.cli.main import app
from lightscan.geometry.pose import Pose
from lightscan.scan.workflow import scan_virtual
from lightscan.sim.default_rig import make_virtual_rig
from lightscan.sim.parts import DEFAULT_RAISED_PIN, PcbPart, StepGauge, bench_rig_model, facing_camera
from lightscan.sim.scene import Cylinder, Plane, Scene, Sphere

runner = CliRunner()

TABLE_Z_MM = 155.0
SPHERE = (np.array([-18.0, 12.0, TABLE_Z_MM - 6.0]), 6.0)
CYLINDER_AXIS_Z_MM = TABLE_Z_MM - 5.0
SPHERE_ROI = "box:-26,4,140,-10,20,154.5"
CYLINDER_ROI = "box:11,4,140,21,20,154.5"
LOWER_LAND_ROI = "box:-13,-22,140,-2,-6,160"
UPPER_LAND_ROI = "box:2,-22,140,13,-6,160"
TABLE_ROI = "box:-35,-30,154,35,-25,156"
#: Fit and step targets: a few um of noise on thousands of points; 0.01 mm leaves room for the edges.
SIZE_TOL_MM = 0.01
STEP_TOL_MM = 0.02
COPLANARITY_TOL_MM = 0.010
#: Volume: the upper land inside the ROI (14 x 18 mm, 2 mm high); each edge of the integrated area
#: (the ROI's box edges and the land's own) is known to about a quarter pixel (0.03 mm at 0.12 mm pixels).
VOLUME_TRUTH_MM3 = 14.0 * 18.0 * 2.0
VOLUME_TOL_MM3 = 2 * (18.0 + 14.0) * 2.0 * 0.03


def _run(*args: str):
    return runner.invoke(app, list(args), catch_exceptions=False)


@pytest.fixture(scope="module")
def scans(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("measure_cli")
    gauge = StepGauge(world_from_part=facing_camera(150.0, y_mm=-14.0))
    axis_along_y = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])
    scene = Scene(
        (
            *gauge.objects(),
            Sphere(SPHERE[0], SPHERE[1], albedo=0.85),
            Cylinder(5.0, 20.0, Pose(axis_along_y, np.array([16.0, 12.0, CYLINDER_AXIS_Z_MM])), albedo=0.85),
            Plane(np.array([0, 0, TABLE_Z_MM]), np.array([0, 0, -1.0]), albedo=0.6),
        )
    )
    params = {"n_steps": 4, "pitch_px": 16.0}
    out = {}
    for name, sc in (("parts", scene), ("pcb", "pcb")):
        rig = make_virtual_rig(sc, model=bench_rig_model(0.5), rng=0)
        out[name] = scan_virtual(root / name, rig=rig, codec="heterodyne", codec_params=params).folder
    return out


def _results(folder: Path) -> dict:
    data = json.loads((folder / "results.json").read_text())
    assert (folder / "report.html").is_file()
    return data


def _value(data: dict, quantity: str) -> float:
    return next(r["value"] for r in data["records"] if r["quantity"] == quantity)


@pytest.mark.parametrize(
    ("kind", "roi", "quantity", "truth"),
    [
        ("sphere", SPHERE_ROI, "sphere_diameter", 12.0),
        ("cylinder", CYLINDER_ROI, "cylinder_diameter", 10.0),
        ("plane", TABLE_ROI, "plane_offset", TABLE_Z_MM),  # normal toward the camera: offset = distance from it
        # a slice of the sphere 3 mm in front of its centre is a circle of radius sqrt(6^2 - 3^2)
        ("circle", "box:-26,4,145.9,-10,20,146.1", "circle_diameter", 2 * np.sqrt(27.0)),
    ],
)
def test_fit_commands(scans, tmp_path: Path, kind: str, roi: str, quantity: str, truth: float) -> None:
    out = tmp_path / kind
    result = _run("measure", kind, str(scans["parts"]), "--roi", roi, "--out", str(out), "--no-db")
    assert result.exit_code == 0, result.output
    assert quantity in result.output and "u (k=1)" in result.output
    data = _results(out)
    assert data["inspection"] == kind and data["fit"]["kind"] == kind
    tol = 3 * SIZE_TOL_MM if kind == "circle" else SIZE_TOL_MM  # the slice is 0.2 mm thick
    assert _value(data, quantity) == pytest.approx(truth, abs=tol)
    html = (out / "report.html").read_text()
    # the report's three plots and the rendered view of the scan
    assert html.count('src="data:image/png;base64,') == 4 and quantity in html
    assert "Rendered view of the scan" in html


def test_line_command(scans, tmp_path: Path) -> None:
    result = _run(
        "measure", "line", str(scans["parts"]), "--roi", f"pixels:100,150,540,151 & {LOWER_LAND_ROI}", "--no-db"
    )
    assert result.exit_code == 0, result.output
    assert "line_form" in result.output and "direction_x" in result.output


def test_step_flatness_volume_and_distance(scans, tmp_path: Path) -> None:
    scan = str(scans["parts"])
    step = _run("measure", "step", scan, "--base", LOWER_LAND_ROI, "--top", UPPER_LAND_ROI, "--out",
                str(tmp_path / "step"), "--no-db", "--lower-limit", "1.99", "--upper-limit", "2.01")  # fmt: skip
    assert step.exit_code == 0, step.output
    assert "PASS" in step.output
    data = _results(tmp_path / "step")
    assert _value(data, "step_height") == pytest.approx(2.0, abs=STEP_TOL_MM)
    assert data["records"][0]["passed"] is True

    flat = _run("measure", "flatness", scan, "--roi", UPPER_LAND_ROI, "--out", str(tmp_path / "flat"), "--no-db")
    assert flat.exit_code == 0, flat.output
    data = _results(tmp_path / "flat")
    assert data["flatness"]["n_excluded"] == int(np.ceil(0.003 * data["flatness"]["n_points"]))

    vol = _run("measure", "volume", scan, "--roi", "box:-1,-23,140,14,-5,160", "--reference",
               "box:-14,-23,140,-1,-5,160", "--out", str(tmp_path / "vol"), "--no-db")  # fmt: skip
    assert vol.exit_code == 0, vol.output
    assert _value(_results(tmp_path / "vol"), "volume") == pytest.approx(VOLUME_TRUTH_MM3, abs=VOLUME_TOL_MM3)

    dist = _run("measure", "distance", scan, "--a", "sphere", "--roi-a", SPHERE_ROI, "--b", "plane", "--roi-b",
                TABLE_ROI, "--out", str(tmp_path / "dist"), "--no-db")  # fmt: skip
    assert dist.exit_code == 0, dist.output
    assert _value(_results(tmp_path / "dist"), "distance") == pytest.approx(SPHERE[1], abs=SIZE_TOL_MM)
    axis = _run("measure", "distance", scan, "--a", "cylinder", "--roi-a", CYLINDER_ROI, "--b", "plane", "--roi-b",
                TABLE_ROI, "--no-db")  # fmt: skip
    assert axis.exit_code == 0 and "angle" in axis.output


def test_coplanarity_command(scans, tmp_path: Path) -> None:
    out = tmp_path / "cop"
    db = f"sqlite:///{tmp_path / 'results.sqlite'}"
    result = _run("measure", "coplanarity", str(scans["pcb"]), "--tolerance", "0.025", "--out", str(out), "--db", db)
    assert result.exit_code == 0, result.output
    assert "recorded as run" in result.output and "FAIL" in result.output
    data = _results(out)
    cop = data["coplanarity"]
    truth = PcbPart.with_raised_pin(DEFAULT_RAISED_PIN, 0.050).truth()
    assert len(cop["pins"]) == 20 and len(cop["flagged"]) == 1
    assert cop["value"] == pytest.approx(truth.coplanarity_mm, abs=COPLANARITY_TOL_MM)
    flagged = cop["pins"][cop["flagged"][0]]["centre_mm"]
    assert np.linalg.norm(np.array(flagged[:2]) - truth.pin_top_centres_mm[DEFAULT_RAISED_PIN, :2]) < 1.0

    from lightscan.measure.store import ResultsStore

    store = ResultsStore(db)
    try:
        rows = store.measurements(quantity="coplanarity")
        pins = store.measurements(quantity="pin_deviation")
    finally:
        store.close()
    assert len(rows) == 1 and rows[0].value == pytest.approx(cop["value"])
    assert len(pins) == 20 and sum(1 for p in pins if p.passed is False) == 1


def test_repeat_virtual_and_scans(scans, tmp_path: Path) -> None:
    result = _run("measure", "repeat", "--scene", "step_gauge", "--n", "2", "--rig-scale", "0.25", "--out",
                  str(tmp_path / "rep"), "--no-db")  # fmt: skip
    assert result.exit_code == 0, result.output
    for text in ("measurement 1", "measurement 2", "mean", "range", "RMS", "reference", "bias"):
        assert text in result.output
    data = _results(tmp_path / "rep")
    q = data["repeatability"]["quantities"][0]
    assert q["quantity"] == "step_height" and q["reference"] == 2.0 and len(q["values"]) == 2

    copy = tmp_path / "parts_again"
    shutil.copytree(scans["parts"], copy)
    again = _run("measure", "repeat", "--scans", str(scans["parts"]), "--scans", str(copy), "--inspection", "sphere",
                 "--roi", SPHERE_ROI, "--reference", "12.0", "--part", "12 mm sphere", "--no-db")  # fmt: skip
    assert again.exit_code == 0, again.output
    assert "12 mm sphere" in again.output and "sphere_diameter bias" in again.output


def _one_line_error(result) -> None:
    assert result.exit_code == 1, result.output
    assert "Traceback" not in result.output
    lines = [line for line in result.output.splitlines() if line.strip() and "━" not in line]
    assert sum(1 for line in lines if line.startswith("error:")) == 1, result.output


def test_bad_input_gives_one_line_and_no_report(scans, tmp_path: Path) -> None:
    out = tmp_path / "never"
    missing = _run("measure", "plane", str(tmp_path / "nothing"), "--out", str(out), "--no-db")
    _one_line_error(missing)
    assert "does not exist" in missing.output
    malformed = _run("measure", "sphere", str(scans["parts"]), "--roi", "pixels:1,2,3", "--out", str(out), "--no-db")
    _one_line_error(malformed)
    assert "--roi" in malformed.output
    few = _run("measure", "sphere", str(scans["parts"]), "--roi", "pixels:0,0,1,0", "--out", str(out), "--no-db")
    _one_line_error(few)
    assert "selects" in few.output and "at least 4" in few.output
    assert not out.exists()
    # an existing report is not overwritten
    done = tmp_path / "done"
    assert (
        _run("measure", "plane", str(scans["parts"]), "--roi", TABLE_ROI, "--out", str(done), "--no-db").exit_code == 0
    )
    before = (done / "results.json").read_text()
    again = _run("measure", "plane", str(scans["parts"]), "--roi", TABLE_ROI, "--out", str(done), "--no-db")
    _one_line_error(again)
    assert "--overwrite" in again.output and (done / "results.json").read_text() == before
    both = _run("measure", "plane", str(scans["parts"]), "--db", "sqlite://", "--no-db")
    assert both.exit_code != 0 and "--no-db" in both.output


@pytest.mark.parametrize("scene", ["pcb", "step_gauge"])
def test_scan_command_offers_the_part_scenes(tmp_path: Path, scene: str) -> None:
    out = tmp_path / scene
    result = _run("scan", "--scene", scene, "--rig-scale", "0.125", "--out", str(out))
    assert result.exit_code == 0, result.output
    manifest = json.loads((out / "manifest.json").read_text())
    assert scene in manifest["notes"] and manifest["stats"]["valid_pixels"] > 0
