"""Real-time video: a camera stream or a video file measured frame by frame.

The camera delivers frames at its own rate (``source_fps``, 30 for the published method's
camera). When measuring one frame takes longer than the gap to the next, the frames
that arrived meanwhile are dropped, except the newest, which is measured next (a
camera's latest-frame policy): the report counts them. :func:`run_stream` plays a
recorded or virtual stream on a simulated clock; :func:`run_live` reads a real camera
in real time, a grabber thread keeping only the newest frame. The throughput gives the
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

import threading
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from lightscan._core.errors import InputError
from lightscan._core.validation import check_positive
from lightscan.photometric.calibrate import LedCalibration
from lightscan.photometric.depth import HeightResult, measure_height

__all__ = [
    "STREAM_REPORT_VERSION",
    "StreamReport",
    "platform_speed_kmh",
    "run_live",
    "run_stream",
    "video_frames",
]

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
    interrupted             --     the run was stopped early (Ctrl-C or a stop request)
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
    interrupted: bool = False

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
        if not isinstance(self.interrupted, bool):
            raise InputError(f"StreamReport.interrupted: expected a bool, got {self.interrupted!r}")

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
            "interrupted": self.interrupted,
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


#: Longest wait for the grabber thread to finish its last grab when the run ends (s).
GRABBER_JOIN_S = 5.0
#: A timestamp gap longer than this many frame periods means the camera lost frames.
_GAP_PERIODS = 1.5


class _Newest:
    """The grabber thread's one-frame slot and its counts (guarded by ``cond``)."""

    def __init__(self) -> None:
        self.cond = threading.Condition()
        self.frame: np.ndarray | None = None
        self.index = -1
        self.arrival = 0.0
        self.delivered = 0  # frames the camera delivered, the ones it lost on the way included
        self.lost = 0  # of those, frames missing from the camera's counter or timestamps
        self.first_arrival: float | None = None
        self.first_index = 0
        self.last_arrival = 0.0
        self.last_index = 0
        self.done = False
        self.error: BaseException | None = None


def _frame_stamp(camera: Any) -> tuple[int | None, float | None]:
    """The camera's frame counter and timestamp (s) of the frame just grabbed, where it has them.

    A camera may offer ``frame_stamp() -> (sequence or None, timestamp_s or None)``; an
    OpenCV capture gives the driver's buffer timestamp (V4L2) as ``CAP_PROP_POS_MSEC``.
    """
    stamp = getattr(camera, "frame_stamp", None)
    if callable(stamp):
        seq, ts = stamp()
        return (None if seq is None else int(seq)), (None if ts is None else float(ts))
    cap = getattr(camera, "_cap", None)
    if cap is not None and hasattr(cap, "get"):
        import cv2

        try:
            ms = float(cap.get(cv2.CAP_PROP_POS_MSEC))
        except (cv2.error, TypeError, ValueError):
            return None, None
        if np.isfinite(ms) and ms > 0:
            return None, ms / 1000.0
    return None, None


def _grabber(
    camera: Any,
    slot: _Newest,
    quit_: threading.Event,
    stop: threading.Event | None,
    frames: int | None,
    deadline: float | None,
    nominal_period: float | None,
    timer: Callable[[], float],
) -> None:
    last_seq: int | None = None
    last_ts: float | None = None
    min_gap: float | None = None
    try:
        while not quit_.is_set() and not (stop is not None and stop.is_set()):
            if frames is not None and slot.delivered >= frames:
                break
            if deadline is not None and timer() >= deadline:
                break
            frame = camera.grab()
            arrival = timer()
            seq, ts = _frame_stamp(camera)
            lost = 0
            if seq is not None:
                if last_seq is not None and seq > last_seq + 1:
                    lost = seq - last_seq - 1
                last_seq = seq
            elif ts is not None:
                if last_ts is not None and ts > last_ts:
                    gap = ts - last_ts
                    min_gap = gap if min_gap is None else min(min_gap, gap)
                    period = nominal_period if nominal_period is not None else min_gap
                    if gap > _GAP_PERIODS * period:
                        lost = max(round(gap / period) - 1, 0)
                last_ts = ts
            with slot.cond:
                slot.delivered += 1 + lost
                slot.lost += lost
                slot.frame = frame
                slot.index = slot.delivered - 1
                slot.arrival = arrival
                if slot.first_arrival is None:
                    slot.first_arrival, slot.first_index = arrival, slot.index
                slot.last_arrival, slot.last_index = arrival, slot.index
                slot.cond.notify_all()
    except BaseException as exc:  # handed to the measuring thread
        slot.error = exc
    finally:
        with slot.cond:
            slot.done = True
            slot.cond.notify_all()


def run_live(
    camera: Any,
    calibration: LedCalibration,
    *,
    frames: int | None = None,
    seconds: float | None = None,
    source_fps: float | None = None,
    frame_length_m: float = 1.0,
    on_result: Callable[[int, HeightResult, float], None] | None = None,
    measure: Callable[[np.ndarray], HeightResult] | None = None,
    stop: threading.Event | None = None,
    timer: Callable[[], float] = time.perf_counter,
) -> StreamReport:
    """Measure a live camera in real time: the newest frame is measured, the others dropped and counted.

    A grabber thread reads ``camera.grab()`` as fast as the camera delivers and keeps
    only the newest frame; the calling thread measures it, then takes the newest frame
    again. Frames replaced before they were measured are dropped. Frames the camera
    itself lost (a gap in its frame counter or in its timestamps, where the camera has
    them) count as delivered and dropped too. Ctrl-C (``KeyboardInterrupt``) or ``stop``
    ends the run cleanly: the report of what was done is returned with
    ``interrupted=True``. The camera is not closed.

    Parameters
    ----------
    camera : Camera
        Anything with ``grab() -> (H, W, 3) uint8 RGB`` (an
        :class:`~lightscan.rig.cameras.OpenCVCamera`, a video file, a test double). It may
        also offer ``frame_stamp() -> (sequence, timestamp_s)`` for the frame just grabbed
        (either may be None).
    calibration : LedCalibration
        For :func:`~lightscan.photometric.depth.measure_height`.
    frames : int, optional
        Stop after the camera delivered this many frames.
    seconds : float, optional
        Stop after this long (s). Without ``frames`` and ``seconds`` the run goes on until
        the camera stops delivering, Ctrl-C or ``stop``.
    source_fps : float, optional
        The camera's nominal frame rate (1/s); default: measured from the frame arrivals.
    frame_length_m : float
        Field length along the travel (m), for the platform speed.
    on_result : callable, optional
        ``on_result(index, result, fps_so_far)`` after each measured frame (the FPS
        readout); ``index`` is the frame's number in the camera's stream.
    measure : callable, optional
        ``measure(frame) -> HeightResult``; default :func:`measure_height` with ``calibration``.
    stop : threading.Event, optional
        Set it (from another thread) to end the run.
    timer : callable
        Clock in seconds.

    Returns
    -------
    StreamReport
        ``frames_in`` the frames the camera delivered, ``frames_dropped`` those not measured.

    Raises
    ------
    InputError
        If a limit, ``source_fps`` or ``frame_length_m`` is not positive.
    DeviceError
        If the camera delivers no frame at all; a camera that stops later (unplugged,
        end of a file) ends the run.
    ShapeError, InputError
        From ``measure`` (a frame of the wrong size or type).
    """
    from lightscan._core.errors import DeviceError

    if frames is not None and (isinstance(frames, bool) or not isinstance(frames, int) or frames < 1):
        raise InputError(f"frames: expected an integer >= 1 or None, got {frames!r}")
    limit_s = None if seconds is None else check_positive(seconds, "seconds")
    nominal = None if source_fps is None else check_positive(source_fps, "source_fps")
    check_positive(frame_length_m, "frame_length_m")
    run = measure if measure is not None else (lambda f: measure_height(f, calibration))
    slot = _Newest()
    quit_ = threading.Event()
    start = timer()
    grabber = threading.Thread(
        target=_grabber,
        args=(camera, slot, quit_, stop, frames, None if limit_s is None else start + limit_s,
              None if nominal is None else 1.0 / nominal, timer),
        name="lightscan-live-grabber",
        daemon=True,
    )  # fmt: skip
    n_done = 0
    busy = latency = 0.0
    interrupted = False
    grabber.start()
    try:
        while True:
            with slot.cond:
                while slot.frame is None and not slot.done:
                    if stop is not None and stop.is_set():
                        break
                    slot.cond.wait(timeout=0.05)
                if slot.frame is None:
                    interrupted = stop is not None and stop.is_set() and not slot.done
                    break
                frame, index, arrival = slot.frame, slot.index, slot.arrival
                slot.frame = None
            t0 = timer()
            result = run(frame)
            t1 = timer()
            busy += max(t1 - t0, 0.0)
            latency += max(t1 - arrival, 0.0)
            n_done += 1
            if on_result is not None:
                on_result(index, result, n_done / busy if busy > 0 else 0.0)
            if stop is not None and stop.is_set():
                interrupted = True
                break
    except KeyboardInterrupt:
        interrupted = True
    finally:
        quit_.set()
        grabber.join(GRABBER_JOIN_S)
    end = timer()
    with slot.cond:
        n_in = slot.delivered
        first, first_i, last, last_i = slot.first_arrival, slot.first_index, slot.last_arrival, slot.last_index
        error = slot.error
    if error is not None and not interrupted:
        if not isinstance(error, DeviceError) or n_in == 0:
            raise error
    elapsed = max(end - start, 0.0)
    if nominal is not None:
        fps = nominal
    elif first is not None and last_i > first_i and last > first:
        fps = (last_i - first_i) / (last - first)
    else:
        fps = max(n_in, 1) / elapsed if elapsed > 0 else 1.0
    out_fps = n_done / elapsed if elapsed > 0 else 0.0
    return StreamReport(
        frames_in=n_in,
        frames_measured=n_done,
        frames_dropped=n_in - n_done,
        source_fps=float(fps),
        measure_fps=n_done / busy if busy > 0 else 0.0,
        output_fps=out_fps,
        mean_latency_ms=1000.0 * latency / n_done if n_done else 0.0,
        frame_length_m=float(frame_length_m),
        platform_speed_kmh=platform_speed_kmh(out_fps, frame_length_m),
        interrupted=interrupted,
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
