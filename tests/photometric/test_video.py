"""The stream runner: the camera's clock, dropped frames, the platform speed of Table 5.2."""

from __future__ import annotations

import numpy as np
import pytest

from lightscan._core.errors import InputError
from lightscan.photometric.depth import HeightResult
from lightscan.photometric.video import StreamReport, platform_speed_kmh, run_stream

#: Table 5.1 (FPS) and Table 5.2 (km/h) of the published method, printed to two decimals.
TABLE_5_1_FPS = (11.87, 6.24, 3.64, 1.76)
TABLE_5_2_KMH = (21.36, 11.23, 6.55, 3.16)


@pytest.mark.parametrize(("fps", "kmh"), list(zip(TABLE_5_1_FPS, TABLE_5_2_KMH, strict=True)))
def test_platform_speed_reproduces_table_5_2(fps: float, kmh: float) -> None:
    assert platform_speed_kmh(fps) == pytest.approx(kmh, abs=0.015)


class _FakeClock:
    """Each measurement takes ``took`` seconds of this clock."""

    def __init__(self, took: float) -> None:
        self.t = 0.0
        self.took = took
        self.calls = 0

    def __call__(self) -> float:
        self.calls += 1
        if self.calls % 2 == 0:
            self.t += self.took
        return self.t


def _frames(n: int):
    for _ in range(n):
        yield np.zeros((4, 6, 3), np.uint8)


def _dummy(frame: np.ndarray) -> HeightResult:
    z = np.zeros(frame.shape[:2], np.float32)
    return HeightResult(z, np.zeros(z.shape, bool), np.zeros(z.shape, bool))


def test_fast_enough_drops_nothing() -> None:
    rep = run_stream(_frames(30), None, measure=_dummy, timer=_FakeClock(0.02), source_fps=30.0)  # type: ignore[arg-type]
    assert (rep.frames_in, rep.frames_measured, rep.frames_dropped) == (30, 30, 0)
    assert rep.measure_fps == pytest.approx(50.0)
    assert rep.output_fps == pytest.approx(30.0)
    assert rep.mean_latency_ms == pytest.approx(20.0)


def test_too_slow_drops_the_frames_that_arrive_meanwhile() -> None:
    """75 ms per frame at 30 FPS: frame 0 ends at 75 ms, frame 1 (33 ms) is superseded by frame 2 (67 ms), ..."""
    readout = []
    rep = run_stream(
        _frames(30),
        None,  # type: ignore[arg-type]
        measure=_dummy,
        timer=_FakeClock(0.075),
        source_fps=30.0,
        on_result=lambda i, r, fps: readout.append((i, fps)),
    )
    assert rep.frames_measured + rep.frames_dropped == 30
    assert rep.frames_dropped > 0
    measured = [i for i, _ in readout]
    assert measured[:4] == [0, 2, 4, 6]
    assert readout[-1][1] == pytest.approx(1 / 0.075)
    assert rep.output_fps == pytest.approx(rep.frames_measured / max(1.0, (measured[-1] / 30) + 0.075), rel=0.05)
    assert rep.platform_speed_kmh == pytest.approx(platform_speed_kmh(rep.output_fps))
    assert StreamReport.from_dict(rep.to_dict()) == rep


def test_report_validation() -> None:
    with pytest.raises(InputError, match="frames_in"):
        StreamReport(3, 2, 0, 30.0, 1.0, 1.0, 1.0, 1.0, 1.0)
    with pytest.raises(InputError, match="source_fps"):
        run_stream(_frames(1), None, source_fps=0.0, measure=_dummy)  # type: ignore[arg-type]
