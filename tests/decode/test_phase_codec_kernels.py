"""The phase codecs' compiled decode (backend="numba") against the NumPy reference (backend="numpy")."""

from __future__ import annotations

import numpy as np
import pytest

from lightscan._core.types import ImageSize
from lightscan.decode.kernels import PHASE_COORD_TOLERANCE_PER_PITCH
from lightscan.patterns.registry import codec_from_name
from lightscan.rig.sequencer import Sequencer
from lightscan.sim.default_rig import make_virtual_rig, scaled_rig_model

#: Pixels whose mask may differ between the backends (a threshold met within rounding), as a fraction.
MAX_TIE_FRACTION = 1e-4
#: float32 rounding of ``uncertainty_px`` (relative).
UNCERTAINTY_REL_TOL = 1e-6

CASES = [
    ("phase", {"n_steps": 4}),
    ("phase", {"n_steps": 3, "pitch_px": 4000.0}),
    ("phase_cue", {"n_steps": 3, "axes": "uv"}),
    ("heterodyne", {"n_steps": 4}),
    ("heterodyne", {"n_steps": 4, "axes": "uv"}),
    ("heterodyne", {"n_steps": 4, "n_frequencies": 2}),
    ("heterodyne", {"n_steps": 5, "n_frequencies": 4, "phase_method": "lsq"}),
    ("gray_phase", {"n_steps": 4, "axes": "uv"}),
    ("gray_phase", {"n_steps": 3, "electrons_per_dn": 4.0}),
]


def _agree(codec, stack) -> None:
    ref = codec.decode(stack, backend="numpy")
    fast = codec.decode(stack)
    ties = int((ref.valid != fast.valid).sum())
    assert ties <= MAX_TIE_FRACTION * ref.valid.size, f"{ties} mask differences"
    both = ref.valid & fast.valid
    for axis in codec.params.axes:
        pitch = codec.fringe_pitches(axis)["fine"]
        a, b = getattr(ref, f"{axis}_proj"), getattr(fast, f"{axis}_proj")
        if both.any():
            assert np.abs(a[both] - b[both]).max() <= PHASE_COORD_TOLERANCE_PER_PITCH * max(pitch, 1.0) * 1.01 + 1e-9
        assert np.isnan(b[~fast.valid]).all()
    # sqrt(a1**2 + a2**2) vs np.hypot: 1 ulp, then float32
    np.testing.assert_allclose(fast.contrast, ref.contrast, rtol=UNCERTAINTY_REL_TOL, atol=1e-6)
    np.testing.assert_allclose(fast.uncertainty_px[both], ref.uncertainty_px[both], rtol=UNCERTAINTY_REL_TOL)
    assert np.isnan(fast.uncertainty_px[~fast.valid]).all()


@pytest.fixture(scope="module")
def rig():
    return make_virtual_rig("steps", model=scaled_rig_model(0.25), rng=3)


@pytest.mark.parametrize(("name", "kw"), CASES)
def test_kernel_matches_reference_on_virtual_rig(rig, name, kw) -> None:
    codec = codec_from_name(name, rig.model.projector.size, **kw)
    stack = Sequencer(rig.projector, rig.cameras).run(codec.generate()).stacks[0]
    assert codec.decode(stack).valid.mean() > 0.2 or name == "phase"
    _agree(codec, stack)


@pytest.mark.parametrize(("name", "kw"), CASES)
@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32])
def test_kernel_matches_reference_on_codec_frames(name, kw, dtype) -> None:
    size = ImageSize(160, 48)
    kw = {k: v for k, v in kw.items() if k != "pitch_px"}
    codec = codec_from_name(name, size, saturation_dn=1e6, **kw)
    rng = np.random.default_rng(0)
    frames = 20.0 + 0.8 * codec.generate().astype(np.float64) + rng.normal(0, 1.5, (codec.n_frames, *size.shape))
    scale = {np.uint8: 1.0, np.uint16: 257.0, np.float32: 1.0 / 255.0}[dtype]
    stack = frames * scale
    stack = np.rint(stack).astype(dtype) if dtype != np.float32 else stack.astype(np.float32)
    _agree(codec, stack)


def test_masks_are_the_references_with_nan_frames() -> None:
    codec = codec_from_name("heterodyne", ImageSize(128, 32), n_steps=4, pitch_px=8.0)
    stack = (40 + 0.7 * codec.generate().astype(np.float32)) / 255.0
    stack[3, 5, 7] = np.nan
    stack[:, 10:12, 40:44] = 0.1  # no modulation
    fast = codec.decode(stack)
    assert not fast.valid[5, 7] and not fast.valid[10:12, 40:44].any()
    _agree(codec, stack)


def test_backend_is_checked() -> None:
    codec = codec_from_name("phase_cue", ImageSize(64, 16))
    with pytest.raises(ValueError, match="backend"):
        codec.decode(codec.generate(), backend="cuda")


def test_plan_is_structured_and_cached() -> None:
    codec = codec_from_name("heterodyne", ImageSize(256, 64), axes="uv", n_frequencies=3)
    plan = codec.decode_plan(np.uint8)
    assert plan is codec.decode_plan(np.dtype(np.uint8))
    assert [a.axis for a in plan.axes] == ["u", "v"]
    u = plan.axes[0]
    assert u.unwrap == "heterodyne" and len(u.fringes) == 3 and len(u.beat_pitches_px) == 3
    assert u.fringes[0].indices == (0, 1, 2, 3) and u.fringes[0].formula == "four_step"
    assert plan.masks.saturation_dn == 255.0
