"""The frame point colours come from: the white frame, else an evenly lit mean of the frames."""

from __future__ import annotations

import numpy as np
import pytest

from lightscan._core.types import ImageSize
from lightscan.patterns.registry import codec_from_name
from lightscan.scan.workflow import _texture_of

SIZE = ImageSize(64, 48)


def test_white_frame_when_the_codec_has_one() -> None:
    codec = codec_from_name("gray", SIZE)
    frames = codec.generate()
    assert codec.white_index is not None
    assert np.array_equal(_texture_of(codec, frames), frames[codec.white_index])


@pytest.mark.parametrize("name", ["phase", "phase_cue", "heterodyne"])
def test_fringe_codecs_without_references_give_an_evenly_lit_picture(name: str) -> None:
    # the projector looking at itself: each N-step set averages to half the light everywhere,
    # so the mean of the frames is flat at 127.5 DN up to the rounding of the uint8 levels
    codec = codec_from_name(name, SIZE, axes="uv", n_steps=4, pitch_px=8)
    assert codec.white_index is None
    frames = codec.generate()
    texture = _texture_of(codec, frames)
    assert texture.shape == frames.shape[1:] and texture.dtype == frames.dtype
    assert np.abs(texture.astype(float) - 127.5).max() <= 1.0


def test_colour_stacks_keep_their_channels() -> None:
    codec = codec_from_name("heterodyne", SIZE, n_steps=4, pitch_px=8)
    frames = np.repeat(codec.generate()[..., None], 3, axis=-1)
    texture = _texture_of(codec, frames)
    assert texture.shape == (*frames.shape[1:3], 3)
    assert np.array_equal(texture[..., 0], texture[..., 2])
