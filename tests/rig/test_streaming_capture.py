"""The Sequencer feeds a streaming decoder frame by frame; the result equals the batch decode."""

from __future__ import annotations

import numpy as np

from lightscan.decode.kernels import StreamingGrayDecoder
from lightscan.patterns.registry import codec_from_name
from lightscan.rig.sequencer import Sequencer
from lightscan.sim.default_rig import make_virtual_rig, scaled_rig_model


def _assert_same(a, b) -> None:
    np.testing.assert_array_equal(a.valid, b.valid)
    np.testing.assert_array_equal(a.u_proj, b.u_proj)


def test_stream_from_sequencer_equals_batch_decode() -> None:
    rig = make_virtual_rig("sphere", model=scaled_rig_model(0.25), rng=3)
    codec = codec_from_name("gray", rig.model.projector.size)
    stream = StreamingGrayDecoder(codec)
    seen: list[int] = []

    def on_frame(t: int, camera: int, image: np.ndarray) -> None:
        assert camera == 0
        seen.append(t)
        stream.push(image)

    capture = Sequencer(rig.projector, rig.cameras).run(codec.generate(), on_frame=on_frame)
    assert seen == list(range(codec.n_frames))
    assert stream.done
    _assert_same(stream.result(), codec.decode(capture.stacks[0], backend="numpy"))


class _FailsOnce:
    """A camera that fails on its 5th grab once, then works (to exercise a retry)."""

    def __init__(self, camera) -> None:
        self._camera = camera
        self._grabs = 0
        self.size = camera.size
        self.bit_depth = camera.bit_depth

    def grab(self) -> np.ndarray:
        self._grabs += 1
        if self._grabs == 5:
            raise RuntimeError("USB hiccup")
        return self._camera.grab()


def test_a_retry_restarts_the_stream_at_frame_zero() -> None:
    rig = make_virtual_rig("plane", model=scaled_rig_model(0.25), rng=4)
    codec = codec_from_name("gray", rig.model.projector.size)
    stream = StreamingGrayDecoder(codec)
    starts = 0

    def on_frame(t: int, camera: int, image: np.ndarray) -> None:
        nonlocal starts
        if t == 0:
            starts += 1
            stream.reset()
        stream.push(image)

    capture = Sequencer(rig.projector, [_FailsOnce(rig.cameras[0])], retries=1).run(codec.generate(), on_frame=on_frame)
    assert starts == 2
    assert capture.metadata["attempts"] == 2
    _assert_same(stream.result(), codec.decode(capture.stacks[0], backend="numpy"))
