"""The full VDI/VDE 2634-2 run on the default virtual rig (1280x1024, full resolution).

What ``lightscan acceptance`` prints for the default rig, asserted against the physics:

- P_F and F of every pose within 1.5x of what the point noise alone gives for the points used
  (the report's own prediction, which ``test_acceptance.py`` checks against repeat scans);
- P_S and SD of every pose within 0.02 mm (the blur's deterministic bias plus noise: a few µm on
  this rig, against a point noise sigma of ~0.025 mm), their stated uncertainties > 0;
- every ratio to the noise floor is value / sigma, at most 0.3 % of any pose's points removed.
"""

from __future__ import annotations

import pytest

from lightscan.measure.acceptance import OUTLIER_FRACTION, run_acceptance

RANGE_FACTOR = 1.5
SIZE_BOUND_MM = 0.02


@pytest.mark.slow
def test_acceptance_on_the_default_rig() -> None:
    report = run_acceptance(rng=0)
    by = {p.name: p for p in report.parameters}
    assert list(by) == ["P_F", "P_S", "SD", "F"]
    sigma = report.noise_sigma_mm
    assert sigma is not None and 0.0 < sigma < 0.1
    print(f"\nnoise floor sigma {sigma:.4f} mm ({report.noise_source}); L0 {report.volume.diagonal_mm:.1f} mm")
    for p in report.parameters:
        assert p.ratio_to_noise == pytest.approx(p.max_abs_mm / sigma)
        print(f"{p.name}: {p.value_mm:+.4f} mm at {p.pose}, {p.ratio_to_noise:.2f} sigma, n {p.n_used}/{p.n_removed}")
    assert len(report.poses) == 24
    for pose in report.poses:
        assert pose.n_removed <= OUTLIER_FRACTION * (pose.n_used + pose.n_removed)
        for name in ("P_F", "F"):
            if name in pose.values_mm:
                pred = pose.predicted_range_mm
                assert pred is not None and pred > 0
                assert 1 / RANGE_FACTOR <= pose.values_mm[name] / pred <= RANGE_FACTOR, (pose.label, name)
        for name in ("P_S", "SD"):
            if name in pose.values_mm:
                assert abs(pose.values_mm[name]) <= SIZE_BOUND_MM, (pose.label, name)
                assert pose.uncertainties_mm[name] > 0
