"""Image stacks: natural order, dtypes kept, lossless round trips, and every error case."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from lightscan._core.colour import rgb_to_grey
from lightscan._core.errors import FileFormatError, InputError, MissingFileError, OutputExistsError, ShapeError
from lightscan._core.images import natural_sort_key, read_image, read_image_stack, write_image_stack

H, W = 24, 32  # small frames: these tests are about files, not pixels


def _frames(n: int, dtype: type = np.uint8, seed: int = 3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.integers(0, np.iinfo(dtype).max, size=(n, H, W), endpoint=True).astype(dtype)


def _imwrite(path: Path, image: np.ndarray) -> None:
    assert cv2.imwrite(str(path), image)


def test_natural_sort_key() -> None:
    names = ["frame_10.png", "frame_2.png", "Frame_1.png", "frame_2b.png", "frame_02.png", "a.png"]
    assert sorted(names, key=natural_sort_key) == [
        "a.png",
        "Frame_1.png",
        "frame_02.png",
        "frame_2.png",
        "frame_2b.png",
        "frame_10.png",
    ]


def test_read_sorts_naturally(tmp_path: Path) -> None:
    for i in (10, 2, 1, 0, 11, 3):
        _imwrite(tmp_path / f"frame_{i}.png", np.full((H, W), i, np.uint8))
    stack, files = read_image_stack(tmp_path)
    assert [f.name for f in files] == [f"frame_{i}.png" for i in (0, 1, 2, 3, 10, 11)]
    assert stack[:, 0, 0].tolist() == [0, 1, 2, 3, 10, 11]


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_write_read_round_trip_keeps_dtype(tmp_path: Path, dtype: type) -> None:
    frames = _frames(5, dtype)
    paths = write_image_stack(tmp_path / "cap", frames)
    assert [p.name for p in paths] == [f"frame_{i:03d}.png" for i in range(5)]
    stack, files = read_image_stack(tmp_path / "cap", expected_count=5)
    assert files == paths
    assert stack.dtype == dtype
    np.testing.assert_array_equal(stack, frames)
    if dtype is np.uint16:
        assert stack.max() > 255  # really 16-bit, not rescaled


def test_tiff_and_bmp(tmp_path: Path) -> None:
    frames16 = _frames(2, np.uint16)
    for i, f in enumerate(frames16):
        _imwrite(tmp_path / f"f{i}.tif", f)
    stack, _ = read_image_stack(tmp_path, pattern="*.tif")
    np.testing.assert_array_equal(stack, frames16)
    frames8 = _frames(2, np.uint8)
    for i, f in enumerate(frames8):
        _imwrite(tmp_path / f"f{i}.bmp", f)
    stack, _ = read_image_stack(tmp_path, pattern="*.bmp")
    np.testing.assert_array_equal(stack, frames8)


def test_colour_frames_to_grey_or_refused(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    bgr = rng.integers(0, 256, size=(2, H, W, 3), dtype=np.uint8)
    for i, f in enumerate(bgr):
        _imwrite(tmp_path / f"c{i}.png", f)
    stack, _ = read_image_stack(tmp_path)
    assert stack.shape == (2, H, W) and stack.dtype == np.uint8
    # the one documented conversion (RGB order), within 1 DN of OpenCV's fixed-point one
    np.testing.assert_array_equal(stack[1], rgb_to_grey(bgr[1][:, :, ::-1]))
    assert np.abs(stack[1].astype(int) - cv2.cvtColor(bgr[1], cv2.COLOR_BGR2GRAY)).max() <= 1
    with pytest.raises(ShapeError, match=r"c0\.png.*to_gray"):
        read_image_stack(tmp_path, to_gray=False)
    bgr16 = bgr[0].astype(np.uint16) * 257
    _imwrite(tmp_path / "deep.png", bgr16)
    grey16 = read_image(tmp_path / "deep.png")
    assert grey16.dtype == np.uint16
    np.testing.assert_array_equal(grey16, rgb_to_grey(bgr16[:, :, ::-1]))


@pytest.mark.parametrize(
    ("dtype", "suffix"), [(np.uint8, ".png"), (np.uint16, ".png"), (np.uint16, ".tif"), (np.float32, ".tif")]
)
def test_colour_stack_round_trip_is_exact_rgb(tmp_path: Path, dtype: type, suffix: str) -> None:
    rng = np.random.default_rng(7)
    if np.issubdtype(dtype, np.integer):
        stack = rng.integers(0, np.iinfo(dtype).max, size=(3, H, W, 3), endpoint=True).astype(dtype)
    else:
        stack = rng.random((3, H, W, 3)).astype(dtype) * 1000
    stack[0, 0, 0] = (np.iinfo(dtype).max if np.issubdtype(dtype, np.integer) else 1.0, 0, 0)  # pure red
    files = write_image_stack(tmp_path, stack, suffix=suffix)
    back, _ = read_image_stack(tmp_path, pattern=f"*{suffix}", colour=True)
    assert back.dtype == stack.dtype and back.shape == stack.shape
    np.testing.assert_array_equal(back, stack)
    # the files are RGB for other tools: OpenCV (BGR) sees red in its last channel
    assert cv2.imread(str(files[0]), cv2.IMREAD_UNCHANGED)[0, 0, 2] == stack[0, 0, 0, 0]
    grey, _ = read_image_stack(tmp_path, pattern=f"*{suffix}")
    np.testing.assert_array_equal(grey, rgb_to_grey(stack))


def test_colour_mode_keeps_grey_frames_and_refuses_mixed_stacks(tmp_path: Path) -> None:
    grey = np.arange(2 * H * W, dtype=np.uint8).reshape(2, H, W)
    write_image_stack(tmp_path, grey)
    back, _ = read_image_stack(tmp_path, colour=True)
    np.testing.assert_array_equal(back, grey)
    _imwrite(tmp_path / "frame_002.png", np.zeros((H, W, 3), np.uint8))
    with pytest.raises(FileFormatError, match=r"frame_002\.png.*colour.*frame_000\.png.*grey"):
        read_image_stack(tmp_path, colour=True)
    with pytest.raises(InputError, match="to_gray"):
        read_image_stack(tmp_path, colour=True, to_gray=True)


def test_write_refuses_float_png_and_bad_channels(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"lossless \.png.*float32"):
        write_image_stack(tmp_path, np.zeros((1, H, W, 3), np.float32))
    with pytest.raises(ShapeError, match=r"\(T, H, W, 3\)"):
        write_image_stack(tmp_path, np.zeros((1, H, W, 4), np.uint8))


def test_missing_folder(tmp_path: Path) -> None:
    with pytest.raises(MissingFileError, match=r"capture folder '.*nowhere' does not exist"):
        read_image_stack(tmp_path / "nowhere")
    (tmp_path / "file.png").write_bytes(b"")
    with pytest.raises(MissingFileError, match="not a folder"):
        read_image_stack(tmp_path / "file.png")


def test_no_matching_images_names_the_pattern(tmp_path: Path) -> None:
    with pytest.raises(FileFormatError, match=r"no files matching '\*\.png'.*empty"):
        read_image_stack(tmp_path)
    _imwrite(tmp_path / "a.tif", np.zeros((H, W), np.uint8))
    with pytest.raises(FileFormatError, match=r"no files matching '\*\.png'.*a\.tif"):
        read_image_stack(tmp_path)


@pytest.mark.parametrize("content", [b"", b"\x89PNG\r\n\x1a\n" + b"\x00" * 20], ids=["empty", "truncated"])
def test_corrupt_image_is_named(tmp_path: Path, content: bytes) -> None:
    write_image_stack(tmp_path, _frames(3))
    (tmp_path / "frame_001.png").write_bytes(content)
    with pytest.raises(FileFormatError, match=r"frame_001\.png"):
        read_image_stack(tmp_path)


def test_random_bytes_png_is_named(tmp_path: Path) -> None:
    write_image_stack(tmp_path, _frames(3))
    (tmp_path / "frame_002.png").write_bytes(np.random.default_rng(11).bytes(4096))
    with pytest.raises(FileFormatError, match=r"frame_002\.png.*not a readable image"):
        read_image_stack(tmp_path)


def test_frames_of_different_sizes(tmp_path: Path) -> None:
    write_image_stack(tmp_path, _frames(3))
    _imwrite(tmp_path / "frame_002.png", np.zeros((H + 1, W), np.uint8))
    with pytest.raises(FileFormatError) as info:
        read_image_stack(tmp_path)
    msg = str(info.value)
    assert "frame_002.png" in msg and f"{W}x{H + 1}" in msg and "frame_000.png" in msg and f"{W}x{H}" in msg


def test_mixed_dtypes(tmp_path: Path) -> None:
    write_image_stack(tmp_path, _frames(3))
    _imwrite(tmp_path / "frame_001.png", np.zeros((H, W), np.uint16))
    with pytest.raises(FileFormatError, match=r"frame_001\.png.*uint16.*uint8"):
        read_image_stack(tmp_path)


def test_expected_count(tmp_path: Path) -> None:
    write_image_stack(tmp_path, _frames(12))
    with pytest.raises(ShapeError, match=r"expected 22 frames for codec gray, found 12 in"):
        read_image_stack(tmp_path, expected_count=22, codec_name="gray")
    with pytest.raises(ShapeError, match=r"expected 10 frames, found 12"):
        read_image_stack(tmp_path, expected_count=10)
    with pytest.raises(InputError, match="expected_count"):
        read_image_stack(tmp_path, expected_count=0)
    with pytest.raises(InputError, match="pattern"):
        read_image_stack(tmp_path, pattern="/abs/*.png")


def test_hidden_and_temporary_files_are_skipped(tmp_path: Path) -> None:
    frames = _frames(2)
    write_image_stack(tmp_path, frames)
    _imwrite(tmp_path / ".frame_002.png.tmp-0123456789abcdef.png", np.zeros((H, W), np.uint8))
    stack, files = read_image_stack(tmp_path)
    assert len(files) == 2
    np.testing.assert_array_equal(stack, frames)


def test_write_refuses_existing_frames(tmp_path: Path) -> None:
    write_image_stack(tmp_path, _frames(3))
    with pytest.raises(OutputExistsError, match="overwrite"):
        write_image_stack(tmp_path, _frames(1, seed=9))
    np.testing.assert_array_equal(read_image_stack(tmp_path)[0], _frames(3))


def test_overwrite_replaces_frames_drops_stale_ones_keeps_other_files(tmp_path: Path) -> None:
    write_image_stack(tmp_path, _frames(5))
    (tmp_path / "notes.txt").write_text("keep me")
    _imwrite(tmp_path / "other_000.png", np.zeros((H, W), np.uint8))
    new = _frames(3, seed=8)
    write_image_stack(tmp_path, new, overwrite=True)
    stack, files = read_image_stack(tmp_path, pattern="frame_*.png")
    np.testing.assert_array_equal(stack, new)
    assert [f.name for f in files] == ["frame_000.png", "frame_001.png", "frame_002.png"]
    assert (tmp_path / "notes.txt").read_text() == "keep me" and (tmp_path / "other_000.png").exists()
    assert not any(".tmp-" in p.name for p in tmp_path.iterdir())


def test_write_validates(tmp_path: Path) -> None:
    with pytest.raises(ShapeError):
        write_image_stack(tmp_path, np.zeros((H, W), np.uint8))
    with pytest.raises(ShapeError):
        write_image_stack(tmp_path, np.zeros((0, H, W), np.uint8))
    with pytest.raises(InputError, match="uint8 or uint16"):
        write_image_stack(tmp_path, np.zeros((2, H, W), np.float32))
    with pytest.raises(InputError, match="prefix"):
        write_image_stack(tmp_path, _frames(1), prefix="../x")
    assert list(tmp_path.iterdir()) == []


def test_custom_prefix(tmp_path: Path) -> None:
    paths = write_image_stack(tmp_path, _frames(2), prefix="ref_")
    assert [p.name for p in paths] == ["ref_000.png", "ref_001.png"]


@pytest.mark.realdata
def test_reads_slstudio_skull_frames(slstudio_dir: Path) -> None:
    stack, files = read_image_stack(slstudio_dir / "skull_gray", expected_count=12)
    assert stack.shape == (12, 1352, 1688) and stack.dtype == np.uint8
    assert [f.name for f in files] == [f"frameSeq_{i:02d}.png" for i in range(12)]
    # Frame 0 is all-on, frame 1 all-off: the lit frame is brighter on average.
    assert stack[0].mean() > stack[1].mean()
