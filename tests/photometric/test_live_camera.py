"""The real-time loop with a camera double: a grabber thread, the newest frame measured, drops counted."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from lightscan._core.errors import DeviceError, InputError
from lightscan.photometric.calibrate import LedCalibration
from lightscan.photometric.depth import HeightResult
from lightscan.photometric.evaluate import measured_object_height
from lightscan.photometric.video import StreamReport, run_live
from lightscan.photometric.virtual import virtual_frame
from lightscan.sim.led_rig import LedRig
from lightscan.sim.led_scenes import led_scene

#: The double's frame period (s): long enough that an instant measurement is always done before the next frame.
PERIOD_S = 0.04
#: A slow measurement takes this many frame periods, so at most one frame in three can be measured.
SLOW_PERIODS = 3
#: Frames per run.
N_FRAMES = 24
#: Object height error on the quarter-size virtual rig (Table 5.3's 16 mm at 800x600, / 4).
OBJECT_TOLERANCE_MM = 4.0


class _FakeCamera:
    """Delivers ``frames`` on its own clock, one every ``period`` s, like a free-running camera.

    ``seq_step`` > 1 makes its frame counter skip numbers (frames lost by the camera);
    ``fail_after`` makes it stop delivering (unplugged) after that many frames.
    """

    def __init__(self, frames: list[np.ndarray], period: float, *, seq_step: int = 1, fail_after: int | None = None,
                 stamps: str = "none") -> None:  # fmt: skip
        self.frames = frames
        self.period = period
        self.seq_step = seq_step
        self.fail_after = fail_after
        self.stamps = stamps
        self.grabs = 0
        self._t0: float | None = None

    def grab(self) -> np.ndarray:
        if self.fail_after is not None and self.grabs >= self.fail_after:
            raise DeviceError("fake camera: unplugged")
        now = time.perf_counter()
        if self._t0 is None:
            self._t0 = now
        due = self._t0 + self.grabs * self.period
        if due > now:
            time.sleep(due - now)
        frame = self.frames[self.grabs % len(self.frames)]
        self.grabs += 1
        return frame

    def frame_stamp(self) -> tuple[int | None, float | None]:
        k = self.grabs - 1
        if self.stamps == "counter":
            return k * self.seq_step, None
        if self.stamps == "time":
            return None, k * self.seq_step * self.period
        return None, None


def _result(frame: np.ndarray) -> HeightResult:
    z = np.zeros(frame.shape[:2], np.float32)
    return HeightResult(z, np.ones(z.shape, bool), np.zeros(z.shape, bool))


def _instant(frame: np.ndarray) -> HeightResult:
    return _result(frame)


def _slow(frame: np.ndarray) -> HeightResult:
    time.sleep(SLOW_PERIODS * PERIOD_S)
    return _result(frame)


def _tiny_frames() -> list[np.ndarray]:
    return [np.full((4, 6, 3), k, np.uint8) for k in range(3)]


def _no_grabber_left() -> bool:
    return not any(t.name == "lightscan-live-grabber" and t.is_alive() for t in threading.enumerate())


def _consistent(rep: StreamReport) -> None:
    assert rep.frames_measured + rep.frames_dropped == rep.frames_in
    assert StreamReport.from_dict(rep.to_dict()) == rep


def test_measure_faster_than_the_camera_drops_nothing() -> None:
    cam = _FakeCamera(_tiny_frames(), PERIOD_S)
    seen: list[int] = []
    rep = run_live(cam, None, frames=N_FRAMES, measure=_instant, on_result=lambda i, r, f: seen.append(i))  # type: ignore[arg-type]
    _consistent(rep)
    assert (rep.frames_in, rep.frames_measured, rep.frames_dropped) == (N_FRAMES, N_FRAMES, 0)
    assert seen == list(range(N_FRAMES))
    assert not rep.interrupted and _no_grabber_left()


def test_measure_slower_than_the_camera_drops_and_counts() -> None:
    """Measuring takes three frame periods: the newest frame is taken each time, at least half are dropped."""
    cam = _FakeCamera(_tiny_frames(), PERIOD_S)
    seen: list[int] = []
    rep = run_live(cam, None, frames=N_FRAMES, measure=_slow, on_result=lambda i, r, f: seen.append(i))  # type: ignore[arg-type]
    _consistent(rep)
    assert rep.frames_in == N_FRAMES
    assert rep.frames_dropped >= N_FRAMES // 2
    assert rep.frames_measured == len(seen) >= 1
    assert seen == sorted(set(seen))  # always a newer frame, never one twice
    assert rep.measure_fps < rep.source_fps
    assert _no_grabber_left()


@pytest.mark.parametrize("stamps", ["counter", "time"])
def test_frames_the_camera_lost_are_delivered_and_dropped(stamps: str) -> None:
    """The camera's counter (or timestamps) jump by two each frame: every other frame was lost on the way."""
    n = 10
    cam = _FakeCamera(_tiny_frames(), PERIOD_S, seq_step=2, stamps=stamps, fail_after=n)
    rep = run_live(cam, None, source_fps=1 / PERIOD_S, measure=_instant)  # type: ignore[arg-type]
    _consistent(rep)
    assert rep.frames_measured == n
    assert rep.frames_in == 2 * n - 1
    assert rep.frames_dropped == n - 1


def test_ctrl_c_stops_cleanly_with_a_report() -> None:
    calls = {"n": 0}

    def interrupted_measure(frame: np.ndarray) -> HeightResult:
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return _result(frame)

    cam = _FakeCamera(_tiny_frames(), PERIOD_S)
    rep = run_live(cam, None, measure=interrupted_measure)  # type: ignore[arg-type]
    _consistent(rep)
    assert rep.interrupted
    assert rep.frames_measured == 2
    assert rep.frames_in >= 3
    assert _no_grabber_left()


def test_stop_event_and_seconds_limit_end_the_run() -> None:
    stop = threading.Event()

    def stop_after_two(i: int, r: HeightResult, f: float) -> None:
        if i >= 1:
            stop.set()

    rep = run_live(_FakeCamera(_tiny_frames(), PERIOD_S), None, measure=_instant, stop=stop, on_result=stop_after_two)  # type: ignore[arg-type]
    assert rep.interrupted and rep.frames_measured == 2
    timed = run_live(_FakeCamera(_tiny_frames(), PERIOD_S), None, measure=_instant, seconds=5 * PERIOD_S)  # type: ignore[arg-type]
    _consistent(timed)
    assert not timed.interrupted and timed.frames_in >= 1 and timed.frames_dropped == 0


def test_camera_errors() -> None:
    with pytest.raises(DeviceError, match="unplugged"):
        run_live(_FakeCamera(_tiny_frames(), PERIOD_S, fail_after=0), None, measure=_instant)  # type: ignore[arg-type]
    rep = run_live(_FakeCamera(_tiny_frames(), PERIOD_S, fail_after=5), None, measure=_instant)  # type: ignore[arg-type]
    assert (rep.frames_in, rep.frames_measured, rep.interrupted) == (5, 5, False)
    for bad in ({"frames": 0}, {"seconds": -1.0}, {"source_fps": 0.0}):
        with pytest.raises(InputError):
            run_live(_FakeCamera(_tiny_frames(), PERIOD_S), None, measure=_instant, **bad)  # type: ignore[arg-type]
    assert _no_grabber_left()


def test_virtual_led_frames_measured_live(small_led_rig: LedRig, small_led_calibration: LedCalibration) -> None:
    """Virtual block frames through the real measurement: every measured frame finds the 5 cm block."""
    scene = led_scene("block", small_led_rig, rng=3)
    frames = [virtual_frame(small_led_rig, scene, rng=k) for k in range(2)]
    heights: list[float] = []

    def collect(i: int, res: HeightResult, fps: float) -> None:
        heights.append(measured_object_height(res.height_mm, scene.height_mm))

    rep = run_live(_FakeCamera(frames, PERIOD_S), small_led_calibration, frames=6, on_result=collect)
    _consistent(rep)
    assert rep.frames_in == 6 and rep.frames_measured == len(heights) >= 1
    real = float(scene.height_mm.max())
    assert all(abs(h - real) < OBJECT_TOLERANCE_MM for h in heights)
