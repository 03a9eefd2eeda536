"""The threaded virtual rig: devices in their own threads, exact timing, and scans as accurate as the direct rig."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from lightscan._core.errors import DeviceError, InputError, ShapeError
from lightscan.geometry.triangulate import triangulate
from lightscan.patterns.registry import codec_from_name
from lightscan.rig.devices import Camera, Projector
from lightscan.rig.sequencer import Sequencer
from lightscan.rig.sync import FreeRunningSync, HardwareTriggerSync, SoftwareTriggerSync
from lightscan.sim import make_virtual_rig, scaled_rig_model
from lightscan.sim.devices import VirtualProjector
from lightscan.sim.threaded import ThreadedCamera, ThreadedProjector, free_running_stream, make_threaded_rig

#: Display latency, jitter and camera timing of the "realistic" rig, scaled down to ms so tests stay fast.
LATENCY_S = 0.008
JITTER_S = 0.002
CAMERA_PERIOD_S = 0.005
CAMERA_LATENCY_S = 0.003
#: Point errors of the threaded and the direct rig agree within this fraction: both are dominated by the
#: Gray-code quantization (uniform over one projector column, the same for both); camera noise only flips
#: the rare pixels right at stripe edges, where the two rigs draw different noise.
SAME_ACCURACY_REL = 0.02
#: Coverage of the lit pixels agrees within this (absolute fraction), for the same reason.
SAME_COVERAGE_ABS = 0.005


@pytest.fixture(scope="module")
def model():
    return scaled_rig_model(0.25)


def _errors(codec, stack, model, truth) -> tuple[float, float, float]:
    pmap = triangulate(codec.decode(stack), model, 0)
    both = pmap.valid & truth.lit
    err = np.linalg.norm(pmap.points_mm[both] - truth.points_mm[both], axis=-1)
    return float(np.sqrt(np.mean(err**2))), float(np.median(err)), float(both.sum() / truth.lit.sum())


@pytest.fixture(scope="module")
def direct_scan(model):
    codec = codec_from_name("gray", model.projector.size)
    rig = make_virtual_rig("sphere", model=model, rng=1)
    stack = Sequencer(rig.projector, rig.cameras).run(codec.generate()).stacks[0]
    return codec, stack, _errors(codec, stack, model, rig.truth(0))


@pytest.mark.parametrize("strategy", ["software", "free_running", "hardware"])
def test_threaded_rig_scans_as_accurately_as_the_direct_rig(model, direct_scan, strategy: str) -> None:
    codec, _stack, (rms_direct, median_direct, coverage_direct) = direct_scan
    sync = {
        "software": SoftwareTriggerSync(LATENCY_S + JITTER_S + CAMERA_LATENCY_S + CAMERA_PERIOD_S),
        "free_running": FreeRunningSync(period_s=3 * CAMERA_PERIOD_S),
        "hardware": HardwareTriggerSync(),
    }[strategy]
    with make_threaded_rig(
        "sphere",
        model=model,
        rng=2,
        mode="triggered" if strategy == "hardware" else "free_running",
        projector_latency_s=LATENCY_S,
        projector_jitter_s=JITTER_S,
        frame_period_s=CAMERA_PERIOD_S,
        camera_latency_s=CAMERA_LATENCY_S,
        buffer_size=64,
    ) as rig:
        capture = Sequencer(rig.projector, rig.cameras, sync=sync, retries=2).run(codec.generate())
        rms, median, coverage = _errors(codec, capture.stacks[0], model, rig.truth(0))
    assert abs(rms - rms_direct) <= SAME_ACCURACY_REL * rms_direct
    assert abs(median - median_direct) <= SAME_ACCURACY_REL * median_direct
    assert abs(coverage - coverage_direct) <= SAME_COVERAGE_ABS
    assert coverage > 0.95


def test_software_trigger_is_bit_identical_to_the_direct_rig(model, direct_scan) -> None:
    """Same seed, same noise stream: with the right wait the threaded rig captures exactly the same frames."""
    codec, stack, _ = direct_scan
    with make_threaded_rig(
        "sphere", model=model, rng=1, projector_latency_s=LATENCY_S, projector_jitter_s=JITTER_S
    ) as rig:
        sync = SoftwareTriggerSync(LATENCY_S + JITTER_S + 0.001)
        threaded = Sequencer(rig.projector, rig.cameras, sync=sync).run(codec.generate()).stacks[0]
    assert np.array_equal(threaded, stack)


def test_projector_schedule_and_sync_output(model) -> None:
    times: list[float] = []
    seen = threading.Event()

    def on_trigger(t: float) -> None:
        times.append(t)
        seen.set()

    with ThreadedProjector(VirtualProjector(model.projector.size), latency_s=0.01, jitter_s=0.0, rng=0) as proj:
        assert isinstance(proj, Projector)
        proj.connect_trigger(on_trigger)
        white = np.full(model.projector.size.shape, 255, np.uint8)
        proj.show(white)
        submitted = proj.last_presented_s
        assert submitted is not None
        assert proj.image_at(submitted).max() == 0  # not visible yet: latency
        assert proj.image_at(submitted + 0.0100001).min() == 255
        assert seen.wait(2.0)
        assert times[0] == pytest.approx(submitted + 0.01)
        with pytest.raises(ShapeError):
            proj.show(np.zeros((3, 3), np.uint8))
        with pytest.raises(InputError, match="uint8"):
            proj.show(white.astype(np.float32))
        frames = np.stack([np.full(model.projector.size.shape, v, np.uint8) for v in (0, 80, 160, 240)])
        proj.start_cycle(frames, 0.02)
        start, phase = proj._cycle[1], proj._cycle[3]  # type: ignore[index]
        for k in range(6):
            level = int(proj.image_at(start + 0.02 * k + 0.001)[0, 0])
            assert level == frames[(phase + k) % 4, 0, 0]
        with pytest.raises(DeviceError, match="cycling"):
            proj.show(white)
        proj.stop_cycle()
        proj.fail_after = proj._shown  # type: ignore[attr-defined]
        with pytest.raises(DeviceError, match="display disconnected"):
            proj.show(white)


def test_camera_modes_timeouts_and_flush(model) -> None:
    rig = make_virtual_rig("plane", model=model, rng=0)
    with ThreadedProjector(VirtualProjector(model.projector.size), latency_s=0.002, jitter_s=0.0) as proj:
        with ThreadedCamera(rig.renderers[0], proj, mode="triggered", timeout_s=0.05, rng=0) as cam:
            assert isinstance(cam, Camera) and cam.bit_depth == 8
            with pytest.raises(DeviceError, match=r"no frame within 0\.05 s"):
                cam.grab()  # nothing shown: no trigger
            proj.show(np.full(model.projector.size.shape, 255, np.uint8))
            bright = cam.grab()
            assert bright.shape == model.cameras[0].size.shape and bright.mean() > 100
        with ThreadedCamera(rig.renderers[0], proj, frame_period_s=0.002, rng=0) as cam:
            cam.grab()
            cam.flush()
            cam.exposure = 50.0
            dim = cam.grab()
            assert dim.mean() < bright.mean() / 2  # a quarter of the exposure
            with pytest.raises(InputError, match="exposure"):
                cam.exposure = -1
        with pytest.raises(InputError, match="jitter_s"):
            ThreadedCamera(rig.renderers[0], proj, frame_period_s=0.001, jitter_s=0.002)


def test_free_running_stream_is_reproducible(model) -> None:
    rig = make_virtual_rig("plane", model=scaled_rig_model(0.125), rng=0)
    frames = codec_from_name("gray", rig.model.projector.size).generate()
    a, ia = free_running_stream(rig.renderers[0], frames, 40, period_s=3, frame_period_s=1, drop_probability=0.2, rng=4)
    b, ib = free_running_stream(rig.renderers[0], frames, 40, period_s=3, frame_period_s=1, drop_probability=0.2, rng=4)
    assert np.array_equal(a, b) and np.array_equal(ia, ib)
    assert a.shape[0] == 40 and set(np.unique(ia)) <= set(range(frames.shape[0]))
    # pattern changes only forward through the cycle (drops skip frames, never patterns backwards)
    steps = np.diff(ia) % frames.shape[0]
    assert np.all(steps <= 2)
