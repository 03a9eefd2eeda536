"""The Sequencer drives a projector and cameras, keeps frame order and reports device failures."""

from __future__ import annotations

import numpy as np
import pytest

from lightscan._core.errors import DeviceError, InputError, ShapeError
from lightscan._core.types import ImageSize
from lightscan.rig import CaptureSet, Sequencer
from lightscan.sim import RenderSettings, default_rig_model, make_virtual_rig, scaled_rig_model

LEVELS = (0, 60, 120, 180, 240)


@pytest.fixture(scope="module")
def rig():
    return make_virtual_rig("plane", model=scaled_rig_model(0.125), rng=0)


def _uniform_frames(size: ImageSize, levels=LEVELS) -> np.ndarray:
    return np.stack([np.full(size.shape, level, np.uint8) for level in levels])


def test_frames_are_captured_in_order(rig) -> None:
    frames = _uniform_frames(rig.projector.size)
    calls = []
    labels = [f"level_{x}" for x in LEVELS]
    capture = Sequencer(rig.projector, rig.cameras).run(
        frames, labels=labels, progress=lambda i, n: calls.append((i, n))
    )
    assert isinstance(capture, CaptureSet)
    assert capture.n_frames == len(LEVELS) and capture.n_cameras == 1
    stack = capture.stacks[0]
    assert stack.shape == (len(LEVELS), *rig.model.cameras[0].size.shape) and stack.dtype == np.uint8
    # each frame matches the noise-free rendering of its own level (mean over the image, noise averages out)
    renderer = rig.renderers[0]
    expected = [float(renderer.expected(f).mean()) for f in frames]
    np.testing.assert_allclose(stack.reshape(len(LEVELS), -1).mean(axis=1), expected, atol=0.1)
    assert np.all(np.diff(expected) > 20)
    assert capture.frame_labels == tuple(labels)
    assert calls == [(i + 1, len(LEVELS)) for i in range(len(LEVELS))]
    meta = capture.metadata
    assert meta["n_frames"] == len(LEVELS) and meta["bit_depths"] == [8]
    assert meta["projector_size"] == rig.projector.size.to_dict()
    assert meta["camera_sizes"] == [rig.model.cameras[0].size.to_dict()]
    assert len(meta["shown_timestamps_s"]) == len(LEVELS) and all(len(t) == 1 for t in meta["grab_timestamps_s"])
    assert np.all(np.diff(meta["shown_timestamps_s"]) >= 0)


def test_every_camera_is_grabbed() -> None:
    model = default_rig_model(camera_size=ImageSize(96, 80), projector_size=ImageSize(96, 60), n_cameras=2)
    rig = make_virtual_rig("plane", model=model, settings=RenderSettings(bit_depth=12, exposure=3000.0), rng=1)
    capture = Sequencer(rig.projector, rig.cameras).run(_uniform_frames(rig.projector.size, (0, 255)))
    assert capture.n_cameras == 2
    for stack in capture.stacks:
        assert stack.shape == (2, 80, 96) and stack.dtype == np.uint16
        assert stack[1].mean() > stack[0].mean() + 1000
    assert capture.frame_labels is None


def test_frame_validation(rig) -> None:
    seq = Sequencer(rig.projector, rig.cameras)
    with pytest.raises(ShapeError, match=r"\(T, 100, 160\).*160x100.*\(3, 10, 10\)"):
        seq.run(np.zeros((3, 10, 10), np.uint8))
    with pytest.raises(InputError, match="uint8"):
        seq.run(np.zeros((2, 100, 160), np.float32))
    with pytest.raises(InputError, match="2 labels"):
        seq.run(np.zeros((2, 100, 160), np.uint8), labels=["only one"])
    with pytest.raises(InputError, match="at least one frame"):
        seq.run(np.zeros((0, 100, 160), np.uint8))


class _FlakyCamera:
    """A camera that fails on a given grab."""

    def __init__(self, size: ImageSize, fail_at: int, shape: tuple[int, ...] | None = None) -> None:
        self._size, self._fail_at, self._shape, self._count = size, fail_at, shape, 0

    @property
    def size(self) -> ImageSize:
        return self._size

    @property
    def bit_depth(self) -> int:
        return 8

    def grab(self) -> np.ndarray:
        self._count += 1
        if self._count - 1 == self._fail_at:
            if self._shape is not None:
                return np.zeros(self._shape, np.uint8)
            raise RuntimeError("USB transfer timed out")
        return np.zeros(self._size.shape, np.uint8)


class _BrokenProjector:
    size = ImageSize(8, 6)

    def show(self, image: np.ndarray) -> None:
        raise OSError("display disconnected")


def test_device_failures_name_frame_and_camera(rig) -> None:
    good = rig.cameras[0]
    flaky = _FlakyCamera(good.size, fail_at=2)
    seq = Sequencer(rig.projector, [good, flaky])
    frames = _uniform_frames(rig.projector.size)
    with pytest.raises(DeviceError, match=r"frame 2 \('c'\): camera 1 failed to grab: USB transfer timed out") as info:
        seq.run(frames, labels="abcde")
    assert isinstance(info.value.__cause__, RuntimeError)
    wrong_shape = _FlakyCamera(good.size, fail_at=1, shape=(5, 5))
    with pytest.raises(DeviceError, match=r"frame 1: camera 0 returned shape \(5, 5\)"):
        Sequencer(rig.projector, [wrong_shape]).run(frames)
    with pytest.raises(DeviceError, match=r"frame 0: the projector failed.*display disconnected"):
        Sequencer(_BrokenProjector(), [_FlakyCamera(ImageSize(4, 4), fail_at=-1)]).run(np.zeros((1, 6, 8), np.uint8))


def test_sequencer_checks_its_devices(rig) -> None:
    with pytest.raises(InputError, match="projector"):
        Sequencer(object(), rig.cameras)  # type: ignore[arg-type]
    with pytest.raises(InputError, match="at least one camera"):
        Sequencer(rig.projector, [])
    with pytest.raises(InputError, match=r"cameras\[0\]"):
        Sequencer(rig.projector, [object()])  # type: ignore[list-item]


def test_capture_set_validation() -> None:
    with pytest.raises(ShapeError, match="stacks\\[1\\]"):
        CaptureSet((np.zeros((2, 4, 4)), np.zeros((3, 4, 4))))
    with pytest.raises(InputError, match="frame_labels"):
        CaptureSet((np.zeros((2, 4, 4)),), frame_labels=("a",))
    with pytest.raises(ShapeError):
        CaptureSet((np.zeros((4, 4)),))
