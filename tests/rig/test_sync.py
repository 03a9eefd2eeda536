"""Synchronization strategies: complete, correctly ordered sequences or a clear error, never a mis-ordered one.

Two kinds of simulated devices are used:

- :func:`lightscan.sim.threaded.free_running_stream`, a deterministic (clock-free) simulation
  of a free-running camera watching a cycling projector with jitter, dropped and duplicated
  frames, to test the stream analysis over many seeds with exact ground truth;
- the threaded virtual rig (:mod:`lightscan.sim.threaded`), projector and camera in their
  own threads with latency and jitter, driven through the Sequencer with each strategy.

Correctness of a captured frame is judged against the noise-free rendering of every
pattern: frame ``k`` must be closest to pattern ``k``.
"""

from __future__ import annotations

import json
import threading

import numpy as np
import pytest

from lightscan._core.errors import DeviceError, InputError, OutputExistsError
from lightscan._core.types import ImageSize
from lightscan.patterns.registry import codec_from_name
from lightscan.rig.sequencer import Sequencer
from lightscan.rig.sync import (
    DirectSync,
    FreeRunningSync,
    HardwareTriggerSync,
    SoftwareTriggerSync,
    call_with_timeout,
    find_black_index,
    make_sync,
    order_free_running_stream,
)
from lightscan.sim import make_virtual_rig, scaled_rig_model
from lightscan.sim.threaded import free_running_stream, make_threaded_rig

#: Camera frames per projected pattern in the free-running simulations (projector period / camera period).
FRAMES_PER_PATTERN = 3
#: Cycles recorded: 2.5 always holds one complete black-to-black cycle.
CYCLES = 2.5
#: Display latency and jitter of the threaded rig (s): short, so the tests stay fast.
DISPLAY_LATENCY_S = 0.004
DISPLAY_JITTER_S = 0.001
CAMERA_PERIOD_S = 0.003
CAMERA_LATENCY_S = 0.001
#: Software-trigger wait that covers the worst display lag (latency + jitter) with margin.
SAFE_WAIT_S = DISPLAY_LATENCY_S + DISPLAY_JITTER_S + 0.002


@pytest.fixture(scope="module")
def small():
    model = scaled_rig_model(0.125)
    rig = make_virtual_rig("plane", model=model, rng=0)
    codec = codec_from_name("gray", model.projector.size)
    frames = codec.generate()
    expected = np.stack([rig.renderers[0].expected(f) for f in frames])
    return model, rig, codec, frames, expected


def _pattern_of(stack: np.ndarray, expected: np.ndarray) -> np.ndarray:
    """For each captured frame, the pattern whose noise-free rendering it is closest to."""
    d = np.abs(stack.astype(np.float32)[:, None] - expected[None]).mean(axis=(2, 3))
    return np.argmin(d, axis=1)


# -- the stream analysis, deterministic, many seeds ------------------------------------------------------------------------


def _stream(small, seed: int, *, drop: float = 0.0, dup: float = 0.0, jitter: float = 0.3):
    _model, rig, codec, frames, _ = small
    n = int(CYCLES * codec.n_frames * FRAMES_PER_PATTERN)
    return free_running_stream(
        rig.renderers[0],
        frames,
        n,
        period_s=float(FRAMES_PER_PATTERN),
        frame_period_s=1.0,
        jitter_s=jitter,
        drop_probability=drop,
        duplicate_probability=dup,
        rng=seed,
    )


def test_clean_streams_are_always_ordered(small) -> None:
    _model, _rig, codec, frames, _ = small
    for seed in range(6):
        stream, truth = _stream(small, seed)
        result = order_free_running_stream(stream, frames)
        assert np.array_equal(truth[result.stream_indices], np.arange(codec.n_frames)), seed
        assert np.array_equal(result.stack, stream[result.stream_indices])
        assert result.complete_cycles >= 1


def test_dropped_and_duplicated_frames_give_order_or_error_never_misorder(small) -> None:
    """24 seeds with 20 % dropped and 10 % duplicated frames: each ends ordered or with a DeviceError."""
    _model, _rig, codec, frames, _ = small
    ok = failed = 0
    for seed in range(24):
        stream, truth = _stream(small, 100 + seed, drop=0.2, dup=0.1)
        try:
            result = order_free_running_stream(stream, frames)
        except DeviceError as exc:
            assert "camera 0" in str(exc)
            failed += 1
            continue
        assert np.array_equal(truth[result.stream_indices], np.arange(codec.n_frames)), f"seed {seed} misordered"
        ok += 1
    # both outcomes happen at this rate: the check is exercised, and most captures still succeed
    assert ok > 0 and failed > 0
    assert ok > failed


def test_heavy_drops_lose_whole_patterns_and_are_refused(small) -> None:
    _model, _rig, codec, frames, _ = small
    for seed in range(5):
        stream, truth = _stream(small, 200 + seed, drop=0.6)
        try:
            result = order_free_running_stream(stream, frames)
        except DeviceError:
            continue
        assert np.array_equal(truth[result.stream_indices], np.arange(codec.n_frames))


def test_a_missing_pattern_is_named(small) -> None:
    _model, _rig, _codec, frames, _ = small
    stream, truth = _stream(small, 7, jitter=0.0)
    keep = truth != 5  # pattern 5 never captured: every cycle is one short
    with pytest.raises(DeviceError, match=r"expected 18: patterns were dropped"):
        order_free_running_stream(stream[keep], frames)


def test_a_doubled_pattern_is_refused(small) -> None:
    _model, _rig, _codec, frames, _ = small
    stream, truth = _stream(small, 8, jitter=0.0)
    # pattern 3 shows up again after pattern 4 in one cycle (a projector hiccup)
    where = int(np.flatnonzero(truth == 4)[-1]) + 1
    again = stream[truth == 3][:FRAMES_PER_PATTERN]
    broken = np.concatenate([stream[:where], again, stream[where:]])
    with pytest.raises(DeviceError, match="camera 0"):
        order_free_running_stream(broken, frames)


def test_too_short_streams_and_dark_streams_are_refused(small) -> None:
    _model, _rig, codec, frames, _ = small
    stream, _truth = _stream(small, 9)
    with pytest.raises(DeviceError, match="record longer"):
        order_free_running_stream(stream[: codec.n_frames * FRAMES_PER_PATTERN // 2], frames)
    with pytest.raises(DeviceError, match="no contrast"):
        order_free_running_stream(np.full_like(stream, 7), frames)


def test_black_frame_and_argument_checks(small) -> None:
    _model, _rig, codec, frames, _ = small
    assert find_black_index(frames) == codec.black_index
    with pytest.raises(InputError, match="exactly one all-black frame"):
        find_black_index(np.zeros((3, 4, 4), np.uint8))
    stream, _ = _stream(small, 1)
    with pytest.raises(InputError, match="boundary_fraction"):
        order_free_running_stream(stream, frames, boundary_fraction=2.0)
    with pytest.raises(InputError, match="stream"):
        order_free_running_stream(stream[:1], frames)


# -- the Sequencer with threaded devices -------------------------------------------------------------------------------------


def _threaded(small, seed: int, **kw):
    model = small[0]
    options = dict(
        model=model,
        rng=seed,
        projector_latency_s=DISPLAY_LATENCY_S,
        projector_jitter_s=DISPLAY_JITTER_S,
        frame_period_s=CAMERA_PERIOD_S,
        camera_latency_s=CAMERA_LATENCY_S,
        camera_jitter_s=0.0005,
        buffer_size=64,
        timeout_s=0.3,
    )
    options.update(kw)
    return make_threaded_rig("plane", **options)


def test_software_trigger_gives_the_direct_rigs_frames(small) -> None:
    """Exact timing by construction: the same noise stream gives bit-identical captures."""
    model, _rig, _codec, frames, _ = small
    direct = make_virtual_rig("plane", model=model, rng=5)
    reference = Sequencer(direct.projector, direct.cameras).run(frames).stacks[0]
    with _threaded(small, 5, duplicate_probability=0.2, drop_probability=0.2) as rig:
        capture = Sequencer(rig.projector, rig.cameras, sync=SoftwareTriggerSync(SAFE_WAIT_S)).run(frames)
    assert np.array_equal(capture.stacks[0], reference)
    assert capture.metadata["sync"]["name"] == "software"


def test_software_trigger_without_wait_detects_stale_frames(small) -> None:
    _model, _rig, _codec, frames, _ = small
    with _threaded(small, 6, projector_latency_s=0.02) as rig:
        with pytest.raises(DeviceError, match="stale frame"):
            Sequencer(rig.projector, rig.cameras, sync=SoftwareTriggerSync(0.0)).run(frames)


@pytest.mark.parametrize("drop, dup", [(0.0, 0.0), (0.1, 0.1)])
def test_hardware_trigger_orders_or_fails(small, drop: float, dup: float) -> None:
    _model, _rig, codec, frames, expected = small
    outcomes = []
    for seed in range(4):
        with _threaded(small, 10 + seed, mode="triggered", drop_probability=drop, duplicate_probability=dup) as rig:
            seq = Sequencer(rig.projector, rig.cameras, sync=HardwareTriggerSync(), grab_timeout_s=2.0)
            try:
                stack = seq.run(frames).stacks[0]
            except DeviceError as exc:
                assert "camera 0" in str(exc)
                outcomes.append("error")
                continue
        assert np.array_equal(_pattern_of(stack, expected), np.arange(codec.n_frames))
        outcomes.append("ok")
    if drop == 0.0:
        assert outcomes == ["ok"] * 4
    else:
        assert "error" in outcomes  # 18 frames at 10 % drop + 10 % duplicate: some sequence breaks


@pytest.mark.parametrize("drop, dup", [(0.0, 0.0), (0.05, 0.05)])
def test_free_running_orders_or_fails(small, drop: float, dup: float) -> None:
    _model, _rig, codec, frames, expected = small
    sync = FreeRunningSync(period_s=FRAMES_PER_PATTERN * CAMERA_PERIOD_S)
    outcomes = []
    for seed in range(3):
        with _threaded(small, 20 + seed, drop_probability=drop, duplicate_probability=dup) as rig:
            try:
                capture = Sequencer(rig.projector, rig.cameras, sync=sync, retries=2).run(frames)
            except DeviceError as exc:
                assert "camera 0" in str(exc)
                outcomes.append("error")
                continue
        assert np.array_equal(_pattern_of(capture.stacks[0], expected), np.arange(codec.n_frames))
        assert capture.metadata["free_running"][0]["complete_cycles"] >= 1
        outcomes.append("ok")
    if drop == 0.0:
        assert outcomes == ["ok"] * 3


def test_free_running_with_a_projector_driven_by_the_sequencer(small) -> None:
    """A projector that cannot cycle on its own: the Sequencer cycles it while the camera streams."""
    _model, _rig, codec, frames, expected = small

    class PlainProjector:  # hides start_cycle: only size and show
        def __init__(self, inner) -> None:
            self.inner = inner

        @property
        def size(self) -> ImageSize:
            return self.inner.size

        def show(self, image):
            return self.inner.show(image)

    with _threaded(small, 30) as rig:
        sync = FreeRunningSync(period_s=FRAMES_PER_PATTERN * CAMERA_PERIOD_S)
        capture = Sequencer(PlainProjector(rig.projector), rig.cameras, sync=sync, retries=2).run(frames)
    assert np.array_equal(_pattern_of(capture.stacks[0], expected), np.arange(codec.n_frames))


# -- failures: timeouts, partial frames on disk, retries -----------------------------------------------------------------


class _FailingOnce:
    """A camera whose first run fails at frame 2 (USB hiccup), then works."""

    def __init__(self, inner) -> None:
        self.inner, self.calls = inner, 0

    @property
    def size(self) -> ImageSize:
        return self.inner.size

    @property
    def bit_depth(self) -> int:
        return self.inner.bit_depth

    def grab(self):
        self.calls += 1
        if self.calls == 3:
            raise RuntimeError("USB transfer error")
        return self.inner.grab()


class _Hanging:
    size = ImageSize(8, 6)
    bit_depth = 8

    def __init__(self) -> None:
        self.release = threading.Event()

    def grab(self):
        self.release.wait(5.0)
        return np.zeros((6, 8), np.uint8)


def test_camera_that_stops_keeps_frames_on_disk(small, tmp_path) -> None:
    _model, _rig, _codec, frames, _ = small
    partial = tmp_path / "partial"
    with _threaded(small, 40) as rig:
        rig.cameras[0].stop_after = 5
        seq = Sequencer(rig.projector, rig.cameras, sync=SoftwareTriggerSync(SAFE_WAIT_S), partial_dir=partial)
        with pytest.raises(DeviceError, match=r"frame 5: camera 0 failed to grab.*no frame within") as info:
            seq.run(frames)
    message = str(info.value)
    assert "saved in" in message and "attempt_1" in message
    saved = sorted((partial / "attempt_1" / "cam0").glob("frame_*.png"))
    record = json.loads((partial / "attempt_1" / "capture.json").read_text())
    assert len(saved) == record["frames_captured"][0] == 5
    assert "no frame within" in record["error"]


def test_retry_recovers_from_a_transient_failure(small) -> None:
    _model, rig, _codec, frames, _ = small
    cam = _FailingOnce(rig.cameras[0])
    capture = Sequencer(rig.projector, [cam], retries=1).run(frames)
    assert capture.metadata["attempts"] == 2 and capture.n_frames == frames.shape[0]
    broken = _FailingOnce(rig.cameras[0])
    broken.grab = lambda: (_ for _ in ()).throw(RuntimeError("USB transfer error"))  # type: ignore[method-assign]
    with pytest.raises(
        DeviceError, match=r"frame 0: camera 0 failed to grab: USB transfer error \(failed 2 attempts\)"
    ) as info:
        Sequencer(rig.projector, [broken], retries=1).run(frames)
    assert isinstance(info.value.__cause__, RuntimeError)


def test_hanging_camera_times_out_instead_of_hanging() -> None:
    cam = _Hanging()
    from lightscan.sim.devices import VirtualProjector

    try:
        with pytest.raises(DeviceError, match=r"frame 0: camera 0 failed to grab: no answer within 0.05 s"):
            Sequencer(VirtualProjector(cam.size), [cam], grab_timeout_s=0.05).run(np.zeros((2, 6, 8), np.uint8))
    finally:
        cam.release.set()
    with pytest.raises(DeviceError, match="no answer"):
        call_with_timeout(lambda: threading.Event().wait(1.0), 0.01)
    assert call_with_timeout(lambda: 3, 1.0) == 3


def test_display_that_disappears_is_a_clear_error(small, tmp_path) -> None:
    _model, _rig, _codec, frames, _ = small
    with _threaded(small, 41) as rig:
        rig.projector.fail_after = 3
        with pytest.raises(DeviceError, match=r"frame 3: the projector failed.*display disconnected"):
            Sequencer(
                rig.projector, rig.cameras, sync=SoftwareTriggerSync(SAFE_WAIT_S), partial_dir=tmp_path / "p"
            ).run(frames)
    assert len(list((tmp_path / "p" / "attempt_1" / "cam0").glob("*.png"))) == 3


def test_partial_dir_must_be_new(small, tmp_path) -> None:
    _model, rig, _codec, frames, _ = small
    (tmp_path / "old.txt").write_text("x")
    with pytest.raises(OutputExistsError, match="partial_dir"):
        Sequencer(rig.projector, rig.cameras, partial_dir=tmp_path).run(frames)


def test_make_sync_and_parameters() -> None:
    assert isinstance(make_sync("direct"), DirectSync)
    sw = make_sync("software", latency_s=0.05)
    assert sw.to_dict()["latency_s"] == 0.05
    assert make_sync("hardware").name == "hardware"
    assert make_sync("free_running", period_s=0.2).to_dict()["period_s"] == 0.2
    with pytest.raises(InputError, match="direct, software, free_running, hardware"):
        make_sync("magic")
    with pytest.raises(InputError, match="latency_s"):
        SoftwareTriggerSync(-1.0)
    with pytest.raises(InputError, match="cycles"):
        FreeRunningSync(cycles=1.5)
    with pytest.raises(InputError, match="sync"):
        make_sync("software", bogus=1)
