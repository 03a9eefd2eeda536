"""The Sequencer: show each frame on the projector, grab every camera, keep the stacks."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lightscan._core.errors import DeviceError, InputError, ShapeError
from lightscan.rig.devices import Camera, Projector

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
        ``shown_timestamps_s`` (T, wall clock when each frame was shown) and
        ``grab_timestamps_s`` (T lists of one time per camera, when each grab returned).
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

    Raises
    ------
    InputError
        If a device does not implement its protocol or there is no camera.

    Examples
    --------
    >>> import numpy as np
    >>> from lightscan.sim import make_virtual_rig, scaled_rig_model
    >>> rig = make_virtual_rig("plane", model=scaled_rig_model(0.125), rng=0)
    >>> frames = np.zeros((2, 100, 160), np.uint8)
    >>> Sequencer(rig.projector, rig.cameras).run(frames).stacks[0].shape
    (2, 128, 160)
    """

    def __init__(self, projector: Projector, cameras: Sequence[Camera]) -> None:
        if not isinstance(projector, Projector):
            raise InputError(f"projector: expected a Projector (size, show), got {type(projector).__name__}")
        cams = tuple(cameras)
        if not cams:
            raise InputError("cameras: expected at least one camera, got none")
        for i, cam in enumerate(cams):
            if not isinstance(cam, Camera):
                raise InputError(f"cameras[{i}]: expected a Camera (size, bit_depth, grab), got {type(cam).__name__}")
        self.projector = projector
        self.cameras = cams

    def run(
        self,
        frames: np.ndarray,
        *,
        labels: Sequence[str] | None = None,
        progress: Callable[[int, int], None] | None = None,
    ) -> CaptureSet:
        """Show every frame and grab every camera after each.

        Parameters
        ----------
        frames : (T, Hp, Wp) or (T, Hp, Wp, 3) uint8
            Projector images in projection order, exactly the projector size.
        labels : sequence of str, optional
            One name per frame, kept in the result.
        progress : callable, optional
            Called as ``progress(done, total)`` after each frame.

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
        DeviceError
            If the projector or a camera fails, or a camera returns an image of the wrong
            shape; the message names the frame and the device.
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

        stacks: list[np.ndarray | None] = [None] * len(self.cameras)
        shown_ts: list[float] = []
        grab_ts: list[list[float]] = []
        for t in range(n):
            name = f"frame {t}" + ("" if label_tuple is None else f" ({label_tuple[t]!r})")
            try:
                self.projector.show(frames[t])
            except Exception as exc:
                raise DeviceError(f"{name}: the projector failed to show it: {exc}") from exc
            shown_ts.append(time.time())
            stamps = []
            for c, cam in enumerate(self.cameras):
                try:
                    image = np.asarray(cam.grab())
                except Exception as exc:
                    raise DeviceError(f"{name}: camera {c} failed to grab: {exc}") from exc
                stamps.append(time.time())
                stacks[c] = self._store(stacks[c], image, t, n, c, name, cam)
            grab_ts.append(stamps)
            if progress is not None:
                progress(t + 1, n)

        metadata = {
            "n_frames": n,
            "projector_size": size.to_dict(),
            "camera_sizes": [cam.size.to_dict() for cam in self.cameras],
            "bit_depths": [int(cam.bit_depth) for cam in self.cameras],
            "shown_timestamps_s": shown_ts,
            "grab_timestamps_s": grab_ts,
        }
        return CaptureSet(tuple(s for s in stacks if s is not None), label_tuple, metadata)

    @staticmethod
    def _store(
        stack: np.ndarray | None, image: np.ndarray, t: int, n: int, c: int, name: str, cam: Camera
    ) -> np.ndarray:
        h, w = cam.size.shape
        if image.shape not in ((h, w), (h, w, 3)):
            raise DeviceError(
                f"{name}: camera {c} returned shape {image.shape}, expected ({h}, {w}) or ({h}, {w}, 3) for its size {cam.size}"
            )
        if stack is None:
            stack = np.empty((n, *image.shape), dtype=image.dtype)
        elif image.shape != stack.shape[1:] or image.dtype != stack.dtype:
            raise DeviceError(
                f"{name}: camera {c} returned {image.shape} {image.dtype}, expected {stack.shape[1:]} {stack.dtype} like its first frame"
            )
        stack[t] = image
        return stack
