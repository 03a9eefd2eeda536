"""Reference-plane mode (seed 000 section 3.5.1.3) on the virtual rig: heights from code differences."""

from __future__ import annotations

import numpy as np
import pytest

from lightscan._core.correspondence import Correspondence
from lightscan._core.errors import CalibrationError, InputError
from lightscan.calibrate.reference_plane import (
    HeightSample,
    code_difference,
    fit_reference_plane,
    heights_from_reference,
)
from lightscan.patterns.registry import codec_from_name
from lightscan.rig.sequencer import Sequencer
from lightscan.sim import Plane, Renderer, RenderSettings, Scene, make_virtual_rig, scaled_rig_model

REFERENCE_Z_MM = 520.0
#: Exact code maps of planes parallel to the reference: h = Δ / (a + b Δ) per pixel is exact up to
#: the lateral shift of the pixel's surface point between heights (sub-0.01 mm here).
MAX_RATIONAL_ERROR_MM = 0.01
#: One smooth scale (quadratic over the image) without the rational term: the scale drifts by
#: ~15 % over this toed-in rig's field, the quadratic follows it to ~1 %; 20 mm vs the 10 mm
#: sample adds the perspective non-linearity (~ h / L = 2-4 %). Allow 1 mm at 20 mm.
MAX_LINEAR_ERROR_MM = 1.0
#: The decoded block: Gray-code quantization (1 projector px ~ 2.5 mm of height at this scale)
#: averages out over the 40 x 40 px patch; per-pixel rational scale from two plates.
MAX_BLOCK_ERROR_MM = 0.3


def _truth_corr(z_mm: float) -> Correspondence:
    rig = scaled_rig_model(0.25)
    scene = Scene((Plane(np.array([0.0, 0.0, z_mm]), np.array([0.0, 0.0, -1.0])),))
    t = Renderer(scene, rig, 0, RenderSettings(noise=False)).truth
    return Correspondence(np.array(t.u_proj), np.array(t.v_proj), t.lit.copy(), rig.projector.size)


@pytest.fixture(scope="module")
def planes():
    return {h: _truth_corr(REFERENCE_Z_MM - h) for h in (0.0, 10.0, 20.0, 30.0)}


def test_rational_per_pixel_model_from_two_heights(planes) -> None:
    ref = planes[0.0]
    samples = [HeightSample(planes[h], h, planes[h].valid) for h in (10.0, 30.0)]
    cal = fit_reference_plane(ref, samples, model="rational", scale_terms="per_pixel")
    hm = heights_from_reference(cal, planes[20.0])
    err = hm.height_mm[hm.valid] - 20.0
    print(f"rational/per-pixel: fit RMS {cal.fit_rms_mm:.4f} mm, 20 mm plane error max {np.abs(err).max():.4f} mm")
    assert hm.valid.mean() > 0.9
    assert np.abs(err).max() < MAX_RATIONAL_ERROR_MM
    assert cal.to_dict()["model"] == "rational"


def test_linear_model_from_one_object(planes) -> None:
    ref = planes[0.0]
    cal = fit_reference_plane(ref, [HeightSample(planes[10.0], 10.0, planes[10.0].valid)], scale_terms="quadratic")
    hm = heights_from_reference(cal, planes[20.0])
    err = hm.height_mm[hm.valid] - 20.0
    const = fit_reference_plane(ref, [HeightSample(planes[10.0], 10.0, planes[10.0].valid)])
    assert const.fit_rms_mm > cal.fit_rms_mm  # one constant scale cannot follow the drift
    print(
        f"constant scale fit RMS {const.fit_rms_mm:.3f} mm; linear/quadratic: 20 mm plane error median {np.median(err):.4f}, max {np.abs(err).max():.4f} mm"
    )
    assert np.abs(err).max() < MAX_LINEAR_ERROR_MM
    # the reference itself is at height zero
    assert np.nanmax(np.abs(heights_from_reference(cal, ref).height_mm)) < 1e-9


def test_decoded_box_on_the_reference() -> None:
    """Decoded Gray codes (not ground truth): a 15 mm block measured against the reference screen."""
    model = scaled_rig_model(0.25)
    codec = codec_from_name("gray", model.projector.size, axes="u")
    normal = np.array([0.0, 0.0, -1.0])

    def scan(objects):
        rig = make_virtual_rig(Scene(objects), model=model, rng=1)
        return codec.decode(Sequencer(rig.projector, rig.cameras).run(codec.generate()).stacks[0])

    ref = scan((Plane(np.array([0.0, 0.0, REFERENCE_Z_MM]), normal),))
    plates = [scan((Plane(np.array([0.0, 0.0, REFERENCE_Z_MM - h]), normal),)) for h in (10.0, 20.0)]
    cal = fit_reference_plane(
        ref,
        [HeightSample(p, h, p.valid) for p, h in zip(plates, (10.0, 20.0), strict=True)],
        model="rational",
        scale_terms="per_pixel",
    )
    step = scan((Plane(np.array([0.0, 0.0, REFERENCE_Z_MM - 15.0]), normal, half_extent_mm=30.0),
                 Plane(np.array([0.0, 0.0, REFERENCE_Z_MM]), normal)))  # fmt: skip
    hm = heights_from_reference(cal, step)
    centre = hm.height_mm[110:150, 140:180]
    print(f"decoded block: mean {np.nanmean(centre):.3f} mm (true 15), background {np.nanmean(hm.height_mm[:30]):.3f}")
    assert np.nanmean(centre) == pytest.approx(15.0, abs=MAX_BLOCK_ERROR_MM)
    assert abs(np.nanmean(hm.height_mm[:30])) < MAX_BLOCK_ERROR_MM


def test_reference_plane_errors(planes) -> None:
    ref = planes[0.0]
    with pytest.raises(CalibrationError, match="two different heights"):
        fit_reference_plane(ref, [HeightSample(planes[10.0], 10.0, planes[10.0].valid)], model="rational")
    with pytest.raises(CalibrationError, match="valid pixels"):
        fit_reference_plane(ref, [HeightSample(planes[10.0], 10.0, np.zeros(ref.shape, bool))])
    with pytest.raises(CalibrationError, match="at least one"):
        fit_reference_plane(ref, [])
    with pytest.raises(InputError, match="axis"):
        code_difference(ref, ref, axis="w")  # type: ignore[arg-type]
    only_u = Correspondence(ref.u_proj, None, ref.valid, ref.projector_size)
    with pytest.raises(InputError, match="'v'"):
        code_difference(only_u, only_u, axis="v")
