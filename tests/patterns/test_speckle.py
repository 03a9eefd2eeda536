"""Random speckle: the self-reference, a reference-plane capture, and the plane on the virtual rig.

The quarter-scale virtual rig (320x256 camera, 320x200 projector, 1 px dots: about 1.4
camera px per dot at 500 mm) captures the pattern once on a reference plane at
``Z0 = 450 mm`` and once on the scene plane at 500 mm (about 21 px of disparity). The plane
RMS is compared with the codec's own limit, computed from the rig itself per valid pixel:

- the matcher's own error: the decode of the noise-free captures (``Renderer.expected``, both
  the reference and the scene) against the true projector column (the parabola's sub-pixel
  bias, "pixel locking", and the block's spread of disparities on a tilted view);
- the noise: the rig's noise model (shot noise ``signal / (e-/DN)``, read noise, 1/12 DN^2
  of rounding) drawn on both noise-free images and propagated by decoding the draws (block
  matching is not linear in the images);

``sigma_u = sqrt(bias**2 + noise**2)``, taken to depth by the triangulation's sensitivity
(mm per projector px). The measured plane RMS must lie within a factor 1.5 of it either way.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from lightscan._core.correspondence import Correspondence
from lightscan._core.errors import InputError, SequenceError, ShapeError
from lightscan._core.types import ImageSize
from lightscan.geometry.light_plane import Plane
from lightscan.geometry.uncertainty import point_sigma_mm
from lightscan.patterns import SpeckleCodec, SpeckleParams, SpeckleReference, codec_from_dict, codec_from_name
from lightscan.patterns.speckle import match_rows, reference_plane_depth
from lightscan.rig.sequencer import Sequencer
from lightscan.scan.workflow import captures_to_maps
from lightscan.sim.default_rig import DEFAULT_BASELINE_MM, make_virtual_rig, scaled_rig_model
from lightscan.sim.scene import Plane as ScenePlane
from lightscan.sim.scene import Scene

RIG_SCALE = 0.25
SEED = 11
REFERENCE_SEED = 12
#: Distance of the reference plane (mm); the scene plane is at the rig's 500 mm.
Z0_MM = 450.0
SCENE_MM = 500.0
#: Measured plane RMS / limit must lie in [1 / LIMIT_FACTOR, LIMIT_FACTOR].
LIMIT_FACTOR = 1.5
#: Noise draws of both images for the propagation.
N_DRAWS = 6
#: The verged rig is not a rectified fronto-parallel pair: the reference-plane depth relation holds to first order.
#: Tolerance of its median depth (relative), from the toe-in of the default rig (about 8.5 degrees).
DEPTH_RELATION_REL = 0.01


@pytest.fixture(scope="module")
def setup():
    model = scaled_rig_model(RIG_SCALE)
    toward = np.array([0.0, 0.0, -1.0])
    ref_rig = make_virtual_rig(
        Scene((ScenePlane(np.array([0.0, 0.0, Z0_MM]), toward, albedo=0.9),)), model=model, rng=REFERENCE_SEED
    )
    rig = make_virtual_rig("plane", model=model, rng=SEED)
    codec = codec_from_name("speckle", model.projector.size)
    pattern = codec.generate()
    ref_image = Sequencer(ref_rig.projector, ref_rig.cameras).run(pattern).stacks[0][0]
    reference = SpeckleReference.from_plane(ref_image, model, Plane((0.0, 0.0, 1.0), Z0_MM))
    return model, ref_rig, rig, codec, reference


def _noise(x: np.ndarray, settings, rng: np.random.Generator) -> np.ndarray:
    var = np.maximum(x, 0) / settings.electrons_per_dn + settings.read_noise_dn**2 + 1.0 / 12.0
    return x + rng.standard_normal(x.shape) * np.sqrt(var)


def test_plane_rms_is_at_its_limit(setup) -> None:
    model, ref_rig, rig, codec, reference = setup
    with_ref = codec_from_name("speckle", model.projector.size, reference=reference)
    stack = Sequencer(rig.projector, rig.cameras).run(codec.generate()).stacks[0]
    view = captures_to_maps(with_ref, stack, model)
    truth = rig.truth(0)
    both = view.pointmap.valid & truth.lit
    err_mm = np.linalg.norm(view.pointmap.points_mm[both] - truth.points_mm[both], axis=-1)

    # the limit: noise-free decode (bias) and decodes of noise draws on both images
    pattern = codec.generate()[0]
    ref_clean = ref_rig.renderers[0].expected(pattern).astype(np.float64)
    scene_clean = rig.renderers[0].expected(pattern).astype(np.float64)
    clean_ref = SpeckleReference(ref_clean, reference.u_proj, Z0_MM)
    clean = with_ref.decode(scene_clean[None], reference=clean_ref)
    rng = np.random.default_rng(SEED)
    s = rig.renderers[0].settings
    draws = []
    for _ in range(N_DRAWS):
        noisy_ref = SpeckleReference(_noise(ref_clean, s, rng), reference.u_proj, Z0_MM)
        draws.append(with_ref.decode(_noise(scene_clean, s, rng)[None], reference=noisy_ref).u_proj)
    use = both & clean.valid & np.isfinite(np.stack(draws)).all(axis=0)
    bias = (clean.u_proj - truth.u_proj)[use]
    noise_var = np.mean([(d - clean.u_proj)[use] ** 2 for d in draws], axis=0)
    unit = Correspondence(
        truth.u_proj, None, truth.lit, model.projector.size, uncertainty_px=np.ones(truth.lit.shape, np.float32)
    )
    sens = point_sigma_mm(unit, model)[use]
    sigma_px = np.sqrt(bias**2 + noise_var)
    figures = {
        "valid_fraction": float(both.sum() / truth.lit.sum()),
        "rms_mm": float(np.sqrt(np.mean(err_mm**2))),
        "rms_u_px": float(np.sqrt(np.mean((view.correspondence.u_proj - truth.u_proj)[both] ** 2))),
        "bias_u_px": float(np.sqrt(np.mean(bias**2))),
        "noise_u_px": float(np.sqrt(np.mean(noise_var))),
        "limit_mm": float(np.sqrt(np.mean((sigma_px * sens) ** 2))),
    }
    figures["ratio"] = figures["rms_mm"] / figures["limit_mm"]
    print(f"speckle (quarter-scale rig, reference at {Z0_MM:g} mm, plane at {SCENE_MM:g} mm): {figures}")
    # blocks of 11 px leave 10 of the 320 columns unmatched; the reference plane's view ends a little earlier
    assert figures["valid_fraction"] > 0.85
    assert 1 / LIMIT_FACTOR <= figures["ratio"] <= LIMIT_FACTOR


def test_reference_plane_depth_relation(setup) -> None:
    model, _, rig, codec, reference = setup
    stack = Sequencer(rig.projector, rig.cameras).run(codec.generate()).stacks[0]
    p = codec.params
    disparity, score, _, _ = match_rows(
        stack[0], reference.image, p.block_size_px, p.min_disparity_px, p.max_disparity_px
    )
    good = score >= p.min_score
    f = float(model.cameras[0].fx)
    z = reference_plane_depth(-disparity[good], Z0_MM, f, DEFAULT_BASELINE_MM)
    median = float(np.median(z))
    print(f"speckle: median depth from the reference relation {median:.2f} mm (plane at {SCENE_MM:g} mm)")
    assert abs(median - SCENE_MM) <= DEPTH_RELATION_REL * SCENE_MM
    assert reference_plane_depth(0.0, Z0_MM, f, DEFAULT_BASELINE_MM) == Z0_MM


def test_self_reference_decodes_shifted_patterns() -> None:
    """A pattern shifted by k columns (a plane at another depth in a rectified pair) decodes to the columns."""
    size = ImageSize(96, 32)
    codec = SpeckleCodec(SpeckleParams(size))
    frame = codec.generate()
    for k in (-7, 3, 12):
        shifted = np.roll(frame, k, axis=2)
        corr = codec.decode(shifted)
        cols = np.arange(size.width) - k
        inside = corr.valid
        assert inside.mean() > 0.7
        assert np.abs(corr.u_proj - cols)[inside].max() <= 0.5


def test_layout_round_trip_and_checks() -> None:
    codec = codec_from_name("speckle", ImageSize(64, 48), dot_fraction=0.3, pattern_seed=4)
    frame = codec.generate()
    assert frame.shape == (1, 48, 64) and set(np.unique(frame)) == {0, 255}
    assert abs((frame > 0).mean() - 0.3) < 0.05
    again = codec_from_dict(json.loads(json.dumps(codec.to_dict())))
    assert again.params == codec.params
    np.testing.assert_array_equal(again.generate(), frame)
    assert not np.array_equal(codec_from_name("speckle", ImageSize(64, 48), pattern_seed=5).generate(), frame)
    with pytest.raises(SequenceError, match="flat"):
        codec.decode(np.full_like(frame, 80))
    with pytest.raises(ShapeError, match="rows"):
        codec.decode(frame[:, :40], check=False)
    for kwargs, match in [
        (dict(block_size_px=8), "block_size_px"),
        (dict(dot_fraction=1.0), "dot_fraction"),
        (dict(min_disparity_px=5, max_disparity_px=6), "max_disparity_px"),
        (dict(min_score=1.5), "min_score"),
    ]:
        with pytest.raises(InputError, match=match):
            SpeckleParams(ImageSize(64, 48), **kwargs)
    with pytest.raises(InputError, match="unknown parameters"):
        codec_from_name("speckle", ImageSize(64, 48), block=3)


def _plane_rms_mm(codec, rig, model) -> tuple[float, float]:
    stack = Sequencer(rig.projector, rig.cameras).run(codec.generate()).stacks[0]
    view = captures_to_maps(codec, stack, model)
    truth = rig.truth(0)
    both = view.pointmap.valid & truth.lit
    err = np.linalg.norm(view.pointmap.points_mm[both] - truth.points_mm[both], axis=-1)
    return float(np.sqrt(np.mean(err**2))), float(both.sum() / truth.lit.sum())


def test_predicted_reference_works_as_a_captured_one(setup) -> None:
    """Without a reference capture, the calibration predicts the reference image (no blur, no shading)."""
    model, _, rig, codec, reference = setup
    predicted = SpeckleReference.from_rig(codec.generate()[0], model, Plane((0.0, 0.0, 1.0), Z0_MM))
    rms_pred, valid_pred = _plane_rms_mm(SpeckleCodec(codec.params, predicted), rig, model)
    rms_capt, valid_capt = _plane_rms_mm(SpeckleCodec(codec.params, reference), rig, model)
    print(
        f"speckle: predicted reference {rms_pred:.4f} mm RMS ({valid_pred:.3f} valid), "
        f"captured reference {rms_capt:.4f} mm ({valid_capt:.3f})"
    )
    assert 1 / LIMIT_FACTOR <= rms_pred / rms_capt <= LIMIT_FACTOR
    assert valid_pred >= valid_capt - 0.01


def test_self_reference_on_a_camera_of_another_size_says_what_to_give(setup) -> None:
    _, _, rig, codec, _ = setup
    stack = Sequencer(rig.projector, rig.cameras).run(codec.generate()).stacks[0]
    with pytest.raises(ShapeError, match="from_plane"):
        codec.decode(stack)
