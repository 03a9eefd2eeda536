"""Global light on the virtual rig: the ensemble of codes against the plain Gray code.

The virtual corner (two planes at 90 degrees, albedo 0.9, turned so that one plane meets
the projector's light at a grazing angle and is lit mostly by the other's reflection)
with three bounces of interreflection. A pixel is decoded wrongly when its projector
column is more than one stripe (1 px: no bit is dropped) from the true column of the
virtual rig's ground truth. Subsurface scattering on a plane shows the other side: it
defeats the fine stripes of the XOR codes, not the wide stripes of the max-min-SW code.
"""

from __future__ import annotations

import numpy as np
import pytest

from lightscan.patterns import codec_from_name
from lightscan.sim import Renderer, make_scene, scaled_rig_model
from lightscan.sim.global_light import GlobalLight, GlobalLightRenderer, concave_corner_scene

SEED = 1811
#: Wrong: farther than one stripe of the finest code from the true projector column (px).
WRONG_PX = 1.0
#: The issue's requirement: at least 10x fewer wrongly decoded pixels than the plain Gray code.
MIN_REDUCTION = 10.0
#: The scene must really defeat the Gray code for the comparison to mean something: at least this fraction of
#: the lit pixels wrong (the grazing plane's wide stripes read the other plane's reflection).
MIN_GRAY_WRONG_FRACTION = 0.02
#: The ensemble keeps most of the corner: masking is not allowed to be the whole story.
MIN_ENSEMBLE_COVERAGE = 0.7
#: The grazing plane: global light there exceeds the direct light (max global / direct of the white frame).
MIN_GLOBAL_TO_DIRECT = 1.0


@pytest.fixture(scope="module")
def corner() -> GlobalLightRenderer:
    rig = scaled_rig_model(0.25)
    scene = concave_corner_scene(albedo=0.9, yaw_deg=25.0)
    return GlobalLightRenderer(Renderer(scene, rig), GlobalLight(bounces=3))


def _wrong_and_valid(corr, truth) -> tuple[int, int]:
    valid = corr.valid & truth.lit
    err = np.abs(corr.u_proj - truth.u_proj)
    return int((valid & (err > WRONG_PX)).sum()), int(valid.sum())


def test_the_corner_is_lit_mostly_by_interreflection_somewhere(corner) -> None:
    white = np.full(corner.projector_size.shape, 255, np.uint8)
    direct = corner.renderer.expected(white)
    indirect = corner.global_part(direct)
    lit = corner.truth.lit
    ratio = indirect[lit] / np.maximum(direct[lit], 1e-3)
    print(f"global / direct in the white frame: median {np.median(ratio):.2f}, max {ratio.max():.2f}")
    assert ratio.max() > MIN_GLOBAL_TO_DIRECT
    assert (indirect[lit] > 0).all()


def test_ensemble_reduces_wrong_pixels_tenfold(corner) -> None:
    truth = corner.truth
    n_lit = int(truth.lit.sum())
    rng = np.random.default_rng(SEED)
    figures = {}
    for name in ("gray", "ensemble"):
        codec = codec_from_name(name, corner.projector_size)
        corr = codec.decode(corner.render_sequence(codec.generate(), rng))
        figures[name] = _wrong_and_valid(corr, truth)
    (gray_wrong, gray_valid), (ens_wrong, ens_valid) = figures["gray"], figures["ensemble"]
    print(
        f"concave corner, {n_lit} lit pixels: plain Gray {gray_wrong} wrong of {gray_valid} decoded "
        f"({100 * gray_wrong / n_lit:.2f} % of lit); ensemble {ens_wrong} wrong of {ens_valid} decoded "
        f"({100 * ens_wrong / n_lit:.3f} % of lit); reduction "
        + (f"{gray_wrong / ens_wrong:.0f}x" if ens_wrong else "to zero")
    )
    assert gray_wrong >= MIN_GRAY_WRONG_FRACTION * n_lit
    assert ens_wrong * MIN_REDUCTION <= gray_wrong
    assert ens_valid >= MIN_ENSEMBLE_COVERAGE * n_lit


#: Subsurface scattering on a plane: 80 % of the light leaves the surface blurred over sigma = 4 camera px
#: (about 4 projector px on this rig), which washes out stripes of 1-2 px (the XOR codes) but not of 6 px.
SUBSURFACE = GlobalLight(bounces=0, subsurface_fraction=0.8, subsurface_sigma_px=4.0)
#: XOR-02 has to fail there (fraction of the lit pixels wrong) ...
MIN_XOR02_WRONG_FRACTION = 0.03
#: ... and the wide-stripe code not.
MAX_WIDE_STRIPE_WRONG_FRACTION = 0.01


def test_subsurface_scattering_defeats_fine_stripes_not_wide_ones() -> None:
    rig = scaled_rig_model(0.25)
    glr = GlobalLightRenderer(Renderer(make_scene("plane"), rig), SUBSURFACE)
    truth = glr.truth
    n_lit = int(truth.lit.sum())
    rng = np.random.default_rng(SEED)
    wrong = {}
    for name in ("xor02", "maxminsw", "ensemble"):
        codec = codec_from_name(name, rig.projector.size)
        wrong[name], _ = _wrong_and_valid(codec.decode(glr.render_sequence(codec.generate(), rng)), truth)
    print(
        "subsurface scattering, wrong pixels of " + str(n_lit) + ": " + ", ".join(f"{k} {v}" for k, v in wrong.items())
    )
    assert wrong["xor02"] >= MIN_XOR02_WRONG_FRACTION * n_lit
    assert wrong["maxminsw"] <= MAX_WIDE_STRIPE_WRONG_FRACTION * n_lit
    assert wrong["ensemble"] * MIN_REDUCTION <= wrong["xor02"]
