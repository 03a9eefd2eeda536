"""Latency calibration: exact on scripted devices with an injected clock, causal on the threaded rig."""

from __future__ import annotations

import numpy as np
import pytest

from lightscan._core.errors import DeviceError, InputError
from lightscan._core.types import ImageSize
from lightscan.rig.latency import LatencyReport, measure_latency
from lightscan.rig.sequencer import Sequencer
from lightscan.rig.sync import SoftwareTriggerSync
from lightscan.sim import make_virtual_rig, scaled_rig_model
from lightscan.sim.threaded import make_threaded_rig

#: Scripted display lag and camera frame period (s) of the fake-clock rig.
LAG_S = 0.037
FRAME_S = 0.010


class _Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.now += max(0.0, seconds)


class _LaggyProjector:
    """Records what was shown when; the image becomes visible LAG_S later."""

    size = ImageSize(16, 10)

    def __init__(self, clock: _Clock) -> None:
        self.clock = clock
        self.history = [(-np.inf, 0)]

    def show(self, image: np.ndarray) -> None:
        self.history.append((self.clock() + LAG_S, int(image.max())))

    def level_at(self, t: float) -> int:
        return [level for when, level in self.history if when <= t][-1]


class _StreamingCamera:
    """Each grab waits one frame period (advancing the clock) and shows what was visible then."""

    size = ImageSize(8, 6)
    bit_depth = 8

    def __init__(self, projector: _LaggyProjector, clock: _Clock, *, blind: bool = False) -> None:
        self.projector, self.clock, self.blind = projector, clock, blind

    def grab(self) -> np.ndarray:
        self.clock.now += FRAME_S
        level = 20 if self.blind else 10 + 0.8 * self.projector.level_at(self.clock.now)
        return np.full(self.size.shape, level, np.uint8)


def test_delays_are_exact_with_an_injected_clock() -> None:
    clock = _Clock()
    proj = _LaggyProjector(clock)
    report = measure_latency(proj, _StreamingCamera(proj, clock), n_flashes=6, clock=clock, sleep=clock.sleep)
    assert len(report.delays_s) == 6 and report.n_missed == 0
    # the first frame exposed after the lag arrives within one frame period of it
    for delay in report.delays_s:
        assert LAG_S <= delay < LAG_S + FRAME_S + 1e-9
    assert report.frame_interval_s == pytest.approx(FRAME_S)
    assert report.recommended_wait_s == pytest.approx(report.max_s + FRAME_S)
    assert report.min_s <= report.median_s <= report.max_s and report.spread_s >= 0
    assert report.white_level_dn > report.black_level_dn + 100


def test_report_round_trip_and_validation() -> None:
    report = LatencyReport((0.03, 0.04, 0.035), 4, 0.01, 10.0, 200.0)
    data = report.to_dict()
    assert data["n_missed"] == 1 and data["median_s"] == pytest.approx(0.035)
    assert LatencyReport.from_dict(data) == report
    with pytest.raises(InputError, match="delays_s"):
        LatencyReport((-1.0,), 1, None, 0, 1)
    with pytest.raises(InputError, match="n_flashes"):
        LatencyReport((0.1, 0.2), 1, None, 0, 1)
    with pytest.raises(InputError, match="LatencyReport"):
        LatencyReport.from_dict({"delays_s": []})


def test_a_camera_that_does_not_see_the_projection_is_refused() -> None:
    clock = _Clock()
    proj = _LaggyProjector(clock)
    with pytest.raises(DeviceError, match="point it at the projected area"):
        measure_latency(proj, _StreamingCamera(proj, clock, blind=True), clock=clock, sleep=clock.sleep)
    with pytest.raises(InputError, match="n_flashes"):
        measure_latency(proj, _StreamingCamera(proj, clock), n_flashes=0)


def test_threaded_rig_latency_is_causal_and_its_wait_gives_exact_captures() -> None:
    """Delays can never be shorter than display lag + camera transfer; waiting the recommended time is safe."""
    model = scaled_rig_model(0.125)
    latency, jitter, cam_latency = 0.006, 0.002, 0.002
    options = dict(
        model=model, rng=3, projector_latency_s=latency, projector_jitter_s=jitter, camera_latency_s=cam_latency
    )
    with make_threaded_rig("plane", **options) as rig:  # type: ignore[arg-type]
        report = measure_latency(rig.projector, rig.cameras[0], n_flashes=5, settle_s=0.01)
    assert report.n_missed == 0
    assert min(report.delays_s) >= latency + cam_latency
    assert report.recommended_wait_s > latency + jitter  # covers the worst display lag
    frames = np.stack([np.full(model.projector.size.shape, v, np.uint8) for v in (0, 255, 0, 255)])
    direct = make_virtual_rig("plane", model=model, rng=3)
    reference = Sequencer(direct.projector, direct.cameras).run(frames).stacks[0]
    with make_threaded_rig("plane", **options) as rig:  # type: ignore[arg-type]
        sync = SoftwareTriggerSync(report.recommended_wait_s)
        captured = Sequencer(rig.projector, rig.cameras, sync=sync).run(frames).stacks[0]
    assert np.array_equal(captured, reference)
