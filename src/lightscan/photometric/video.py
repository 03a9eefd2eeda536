"""Real-time video: a camera stream or a video file measured frame by frame.

The camera delivers frames at its own rate (``source_fps``, 30 for the published method's
camera). When measuring one frame takes longer than the gap to the next, the frames
that arrived meanwhile are dropped, except the newest, which is measured next (a
camera's latest-frame policy): the report counts them. The throughput gives the
platform speed by the published method's rule (Table 5.2): consecutive measured frames overlap by
half a frame, so the platform may advance half a frame length per measured frame.

==========================  ===========================================================
name                        what it is
==========================  ===========================================================
:func:`platform_speed_kmh`  ``fps * frame_length_m / frames_per_length * 3.6``
:func:`run_stream`          measure an iterable of frames on the camera's clock, report
:class:`StreamReport`       frames in / measured / dropped, FPS, latency, speed
==========================  ===========================================================
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from lightscan._core.errors import InputError
from lightscan._core.validation import check_positive
from lightscan.photometric.calibrate import LedCalibration
from lightscan.photometric.depth import HeightResult, measure_height

__all__ = ["STREAM_REPORT_VERSION", "StreamReport", "platform_speed_kmh", "run_stream", "video_frames"]

STREAM_REPORT_VERSION = 1
#: Frames per frame length along the travel (the published method: two frames per metre of a 1 m frame).
FRAMES_PER_LENGTH = 2.0


def platform_speed_kmh(fps: float, frame_length_m: float = 1.0, frames_per_length: float = FRAMES_PER_LENGTH) -> float:
    """Largest platform speed at which consecutive measured frames still overlap enough.

    Parameters
    ----------
    fps : float
        Measured frames per second.
    frame_length_m : float
        Length of the field along the travel (m); the published method's frame covers 1 m.
    frames_per_length : float
        Measured frames per field length (2: each frame moves by half a frame).

    Returns
    -------
    float
        km/h. ``platform_speed_kmh(11.87)`` is the published method's 21.37 km/h at 800x600.

    Raises
    ------
    InputError
        If a value is not positive (``fps`` may be 0).

    Examples
    --------
    >>> round(platform_speed_kmh(3.64), 2)
    6.55
    """
    f = check_positive(fps, "fps", allow_zero=True)
    length = check_positive(frame_length_m, "frame_length_m")
    per = check_positive(frames_per_length, "frames_per_length")
    return f * length / per * 3.6


@dataclass(frozen=True)
class StreamReport:
    """What a stream run did.

    ======================  =====  ==================================================
    field                   unit   meaning
    ======================  =====  ==================================================
    frames_in               --     frames the source delivered
    frames_measured         --     frames measured
    frames_dropped          --     frames skipped because measuring fell behind
    source_fps              1/s    the source's frame rate
    measure_fps             1/s    1 / mean time to measure one frame
    output_fps              1/s    measured frames per second of stream time
    mean_latency_ms         ms     arrival to result, mean over measured frames
    frame_length_m          m      field length along the travel
    platform_speed_kmh      km/h   Table 5.2's rule at ``output_fps``
    ======================  =====  ==================================================
    """

    frames_in: int
    frames_measured: int
    frames_dropped: int
    source_fps: float
    measure_fps: float
    output_fps: float
    mean_latency_ms: float
    frame_length_m: float
    platform_speed_kmh: float

    def __post_init__(self) -> None:
        for name in ("frames_in", "frames_measured", "frames_dropped"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise InputError(f"StreamReport.{name}: expected an integer >= 0, got {v!r}")
        if self.frames_measured + self.frames_dropped != self.frames_in:
            raise InputError(
                f"StreamReport: expected frames_measured + frames_dropped == frames_in, got "
                f"{self.frames_measured} + {self.frames_dropped} != {self.frames_in}"
            )
        check_positive(self.source_fps, "source_fps")
        for name in ("measure_fps", "output_fps", "mean_latency_ms", "platform_speed_kmh"):
            check_positive(getattr(self, name), name, allow_zero=True)
        check_positive(self.frame_length_m, "frame_length_m")

    def to_dict(self) -> dict[str, Any]:
        return {
            "version": STREAM_REPORT_VERSION,
            "frames_in": self.frames_in,
            "frames_measured": self.frames_measured,
            "frames_dropped": self.frames_dropped,
            "source_fps": self.source_fps,
            "measure_fps": self.measure_fps,
            "output_fps": self.output_fps,
            "mean_latency_ms": self.mean_latency_ms,
            "frame_length_m": self.frame_length_m,
            "platform_speed_kmh": self.platform_speed_kmh,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> StreamReport:
        if not isinstance(data, dict) or data.get("version") != STREAM_REPORT_VERSION:
            raise InputError(f"StreamReport: expected a mapping with version {STREAM_REPORT_VERSION}, got {data!r}")
        try:
            return cls(**{k: v for k, v in data.items() if k != "version"})
        except TypeError as exc:
            raise InputError(f"StreamReport: bad fields ({exc})") from exc


def run_stream(
    frames: Iterable[np.ndarray],
    calibration: LedCalibration,
    *,
    source_fps: float = 30.0,
    frame_length_m: float = 1.0,
    on_result: Callable[[int, HeightResult, float], None] | None = None,
    measure: Callable[[np.ndarray], HeightResult] | None = None,
    timer: Callable[[], float] = time.perf_counter,
) -> StreamReport:
    """Measure a stream frame by frame on the source's clock, dropping what falls behind.

    Frame ``i`` arrives at ``i / source_fps`` s. Measuring starts when the previous
    measurement is done; a frame whose successor has already arrived by then is dropped
    (the newer one is measured instead).

    Parameters
    ----------
    frames : iterable of ndarray (H, W, 3) uint8
        The stream (a camera, a video file, virtual frames).
    calibration : LedCalibration
        For :func:`~lightscan.photometric.depth.measure_height`.
    source_fps : float
        The source's frame rate (1/s).
    frame_length_m : float
        Field length along the travel (m), for the platform speed.
    on_result : callable, optional
        ``on_result(index, result, fps_so_far)`` after each measured frame (the FPS readout).
    measure : callable, optional
        ``measure(frame) -> HeightResult``; default :func:`measure_height` with ``calibration``.
    timer : callable
        Clock in seconds used to time each measurement.

    Returns
    -------
    StreamReport

    Raises
    ------
    InputError
        If ``source_fps`` or ``frame_length_m`` is not positive.
    """
    fps = check_positive(source_fps, "source_fps")
    check_positive(frame_length_m, "frame_length_m")
    run = measure if measure is not None else (lambda f: measure_height(f, calibration))
    period = 1.0 / fps
    free_at = 0.0
    n_in = n_done = n_drop = 0
    busy = 0.0
    latency = 0.0
    last_end = 0.0
    for i, frame in enumerate(frames):
        n_in += 1
        arrival = i * period
        if free_at > arrival + period:  # the next frame is there before we are free
            n_drop += 1
            continue
        start = max(free_at, arrival)
        t0 = timer()
        result = run(frame)
        took = max(timer() - t0, 0.0)
        free_at = start + took
        last_end = free_at
        busy += took
        latency += free_at - arrival
        n_done += 1
        if on_result is not None:
            on_result(i, result, n_done / busy if busy > 0 else 0.0)
    stream_time = max(n_in * period, last_end)
    out_fps = n_done / stream_time if stream_time > 0 else 0.0
    return StreamReport(
        frames_in=n_in,
        frames_measured=n_done,
        frames_dropped=n_drop,
        source_fps=fps,
        measure_fps=n_done / busy if busy > 0 else 0.0,
        output_fps=out_fps,
        mean_latency_ms=1000.0 * latency / n_done if n_done else 0.0,
        frame_length_m=float(frame_length_m),
        platform_speed_kmh=platform_speed_kmh(out_fps, frame_length_m),
    )


def video_frames(path: str, *, limit: int | None = None) -> Iterator[np.ndarray]:
    """RGB uint8 frames of a video file (OpenCV), at most ``limit``.

    Raises
    ------
    MissingFileError, DeviceError
        As for :class:`lightscan.rig.cameras.VideoFileCamera`.
    """
    from lightscan._core.errors import DeviceError
    from lightscan.rig.cameras import VideoFileCamera

    cam = VideoFileCamera(path)
    try:
        n = 0
        while limit is None or n < limit:
            try:
                frame = cam.grab()
            except DeviceError:
                return
            yield np.ascontiguousarray(frame)
            n += 1
    finally:
        cam.close()
