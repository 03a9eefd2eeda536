"""Re-ordering a free-running capture by its all-black frame."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.types import ImageSize
from lightscan.decode import frame_brightness, reorder_free_running
from lightscan.patterns import GrayCodeCodec, GrayCodeParams

#: Synthetic camera levels and read noise (DN).
BLACK_DN, WHITE_DN, NOISE_DN = 8.0, 180.0, 2.0


def _captures(codec: GrayCodeCodec, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    frames = codec.generate().astype(np.float32) / 255.0
    signal = BLACK_DN + frames * (WHITE_DN - BLACK_DN) + rng.normal(0.0, NOISE_DN, frames.shape)
    return np.clip(np.rint(signal), 0, 255).astype(np.uint8)


@pytest.mark.parametrize("references", ["last", "first"])
def test_every_rotation_is_recovered(references: str) -> None:
    codec = GrayCodeCodec(GrayCodeParams(ImageSize(64, 48), references=references))
    ordered = _captures(codec)
    n = codec.n_frames
    for start in range(n):  # the capture began on pattern `start`
        free_running = ordered[(start + np.arange(n)) % n]
        back, shift = reorder_free_running(free_running, codec.black_index)
        assert shift == start
        assert back.dtype == ordered.dtype
        np.testing.assert_array_equal(back, ordered)


def test_reorder_then_decode_is_the_identity() -> None:
    codec = GrayCodeCodec(GrayCodeParams(ImageSize(100, 20), axes="uv"))
    ordered = _captures(codec, seed=1)
    back, shift = reorder_free_running(np.roll(ordered, 7, axis=0), codec.black_index)
    assert shift == codec.n_frames - 7
    corr = codec.decode(back)
    assert corr.valid.all()
    np.testing.assert_array_equal(corr.u_proj, np.broadcast_to(np.arange(100.0), (20, 100)))


def test_hot_pixels_in_the_black_frame_do_not_fool_it() -> None:
    """0.9 % saturated pixels raise the plain mean of the black frame above a dark bit frame; the trimmed mean
    ignores them."""
    rng = np.random.default_rng(4)
    shape = (60, 80)
    frames = np.full((4, *shape), 2, dtype=np.uint16)
    frames[0] = 3000  # white
    frames[1][:, :12] = 3000  # a bit frame with only 15 % of the view lit
    frames[2][:, :40] = 3000
    black = 3
    hot = rng.choice(frames[black].size, size=int(0.009 * frames[black].size), replace=False)
    frames[black].flat[hot] = 65535
    assert frames[black].mean() > frames[1].mean()  # the plain mean would pick frame 1
    back, shift = reorder_free_running(np.roll(frames, 2, axis=0), black_index=black)
    assert shift == 2
    np.testing.assert_array_equal(back, frames)


def test_colour_stacks_are_accepted() -> None:
    codec = GrayCodeCodec(GrayCodeParams(ImageSize(32, 8), inverse=False))
    ordered = np.repeat(_captures(codec)[..., np.newaxis], 3, axis=-1)
    back, shift = reorder_free_running(np.roll(ordered, 3, axis=0), codec.black_index)
    assert shift == codec.n_frames - 3
    np.testing.assert_array_equal(back, ordered)


def test_no_clear_black_frame_raises() -> None:
    rng = np.random.default_rng(2)
    flat = rng.normal(100.0, 2.0, size=(10, 30, 40)).astype(np.float32)
    with pytest.raises(InputError, match="could not find the all-black frame"):
        reorder_free_running(flat, 3)
    codec = GrayCodeCodec(GrayCodeParams(ImageSize(64, 48)))
    captures = _captures(codec)
    captures[0] = captures[codec.black_index]  # two black frames
    with pytest.raises(InputError, match=r"could not find the all-black frame.*next darkest"):
        reorder_free_running(captures, codec.black_index)
    with pytest.raises(InputError, match="could not find the all-black frame"):
        reorder_free_running(np.zeros((5, 4, 4), np.uint8), 0)  # all frames equal


def test_argument_errors() -> None:
    stack = np.zeros((4, 3, 3), np.uint8)
    with pytest.raises(InputError, match=r"black_index: expected an integer in \[0, 3\], got 4"):
        reorder_free_running(stack, 4)
    with pytest.raises(ShapeError, match="captures"):
        reorder_free_running(stack[0], 0)
    with pytest.raises(ShapeError, match="T >= 2"):
        reorder_free_running(stack[:1], 0)
    with pytest.raises(InputError, match="min_separation"):
        reorder_free_running(stack, 0, min_separation=0.0)


def test_frame_brightness_is_a_trimmed_mean() -> None:
    frame = np.arange(1000, dtype=np.float64).reshape(1, 10, 100)
    frame[0, -1, -5:] = 1e9  # the 5 brightest pixels become outliers
    assert frame_brightness(frame)[0] == pytest.approx(np.arange(10, 990).mean())
    assert frame_brightness(frame, trim=0.0)[0] == pytest.approx(frame.mean())
    with_nan = np.array([[[1.0, np.nan, 3.0]]])
    assert frame_brightness(with_nan, trim=0.0)[0] == pytest.approx(2.0)


@pytest.mark.realdata
def test_slstudio_skull_sequence_rotations(slstudio_dir: Path) -> None:
    cv2 = pytest.importorskip("cv2")
    frames = np.stack(
        [
            cv2.imread(str(slstudio_dir / "skull_gray" / f"frameSeq_{i:02d}.png"), cv2.IMREAD_UNCHANGED)
            for i in range(12)
        ]
    )
    codec = GrayCodeCodec(GrayCodeParams(ImageSize(1824, 1140), inverse=False, references="first", drop_lsb=1))
    assert codec.black_index == 1
    for start in (0, 1, 5, 11):
        back, shift = reorder_free_running(frames[(start + np.arange(12)) % 12], codec.black_index)
        assert shift == start
        np.testing.assert_array_equal(back, frames)
