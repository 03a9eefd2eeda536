"""A virtual rig whose projector and cameras run as separate threads, like real hardware.

:class:`ThreadedProjector` wraps a :class:`~lightscan.sim.devices.VirtualProjector`: ``show``
returns at once (like a flip) and the image reaches the "screen" ``latency_s`` plus a
random jitter later, in a display thread that also drives the projector's sync output
(trigger listeners). It can also cycle a sequence on its own (``start_cycle``), like a DLP
kit playing its pattern buffer, starting anywhere in the cycle.

:class:`ThreadedCamera` renders what the projector shows through a
:class:`~lightscan.sim.devices.VirtualCamera`, either **free-running** (a frame every
``frame_period_s`` with jitter, delivered ``latency_s`` later into a small driver buffer
that drops its oldest frame when full, like V4L2) or **triggered** by the projector's sync
output. Frames can be dropped or duplicated at random; a camera can be told to stop
delivering after some frames. ``grab`` waits for the next buffered frame with a timeout.

Timing is exact by construction: every frame carries the nominal time of its exposure,
and the pattern it shows is looked up in the projector's schedule at that time, so a
late thread delays a delivery but never changes what a frame shows. Frames are rendered
when grabbed (in the caller's thread), so the camera noise comes from the camera's
``rng`` in grab order, exactly as on the direct virtual rig. All randomness (jitter,
cycle phase, drops, duplicates, noise) comes from ``rng`` arguments.

:func:`free_running_stream` simulates the same free-running capture without threads and
without a clock (deterministic, for tests over many seeds).
"""

from __future__ import annotations

import bisect
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

import numpy as np

from lightscan._core.errors import DeviceError, InputError, ShapeError
from lightscan._core.types import ImageSize
from lightscan._core.validation import as_rng, check_choice, check_positive, check_range
from lightscan.geometry.rig_model import RigModel
from lightscan.sim.devices import VirtualCamera, VirtualProjector
from lightscan.sim.renderer import GroundTruth, Renderer, RenderSettings
from lightscan.sim.scene import Scene

__all__ = [
    "ThreadedCamera",
    "ThreadedProjector",
    "ThreadedRig",
    "free_running_stream",
    "make_threaded_rig",
]

CAMERA_MODES = ("free_running", "triggered")
#: How long (s) the schedule keeps past images for cameras looking back at an exposure time.
_HISTORY_S = 5.0


def _check_image(image: np.ndarray, size: ImageSize) -> np.ndarray:
    img = np.asarray(image)
    h, w = size.shape
    if img.shape not in ((h, w), (h, w, 3)):
        raise ShapeError(f"image: expected shape ({h}, {w}) or ({h}, {w}, 3) for projector {size}, got {img.shape}")
    if img.dtype != np.uint8:
        raise InputError(f"image: expected dtype uint8, got {img.dtype}")
    out = img.copy()
    out.setflags(write=False)
    return out


def _check_probability(value: float, name: str) -> float:
    v = check_range(value, 0.0, 1.0, name)
    if v >= 1.0:
        raise InputError(f"{name}: expected a probability in [0, 1), got {value!r}")
    return v


class ThreadedProjector:
    """A virtual projector with display latency, jitter and a sync output, run by a display thread.

    Parameters
    ----------
    projector : VirtualProjector
        Holds the image currently on the "screen" (updated by the display thread).
    latency_s : float
        Time from ``show`` returning to the image being visible (s).
    jitter_s : float
        Extra delay drawn uniformly in ``[0, jitter_s]`` per frame (s).
    fail_after : int, optional
        ``show`` raises DeviceError ("display disconnected") after this many frames.
    rng : Generator or int or None
        Jitter and the starting phase of a cycle.
    clock : callable
        Monotonic seconds.
    """

    def __init__(
        self,
        projector: VirtualProjector,
        *,
        latency_s: float = 0.008,
        jitter_s: float = 0.002,
        fail_after: int | None = None,
        rng: np.random.Generator | int | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not isinstance(projector, VirtualProjector):
            raise InputError(f"projector: expected a VirtualProjector, got {type(projector).__name__}")
        self.inner = projector
        self.latency_s = check_positive(latency_s, "latency_s", allow_zero=True)
        self.jitter_s = check_positive(jitter_s, "jitter_s", allow_zero=True)
        if fail_after is not None and (
            isinstance(fail_after, bool) or not isinstance(fail_after, int) or fail_after < 0
        ):
            raise InputError(f"fail_after: expected an integer >= 0 or None, got {fail_after!r}")
        self.fail_after = fail_after
        self._rng = as_rng(rng)
        self._clock = clock
        self._lock = threading.Condition()
        black = np.zeros(projector.size.shape, np.uint8)
        black.setflags(write=False)
        self._times: list[float] = [-math.inf]
        self._images: list[np.ndarray] = [black]
        self._pending: deque[tuple[float, np.ndarray]] = deque()
        self._cycle: tuple[np.ndarray, float, float, int] | None = None  # frames, start, period, phase
        self._cycle_next = math.inf  # next cycle step the display thread presents
        self._listeners: list[Callable[[float], None]] = []
        self._shown = 0
        #: Clock time of the last ``show`` (what a flip returning tells a real application).
        self.last_presented_s: float | None = None
        self._closed = False
        self._thread = threading.Thread(target=self._display_loop, daemon=True, name="virtual display")
        self._thread.start()

    # -- protocol ---------------------------------------------------------------------------------------------------------
    @property
    def size(self) -> ImageSize:
        return self.inner.size

    def show(self, image: np.ndarray) -> None:
        """Queue ``image``; it becomes visible ``latency_s`` + jitter later (:attr:`last_presented_s`: the submit time).

        Raises
        ------
        ShapeError, InputError
            Wrong image shape or dtype.
        DeviceError
            The projector was closed, or ``fail_after`` frames were shown (display gone).
        """
        img = _check_image(image, self.size)
        with self._lock:
            if self._closed:
                raise DeviceError("virtual projector: closed")
            if self.fail_after is not None and self._shown >= self.fail_after:
                raise DeviceError(f"virtual projector: display disconnected after {self._shown} frames")
            if self._cycle is not None:
                raise DeviceError("virtual projector: cycling a sequence; stop_cycle() before show()")
            now = self._clock()
            visible = max(now + self.latency_s + self.jitter_s * float(self._rng.random()), self._times[-1])
            self._times.append(visible)
            self._images.append(img)
            self._prune(now)
            self._pending.append((visible, img))
            self._shown += 1
            self.last_presented_s = now
            self._lock.notify_all()

    # -- free-running projection ------------------------------------------------------------------------------------------
    def start_cycle(self, frames: np.ndarray, period_s: float) -> None:
        """Cycle ``frames`` on the projector's own clock, each for ``period_s``, from a random frame.

        Raises
        ------
        ShapeError, InputError
            Bad frames or period.
        """
        stack = np.asarray(frames)
        if stack.ndim not in (3, 4) or stack.shape[0] < 1:
            raise ShapeError(f"frames: expected (T, Hp, Wp) or (T, Hp, Wp, 3), got {stack.shape}")
        checked = np.stack([_check_image(f, self.size) for f in stack])
        checked.setflags(write=False)
        period = check_positive(period_s, "period_s")
        with self._lock:
            now = self._clock()
            start = max(now + self.latency_s, self._times[-1])
            phase = int(self._rng.integers(checked.shape[0]))
            self._cycle = (checked, start, period, phase)
            self._cycle_next = start
            self._lock.notify_all()

    def stop_cycle(self) -> None:
        """Stop cycling; the pattern on screen at that moment stays."""
        with self._lock:
            if self._cycle is None:
                return
            now = self._clock()
            last = self._cycle_image(now)
            end = max(now, self._cycle[1])
            self._cycle = None
            self._times.append(end)
            self._images.append(last)
            self._lock.notify_all()

    def _cycle_image(self, t: float) -> np.ndarray:
        assert self._cycle is not None
        frames, start, period, phase = self._cycle
        step = math.floor((t - start) / period + 1e-9)  # a step boundary belongs to the new step
        return frames[(phase + step) % frames.shape[0]]

    # -- what is on screen when --------------------------------------------------------------------------------------------
    def image_at(self, t: float) -> np.ndarray:
        """The image visible at clock time ``t`` (read-only array)."""
        with self._lock:
            if self._cycle is not None and t >= self._cycle[1]:
                return self._cycle_image(t)
            i = bisect.bisect_right(self._times, t) - 1
            return self._images[max(i, 0)]

    def connect_trigger(self, callback: Callable[[float], None]) -> None:
        """Call ``callback(t)`` from the display thread whenever a frame becomes visible at time ``t``."""
        with self._lock:
            self._listeners.append(callback)

    def _prune(self, now: float) -> None:
        keep = bisect.bisect_left(self._times, now - _HISTORY_S) - 1
        if keep > 0:
            del self._times[:keep]
            del self._images[:keep]

    def _display_loop(self) -> None:
        while True:
            with self._lock:
                while not self._closed and not self._pending and self._cycle is None:
                    self._lock.wait(0.5)
                if self._closed:
                    return
                cycling = not self._pending and self._cycle is not None
                if self._pending:
                    visible, img = self._pending[0]
                elif self._cycle is not None:
                    visible = self._cycle_next
                    img = self._cycle_image(visible)
                else:  # pragma: no cover - woken without work
                    continue
                now = self._clock()
                if visible > now:
                    self._lock.wait(visible - now)
                    continue  # re-check: new work, stop, or time reached
                if cycling:
                    assert self._cycle is not None
                    period = self._cycle[2]
                    # next step; a display thread that fell behind skips to the step after now
                    self._cycle_next = visible + period * max(1, math.ceil((now - visible) / period + 1e-9))
                else:
                    self._pending.popleft()
                listeners = list(self._listeners)
            self.inner.show(img)
            for callback in listeners:
                callback(visible)

    def close(self) -> None:
        """Stop the display thread."""
        with self._lock:
            self._closed = True
            self._lock.notify_all()
        self._thread.join(2.0)

    def __enter__(self) -> ThreadedProjector:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _Frame:
    """A captured frame: the pattern seen at its exposure time, rendered once when first grabbed."""

    __slots__ = ("exposure", "image", "pattern", "time_s")

    def __init__(self, pattern: np.ndarray, time_s: float, exposure: float) -> None:
        self.pattern = pattern
        self.time_s = time_s
        self.exposure = exposure
        self.image: np.ndarray | None = None


class ThreadedCamera:
    """A virtual camera run by its own thread: free-running or triggered, with latency, drops and duplicates.

    Parameters
    ----------
    renderer : Renderer
        What the camera sees.
    projector : ThreadedProjector
        Whose schedule the frames show (and whose sync output triggers a triggered camera).
    mode : {"free_running", "triggered"}
    frame_period_s : float
        Free-running frame period (s).
    latency_s : float
        Exposure to delivery (readout and transfer, s).
    jitter_s : float
        Free-running exposure jitter, uniform in ``[0, jitter_s]``, below the period (s).
    drop_probability, duplicate_probability : float
        Chance that a frame (or a trigger) is lost / delivered twice.
    buffer_size : int
        Frames the driver buffers; when full the oldest is dropped.
    timeout_s : float
        Longest wait in ``grab`` (s).
    stop_after : int, optional
        Hand out this many frames through ``grab``, then nothing (a camera that stops
        delivering); may be set at any time.
    rng : Generator or int or None
        Camera noise (consumed in grab order, like the direct virtual camera).
    timing_rng : Generator or int or None
        Jitter, drops and duplicates.
    clock : callable
        Monotonic seconds.
    """

    def __init__(
        self,
        renderer: Renderer,
        projector: ThreadedProjector,
        *,
        mode: Literal["free_running", "triggered"] = "free_running",
        frame_period_s: float = 0.005,
        latency_s: float = 0.003,
        jitter_s: float = 0.0005,
        drop_probability: float = 0.0,
        duplicate_probability: float = 0.0,
        buffer_size: int = 4,
        timeout_s: float = 1.0,
        stop_after: int | None = None,
        rng: np.random.Generator | int | None = None,
        timing_rng: np.random.Generator | int | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not isinstance(renderer, Renderer):
            raise InputError(f"renderer: expected a Renderer, got {type(renderer).__name__}")
        if not isinstance(projector, ThreadedProjector):
            raise InputError(f"projector: expected a ThreadedProjector, got {type(projector).__name__}")
        self.mode = check_choice(mode, CAMERA_MODES, "mode")
        self.frame_period_s = check_positive(frame_period_s, "frame_period_s")
        self.latency_s = check_positive(latency_s, "latency_s", allow_zero=True)
        self.jitter_s = check_positive(jitter_s, "jitter_s", allow_zero=True)
        if self.jitter_s >= self.frame_period_s:
            raise InputError(f"jitter_s: expected less than frame_period_s ({frame_period_s}), got {jitter_s!r}")
        self.drop_probability = _check_probability(drop_probability, "drop_probability")
        self.duplicate_probability = _check_probability(duplicate_probability, "duplicate_probability")
        if isinstance(buffer_size, bool) or not isinstance(buffer_size, int) or buffer_size < 1:
            raise InputError(f"buffer_size: expected an integer >= 1, got {buffer_size!r}")
        self.timeout_s = check_positive(timeout_s, "timeout_s")
        if stop_after is not None and (
            isinstance(stop_after, bool) or not isinstance(stop_after, int) or stop_after < 0
        ):
            raise InputError(f"stop_after: expected an integer >= 0 or None, got {stop_after!r}")
        self.stop_after = stop_after
        self.renderer = renderer
        self.projector = projector
        self._noise = as_rng(rng)
        self._sensor_projector = VirtualProjector(renderer.projector_size)
        self._camera = VirtualCamera(renderer, self._sensor_projector, self._noise)
        self._timing = as_rng(timing_rng)
        self._clock = clock
        self._exposure = float(renderer.settings.exposure)
        self._lock = threading.Condition()
        self._buffer: deque[_Frame] = deque(maxlen=buffer_size)
        self._in_transit: deque[tuple[float, _Frame, int]] = deque()  # deliver at, frame, copies
        self._watermark = -math.inf
        self._delivered = 0
        self._grabbed = 0
        self._render_lock = threading.Lock()
        self.last_frame_time_s: float | None = None
        #: Frames lost because the buffer was full (the consumer was too slow).
        self.overflowed = 0
        self._closed = False
        self._epoch = clock()
        if self.mode == "triggered":
            projector.connect_trigger(self._on_trigger)
        self._thread = threading.Thread(target=self._loop, daemon=True, name="virtual camera")
        self._thread.start()

    # -- protocol ---------------------------------------------------------------------------------------------------------
    @property
    def size(self) -> ImageSize:
        return self.renderer.camera_size

    @property
    def bit_depth(self) -> int:
        return self.renderer.settings.bit_depth

    @property
    def exposure(self) -> float:
        """Signal of a white projector pixel on an albedo-1 surface facing the projector (DN)."""
        return self._exposure

    @exposure.setter
    def exposure(self, value: float) -> None:
        self._exposure = check_positive(value, "exposure")

    def grab(self) -> np.ndarray:
        """The oldest buffered frame, waiting up to ``timeout_s`` for one: (H, W) uint8 or uint16.

        Raises
        ------
        DeviceError
            No frame arrived within ``timeout_s`` (camera stopped, trigger missed, closed).
        """
        deadline = self._clock() + self.timeout_s
        with self._lock:
            while not self._buffer or (self.stop_after is not None and self._grabbed >= self.stop_after):
                remaining = deadline - self._clock()
                if self._closed or remaining <= 0:
                    raise DeviceError(
                        f"virtual camera ({self.mode}): no frame within {self.timeout_s:g} s"
                        + (" (closed)" if self._closed else "")
                    )
                self._lock.wait(remaining)
            frame = self._buffer.popleft()
            self._grabbed += 1
        self.last_frame_time_s = frame.time_s
        return self._render(frame)

    def flush(self) -> int:
        """Discard buffered frames and those already exposed but still in transit; return how many."""
        with self._lock:
            n = len(self._buffer) + sum(copies for _, _, copies in self._in_transit)
            self._buffer.clear()
            self._in_transit.clear()
            self._watermark = self._clock()
            return n

    def _render(self, frame: _Frame) -> np.ndarray:
        with self._render_lock:
            if frame.image is None:
                if frame.exposure == self.renderer.settings.exposure:
                    self._sensor_projector.show(frame.pattern)
                    frame.image = self._camera.grab()
                else:
                    frame.image = self._render_scaled(frame.pattern, frame.exposure)
                frame.image.setflags(write=False)
            return frame.image

    def _render_scaled(self, pattern: np.ndarray, exposure: float) -> np.ndarray:
        """The renderer's photometric chain at another exposure (noise from the camera's rng)."""
        s = self.renderer.settings
        scaled = replace(s, exposure=exposure)
        image = self.renderer.expected(pattern) * np.float32(exposure / s.exposure)
        if s.noise:
            variance = np.maximum(image, 0.0) * np.float32(1.0 / s.electrons_per_dn)
            variance += np.float32(s.read_noise_dn**2)
            image += np.sqrt(variance) * self._noise.standard_normal(image.shape, dtype=np.float32)
        np.rint(image, out=image)
        np.clip(image, 0, scaled.max_dn, out=image)
        return image.astype(scaled.dtype)

    # -- the camera thread -------------------------------------------------------------------------------------------------
    def _expose(self, t: float) -> None:
        """Schedule the delivery of a frame exposed at ``t`` (called with the lock held)."""
        if self._timing.random() < self.drop_probability:
            return
        copies = 2 if self._timing.random() < self.duplicate_probability else 1
        frame = _Frame(self.projector.image_at(t), t, self._exposure)
        self._in_transit.append((t + self.latency_s, frame, copies))
        self._lock.notify_all()

    def _on_trigger(self, t: float) -> None:
        with self._lock:
            if not self._closed:
                self._expose(t)

    def _loop(self) -> None:
        k = 0
        next_exposure = self._epoch + self._timing.random() * self.jitter_s
        while True:
            with self._lock:
                if self._closed:
                    return
                now = self._clock()
                if self.mode == "free_running" and now >= next_exposure:
                    self._expose(next_exposure)
                    k += 1
                    next_exposure = self._epoch + k * self.frame_period_s + self._timing.random() * self.jitter_s
                while self._in_transit and self._in_transit[0][0] <= now:
                    _, frame, copies = self._in_transit.popleft()
                    if frame.time_s < self._watermark:
                        continue
                    for _ in range(copies):
                        if len(self._buffer) == self._buffer.maxlen:
                            self.overflowed += 1
                        self._buffer.append(frame)
                        self._delivered += 1
                    self._lock.notify_all()
                wake = [self._in_transit[0][0]] if self._in_transit else []
                if self.mode == "free_running":
                    wake.append(next_exposure)
                delay = (min(wake) - now) if wake else 0.5
                if delay > 0:
                    self._lock.wait(delay)

    def close(self) -> None:
        """Stop the camera thread; later grabs fail at once."""
        with self._lock:
            self._closed = True
            self._lock.notify_all()
        self._thread.join(2.0)

    def __enter__(self) -> ThreadedCamera:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass(frozen=True)
class ThreadedRig:
    """A threaded virtual rig: model, scene, renderers, the threaded projector and cameras."""

    model: RigModel
    scene: Scene
    renderers: tuple[Renderer, ...]
    projector: ThreadedProjector
    cameras: tuple[ThreadedCamera, ...]

    def truth(self, camera_index: int = 0) -> GroundTruth:
        """Ground truth of camera ``camera_index``."""
        if not 0 <= camera_index < len(self.renderers):
            raise InputError(f"camera_index: expected 0..{len(self.renderers) - 1}, got {camera_index!r}")
        return self.renderers[camera_index].truth

    def close(self) -> None:
        """Stop every device thread."""
        for cam in self.cameras:
            cam.close()
        self.projector.close()

    def __enter__(self) -> ThreadedRig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def make_threaded_rig(
    scene: str | Scene = "plane",
    *,
    model: RigModel | None = None,
    settings: RenderSettings | None = None,
    rng: np.random.Generator | int | None = None,
    mode: Literal["free_running", "triggered"] = "free_running",
    projector_latency_s: float = 0.008,
    projector_jitter_s: float = 0.002,
    frame_period_s: float = 0.005,
    camera_latency_s: float = 0.003,
    camera_jitter_s: float = 0.0005,
    drop_probability: float = 0.0,
    duplicate_probability: float = 0.0,
    buffer_size: int = 8,
    timeout_s: float = 1.0,
    mesh_path: str | Path | None = None,
) -> ThreadedRig:
    """Build a threaded virtual rig (see the module docstring); close it when done.

    The camera noise of camera ``i`` uses the same random stream as camera ``i`` of
    ``make_virtual_rig(scene, model=model, settings=settings, rng=rng)`` (for equal integer
    seeds), so both rigs capture identical images when the synchronization is right.
    Timing randomness comes from further streams spawned from ``rng``.

    Parameters
    ----------
    scene, model, settings, mesh_path
        As for :func:`~lightscan.sim.default_rig.make_virtual_rig`.
    rng : Generator or int or None
    mode : {"free_running", "triggered"}
        How the cameras run (triggered: by the projector's sync output).
    projector_latency_s, projector_jitter_s : float
        Display latency and its jitter (s).
    frame_period_s, camera_latency_s, camera_jitter_s : float
        Camera frame period (free-running), delivery latency, exposure jitter (s).
    drop_probability, duplicate_probability : float
        Per frame (or trigger).
    buffer_size : int
        Frames each camera driver buffers (the oldest is dropped when it is full).
    timeout_s : float
        Longest wait of a camera grab (s).

    Returns
    -------
    ThreadedRig
    """
    from lightscan.sim.default_rig import make_virtual_rig

    gen = as_rng(rng)
    n_cams = 1 if model is None else len(model.cameras)
    noise = gen.spawn(n_cams)
    timing = gen.spawn(n_cams + 1)
    base = make_virtual_rig(scene, model=model, settings=settings, rng=0, mesh_path=mesh_path)  # type: ignore[arg-type]
    projector = ThreadedProjector(
        VirtualProjector(base.model.projector.size),
        latency_s=projector_latency_s,
        jitter_s=projector_jitter_s,
        rng=timing[0],
    )
    cameras = tuple(
        ThreadedCamera(
            renderer,
            projector,
            mode=mode,
            frame_period_s=frame_period_s,
            latency_s=camera_latency_s,
            jitter_s=camera_jitter_s,
            drop_probability=drop_probability,
            duplicate_probability=duplicate_probability,
            buffer_size=buffer_size,
            timeout_s=timeout_s,
            rng=noise[i],
            timing_rng=timing[i + 1],
        )
        for i, renderer in enumerate(base.renderers)
    )
    return ThreadedRig(base.model, base.scene, base.renderers, projector, cameras)


def free_running_stream(
    renderer: Renderer,
    frames: np.ndarray,
    n_stream: int,
    *,
    period_s: float,
    frame_period_s: float,
    jitter_s: float = 0.0,
    drop_probability: float = 0.0,
    duplicate_probability: float = 0.0,
    rng: np.random.Generator | int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """A free-running capture simulated without threads or clock: what :class:`ThreadedCamera` records.

    The projector cycles ``frames`` (each for ``period_s``) from a random frame and phase;
    the camera exposes every ``frame_period_s`` with jitter uniform in ``[0, jitter_s]``;
    each frame is dropped or delivered twice with the given probabilities.

    Parameters
    ----------
    renderer : Renderer
    frames : (T, Hp, Wp) uint8
    n_stream : int
        Frames delivered.
    period_s, frame_period_s, jitter_s : float
    drop_probability, duplicate_probability : float
    rng : Generator or int or None
        Phase, jitter, drops, duplicates and camera noise.

    Returns
    -------
    stream : (n_stream, H, W)
        Delivered frames, in the camera's dtype.
    pattern_index : (n_stream,) int
        The pattern each delivered frame shows (ground truth).
    """
    gen = as_rng(rng)
    stack = np.asarray(frames)
    n_pat = stack.shape[0]
    period = check_positive(period_s, "period_s")
    fp = check_positive(frame_period_s, "frame_period_s")
    drop = _check_probability(drop_probability, "drop_probability")
    dup = _check_probability(duplicate_probability, "duplicate_probability")
    if isinstance(n_stream, bool) or not isinstance(n_stream, int) or n_stream < 1:
        raise InputError(f"n_stream: expected an integer >= 1, got {n_stream!r}")
    start_frame = int(gen.integers(n_pat))
    phase_s = float(gen.random()) * period
    out: list[np.ndarray] = []
    index: list[int] = []
    k = 0
    while len(out) < n_stream:
        t = k * fp + float(gen.random()) * jitter_s
        k += 1
        if gen.random() < drop:
            continue
        pattern = (start_frame + math.floor((t + phase_s) / period)) % n_pat
        image = renderer.render(stack[pattern], gen)
        for _ in range(2 if gen.random() < dup else 1):
            if len(out) < n_stream:
                out.append(image)
                index.append(pattern)
    return np.stack(out), np.asarray(index, dtype=np.int64)
