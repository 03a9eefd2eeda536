"""Live mode: frames at the projector's rate, late frames dropped and counted, re-detection on request."""

from __future__ import annotations

import numpy as np
import pytest

from lightscan._core.errors import InputError, MissingFileError
from lightscan._core.types import ImageSize
from lightscan.correct.live import LiveCorrector, SyntheticSource, VideoFileSource, default_virtual_boards
from lightscan.correct.model import BoardDetection, DetectionResult
from lightscan.sim import VirtualProjector, scaled_rig_model
from lightscan.sim.sensor_boards import PlacedBoard

MODEL = scaled_rig_model(0.5)  # 640x400 projector
FPS = 60.0
PERIOD_S = 1.0 / FPS


class FakeClock:
    """Time that moves only when the loop sleeps or a frame is read (``cost_s`` per read)."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t

    def sleep(self, s: float) -> None:
        self.t += s


class CostlySource(SyntheticSource):
    def __init__(self, clock: FakeClock, cost_s: float, n: int | None) -> None:
        super().__init__(ImageSize(160, 90), n)
        self.clock, self.cost_s = clock, cost_s

    def read(self) -> np.ndarray | None:
        self.clock.t += self.cost_s
        return super().read()


def truth_detection(placed: tuple[PlacedBoard, ...], failed: tuple[int, ...] = ()) -> DetectionResult:
    boards = []
    for p in placed:
        uv = MODEL.projector.project(MODEL.proj_from_world.apply(p.sensors_world_mm()))
        k = p.board.n_sensors
        if p.board.board_id in failed:
            ok = np.ones(k, bool)
            ok[0] = False
            uv[0] = np.nan
            boards.append(BoardDetection(p.board.board_id, p.board.sensors_mm, uv, ok, "failed", "sensor 0: dark"))
        else:
            boards.append(BoardDetection(p.board.board_id, p.board.sensors_mm, uv, np.ones(k, bool), "ok", None))
    return DetectionResult(tuple(boards), MODEL.projector.size, n_frames=34, duration_s_at_60hz=34 / 60)


def centre_px(placed: PlacedBoard) -> tuple[int, int]:
    b = placed.board
    c = placed.world_from_board.apply(np.array([[b.width_mm / 2, b.height_mm / 2, 0.0]]))
    uv = MODEL.projector.project(MODEL.proj_from_world.apply(c))[0]
    return round(float(uv[0])), round(float(uv[1]))


def test_keeps_the_rate_without_drops_when_fast_enough() -> None:
    clock = FakeClock()
    projector = VirtualProjector(MODEL.projector.size)
    placed = default_virtual_boards(MODEL)
    live = LiveCorrector(
        projector,
        lambda: truth_detection(placed),
        CostlySource(clock, 0.2 * PERIOD_S, 30),
        fps=FPS,
        clock=clock,
        sleep=clock.sleep,
    )
    stats = live.run()
    assert stats.frames_shown == 30 and stats.frames_dropped == 0 and projector.frames_shown == 30
    assert stats.boards_warped == 2
    # 30 frames at 60 Hz: the last one is shown at 29 periods after the start
    assert stats.duration_s == pytest.approx(29 * PERIOD_S + 0.2 * PERIOD_S, abs=1e-9)
    for p in placed:
        u, v = centre_px(p)
        assert projector.current[v, u].max() > 0  # the video lands on both boards


def test_late_frames_are_dropped_and_counted() -> None:
    clock = FakeClock()
    projector = VirtualProjector(MODEL.projector.size)
    placed = default_virtual_boards(MODEL)
    # every read costs 1.5 periods: the loop falls behind and skips video frames to keep the clock
    live = LiveCorrector(
        projector,
        lambda: truth_detection(placed),
        CostlySource(clock, 1.5 * PERIOD_S, None),
        fps=FPS,
        clock=clock,
        sleep=clock.sleep,
    )
    stats = live.run(max_frames=60)
    assert stats.frames_shown + stats.frames_dropped == 60
    assert stats.frames_dropped > 0 and stats.frames_shown > 0
    assert stats.frames_shown == projector.frames_shown


def test_redetection_on_request_stops_lighting_a_failed_board() -> None:
    clock = FakeClock()
    projector = VirtualProjector(MODEL.projector.size)
    placed = default_virtual_boards(MODEL)
    results = iter([truth_detection(placed), truth_detection(placed, failed=(1,))])
    live = LiveCorrector(
        projector,
        lambda: next(results),
        CostlySource(clock, 0.1 * PERIOD_S, 20),
        fps=FPS,
        clock=clock,
        sleep=clock.sleep,
    )
    seen: list[int] = []

    def on_frame(index: int, stats: object) -> None:
        seen.append(len(live.homographies))
        if index == 10:
            live.request_detection()

    stats = live.run(on_frame=on_frame)
    assert stats.detections == 2 and stats.boards_warped == 1
    assert seen[:10] == [2] * 10 and seen[10:] == [1] * 10
    u, v = centre_px(placed[1])
    assert projector.current[v, u].max() == 0  # the failed board is dark
    u, v = centre_px(placed[0])
    assert projector.current[v, u].max() > 0


def test_video_file_source(tmp_path) -> None:
    import cv2

    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (64, 48))
    for i in range(5):
        writer.write(np.full((48, 64, 3), 40 * i, np.uint8))
    writer.release()
    source = VideoFileSource(path)
    frames = list(source)
    source.close()
    assert source.size == ImageSize(64, 48) and len(frames) == 5 and source.fps == pytest.approx(30.0)
    assert frames[3].shape == (48, 64, 3) and abs(int(frames[3].mean()) - 120) <= 3
    with pytest.raises(MissingFileError):
        VideoFileSource(tmp_path / "none.avi")
    bad = tmp_path / "bad.avi"
    bad.write_bytes(b"not a video")
    with pytest.raises(InputError, match="not a video"):
        VideoFileSource(bad)


def test_bad_detection_is_refused() -> None:
    projector = VirtualProjector(MODEL.projector.size)
    other = DetectionResult((), ImageSize(1024, 768), 0, 0.0)
    live = LiveCorrector(projector, lambda: other, SyntheticSource(n_frames=1))
    with pytest.raises(InputError, match="projector"):
        live.run()
    with pytest.raises(InputError, match="fps"):
        LiveCorrector(projector, lambda: other, SyntheticSource(), fps=0.0)
