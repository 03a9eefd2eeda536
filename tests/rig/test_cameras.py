"""Cameras through one protocol: a video file and an image folder read exactly like a webcam."""

from __future__ import annotations

import sys

import cv2
import numpy as np
import pytest

from lightscan._core.errors import DeviceError, FileFormatError, MissingFileError
from lightscan._core.images import write_image_stack
from lightscan._core.types import ImageSize
from lightscan.rig.cameras import (
    CameraInfo,
    GenICamCamera,
    ImageFolderCamera,
    OpenCVCamera,
    VideoFileCamera,
    list_cameras,
)
from lightscan.rig.devices import Camera
from lightscan.rig.sequencer import Sequencer
from lightscan.sim.devices import VirtualProjector

SIZE = ImageSize(64, 48)
N_FRAMES = 5


def _frames(colour: bool) -> np.ndarray:
    rng = np.random.default_rng(1)
    shape = (N_FRAMES, *SIZE.shape, 3) if colour else (N_FRAMES, *SIZE.shape)
    return rng.integers(0, 256, shape, dtype=np.uint8)


def _write_video(path, frames: np.ndarray) -> None:
    """Lossless FFV1 (this OpenCV build's FFmpeg writes and reads it bit-exact)."""
    colour = frames.ndim == 4
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"FFV1"), 10.0, (SIZE.width, SIZE.height), colour)
    assert writer.isOpened(), "this OpenCV build cannot write FFV1"
    for f in frames:
        writer.write(f[:, :, ::-1] if colour else f)  # OpenCV writes BGR
    writer.release()


@pytest.fixture
def grey_video(tmp_path):
    frames = _frames(False)
    path = tmp_path / "grey.avi"
    _write_video(path, frames)
    return path, frames


def test_video_file_frames_come_back_exactly(grey_video, tmp_path) -> None:
    path, frames = grey_video
    cam = VideoFileCamera(path, grey=True)
    assert isinstance(cam, Camera)
    assert cam.size == SIZE and cam.bit_depth == 8 and cam.n_frames == N_FRAMES
    for f in frames:
        np.testing.assert_array_equal(cam.grab(), f)
    with pytest.raises(DeviceError, match=f"ended after {N_FRAMES} frame"):
        cam.grab()
    cam.close()
    colour = _frames(True)
    _write_video(tmp_path / "colour.avi", colour)
    with VideoFileCamera(tmp_path / "colour.avi") as cam:
        got = cam.grab()
        assert got.shape == (*SIZE.shape, 3)
        np.testing.assert_array_equal(got, colour[0])  # RGB, as the projector's colour frames


def test_video_file_loops_and_errors(grey_video, tmp_path) -> None:
    path, frames = grey_video
    with VideoFileCamera(path, grey=True, loop=True) as cam:
        got = [cam.grab() for _ in range(N_FRAMES + 2)]
    np.testing.assert_array_equal(got[N_FRAMES], frames[0])
    with pytest.raises(MissingFileError):
        VideoFileCamera(tmp_path / "missing.avi")
    (tmp_path / "junk.avi").write_bytes(b"not a video")
    with pytest.raises(FileFormatError):
        VideoFileCamera(tmp_path / "junk.avi")


def test_opencv_camera_reads_a_stream_and_reports_refused_settings(grey_video) -> None:
    """A file through the webcam class: the frames, and the manual settings a file backend cannot take."""
    path, frames = grey_video
    with OpenCVCamera(str(path), backend="ffmpeg", grey=True, exposure=100.0, gain=2.0) as cam:
        assert isinstance(cam, Camera) and cam.size == SIZE
        np.testing.assert_array_equal(cam.grab(), frames[0])
        assert {"auto_exposure", "exposure", "gain", "auto_white_balance"} <= set(cam.refused)
        assert cam.settings["exposure"]["requested"] == 100.0 and cam.settings["exposure"]["accepted"] is False
        with pytest.raises(DeviceError, match="refused exposure"):
            cam.exposure = 50.0
        assert cam.flush() == 1  # buffer_size 1: one frame dropped
        np.testing.assert_array_equal(cam.grab(), frames[2])


def test_opencv_camera_that_does_not_exist() -> None:
    with pytest.raises(DeviceError, match="cannot be opened"):
        OpenCVCamera("/dev/video-does-not-exist", backend="v4l2", timeout_s=0.5)


def test_image_folder_replays_in_natural_order(tmp_path) -> None:
    stack = np.random.default_rng(2).integers(0, 4096, (12, *SIZE.shape), dtype=np.uint16)
    write_image_stack(tmp_path / "caps", stack)
    cam = ImageFolderCamera(tmp_path / "caps")
    assert isinstance(cam, Camera)
    assert cam.size == SIZE and cam.bit_depth == 16 and cam.n_frames == 12
    got = np.stack([cam.grab() for _ in range(12)])
    assert got.dtype == np.uint16
    np.testing.assert_array_equal(got, stack)
    with pytest.raises(DeviceError, match="no more frames after 12"):
        cam.grab()
    cam.rewind()
    np.testing.assert_array_equal(cam.grab(), stack[0])
    with pytest.raises(MissingFileError):
        ImageFolderCamera(tmp_path / "nothing")
    with pytest.raises(FileFormatError, match="no files matching"):
        ImageFolderCamera(tmp_path / "caps", pattern="*.tif")


def test_a_video_and_a_folder_drive_the_sequencer_like_a_webcam(grey_video, tmp_path) -> None:
    path, frames = grey_video
    projector = VirtualProjector(ImageSize(8, 4))
    patterns = np.zeros((N_FRAMES, 4, 8), np.uint8)
    with VideoFileCamera(path, grey=True) as video:
        from_video = Sequencer(projector, [video]).run(patterns).stacks[0]
    np.testing.assert_array_equal(from_video, frames)
    write_image_stack(tmp_path / "replay", from_video)
    from_folder = Sequencer(projector, [ImageFolderCamera(tmp_path / "replay")]).run(patterns).stacks[0]
    np.testing.assert_array_equal(from_folder, frames)


def test_genicam_without_harvesters_is_a_clear_error(monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "harvesters", None)
    monkeypatch.setitem(sys.modules, "harvesters.core", None)
    with pytest.raises(DeviceError, match="harvesters"):
        GenICamCamera()


def test_list_cameras() -> None:
    found = list_cameras()
    assert all(isinstance(c, CameraInfo) for c in found)
    assert CameraInfo("/dev/video0", "cam", "v4l2").to_dict() == {"id": "/dev/video0", "name": "cam", "kind": "v4l2"}
