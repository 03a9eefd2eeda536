"""The Sequencer: show each frame on the projector, grab every camera, keep the stacks."""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lightscan._core.errors import DeviceError, InputError, LightscanError, OutputExistsError, ShapeError
from lightscan._core.files import atomic_write_text
from lightscan._core.images import write_image_stack
from lightscan.rig.devices import Camera, Projector
from lightscan.rig.sync import DEFAULT_GRAB_TIMEOUT_S, CaptureContext, DirectSync, SyncStrategy

__all__ = ["CaptureSet", "Sequencer"]


@dataclass(frozen=True)
class CaptureSet:
    """The images of one capture sequence.

    Attributes
    ----------
    stacks : tuple of ndarray
        One stack per camera, ``(T, H, W)`` or ``(T, H, W, 3)``, in the dtype the camera gave.
    frame_labels : tuple of str or None
        A name per frame (e.g. ``"gray_x_3"``), or ``None``.
    metadata : dict
        JSON-ready: ``n_frames``, ``projector_size``, ``camera_sizes``, ``bit_depths``,
        ``shown_timestamps_s`` (T, wall clock when each frame was shown; for a free-running
        capture, when its frame arrived), ``grab_timestamps_s`` (T lists of one time per
        camera, when each frame was stored), ``sync`` (the strategy's parameters),
        ``attempts`` (1 + retries used) and whatever the strategy adds (``free_running``).
    """

    stacks: tuple[np.ndarray, ...]
    frame_labels: tuple[str, ...] | None = None
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        stacks = tuple(self.stacks)
        if not stacks:
            raise InputError("CaptureSet.stacks: expected at least one camera stack, got none")
        n = None
        for i, s in enumerate(stacks):
            if not isinstance(s, np.ndarray) or s.ndim not in (3, 4) or (s.ndim == 4 and s.shape[3] != 3):
                raise ShapeError(
                    f"CaptureSet.stacks[{i}]: expected an array (T, H, W) or (T, H, W, 3), got {np.shape(s)}"
                )
            if n is None:
                n = s.shape[0]
            elif s.shape[0] != n:
                raise ShapeError(f"CaptureSet.stacks[{i}]: expected {n} frames like stacks[0], got {s.shape[0]}")
        object.__setattr__(self, "stacks", stacks)
        if self.frame_labels is not None:
            labels = tuple(str(x) for x in self.frame_labels)
            if len(labels) != n:
                raise InputError(f"CaptureSet.frame_labels: expected {n} labels (one per frame), got {len(labels)}")
            object.__setattr__(self, "frame_labels", labels)
        if not isinstance(self.metadata, dict):
            raise InputError(f"CaptureSet.metadata: expected a dict, got {type(self.metadata).__name__}")

    @property
    def n_frames(self) -> int:
        return int(self.stacks[0].shape[0])

    @property
    def n_cameras(self) -> int:
        return len(self.stacks)


class Sequencer:
    """Drives a projector and cameras through a sequence of frames.

    Parameters
    ----------
    projector : Projector
    cameras : sequence of Camera
        At least one; each is grabbed once per frame, in order.
    sync : SyncStrategy, optional
        How frames and grabs are synchronized (see :mod:`lightscan.rig.sync`); default
        :class:`~lightscan.rig.sync.DirectSync` (show, then grab).
    retries : int
        How many times a capture that failed with a device error is started again from
        the first frame (0: fail at once).
    partial_dir : path, optional
        Where the frames captured before a failure are written (one sub-folder per failed
        attempt: ``attempt_1/cam0/frame_000.png`` ..., ``attempt_1/capture.json`` with the
        error; the raw stream of a free-running capture in ``cam0_stream/``). Must be
        absent or empty when :meth:`run` starts.
    grab_timeout_s : float or None
        Longest wait for one frame (s); a camera that stops delivering ends the capture
        with a DeviceError instead of a hang. ``None`` waits forever.
    clock, sleep : callables, optional
        ``time.monotonic`` and ``time.sleep`` by default; injectable for tests.

    Raises
    ------
    InputError
        If a device does not implement its protocol, there is no camera, or an option is bad.

    Examples
    --------
    >>> import numpy as np
    >>> from lightscan.sim import make_virtual_rig, scaled_rig_model
    >>> rig = make_virtual_rig("plane", model=scaled_rig_model(0.125), rng=0)
    >>> frames = np.zeros((2, 100, 160), np.uint8)
    >>> Sequencer(rig.projector, rig.cameras).run(frames).stacks[0].shape
    (2, 128, 160)
    """

    def __init__(
        self,
        projector: Projector,
        cameras: Sequence[Camera],
        *,
        sync: SyncStrategy | None = None,
        retries: int = 0,
        partial_dir: str | os.PathLike[str] | None = None,
        grab_timeout_s: float | None = DEFAULT_GRAB_TIMEOUT_S,
        clock: Callable[[], float] | None = None,
        sleep: Callable[[float], None] | None = None,
    ) -> None:
        if not isinstance(projector, Projector):
            raise InputError(f"projector: expected a Projector (size, show), got {type(projector).__name__}")
        cams = tuple(cameras)
        if not cams:
            raise InputError("cameras: expected at least one camera, got none")
        for i, cam in enumerate(cams):
            if not isinstance(cam, Camera):
                raise InputError(f"cameras[{i}]: expected a Camera (size, bit_depth, grab), got {type(cam).__name__}")
        strategy = DirectSync() if sync is None else sync
        if not callable(getattr(strategy, "capture", None)):
            raise InputError(f"sync: expected a synchronization strategy (see lightscan.rig.sync), got {sync!r}")
        if isinstance(retries, bool) or not isinstance(retries, (int, np.integer)) or retries < 0:
            raise InputError(f"retries: expected an integer >= 0, got {retries!r}")
        if grab_timeout_s is not None:
            try:
                ok = float(grab_timeout_s) > 0 and np.isfinite(float(grab_timeout_s))
            except (TypeError, ValueError):
                ok = False
            if not ok:
                raise InputError(f"grab_timeout_s: expected a number > 0 (s) or None, got {grab_timeout_s!r}")
        self.projector = projector
        self.cameras = cams
        self.sync = strategy
        self.retries = int(retries)
        self.partial_dir = None if partial_dir is None else Path(partial_dir)
        self.grab_timeout_s = None if grab_timeout_s is None else float(grab_timeout_s)
        self._clock = time.monotonic if clock is None else clock
        self._sleep = time.sleep if sleep is None else sleep

    def run(
        self,
        frames: np.ndarray,
        *,
        labels: Sequence[str] | None = None,
        progress: Callable[[int, int], None] | None = None,
        on_frame: Callable[[int, int, np.ndarray], None] | None = None,
    ) -> CaptureSet:
        """Show every frame and grab every camera after each (as the sync strategy says).

        Parameters
        ----------
        frames : (T, Hp, Wp) or (T, Hp, Wp, 3) uint8
            Projector images in projection order, exactly the projector size.
        labels : sequence of str, optional
            One name per frame, kept in the result.
        progress : callable, optional
            Called as ``progress(done, total)`` as frames are captured.
        on_frame : callable, optional
            Called as ``on_frame(t, camera_index, image)`` as soon as frame ``t`` of a
            camera is stored in its final place (software and hardware sync: right
            after its grab; free-running: after the stream is re-ordered). A retry
            starts again at ``t = 0``. Feeds streaming decoders such as
            :class:`lightscan.decode.kernels.StreamingGrayDecoder`.

        Returns
        -------
        CaptureSet
            Stacks in frame order, one per camera.

        Raises
        ------
        ShapeError
            If the frames are not (T, Hp, Wp[, 3]) of the projector size.
        InputError
            If the frames are not uint8, there are none, or ``labels`` has the wrong length.
        OutputExistsError
            If ``partial_dir`` exists and is not empty (checked before any capture).
        DeviceError
            If the projector or a camera fails, times out, returns an image of the wrong
            shape, or the strategy cannot vouch for the frame order, after all retries;
            the message names the frame and the device, and where the partial frames went.
        """
        frames = np.asarray(frames)
        size = self.projector.size
        hp, wp = size.shape
        if frames.ndim not in (3, 4) or frames.shape[1:3] != (hp, wp) or (frames.ndim == 4 and frames.shape[3] != 3):
            raise ShapeError(
                f"frames: expected shape (T, {hp}, {wp}) or (T, {hp}, {wp}, 3) for projector {size}, got {frames.shape}"
            )
        if frames.dtype != np.uint8:
            raise InputError(f"frames: expected dtype uint8, got {frames.dtype}")
        n = frames.shape[0]
        if n == 0:
            raise InputError("frames: expected at least one frame, got 0")
        label_tuple = None if labels is None else tuple(str(x) for x in labels)
        if label_tuple is not None and len(label_tuple) != n:
            raise InputError(f"labels: expected {n} labels (one per frame), got {len(label_tuple)}")
        if self.partial_dir is not None and self.partial_dir.exists():
            if not self.partial_dir.is_dir() or any(self.partial_dir.iterdir()):
                raise OutputExistsError(
                    f"partial_dir: {str(self.partial_dir)!r} exists and is not an empty folder; "
                    "choose a new folder for the frames of a failed capture"
                )

        attempts = self.retries + 1
        for attempt in range(1, attempts + 1):
            ctx = CaptureContext(
                self.projector,
                self.cameras,
                frames,
                label_tuple,
                grab_timeout_s=self.grab_timeout_s,
                clock=self._clock,
                sleep=self._sleep,
                progress=progress,
                on_frame=on_frame,
            )
            try:
                self.sync.capture(ctx)
                ctx.check_complete()
            except DeviceError as exc:
                saved = self._save_partial(ctx, attempt, exc)
                if attempt < attempts:
                    continue
                notes = []
                if attempts > 1:
                    notes.append(f"failed {attempts} attempts")
                if saved:
                    notes.append(saved)
                if not notes:
                    raise
                raise DeviceError(f"{exc} ({'; '.join(notes)})") from (exc.__cause__ or exc)
            break

        metadata: dict[str, Any] = {
            "n_frames": n,
            "projector_size": size.to_dict(),
            "camera_sizes": [cam.size.to_dict() for cam in self.cameras],
            "bit_depths": [int(cam.bit_depth) for cam in self.cameras],
            "shown_timestamps_s": [float(x) for x in ctx.shown_timestamps_s if x is not None],
            "grab_timestamps_s": [[float(x) for x in row if x is not None] for row in ctx.grab_timestamps_s],
            "sync": self.sync.to_dict() if callable(getattr(self.sync, "to_dict", None)) else str(self.sync),
            "attempts": attempt,
            **ctx.extra,
        }
        return CaptureSet(tuple(s for s in ctx.stacks if s is not None), label_tuple, metadata)

    def _save_partial(self, ctx: CaptureContext, attempt: int, exc: BaseException) -> str:
        """Write what ``ctx`` holds into ``partial_dir/attempt_<k>``; return a note for the error message."""
        if self.partial_dir is None:
            return ""
        folder = self.partial_dir / f"attempt_{attempt}"
        written = 0
        try:
            folder.mkdir(parents=True, exist_ok=True)
            counts = []
            for c, stack in enumerate(ctx.partial_stacks()):
                counts.append(0 if stack is None else int(stack.shape[0]))
                if stack is not None and stack.shape[0]:
                    _write_frames(folder / f"cam{c}", stack)
                    written += int(stack.shape[0])
            stream_counts = []
            for c, stream in enumerate(ctx.streams):
                stream_counts.append(len(stream))
                if stream:
                    _write_frames(folder / f"cam{c}_stream", np.stack(stream))
            info = {
                "error": str(exc),
                "attempt": attempt,
                "n_frames": ctx.n_frames,
                "frames_captured": counts,
                "stream_frames": stream_counts,
                "labels": None if ctx.labels is None else list(ctx.labels),
                "sync": self.sync.to_dict() if callable(getattr(self.sync, "to_dict", None)) else str(self.sync),
            }
            atomic_write_text(folder / "capture.json", json.dumps(info, indent=2) + "\n")
        except (LightscanError, OSError) as save_exc:
            return f"saving the partial frames to {str(folder)!r} failed: {save_exc}"
        return f"the {written} frame(s) captured so far are saved in {str(folder)!r}"


def _write_frames(folder: Path, stack: np.ndarray) -> None:
    """Lossless PNG frames, grey or RGB (:func:`~lightscan._core.images.write_image_stack`)."""
    write_image_stack(folder, stack)
