"""The codec comparison: every registered codec on the same virtual scenes, the claims checked from the numbers.

The scans run on the quarter-scale default rig (320x256 camera) with a subset of the registry
(one or two codecs per family of methods, plus every one-shot codec that is registered) and a
short motion sweep, to stay within the test budget; ``lightscan compare`` runs the full set.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import replace

import numpy as np
import pytest

from lightscan._core.errors import InputError
from lightscan.measure import codec_comparison as cc
from lightscan.measure.codec_comparison import (
    ClaimVerdict,
    CodecResult,
    ComparisonTable,
    compare_codecs,
    evaluate_claims,
    family_setting,
)
from lightscan.patterns.registry import CODEC_FAMILIES
from lightscan.sim.default_rig import scaled_rig_model

RIG_SCALE = 0.25
SPEEDS = (0.0, 4.0)
#: The scenes the claims use (the dark plane and the interreflecting corner run in ``lightscan compare``).
SCENARIOS = ("plane", "steps", "coloured", "noisy", "moving")
#: Multi-frame codecs of the test: Gray code (20 frames), 4-step phase shift, the direct ramp.
MULTI_FRAME = ("gray", "phase", "ramp")
#: Two runs of a one-shot codec on the same (centred) sphere frame differ only by camera noise: its
#: fraction of good points may change by a few pixels of the sphere's ~10^4, far below this.
ONE_SHOT_GOOD_SPREAD = 0.02


def _one_shot_codecs() -> list[str]:
    size = scaled_rig_model(RIG_SCALE).projector.size
    names = []
    for name, family in CODEC_FAMILIES.items():
        try:
            if family.build(size).n_frames == 1:
                names.append(name)
        except Exception:  # a family that cannot be built at this size is not compared here
            continue
    return names


@pytest.fixture(scope="module")
def table() -> ComparisonTable:
    names = [*MULTI_FRAME, *_one_shot_codecs()]
    result = compare_codecs(
        names, rig_scale=RIG_SCALE, speed_mm_per_frame=4.0, speeds_mm_per_frame=SPEEDS, rng=0, scenarios=SCENARIOS
    )
    print()
    print(result.to_markdown())
    for row in result.rows:
        print(
            row.codec, "speed RMS", [f"{x:.3g}" for x in row.speed_rms_mm], "good", [f"{x:.3g}" for x in row.speed_good]
        )
        for failure in row.failures:
            print("  not measured:", failure)
    for claim in evaluate_claims(result):
        print(f"{claim.verdict}: {claim.claim} -- {claim.explanation}")
    return result


def test_table_has_every_codec_and_column(table: ComparisonTable) -> None:
    assert [r.codec for r in table.rows][: len(MULTI_FRAME)] == list(MULTI_FRAME)
    gray = table.row("gray")
    assert gray.frames == CODEC_FAMILIES["gray"].build(scaled_rig_model(RIG_SCALE).projector.size).n_frames
    assert not gray.one_shot and gray.category == "time"
    assert table.row("ramp").category == "direct"
    for row in table.rows:
        assert len(row.speed_good) == len(SPEEDS)
        if row.failures == ():
            assert np.isfinite(row.plane_rms_mm) and 0 < row.plane_coverage <= 1
    # a dense code covers the whole lit plane
    assert gray.plane_coverage > 0.99
    with pytest.raises(InputError, match="codec"):
        table.row("nonexistent")


def test_gray_plane_rms_is_its_stripe_quantization(table: ComparisonTable) -> None:
    """Gray code's plane error is its 1 projector px stripe: sigma_u = 1/sqrt(12) px through dz/du = z^2/(f_p b).

    At 500 mm with the quarter-scale projector (f_p = 450 px) and a 150 mm baseline, dz/du = 3.70 mm/px,
    so the quantization limit is 1.07 mm (the toe-in changes it by a few %); within 1.5x.
    """
    limit = 500.0**2 / (1800.0 * RIG_SCALE * 150.0) / math.sqrt(12)
    ratio = table.row("gray").plane_rms_mm / limit
    print(
        f"gray plane RMS {table.row('gray').plane_rms_mm:.3f} mm, quantization limit {limit:.3f} mm, ratio {ratio:.2f}"
    )
    assert 1 / 1.5 < ratio < 1.5


def test_claims_follow_the_numbers(table: ComparisonTable) -> None:
    """Each verdict is recomputed here from the rows (not hard-coded)."""
    claims = {c.claim: c for c in evaluate_claims(table)}
    assert len(claims) == 4
    time_rows = [r for r in table.rows if r.category == "time"]
    other_rows = [r for r in table.rows if r.category != "time" and np.isfinite(r.plane_rms_mm)]
    best_time = min(r.plane_rms_mm for r in time_rows)
    (time_claim,) = [c for k, c in claims.items() if k.startswith("time multiplexing")]
    expected = all(best_time < r.plane_rms_mm for r in other_rows)
    assert time_claim.verdict == ("confirmed" if expected else "contradicted")
    assert time_claim.numbers["best_plane_rms_mm_time"] == best_time

    (direct_claim,) = [c for k, c in claims.items() if k.startswith("direct")]
    direct = [r.plane_rms_mm for r in table.rows if r.category == "direct"]
    assert direct_claim.numbers["median_plane_rms_mm_direct"] == pytest.approx(float(np.median(direct)))
    if direct_claim.verdict == "confirmed":
        assert all(
            direct_claim.numbers["median_plane_rms_mm_direct"] > direct_claim.numbers[f"median_plane_rms_mm_{c}"]
            for c in ("time", "spatial")
            if f"median_plane_rms_mm_{c}" in direct_claim.numbers
        )

    (spatial_claim,) = [c for k, c in claims.items() if k.startswith("spatial")]
    spatial = [r for r in table.rows if r.category == "spatial"]
    if not spatial:
        assert spatial_claim.verdict == "untested"
    else:
        assert spatial_claim.numbers["spatial_all_one_shot"] == all(r.one_shot for r in spatial)
        edges = (
            spatial_claim.numbers["median_edge_good_ratio_spatial"]
            < spatial_claim.numbers["median_edge_good_ratio_time"]
        )
        colour = (
            spatial_claim.numbers["median_coloured_over_plane_rms_spatial"]
            > spatial_claim.numbers["median_coloured_over_plane_rms_time"]
        )
        want = spatial_claim.numbers["spatial_all_one_shot"] and edges and colour
        assert spatial_claim.verdict == ("confirmed" if want else "contradicted")


def test_on_a_moving_sphere_one_shot_codecs_hold_where_multi_frame_codecs_break(table: ComparisonTable) -> None:
    one_shot = [r for r in table.rows if r.one_shot and all(np.isfinite(r.speed_good))]
    if not one_shot:
        pytest.skip("no one-shot codec is registered yet (De Bruijn, M-array, speckle come with their modules)")
    gray = table.row("gray")
    # multi-frame: the Gray code sees the sphere at 20 positions and breaks within the sweep
    assert math.isfinite(gray.break_speed_mm_per_frame)
    assert gray.speed_good[-1] < cc.BROKEN_GOOD_RATIO * gray.speed_good[0]
    for r in one_shot:
        # one frame: the speed changes nothing but the noise
        assert max(r.speed_good) - min(r.speed_good) < ONE_SHOT_GOOD_SPREAD, r.codec
        assert r.break_speed_mm_per_frame == math.inf
    (claim,) = [c for c in evaluate_claims(table) if c.claim.startswith("on a moving object")]
    multi = [r.break_speed_mm_per_frame for r in table.rows if not r.one_shot]
    holds = math.isfinite(float(np.median(multi))) and all(
        r.break_speed_mm_per_frame > float(np.median(multi)) for r in one_shot
    )
    print(claim.explanation)
    assert claim.verdict == ("confirmed" if holds else "contradicted")


def test_save_writes_csv_markdown_json_and_figure(table: ComparisonTable, tmp_path) -> None:
    paths = table.save(tmp_path / "cmp")
    rows = list(csv.DictReader(io.StringIO(paths["csv"].read_text())))
    assert [r["codec"] for r in rows] == [r.codec for r in table.rows]
    assert float(rows[0]["plane_rms_mm"]) == pytest.approx(table.rows[0].plane_rms_mm)
    markdown = paths["markdown"].read_text()
    assert all(f"| {r.codec} |" in markdown for r in table.rows)
    assert "confirmed" in markdown or "contradicted" in markdown
    data = json.loads(paths["json"].read_text())
    again = ComparisonTable.from_dict(data)
    assert [r.codec for r in again.rows] == [r.codec for r in table.rows]
    assert again.row("gray").speed_good == pytest.approx(table.row("gray").speed_good)
    assert len(data["claims"]) == 4
    assert paths["figure"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(Exception, match="not empty"):
        table.save(tmp_path / "cmp")


def _row(codec: str, category: str, frames: int, **values: float) -> CodecResult:
    base = dict.fromkeys(("speed_rms_mm", "speed_coverage", "speed_good"), (math.nan, math.nan))
    return CodecResult(codec, category, frames, frames == 1, False, **{**base, **values})  # type: ignore[arg-type]


def test_claims_on_made_up_tables_go_both_ways() -> None:
    speeds = (0.0, 1.0)
    good = ComparisonTable(
        (
            _row(
                "t",
                "time",
                8,
                plane_rms_mm=0.1,
                edge_good_ratio=1.0,
                coloured_rms_mm=0.1,
                noisy_rms_mm=0.2,
                break_speed_mm_per_frame=1.0,
            ),
            _row(
                "s",
                "spatial",
                1,
                plane_rms_mm=0.5,
                edge_good_ratio=0.5,
                coloured_rms_mm=2.0,
                noisy_rms_mm=0.6,
                break_speed_mm_per_frame=math.inf,
            ),
            _row(
                "d",
                "direct",
                3,
                plane_rms_mm=5.0,
                edge_good_ratio=1.0,
                coloured_rms_mm=5.0,
                noisy_rms_mm=50.0,
                break_speed_mm_per_frame=1.0,
            ),
        ),
        RIG_SCALE,
        1.0,
        speeds,
    )
    assert [c.verdict for c in evaluate_claims(good)] == ["confirmed"] * 4
    bad = replace(good, rows=tuple(replace(r, plane_rms_mm=1.0 / r.plane_rms_mm) for r in good.rows))
    verdicts = [c.verdict for c in evaluate_claims(bad)]
    assert verdicts[0] == "contradicted" and verdicts[2] == "contradicted"
    only_time = replace(good, rows=good.rows[:1])
    assert [c.verdict for c in evaluate_claims(only_time)] == ["untested"] * 4
    assert all(isinstance(c, ClaimVerdict) and json.dumps(c.to_dict()) for c in evaluate_claims(good))


def test_a_newly_registered_family_is_compared_with_its_defaults(monkeypatch) -> None:
    families = {"my_ramp": replace(CODEC_FAMILIES["ramp"], name="my_ramp")}
    monkeypatch.setattr(cc, "CODEC_FAMILIES", families)
    result = compare_codecs(
        rig_scale=RIG_SCALE, speeds_mm_per_frame=(0.0,), speed_mm_per_frame=0.0, scenarios=("plane",)
    )
    (row,) = result.rows
    # not in the settings table: a multi-frame family counts as time multiplexing, default parameters
    assert row.codec == "my_ramp" and row.category == family_setting("my_ramp").category == "time"
    assert row.frames == 3 and row.plane_coverage > 0.99
    assert math.isnan(row.edge_rms_mm) and math.isnan(row.moving_good)  # scenes not run


def test_bad_arguments_are_refused() -> None:
    with pytest.raises(InputError, match="unknown"):
        compare_codecs(["gray", "no_such_codec"])
    with pytest.raises(InputError, match="rig_scale"):
        compare_codecs(["gray"], rig_scale=0)
    with pytest.raises(InputError, match="speed"):
        compare_codecs(["gray"], speeds_mm_per_frame=(-1.0,))
    with pytest.raises(InputError, match="scenarios"):
        compare_codecs(["gray"], scenarios=("plane", "underwater"))
    with pytest.raises(InputError, match="category"):
        cc.FamilySetting("sideways")
