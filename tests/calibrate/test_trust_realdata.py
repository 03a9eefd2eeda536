"""Real captures: SLStudio's six calibration sequences, default options — what each board measures.

Every sequence is held out in turn and measured by the calibration of the other five. The
requirement: every held-out board within ±500 ppm scale error and 200 µm corner RMS, or the
calibration flags itself weakly constrained and names the poses to add.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from lightscan._core.types import ImageSize
from lightscan.calibrate import trust
from lightscan.calibrate.rig_file import load_rig_calibration
from lightscan.calibrate.workflow import calibrate_rig_folder

pytestmark = pytest.mark.realdata

PROJECTOR = ImageSize(1824, 1140)
N_SEQUENCES = 6


@pytest.fixture(scope="module")
def run(slstudio_dir: Path, tmp_path_factory):
    out = tmp_path_factory.mktemp("trust") / "rig"
    return calibrate_rig_folder(slstudio_dir / "calibration", out, projector_size=PROJECTOR)


def _within(board: trust.BoardCheck) -> bool:
    return abs(board.scale_error_ppm) <= trust.MAX_HELD_OUT_SCALE_PPM and (
        board.corner_rms_um <= trust.MAX_HELD_OUT_CORNER_UM
    )


def test_every_board_measured_without_it_or_flagged(run) -> None:
    report = run.trust
    assert report is not None and report.cross_validation is not None
    cv = report.cross_validation
    assert len(cv.views) == N_SEQUENCES and cv.n_folds == N_SEQUENCES
    print("\nsequence | in-sample corner RMS µm | scale ppm | held-out corner RMS µm | scale ppm | RMS px in/out")
    for v in cv.views:
        assert v.board is not None
        print(
            f"{v.name} | {v.in_sample_board.corner_rms_um:.1f} | {v.in_sample_board.scale_error_ppm:+.0f} | "
            f"{v.board.corner_rms_um:.1f} | {v.board.scale_error_ppm:+.0f} | "
            f"{v.in_sample_rms_px:.3f}/{v.held_out_rms_px:.3f}"
        )
    outside = [v.name for v in cv.views if v.board is not None and not _within(v.board)]
    print(f"outside the limits: {outside}; weakly constrained: {cv.weakly_constrained}; {cv.reasons}")
    if outside:
        assert cv.weakly_constrained
        assert all(any(r.startswith(name + ":") for r in cv.reasons) for name in outside)
        assert report.advice is not None and len(report.advice.advised) == 3
        for a in report.advice.advised:
            print("add:", a.describe(), f"-> {a.predicted_worst_length_std_um:.0f} µm")
        text = run.report_path.read_text()
        assert "weakly constrained" in text and "Board poses to add" in text
        assert all(a.describe() in text for a in report.advice.advised)


def test_self_check_in_the_report_and_json(run) -> None:
    check = run.trust.self_check
    assert [b.name for b in check.views] == [v.name for v in run.result.views]
    print(
        f"in-sample: corner RMS {check.corner_rms_um:.1f} µm, scale {check.scale_error_ppm:+.0f} ppm "
        f"(max |scale| {check.max_abs_scale_error_ppm:.0f} ppm), flatness RMS {check.flatness_rms_um:.1f} µm"
    )
    # the boards the calibration saw: all within the corner limit
    assert all(b.corner_rms_um <= trust.MAX_HELD_OUT_CORNER_UM for b in check.views)
    doc = json.loads((run.calibration_path.parent / "trust.json").read_text())
    assert doc["self_check"]["corner_rms_um"] == pytest.approx(check.corner_rms_um)
    assert run.extra["board_corner_rms_um"] == pytest.approx(check.corner_rms_um)
    unc = run.trust.uncertainty
    assert unc is not None and unc.worst_length_std_um > 0
    print(f"worst-case length uncertainty {unc.worst_length_std_um:.0f} µm on {unc.worst_length_mm:.0f} mm")


def test_boards_measure_better_than_with_the_published_calibration(run, slstudio_dir: Path) -> None:
    """SLStudio's own calibration.xml, made from the same sequences, measures the same boards."""
    pub = load_rig_calibration(slstudio_dir / "calibration" / "calibration.xml").model
    published = dataclasses.replace(
        run.result, camera=pub.cameras[0], projector=pub.projector, proj_from_cam=pub.proj_from_cam(0)
    )
    used = [v for v in run.views if v.name in {e.name for e in run.result.views}]
    theirs = trust.self_check(published, used)
    ours = run.trust.self_check
    for a, b in zip(ours.views, theirs.views, strict=True):
        print(f"{a.name}: lightscan {a.corner_rms_um:.0f} µm {a.scale_error_ppm:+.0f} ppm; "
              f"calibration.xml {b.corner_rms_um:.0f} µm {b.scale_error_ppm:+.0f} ppm")  # fmt: skip
    assert ours.max_abs_scale_error_ppm < theirs.max_abs_scale_error_ppm
    assert ours.corner_rms_um < theirs.corner_rms_um


def test_non_flat_board_by_cross_validation(run) -> None:
    """Does a bowed board model (degree 2) measure the held-out boards better? The answer is asserted as found."""
    from lightscan.calibrate.board_shape import MIN_IMPROVEMENT, compare_board_models

    used = [v for v in run.views if v.name in {e.name for e in run.result.views}]
    cmp = compare_board_models(used, run.result.camera.size, PROJECTOR, degree=2, outlier_factor=3.0)
    for row in zip(cmp.names, cmp.flat_corner_rms_um, cmp.shaped_corner_rms_um, cmp.flat_scale_ppm,
                   cmp.shaped_scale_ppm, strict=True):  # fmt: skip
        print("{}: corner RMS flat {:.1f} / shaped {:.1f} µm, scale flat {:+.0f} / shaped {:+.0f} ppm".format(*row))
    gain = 1 - np.mean(cmp.shaped_corner_rms_um) / np.mean(cmp.flat_corner_rms_um)
    print(f"shape {np.round(cmp.shape.coefficients, 4)} mm; held-out corner RMS gain {gain:.1%}; "
          f"preferred: {cmp.prefer_shaped}")  # fmt: skip
    # the shared boards bow by about a tenth of a millimetre, but modelling it gains less than the threshold
    assert cmp.prefer_shaped == (gain > MIN_IMPROVEMENT and max(map(abs, cmp.shaped_scale_ppm)) <= max(
        map(abs, cmp.flat_scale_ppm)))  # fmt: skip
    assert not cmp.prefer_shaped
