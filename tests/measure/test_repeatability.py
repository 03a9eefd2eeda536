"""Repeatability: statistics by definition, and 5 virtual scans of a 20 mm sphere and of a 2 mm step gauge.

The virtual parts sit on the bench rig (``bench_rig_model(0.5)``, 0.12 mm pixels at 150 mm),
scanned with the 4-step heterodyne codec, each scan with its own camera noise stream.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from lightscan._core.errors import FileFormatError, InputError
from lightscan.measure.repeatability import (
    QuantityRepeatability,
    RepeatabilityResult,
    repeat_virtual,
    repeatability,
    repeatability_table,
)

N_SCANS = 5
#: Sphere: each fit's standard uncertainty of the diameter is ~2 um (20 000 points, 18 um RMS); the
#: 5-scan mean must be within 5 um of the truth (trueness) and scatter less than 5 um (repeatability).
SPHERE_BIAS_TOL_MM = 0.005
SPHERE_RMS_TOL_MM = 0.005
#: Step gauge: the brief's 0.02 mm on each scan; the bias of the mean is held to 5 um.
STEP_TOL_MM = 0.02
STEP_BIAS_TOL_MM = 0.005


def test_statistics_by_definition() -> None:
    values = (2.001, 1.999, 2.003, 2.000)
    q = QuantityRepeatability("step_height", "mm", values, reference=2.0005)
    assert q.mean == pytest.approx(np.mean(values))
    assert q.std == pytest.approx(np.std(values, ddof=1))
    assert q.rms == pytest.approx(math.sqrt(np.mean((np.array(values) - np.mean(values)) ** 2)))
    assert q.range == pytest.approx(0.004)
    assert q.bias == pytest.approx(np.mean(values) - 2.0005)
    assert q.rms_error == pytest.approx(math.sqrt(np.mean((np.array(values) - 2.0005) ** 2)))
    no_ref = QuantityRepeatability("x", "mm", values)
    assert no_ref.bias is None and no_ref.rms_error is None


def test_repeatability_from_values_and_round_trip() -> None:
    r = repeatability(
        "gauge",
        [{"a": 1.0, "b": 10.0}, {"a": 1.2, "b": 10.5}, {"a": 0.9, "b": 9.5}],
        references={"a": 1.0},
        units={"b": "mm^3"},
        sources=("s1", "s2", "s3"),
    )
    assert r.n == 3 and r.quantity("b").unit == "mm^3" and r.quantity("b").bias is None
    back = RepeatabilityResult.from_dict(json.loads(json.dumps(r.to_dict())))
    assert back == r
    with pytest.raises(InputError, match="'a', 'b'"):
        r.quantity("c")
    with pytest.raises(FileFormatError, match="version"):
        RepeatabilityResult.from_dict({**r.to_dict(), "version": 99})


def test_table_layout() -> None:
    r = repeatability("sphere", [{"d": 20.001}, {"d": 19.999}, {"d": 20.002}], references={"d": 20.0})
    t = repeatability_table([r])
    assert t.header == (
        "part", "quantity", "unit", "measurement 1", "measurement 2", "measurement 3", "mean", "range", "RMS",
        "reference", "bias",
    )  # fmt: skip
    row = t.rows[0]
    assert row[:3] == ("sphere", "d", "mm")
    assert row[3:6] == ("20.00100", "19.99900", "20.00200")
    assert row[-2:] == ("20.00000", "0.00067")


def test_records_report_bias_and_spread() -> None:
    r = repeatability("sphere", [{"d": 20.001}, {"d": 19.999}], references={"d": 20.0})
    names = [rec.quantity for rec in r.records()]
    assert names == ["d mean", "d RMS", "d range", "d bias"]


def test_bad_inputs() -> None:
    with pytest.raises(InputError, match="at least 2"):
        repeatability("x", [{"a": 1.0}])
    with pytest.raises(InputError, match=r"measurements\[1\]"):
        repeatability("x", [{"a": 1.0}, {"b": 1.0}])
    with pytest.raises(InputError, match="measurements"):
        repeatability("x", [{"a": 1.0}, {"a": "one"}])
    with pytest.raises(InputError, match="scene"):
        repeat_virtual("dumbbell")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="n"):
        repeat_virtual("sphere", 1)


def _print_table(result: RepeatabilityResult) -> None:
    t = result.table()
    print("\n" + " | ".join(t.header))
    for row in t.rows:
        print(" | ".join(str(c) for c in row))


def test_five_virtual_scans_of_a_20_mm_sphere() -> None:
    r = repeat_virtual("sphere", N_SCANS, rng=11)
    _print_table(r)
    q = r.quantity("sphere_diameter")
    assert q.n == N_SCANS and q.reference == 20.0
    assert len(set(q.values)) == N_SCANS  # independent noise: no two scans alike
    assert q.bias is not None and abs(q.bias) < SPHERE_BIAS_TOL_MM
    assert q.rms < SPHERE_RMS_TOL_MM and q.range < 4 * SPHERE_RMS_TOL_MM
    # each scan's own fit uncertainty is of the size of the scatter (not 10x off either way)
    u = float(np.mean([x for x in q.uncertainties if x is not None]))
    assert 0.1 < q.std / u < 10
    # both the spread and the bias are reported in the table
    row = r.table().rows[0]
    assert row[-3] == f"{q.rms:.5f}" and row[-1] == f"{q.bias:.5f}"


def test_five_virtual_scans_of_the_step_gauge() -> None:
    r = repeat_virtual("step_gauge", N_SCANS, rng=12)
    _print_table(r)
    q = r.quantity("step_height")
    assert q.reference == 2.0
    assert max(abs(v - 2.0) for v in q.values) < STEP_TOL_MM
    assert q.bias is not None and abs(q.bias) < STEP_BIAS_TOL_MM
