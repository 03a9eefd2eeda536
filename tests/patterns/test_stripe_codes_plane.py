"""The binary stripe codes' plane error on the virtual rig is their stripe quantization.

Every binary stripe code (plain binary, Gray, XOR-02, XOR-04, the wide-stripe Gray code and
their ensemble) resolves the projector column to one stripe of 1 px; the decoded column is the
stripe centre, so its error is uniform over the stripe: sigma_u = 1/sqrt(12) px. Through the
triangulation's depth sensitivity dz/du = z^2 / (f_p b) (z = 500 mm, f_p = 1800 px times the
rig scale, baseline b = 150 mm) the plane RMS limit on the quarter-scale rig is 1.07 mm (the
cameras' toe-in moves it by a few %). Camera blur and noise at the narrowest stripes add a
little on top (most for XOR-02, whose finest stripes are 1 px wide).
"""

from __future__ import annotations

import math

import pytest

from lightscan.measure.codec_comparison import compare_codecs

RIG_SCALE = 0.25
WORKING_DISTANCE_MM = 500.0
PROJECTOR_FOCAL_PX = 1800.0 * RIG_SCALE
BASELINE_MM = 150.0
#: The plane RMS of each code lies within this factor of the quantization limit (either way).
LIMIT_FACTOR = 1.5
CODES = ("binary", "gray", "xor02", "xor04", "maxminsw", "ensemble")


def quantization_limit_mm() -> float:
    """sigma_u = 1/sqrt(12) px through dz/du = z^2 / (f_p b) (mm)."""
    return WORKING_DISTANCE_MM**2 / (PROJECTOR_FOCAL_PX * BASELINE_MM) / math.sqrt(12.0)


@pytest.fixture(scope="module")
def plane_rms() -> dict[str, float]:
    table = compare_codecs(CODES, rig_scale=RIG_SCALE, scenarios=("plane",), rng=3)
    return {name: table.row(name).plane_rms_mm for name in CODES}


@pytest.mark.parametrize("name", CODES)
def test_plane_rms_is_the_stripe_quantization(plane_rms: dict[str, float], name: str) -> None:
    limit = quantization_limit_mm()
    ratio = plane_rms[name] / limit
    print(f"{name}: plane RMS {plane_rms[name]:.3f} mm, quantization limit {limit:.3f} mm, ratio {ratio:.2f}")
    assert 1 / LIMIT_FACTOR < ratio < LIMIT_FACTOR
