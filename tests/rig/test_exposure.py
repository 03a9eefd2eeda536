"""Automatic exposure from a white/black pair, and HDR merging of several exposures."""

from __future__ import annotations

import numpy as np
import pytest

from lightscan._core.errors import DeviceError, InputError, ShapeError
from lightscan._core.types import ImageSize
from lightscan.patterns.registry import codec_from_name
from lightscan.rig.exposure import auto_exposure, capture_hdr, merge_hdr
from lightscan.sim import RenderSettings, make_virtual_rig, scaled_rig_model

#: Rounding to integer DN: the largest error of one captured value (DN).
QUANTIZATION_DN = 0.5


class _ExposureCamera:
    """A virtual camera with a settable exposure (signal of white, DN), on the direct rig."""

    def __init__(self, rig, exposure: float, rng: int = 0) -> None:
        self.rig, self.exposure, self._rng = rig, float(exposure), np.random.default_rng(rng)

    @property
    def size(self) -> ImageSize:
        return self.rig.renderers[0].camera_size

    @property
    def bit_depth(self) -> int:
        return 8

    def grab(self) -> np.ndarray:
        r = self.rig.renderers[0]
        s = r.settings
        image = r.expected(self.rig.projector.current) * np.float32(self.exposure / s.exposure)
        image += np.sqrt(np.maximum(image, 0) / s.electrons_per_dn + s.read_noise_dn**2) * self._rng.standard_normal(
            image.shape, dtype=np.float32
        )
        return np.clip(np.rint(image), 0, 255).astype(np.uint8)


@pytest.fixture(scope="module")
def rig():
    return make_virtual_rig("sphere", model=scaled_rig_model(0.125), rng=0)


@pytest.mark.parametrize("start", [2000.0, 20.0])
def test_auto_exposure_reaches_the_target_without_saturation(rig, start: float) -> None:
    cam = _ExposureCamera(rig, start)
    result = auto_exposure(rig.projector, cam, target=0.85, tolerance=0.05)
    assert cam.exposure == result.exposure
    assert abs(result.white_level_dn / 255 - 0.85) <= 0.05
    assert result.saturated_fraction <= 1e-3
    assert result.contrast_dn > 0.5 * 255
    assert result.iterations == len(result.history) >= 2
    assert result.to_dict()["exposure"] == result.exposure


def test_auto_exposure_refuses_too_little_contrast_and_cameras_without_control() -> None:
    # room light as bright as the projector: white - black is about half of white, below a 60 % limit
    bright_room = make_virtual_rig("plane", model=scaled_rig_model(0.125), settings=RenderSettings(ambient=1.0), rng=0)
    with pytest.raises(DeviceError, match="ambient light"):
        auto_exposure(bright_room.projector, _ExposureCamera(bright_room, 20.0), min_contrast=0.6)
    with pytest.raises(InputError, match="exposure"):
        auto_exposure(bright_room.projector, bright_room.cameras[0])
    with pytest.raises(ShapeError, match="mask"):
        auto_exposure(bright_room.projector, _ExposureCamera(bright_room, 20.0), mask=np.ones((2, 2), bool))
    with pytest.raises(DeviceError, match="no exposure within"):
        auto_exposure(bright_room.projector, _ExposureCamera(bright_room, 1.0), exposure_limits=(0.5, 2.0))


def test_merge_hdr_keeps_the_brightest_unsaturated_exposure() -> None:
    rng = np.random.default_rng(0)
    radiance = np.exp(rng.uniform(np.log(0.05), np.log(200.0), (12, 16)))  # DN per unit exposure, 4000:1
    pattern = np.stack([np.where(rng.random((12, 16)) < 0.5, 1.0, 0.1) for _ in range(5)])
    exposures = (1.0, 8.0, 64.0)
    signal = pattern[None] * radiance[None, None] * np.asarray(exposures)[:, None, None, None]
    stacks = [np.clip(np.rint(s), 0, 255).astype(np.uint8) for s in signal]
    hdr = merge_hdr(stacks, exposures)
    assert hdr.stack.dtype == np.float32 and hdr.reference_exposure == 64.0
    for i in range(len(exposures)):
        unsat = (signal[i] < 254.5).all(axis=0)
        longer_unsat = np.zeros_like(unsat)
        for j in range(i + 1, len(exposures)):
            longer_unsat |= (signal[j] < 254.5).all(axis=0)
        expect = unsat & ~longer_unsat
        assert np.array_equal(hdr.chosen == i, expect | ((i == 0) & ~unsat & ~longer_unsat))
    truth = pattern * radiance * 64.0
    ok = ~hdr.saturated
    bound = QUANTIZATION_DN * 64.0 / np.asarray(exposures)[hdr.chosen]  # rounding error scaled to the reference
    assert np.all(np.abs(hdr.stack - truth)[:, ok] <= bound[ok] + 1e-3)
    assert hdr.saturated.sum() == int((~(signal[0] < 254.5).all(axis=0)).sum())


def test_merge_hdr_validation() -> None:
    a = np.zeros((2, 3, 4), np.uint8)
    with pytest.raises(InputError, match="different"):
        merge_hdr([a, a], [1.0, 1.0])
    with pytest.raises(ShapeError, match="stacks\\[1\\]"):
        merge_hdr([a, np.zeros((2, 3, 5), np.uint8)], [1.0, 2.0])
    with pytest.raises(InputError, match="one stack per exposure"):
        merge_hdr([a], [1.0, 2.0])


def test_hdr_capture_decodes_where_one_exposure_saturates() -> None:
    """Per-pixel thresholds fail where the long exposure saturates and the short one is too dark; HDR does not."""
    rig = make_virtual_rig("sphere", model=scaled_rig_model(0.125), settings=RenderSettings(blur_sigma_px=1.0), rng=0)
    truth = rig.truth(0)
    exposures = [1000.0, 250.0, 15.0]
    codec = codec_from_name("gray", rig.model.projector.size, inverse=False)
    frames = codec.generate()
    cam = _ExposureCamera(rig, exposures[0])
    hdr = capture_hdr(rig.projector, cam, frames, exposures)
    good_single = []
    for e in exposures:
        cam.exposure = e
        good_single.append(_good(codec.decode(np.stack([_grab(rig, cam, f) for f in frames])), truth))
    # the default 4 % of full scale as the contrast limit, at the reference (longest) exposure
    hdr_codec = codec_from_name("gray", rig.model.projector.size, inverse=False, min_contrast=0.04 * 255 * 1000 / 250)
    good_hdr = _good(hdr_codec.decode(hdr.stack), truth)
    assert good_hdr > good_single[0] + 0.2  # saturated
    assert good_hdr > good_single[2] + 0.2  # too dark
    assert good_hdr >= max(good_single) - 0.02
    assert (hdr.chosen == 1).sum() > (hdr.chosen == 0).sum()


def _grab(rig, cam, frame):
    rig.projector.show(frame)
    return cam.grab()


def _good(corr, truth) -> float:
    """Fraction of lit pixels decoded within one projector column of the truth."""
    ok = corr.valid & truth.lit & (np.abs(corr.u_proj - truth.u_proj) <= 1.0)
    return float(ok.sum() / truth.lit.sum())
