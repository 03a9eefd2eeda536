"""Synchronization strategies: how the Sequencer makes sure each grab shows the right pattern.

A camera frame shows a projected pattern only if its exposure happened after the
pattern reached the screen (display latency: driver, compositor, the projector's own
processing) and before the next pattern replaced it. Four strategies cover the rigs a
user may have:

=============================== ==============================================================
strategy                        when to use it
=============================== ==============================================================
:class:`DirectSync`             the camera's ``grab`` returns a frame exposed after the call
                                began and the projector's ``show`` returns once the image is
                                visible (the virtual rig; a camera in software-trigger mode
                                behind a projector without lag).
:class:`SoftwareTriggerSync`    a webcam or any streaming camera: show, wait the measured
                                display + camera latency (:mod:`lightscan.rig.latency`),
                                flush the frames buffered meanwhile, grab the next one.
:class:`FreeRunningSync`        a camera (and possibly a projector) running on its own clock
                                (a free-running capture): record the stream continuously,
                                cut it into one segment per pattern, re-order the cycle from
                                the all-black frame, and refuse a stream where a pattern was
                                dropped or doubled instead of returning it mis-ordered.
:class:`HardwareTriggerSync`    the projector's sync output triggers the camera (the
                                reference setup): the grab blocks for the triggered frame (with a
                                timeout); unexpected extra frames (spurious triggers) are an
                                error.
=============================== ==============================================================

Optional device capabilities the strategies use when present (duck-typed, see
:class:`Flushable` and :class:`CyclingProjector`):

- ``camera.flush() -> int`` discards buffered frames and returns how many;
- ``projector.last_presented_s``: the time (``time.monotonic`` seconds) the last frame was
  presented, set by ``show``; otherwise the time ``show`` returned is used;
- ``projector.start_cycle(frames, period_s)`` / ``stop_cycle()``: a projector that cycles
  the sequence on its own (a DLP kit with a pattern buffer, the threaded virtual
  projector).

Every wait has a timeout: each grab runs under :func:`call_with_timeout`, so a camera that
stops delivering ends the capture with a :class:`~lightscan._core.errors.DeviceError`
instead of a hang.
"""

from __future__ import annotations

import itertools
import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from lightscan._core.errors import DeviceError, InputError
from lightscan._core.validation import check_positive, check_range
from lightscan.decode.reorder import reorder_free_running
from lightscan.rig.devices import Camera, Projector

__all__ = [
    "DEFAULT_GRAB_TIMEOUT_S",
    "SYNC_NAMES",
    "CaptureContext",
    "CyclingProjector",
    "DirectSync",
    "Flushable",
    "FreeRunningResult",
    "FreeRunningSync",
    "HardwareTriggerSync",
    "SoftwareTriggerSync",
    "SyncStrategy",
    "call_with_timeout",
    "find_black_index",
    "make_sync",
    "order_free_running_stream",
    "presented_time",
]

#: Longest wait for one frame from a camera before the capture is abandoned (s).
DEFAULT_GRAB_TIMEOUT_S = 10.0
#: Names accepted by :func:`make_sync`.
SYNC_NAMES = ("direct", "software", "free_running", "hardware")
#: Pixels of each frame used for the stream statistics (a regular subsample; plenty for means).
_STREAM_SAMPLE_PX = 6_000
#: Projector pixels used for the expected-pattern correlations.
_PATTERN_SAMPLE_PX = 8_192
#: Projector frame pairs correlated at least this strongly (inverse pairs: -1) are checked in the capture.
_STRONG_PATTERN_CORRELATION = 0.9
#: Projector frames whose mean level differs by at least this (fraction of full scale) must keep their order.
_BRIGHTNESS_ORDER_GAP = 0.25


@runtime_checkable
class Flushable(Protocol):
    """A camera that can discard the frames it has buffered."""

    def flush(self) -> int:
        """Discard every buffered frame; return how many were discarded."""
        ...


@runtime_checkable
class CyclingProjector(Protocol):
    """A projector that cycles a sequence on its own clock (free-running projection)."""

    def start_cycle(self, frames: np.ndarray, period_s: float) -> None: ...

    def stop_cycle(self) -> None: ...


class _Timeout(DeviceError):
    """A device call that did not return in time."""


def call_with_timeout(fn: Callable[[], Any], timeout_s: float | None, what: str = "call") -> Any:
    """Run ``fn()`` and return its result, giving up after ``timeout_s`` seconds.

    ``fn`` runs in a daemon thread; an exception it raises is raised again here. When it
    does not return in time a :class:`~lightscan._core.errors.DeviceError` is raised (the
    thread is left to finish on its own: a driver call cannot be interrupted from Python).
    ``timeout_s=None`` calls ``fn`` directly.

    Raises
    ------
    DeviceError
        ``fn`` did not return within ``timeout_s``.
    """
    if timeout_s is None:
        return fn()
    box: dict[str, Any] = {}

    def target() -> None:
        try:
            box["value"] = fn()
        except BaseException as exc:  # handed to the caller
            box["error"] = exc

    worker = threading.Thread(target=target, daemon=True, name=f"lightscan {what}")
    worker.start()
    worker.join(timeout_s)
    if worker.is_alive():
        raise _Timeout(f"no answer within {timeout_s:g} s (the device stopped delivering?)")
    if "error" in box:
        raise box["error"]
    return box.get("value")


def _is_time(value: Any) -> bool:
    return isinstance(value, (float, int, np.floating, np.integer)) and not isinstance(value, (bool, np.bool_))


def presented_time(projector: Projector, clock: Callable[[], float] = time.monotonic) -> float:
    """When the projector's last frame was presented: its ``last_presented_s`` if it has one, else ``clock()``."""
    stamp: Any = getattr(projector, "last_presented_s", None)
    return float(stamp) if _is_time(stamp) else clock()


class CaptureContext:
    """What a strategy works with: the devices, the frames, where the captures go, the clock.

    Built by :class:`~lightscan.rig.sequencer.Sequencer` for each attempt; strategies call
    :meth:`show`, :meth:`grab`, :meth:`flush` and :meth:`store`. Everything captured so
    far stays readable (:meth:`partial_stacks`, :attr:`streams`) when a strategy fails.

    Parameters
    ----------
    projector : Projector
    cameras : sequence of Camera
    frames : (T, Hp, Wp) or (T, Hp, Wp, 3) uint8
    labels : tuple of str or None
    grab_timeout_s : float or None
        Limit of each grab (s); ``None`` waits forever.
    clock, sleep : callables
        ``clock()`` in seconds (monotonic) and ``sleep(seconds)``; injectable for tests.
    progress : callable or None
        ``progress(done, total)``.
    on_frame : callable or None
        ``on_frame(t, camera_index, image)``, called once a frame is stored in its
        final place (so a streaming decoder can start before the sequence ends).
    """

    def __init__(
        self,
        projector: Projector,
        cameras: Sequence[Camera],
        frames: np.ndarray,
        labels: tuple[str, ...] | None,
        *,
        grab_timeout_s: float | None = DEFAULT_GRAB_TIMEOUT_S,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
        progress: Callable[[int, int], None] | None = None,
        on_frame: Callable[[int, int, np.ndarray], None] | None = None,
    ) -> None:
        self.projector = projector
        self.cameras = tuple(cameras)
        self.frames = frames
        self.labels = labels
        self.grab_timeout_s = grab_timeout_s
        self.clock = clock
        self.sleep = sleep
        self._progress = progress
        self._on_frame = on_frame
        n = int(frames.shape[0])
        self.stacks: list[np.ndarray | None] = [None] * len(self.cameras)
        self.counts = [0] * len(self.cameras)
        self.shown_timestamps_s: list[float | None] = [None] * n
        self.grab_timestamps_s: list[list[float | None]] = [[None] * len(self.cameras) for _ in range(n)]
        #: Raw frames of a free-running capture, per camera (kept for the partial save on failure).
        self.streams: list[list[np.ndarray]] = [[] for _ in self.cameras]
        #: Extra JSON-ready metadata a strategy adds to the CaptureSet.
        self.extra: dict[str, Any] = {}

    @property
    def n_frames(self) -> int:
        return int(self.frames.shape[0])

    def frame_name(self, t: int) -> str:
        return f"frame {t}" + ("" if self.labels is None else f" ({self.labels[t]!r})")

    def progress(self, done: int, total: int) -> None:
        if self._progress is not None:
            self._progress(done, total)

    def wait_until(self, deadline_s: float) -> None:
        """Sleep until ``clock() >= deadline_s``."""
        remaining = deadline_s - self.clock()
        if remaining > 0:
            self.sleep(remaining)

    def show(self, t: int, *, record: bool = True) -> float:
        """Show frame ``t``; return when it was presented (``clock`` seconds).

        Raises
        ------
        DeviceError
            The projector failed (the message names the frame).
        """
        try:
            self.projector.show(self.frames[t])
        except Exception as exc:
            raise DeviceError(f"{self.frame_name(t)}: the projector failed to show it: {exc}") from exc
        presented = presented_time(self.projector, self.clock)
        if record:
            self.shown_timestamps_s[t] = time.time()
        return presented

    def grab(self, c: int, name: str) -> np.ndarray:
        """One frame from camera ``c`` (under the grab timeout); ``name`` says what it is for.

        Raises
        ------
        DeviceError
            The camera failed or gave no frame in time (the message names ``name`` and the camera).
        """
        cam = self.cameras[c]
        try:
            image = call_with_timeout(cam.grab, self.grab_timeout_s, f"grab camera {c}")
        except _Timeout as exc:
            raise DeviceError(f"{name}: camera {c} failed to grab: {exc}") from None
        except Exception as exc:
            raise DeviceError(f"{name}: camera {c} failed to grab: {exc}") from exc
        return np.asarray(image)

    def flush(self, c: int, name: str, fallback_frames: int = 0) -> int:
        """Discard camera ``c``'s buffered frames (``flush()`` if it has one, else grab ``fallback_frames``)."""
        cam = self.cameras[c]
        if isinstance(cam, Flushable):
            try:
                return int(call_with_timeout(cam.flush, self.grab_timeout_s, f"flush camera {c}"))
            except _Timeout as exc:
                raise DeviceError(f"{name}: camera {c} failed to flush: {exc}") from None
            except Exception as exc:
                raise DeviceError(f"{name}: camera {c} failed to flush: {exc}") from exc
        for _ in range(fallback_frames):
            self.grab(c, name)
        return fallback_frames

    def store(self, t: int, c: int, image: np.ndarray) -> None:
        """Keep ``image`` as camera ``c``'s frame ``t``.

        Raises
        ------
        DeviceError
            Wrong shape for the camera, or a shape / dtype unlike the camera's first frame.
        """
        name = self.frame_name(t)
        cam = self.cameras[c]
        h, w = cam.size.shape
        if image.shape not in ((h, w), (h, w, 3)):
            raise DeviceError(
                f"{name}: camera {c} returned shape {image.shape}, expected ({h}, {w}) or ({h}, {w}, 3) for its size {cam.size}"
            )
        stack = self.stacks[c]
        if stack is None:
            stack = np.empty((self.n_frames, *image.shape), dtype=image.dtype)
            self.stacks[c] = stack
        elif image.shape != stack.shape[1:] or image.dtype != stack.dtype:
            raise DeviceError(
                f"{name}: camera {c} returned {image.shape} {image.dtype}, expected {stack.shape[1:]} {stack.dtype} like its first frame"
            )
        stack[t] = image
        self.counts[c] = max(self.counts[c], t + 1)
        self.grab_timestamps_s[t][c] = time.time()
        if self._on_frame is not None:
            self._on_frame(t, c, stack[t])

    def partial_stacks(self) -> list[np.ndarray | None]:
        """Frames stored so far per camera (``None`` for a camera without any)."""
        return [None if s is None else s[: self.counts[c]] for c, s in enumerate(self.stacks)]

    def check_complete(self) -> None:
        """Raise DeviceError unless every camera has every frame."""
        for c, count in enumerate(self.counts):
            if count != self.n_frames or self.stacks[c] is None:
                raise DeviceError(f"camera {c}: {count} of {self.n_frames} frames captured; the sequence is incomplete")
        for t, stamp in enumerate(self.shown_timestamps_s):
            if stamp is None:
                self.shown_timestamps_s[t] = min(x for x in self.grab_timestamps_s[t] if x is not None)


class SyncStrategy(Protocol):
    """How a Sequencer shows frames and grabs cameras: fills a :class:`CaptureContext`."""

    @property
    def name(self) -> str: ...

    def capture(self, ctx: CaptureContext) -> None: ...

    def to_dict(self) -> dict[str, Any]: ...


def _check_count(value: Any, name: str, minimum: int = 0) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise InputError(f"{name}: expected an integer >= {minimum}, got {value!r}")
    return int(value)


@dataclass(frozen=True)
class DirectSync:
    """Show each frame, then grab every camera right away (the Sequencer's default).

    Right for devices whose ``show`` returns once the frame is visible and whose ``grab``
    returns a frame exposed after the call began: the virtual rig, or a camera triggered
    by software on each grab behind a projector without display lag.
    """

    @property
    def name(self) -> str:
        return "direct"

    def capture(self, ctx: CaptureContext) -> None:
        n = ctx.n_frames
        for t in range(n):
            ctx.show(t)
            for c in range(len(ctx.cameras)):
                ctx.store(t, c, ctx.grab(c, ctx.frame_name(t)))
            ctx.progress(t + 1, n)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name}


@dataclass(frozen=True)
class SoftwareTriggerSync:
    """Show, wait the display + camera latency, flush stale frames, grab.

    Attributes
    ----------
    latency_s : float
        Time from ``show`` returning to the first camera frame that can show the new
        pattern (s): use :attr:`lightscan.rig.latency.LatencyReport.recommended_wait_s`.
    flush_frames : int
        For cameras without ``flush()``: frames grabbed and discarded after the wait
        (their driver buffer depth; 0 trusts the camera to have no buffer).
    stale_fraction : float or None
        Stale-frame check: when two consecutive projected frames differ strongly (at least
        a quarter of their pixels by half the range), the two captures must differ by a
        mean of at least this fraction of the camera's full scale, else the second one is
        a stale frame (the wait was too short) and the capture fails instead of returning
        a sequence shifted by one. ``None`` switches the check off (very dark or
        low-contrast objects).
    """

    latency_s: float
    flush_frames: int = 0
    stale_fraction: float | None = 0.02

    def __post_init__(self) -> None:
        check_positive(self.latency_s, "latency_s", allow_zero=True)
        _check_count(self.flush_frames, "flush_frames")
        if self.stale_fraction is not None:
            check_range(self.stale_fraction, 0.0, 1.0, "stale_fraction")

    @property
    def name(self) -> str:
        return "software"

    def capture(self, ctx: CaptureContext) -> None:
        n = ctx.n_frames
        for t in range(n):
            name = ctx.frame_name(t)
            presented = ctx.show(t)
            ctx.wait_until(presented + self.latency_s)
            for c in range(len(ctx.cameras)):
                ctx.flush(c, name, self.flush_frames)
                ctx.store(t, c, ctx.grab(c, name))
                if self.stale_fraction is not None and t > 0:
                    self._check_fresh(ctx, t, c)
            ctx.progress(t + 1, n)

    def _check_fresh(self, ctx: CaptureContext, t: int, c: int) -> None:
        before, now = ctx.frames[t - 1].astype(np.int16), ctx.frames[t].astype(np.int16)
        if np.mean(np.abs(now - before) >= 128) < 0.25:
            return  # the projected frames are too alike to tell
        stack = ctx.stacks[c]
        assert stack is not None
        change = float(np.mean(np.abs(stack[t].astype(np.float64) - stack[t - 1])))
        full = float(2 ** int(ctx.cameras[c].bit_depth) - 1)
        if change < float(self.stale_fraction or 0.0) * full:
            raise DeviceError(
                f"{ctx.frame_name(t)}: camera {c} returned a frame that looks like the previous one (mean change "
                f"{change:.2f} DN, expected at least {100 * float(self.stale_fraction or 0):g} % of {full:.0f} DN): a "
                f"stale frame; wait longer than latency_s = {self.latency_s:g} s (run the latency calibration)"
            )

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "latency_s": float(self.latency_s),
            "flush_frames": int(self.flush_frames),
            "stale_fraction": self.stale_fraction,
        }


@dataclass(frozen=True)
class HardwareTriggerSync:
    """The projector's sync output triggers the cameras: each grab blocks for its triggered frame.

    Before each frame the cameras' buffers are flushed (cameras with ``flush()``); a camera
    that had buffered a frame nobody asked for got a spurious or duplicated trigger, and
    with ``strict`` that is an error, since from then on every frame would be one late.
    A missed trigger shows as a grab timeout.

    Attributes
    ----------
    strict : bool
        Raise on unexpected buffered frames (default) instead of discarding them.
    """

    strict: bool = True

    @property
    def name(self) -> str:
        return "hardware"

    def capture(self, ctx: CaptureContext) -> None:
        n = ctx.n_frames
        for c in range(len(ctx.cameras)):
            ctx.flush(c, "before the first frame")
        for t in range(n):
            name = ctx.frame_name(t)
            if t > 0:
                for c in range(len(ctx.cameras)):
                    extra = ctx.flush(c, name)
                    if extra and self.strict:
                        raise DeviceError(
                            f"{ctx.frame_name(t - 1)}: camera {c} delivered {extra} frame(s) more than triggers were "
                            "sent (a duplicated or spurious trigger); the rest of the sequence would be out of order"
                        )
            ctx.show(t)
            for c in range(len(ctx.cameras)):
                ctx.store(t, c, ctx.grab(c, name))
            ctx.progress(t + 1, n)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "strict": bool(self.strict)}


# -- free-running capture -------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FreeRunningResult:
    """A free-running stream cut into patterns and put in projection order.

    Attributes
    ----------
    stack : (T, H, W) or (T, H, W, 3) array
        One frame per pattern, in projection order, in the stream's dtype (the middle
        frame of the pattern's segment: no averaging, no rescaling).
    stream_indices : (T,) int
        Which stream frame each pattern's frame is.
    segments : tuple of (start, stop)
        The segments found (stream frame ranges, stop exclusive), after dropping short ones.
    complete_cycles : int
        Full cycles (black to black) found and checked in the stream.
    """

    stack: np.ndarray
    stream_indices: np.ndarray
    segments: tuple[tuple[int, int], ...]
    complete_cycles: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (without the images)."""
        return {
            "stream_indices": [int(i) for i in self.stream_indices],
            "n_segments": len(self.segments),
            "complete_cycles": int(self.complete_cycles),
        }


def _grey_float(stack: np.ndarray) -> np.ndarray:
    arr = np.asarray(stack)
    if arr.ndim == 4:
        arr = arr.mean(axis=3, dtype=np.float32)
    return arr.astype(np.float32, copy=False)


def _pattern_runs(frames: np.ndarray) -> np.ndarray:
    """Run id of each frame: consecutive identical frames (cyclically) share one run."""
    n = frames.shape[0]
    flat = frames.reshape(n, -1)
    starts = [k for k in range(n) if not np.array_equal(flat[k], flat[k - 1])]
    if not starts:
        raise InputError("frames: all frames are identical; a free-running capture cannot be ordered")
    run_of = np.empty(n, dtype=np.int64)
    first = starts[0]
    run = -1
    for i in range(n):
        k = (first + i) % n
        if k in starts:
            run += 1
        run_of[k] = run
    return run_of


def find_black_index(frames: np.ndarray) -> int:
    """Index of the one all-black frame of a sequence.

    Raises
    ------
    InputError
        No frame, or more than one, is all zeros.
    """
    flat = np.asarray(frames).reshape(frames.shape[0], -1)
    black = np.flatnonzero(~flat.any(axis=1))
    if black.size != 1:
        raise InputError(
            f"frames: a free-running capture needs exactly one all-black frame to re-order by, found {black.size}; "
            "pass black_index"
        )
    return int(black[0])


def order_free_running_stream(
    stream: np.ndarray,
    frames: np.ndarray,
    *,
    black_index: int | None = None,
    boundary_fraction: float = 0.002,
    min_segment_frames: int = 1,
    min_correlation: float = 0.5,
    camera_index: int = 0,
) -> FreeRunningResult:
    """Cut a free-running camera stream into patterns and put one cycle in projection order.

    The stream holds consecutive camera frames while the projector cycles ``frames``
    (starting anywhere in the cycle, each pattern seen by one or more camera frames).

    1. The darkest and brightest frames give a per-pixel black level and contrast; frames
       are normalized to ``(frame - black) / contrast`` on the pixels with contrast.
    2. A boundary lies between two consecutive frames when more than ``boundary_fraction``
       of the pixels changed by more than half their contrast; segments shorter than
       ``min_segment_frames`` are dropped (frames exposed across a pattern change), and so
       is the first segment (what was on screen before the sequence started).
    3. Black segments (no pixel brighter than half its contrast) are found; every pair of consecutive black segments must enclose
       exactly one cycle (as many segments as the sequence has distinct consecutive
       patterns), and every cycle must look like the first one. A dropped pattern,
       a doubled one or a transition frame breaks the count and is an error.
    4. The first complete cycle is rotated into projection order with
       :func:`lightscan.decode.reorder.reorder_free_running`.
    5. The order is checked against the projected frames: frame pairs strongly
       correlated in the projector (a pattern and its inverse: -1) must be correlated the
       same way in the capture (at least ``min_correlation``), and frames clearly brighter
       in the projector must be brighter in the capture.

    Parameters
    ----------
    stream : (N, H, W) or (N, H, W, 3) array
        Camera frames in the order they arrived.
    frames : (T, Hp, Wp) or (T, Hp, Wp, 3) uint8
        The projected sequence in projection order.
    black_index : int, optional
        Index of the all-black frame (default: the one all-zero frame of ``frames``).
    boundary_fraction : float, in [0, 1)
        Fraction of the pixels with contrast that must change (by more than half their
        contrast) between two frames for them to show different patterns; camera noise
        never changes a pixel by that much, a pattern change changes many.
    min_segment_frames : int
        Shortest segment kept (use 2 when the camera runs at least 3x faster than the
        projector and its exposure may straddle a pattern change).
    min_correlation : float, in (0, 1]
        See step 5.
    camera_index : int
        Only used in error messages.

    Returns
    -------
    FreeRunningResult

    Raises
    ------
    InputError
        Bad arguments (no unique black frame, shapes).
    DeviceError
        The stream cannot be ordered with certainty: no contrast, no complete cycle, a
        cycle with missing or extra patterns, cycles that disagree, or an order that does
        not match the projected frames. Nothing mis-ordered is ever returned.
    """
    s = np.asarray(stream)
    f = np.asarray(frames)
    if s.ndim not in (3, 4) or s.shape[0] < 2:
        raise InputError(f"stream: expected (N, H, W) or (N, H, W, 3) with N >= 2, got shape {s.shape}")
    if f.ndim not in (3, 4) or f.shape[0] < 2:
        raise InputError(f"frames: expected (T, Hp, Wp) or (T, Hp, Wp, 3) with T >= 2, got shape {f.shape}")
    check_range(boundary_fraction, 0.0, 1.0, "boundary_fraction")
    min_seg = _check_count(min_segment_frames, "min_segment_frames", 1)
    check_range(min_correlation, 0.0, 1.0, "min_correlation")
    n_pat = f.shape[0]
    black = find_black_index(f) if black_index is None else _check_count(black_index, "black_index")
    if black >= n_pat:
        raise InputError(f"black_index: expected an integer in [0, {n_pat - 1}], got {black}")
    cam = f"camera {camera_index}"
    run_of = _pattern_runs(f)
    n_runs = int(run_of.max()) + 1
    if n_runs < 2:
        raise InputError("frames: a free-running capture needs at least two different consecutive frames")

    # 1. normalization on a regular subsample of the pixels with contrast
    grey = _grey_float(s).reshape(s.shape[0], -1)
    step = max(1, math.ceil(grey.shape[1] / _STREAM_SAMPLE_PX))
    sample = grey[:, ::step]
    level = sample.mean(axis=1)
    dark, bright = sample[int(np.argmin(level))], sample[int(np.argmax(level))]
    contrast = bright - dark
    lit = contrast > 0.25 * float(np.percentile(contrast, 99))
    if float(np.percentile(contrast, 99)) <= 0 or lit.sum() < 16:
        raise DeviceError(
            f"{cam}: the free-running stream shows no contrast between its darkest and brightest frames; "
            "is the camera looking at the projected area, and are both running?"
        )
    norm = (sample[:, lit] - dark[lit]) / contrast[lit]

    # 2. segments
    change = _changed_fraction(norm[1:], norm[:-1])
    cuts = [0, *(int(i) + 1 for i in np.flatnonzero(change > boundary_fraction)), s.shape[0]]
    # the first segment is what was on screen before the sequence started (or a pattern seen
    # from its middle): it is never used
    segments = [(a, b) for a, b in list(itertools.pairwise(cuts))[1:] if b - a >= min_seg]
    if len(segments) < n_runs + 1:
        raise DeviceError(
            f"{cam}: the free-running stream of {s.shape[0]} frames holds {len(segments)} pattern segment(s), "
            f"fewer than one cycle of {n_runs} patterns plus a black frame; record longer (more cycles) or "
            "show each pattern longer"
        )
    csum = np.concatenate([np.zeros((1, norm.shape[1])), np.cumsum(norm, axis=0, dtype=np.float64)])
    seg_mean = np.stack([(csum[b] - csum[a]) / (b - a) for a, b in segments]).astype(np.float32)

    # 3. black segments (as dark as the darkest frame everywhere) and cycle counts
    levels = _pattern_levels(f)
    blacks = np.flatnonzero(_changed_fraction(seg_mean, np.zeros_like(seg_mean[:1])) <= boundary_fraction)
    if blacks.size < 2:
        raise DeviceError(
            f"{cam}: found {blacks.size} all-black segment(s) in the free-running stream, need two to delimit a "
            "complete cycle; record longer (more cycles)"
        )
    gaps = np.diff(blacks)
    bad = np.flatnonzero(gaps != n_runs)
    if bad.size:
        i = int(bad[0])
        got = int(gaps[i])
        what = (
            "patterns were dropped"
            if got < n_runs
            else "patterns were doubled or split by frames across a change, or a black frame was dropped"
        )
        raise DeviceError(
            f"{cam}: between the all-black frames at stream frames {segments[blacks[i]][0]} and "
            f"{segments[blacks[i + 1]][0]} there are {got} pattern segment(s), expected {n_runs}: "
            f"{what}; the sequence cannot be ordered with certainty (if this repeats, a "
            "pattern may look all black or identical to its neighbour to the camera: is all of the projected "
            "area in view?)"
        )
    first = int(blacks[0])
    cycles = int(blacks.size - 1)
    for j in range(1, cycles):
        start = int(blacks[j])
        diff = _changed_fraction(seg_mean[start : start + n_runs], seg_mean[first : first + n_runs])
        if np.any(diff > boundary_fraction):
            k = int(np.argmax(diff))
            raise DeviceError(
                f"{cam}: cycle {j + 1} of the free-running stream differs from cycle 1 at its segment {k} "
                f"({100 * diff[k]:.2f} % of the pixels changed, limit {100 * boundary_fraction:g} %); "
                "the stream is inconsistent"
            )

    # 4. one frame per run, then per pattern, in capture order of the first cycle
    black_run = int(run_of[black])
    picks = []
    for i in range(n_runs):
        a, b = segments[first + i]
        picks.append((a + b - 1) // 2)
    # capture order of the first cycle starts at the black run; order by run
    run_to_pick = {(black_run + i) % n_runs: picks[i] for i in range(n_runs)}
    stream_indices = np.array([run_to_pick[int(run_of[k])] for k in range(n_pat)], dtype=np.int64)
    if n_runs == n_pat:
        cycle = s[np.array(picks)]
        # the black segment was identified pixel by pixel above; the brightness test only confirms it
        ordered, shift = reorder_free_running(cycle, black, min_separation=1e-3)
        if shift != black:
            raise DeviceError(
                f"{cam}: the darkest frame of the cycle is not the black segment it was cut at (shift {shift}, "
                f"expected {black}); the stream is inconsistent"
            )
        stack = ordered
    else:
        stack = s[stream_indices]

    # 5. check against the projected frames
    seg_of_pattern = np.array([first + ((int(run_of[k]) - black_run) % n_runs) for k in range(n_pat)])
    _check_against_patterns(f, run_of, levels, seg_mean[seg_of_pattern], min_correlation, cam)
    return FreeRunningResult(stack, stream_indices, tuple(segments), cycles)


def _changed_fraction(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per row: fraction of the pixels whose normalized value differs by more than half the contrast."""
    return (np.abs(a - b) > 0.5).mean(axis=1)


def _pattern_levels(frames: np.ndarray) -> np.ndarray:
    return _grey_float(frames).reshape(frames.shape[0], -1).mean(axis=1) / 255.0


def _check_against_patterns(
    frames: np.ndarray,
    run_of: np.ndarray,
    levels: np.ndarray,
    captured: np.ndarray,
    min_correlation: float,
    cam: str,
) -> None:
    n = frames.shape[0]
    proj = _grey_float(frames).reshape(n, -1)
    proj = proj[:, :: max(1, proj.shape[1] // _PATTERN_SAMPLE_PX)] / 255.0

    def corr(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        centred = x - x.mean(axis=1, keepdims=True)
        norm = np.linalg.norm(centred, axis=1)
        ok = norm > 1e-6 * math.sqrt(x.shape[1])
        safe = np.where(ok, norm, 1.0)
        unit = centred / safe[:, None]
        return unit @ unit.T, ok

    cp, okp = corr(proj)
    cc, okc = corr(captured)
    for k in range(n):
        for m in range(k + 1, n):
            if run_of[k] == run_of[m]:
                continue
            if okp[k] and okp[m] and abs(cp[k, m]) >= _STRONG_PATTERN_CORRELATION:
                got = cc[k, m] if (okc[k] and okc[m]) else 0.0
                if got * np.sign(cp[k, m]) < min_correlation:
                    raise DeviceError(
                        f"{cam}: after re-ordering, frames {k} and {m} correlate {got:+.2f} in the capture but "
                        f"{cp[k, m]:+.2f} in the projected patterns; the order is wrong (dropped or doubled frames?)"
                    )
            gap = levels[k] - levels[m]
            if abs(gap) >= _BRIGHTNESS_ORDER_GAP:
                brighter, darker = (k, m) if gap > 0 else (m, k)
                if captured[brighter].mean() <= captured[darker].mean():
                    raise DeviceError(
                        f"{cam}: after re-ordering, frame {brighter} is not brighter than frame {darker} in the "
                        "capture although it is in the projected patterns; the order is wrong"
                    )


@dataclass(frozen=True)
class FreeRunningSync:
    """Record a free-running camera while the sequence cycles; cut, re-order and check it.

    When the projector cycles on its own (:class:`CyclingProjector`), it is started with
    the frames and ``period_s``; otherwise the Sequencer cycles the frames itself, holding
    each for ``period_s`` while it records. The camera is grabbed continuously
    (round-robin over cameras) for ``cycles`` cycles; each camera's stream is then ordered
    by :func:`order_free_running_stream`, which raises
    :class:`~lightscan._core.errors.DeviceError` rather than return a mis-ordered sequence.
    Each pattern should last at least two camera frame periods, so jitter cannot hide it.

    Attributes
    ----------
    period_s : float
        How long each pattern is shown (s).
    cycles : float
        Cycles to record; 2.5 guarantees one complete black-to-black cycle whatever the phase.
    black_index : int, optional
        The all-black frame (default: the one all-zero frame).
    boundary_fraction, min_segment_frames, min_correlation
        See :func:`order_free_running_stream`.
    max_frames_per_pattern : int
        Cap on the frames recorded per pattern shown (memory guard for fast cameras).
    """

    period_s: float = 0.1
    cycles: float = 2.5
    black_index: int | None = None
    boundary_fraction: float = 0.002
    min_segment_frames: int = 1
    min_correlation: float = 0.5
    max_frames_per_pattern: int = 32

    def __post_init__(self) -> None:
        check_positive(self.period_s, "period_s")
        if check_positive(self.cycles, "cycles") < 2.0:
            raise InputError(
                f"cycles: expected at least 2 (one complete cycle needs two black frames), got {self.cycles!r}"
            )
        if self.black_index is not None:
            _check_count(self.black_index, "black_index")
        check_range(self.boundary_fraction, 0.0, 1.0, "boundary_fraction")
        _check_count(self.min_segment_frames, "min_segment_frames", 1)
        check_range(self.min_correlation, 0.0, 1.0, "min_correlation")
        _check_count(self.max_frames_per_pattern, "max_frames_per_pattern", 1)

    @property
    def name(self) -> str:
        return "free_running"

    def _grab_all(self, ctx: CaptureContext, name: str) -> None:
        for c in range(len(ctx.cameras)):
            ctx.streams[c].append(ctx.grab(c, name))

    def capture(self, ctx: CaptureContext) -> None:
        n = ctx.n_frames
        black = find_black_index(ctx.frames) if self.black_index is None else self.black_index
        if black >= n:
            raise InputError(f"black_index: expected an integer in [0, {n - 1}], got {black}")
        n_shows = math.ceil(self.cycles * n)
        cap = n_shows * self.max_frames_per_pattern
        proj = ctx.projector
        if isinstance(proj, CyclingProjector):
            try:
                proj.start_cycle(ctx.frames, self.period_s)
            except Exception as exc:
                raise DeviceError(f"the projector failed to start cycling the sequence: {exc}") from exc
            try:
                for c in range(len(ctx.cameras)):
                    ctx.flush(c, "before the stream")
                deadline = ctx.clock() + n_shows * self.period_s
                while ctx.clock() < deadline and len(ctx.streams[0]) < cap:
                    self._grab_all(ctx, f"stream frame {len(ctx.streams[0])}")
                    ctx.progress(min(n - 1, len(ctx.streams[0]) * n // max(cap, 1)), n)
            finally:
                try:
                    proj.stop_cycle()
                except Exception as exc:
                    raise DeviceError(f"the projector failed to stop cycling: {exc}") from exc
        else:
            for c in range(len(ctx.cameras)):
                ctx.flush(c, "before the stream")
            for i in range(n_shows):
                presented = ctx.show(i % n, record=False)
                deadline = presented + self.period_s
                grabbed = 0
                while grabbed < self.max_frames_per_pattern and (grabbed == 0 or ctx.clock() < deadline):
                    self._grab_all(ctx, f"stream frame {len(ctx.streams[0])}")
                    grabbed += 1
                ctx.wait_until(deadline)
                ctx.progress(min(n - 1, i * n // n_shows), n)
        summary = []
        for c in range(len(ctx.cameras)):
            result = order_free_running_stream(
                np.stack(ctx.streams[c]),
                ctx.frames,
                black_index=black,
                boundary_fraction=self.boundary_fraction,
                min_segment_frames=self.min_segment_frames,
                min_correlation=self.min_correlation,
                camera_index=c,
            )
            for t in range(n):
                ctx.store(t, c, result.stack[t])
            summary.append({"stream_length": len(ctx.streams[c]), **result.to_dict()})
        ctx.extra["free_running"] = summary
        ctx.progress(n, n)

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "period_s": float(self.period_s),
            "cycles": float(self.cycles),
            "black_index": self.black_index,
            "boundary_fraction": float(self.boundary_fraction),
            "min_segment_frames": int(self.min_segment_frames),
            "min_correlation": float(self.min_correlation),
            "max_frames_per_pattern": int(self.max_frames_per_pattern),
        }


def make_sync(name: str, **params: Any) -> SyncStrategy:
    """A strategy by name: ``"direct"``, ``"software"`` (needs ``latency_s``), ``"free_running"``, ``"hardware"``.

    Raises
    ------
    InputError
        Unknown name (the valid ones are listed) or bad parameters.
    """
    builders: dict[str, Callable[..., SyncStrategy]] = {
        "direct": DirectSync,
        "software": SoftwareTriggerSync,
        "free_running": FreeRunningSync,
        "hardware": HardwareTriggerSync,
    }
    if name not in builders:
        raise InputError(f"sync: expected one of {', '.join(SYNC_NAMES)}, got {name!r}")
    try:
        return builders[name](**params)
    except TypeError as exc:
        raise InputError(f"sync {name!r}: bad parameters {sorted(params)}: {exc}") from None
