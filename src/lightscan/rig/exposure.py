"""Exposure: choose it from a white/black pair, or merge several exposures (HDR).

Automatic exposure (the camera's own automatic exposure must be
off, and one fixed exposure used for the whole sequence) shows the all-white frame and
adjusts the camera's ``exposure`` until a high percentile of the object's pixels sits at
``target`` of full scale with (almost) no saturated pixel, then checks that white and
black are far enough apart to decode.

HDR capture repeats the sequence at several exposures and keeps, per pixel, the brightest
exposure at which that pixel is unsaturated in every frame (so all frames of a pixel come
from one exposure and compare correctly), scaled to a common radiometric unit: DN at the
reference exposure, black level removed. The merged stack is float32.

Cameras with an exposure control expose a read/write ``exposure`` attribute, in their
own unit (the OpenCV backends' unit, microseconds for GenICam, DN of white for the
virtual cameras); the response is assumed linear in it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from lightscan._core.errors import DeviceError, InputError, ShapeError
from lightscan._core.validation import check_positive, check_range
from lightscan.rig.devices import Camera, Projector
from lightscan.rig.sync import Flushable, SyncStrategy, call_with_timeout

__all__ = ["ExposureResult", "HdrCapture", "auto_exposure", "capture_hdr", "merge_hdr"]

#: Largest change of exposure in one step of the search (factor).
_MAX_STEP = 4.0


@dataclass(frozen=True)
class ExposureResult:
    """The exposure chosen by :func:`auto_exposure` and what it gives.

    Attributes
    ----------
    exposure : float
        Chosen exposure (the camera's unit); the camera is left at it.
    white_level_dn : float
        The ``percentile`` of the object's pixels in the white frame (DN).
    black_level_dn : float
        Median of the object's pixels in the black frame (DN).
    saturated_fraction : float
        Fraction of the object's pixels at full scale in the white frame.
    iterations : int
        Exposures tried.
    history : tuple of (exposure, white_level_dn, saturated_fraction)
    """

    exposure: float
    white_level_dn: float
    black_level_dn: float
    saturated_fraction: float
    iterations: int
    history: tuple[tuple[float, float, float], ...]

    @property
    def contrast_dn(self) -> float:
        return self.white_level_dn - self.black_level_dn

    def to_dict(self) -> dict[str, Any]:
        return {
            "exposure": self.exposure,
            "white_level_dn": self.white_level_dn,
            "black_level_dn": self.black_level_dn,
            "contrast_dn": self.contrast_dn,
            "saturated_fraction": self.saturated_fraction,
            "iterations": self.iterations,
            "history": [list(h) for h in self.history],
        }


def _has_exposure(camera: Camera) -> bool:
    try:
        float(camera.exposure)  # type: ignore[attr-defined]
    except (AttributeError, TypeError, ValueError):
        return False
    return True


def _fresh_frame(camera: Camera, timeout_s: float) -> np.ndarray:
    """A frame exposed after now: flush (or grab one to throw away), then grab."""
    try:
        if isinstance(camera, Flushable):
            call_with_timeout(camera.flush, timeout_s, "flush")
        else:
            call_with_timeout(camera.grab, timeout_s, "grab")
        image = np.asarray(call_with_timeout(camera.grab, timeout_s, "grab"))
    except Exception as exc:
        raise DeviceError(f"exposure: the camera failed to grab: {exc}") from exc
    return image.mean(axis=2) if image.ndim == 3 else image


def _show(projector: Projector, image: np.ndarray, what: str) -> None:
    try:
        projector.show(image)
    except Exception as exc:
        raise DeviceError(f"exposure: the projector failed to show the {what} frame: {exc}") from exc


def auto_exposure(
    projector: Projector,
    camera: Camera,
    *,
    target: float = 0.85,
    percentile: float = 99.5,
    max_saturated_fraction: float = 1e-3,
    min_contrast: float = 0.1,
    mask: np.ndarray | None = None,
    exposure_limits: tuple[float | None, float | None] = (None, None),
    tolerance: float = 0.08,
    max_iterations: int = 12,
    timeout_s: float = 2.0,
) -> ExposureResult:
    """Choose the camera's exposure from the all-white and all-black frames.

    Parameters
    ----------
    projector : Projector
    camera : Camera
        With a read/write ``exposure`` (linear response assumed).
    target : float, in (0, 1)
        Wanted level of the ``percentile`` of the object's pixels in white (fraction of full scale).
    percentile : float, in (50, 100]
        Which bright pixel is put at ``target``.
    max_saturated_fraction : float
        Largest accepted fraction of object pixels at full scale in white.
    min_contrast : float, in (0, 1)
        White minus black at the chosen exposure must be at least this fraction of full scale.
    mask : (H, W) bool, optional
        The object's pixels (default: the whole image).
    exposure_limits : (min, max)
        Range of the camera's exposure (``None``: unbounded).
    tolerance : float
        Accepted distance of the level from ``target`` (fraction of full scale).
    max_iterations : int
        Exposures tried before giving up.
    timeout_s : float
        Longest wait for one frame (s).

    Returns
    -------
    ExposureResult

    Raises
    ------
    InputError
        The camera has no ``exposure`` control, or a bad parameter.
    DeviceError
        No exposure in the limits reaches the target without saturation, or white and
        black stay closer than ``min_contrast`` (too much ambient light, projector too
        weak), or a device failed.
    """
    if not _has_exposure(camera):
        raise InputError(f"camera: expected a camera with an 'exposure' control, got {type(camera).__name__}")
    check_range(target, 0.0, 1.0, "target")
    check_range(percentile, 50.0, 100.0, "percentile")
    check_range(max_saturated_fraction, 0.0, 1.0, "max_saturated_fraction")
    check_range(min_contrast, 0.0, 1.0, "min_contrast")
    check_positive(tolerance, "tolerance")
    if isinstance(max_iterations, bool) or not isinstance(max_iterations, int) or max_iterations < 1:
        raise InputError(f"max_iterations: expected an integer >= 1, got {max_iterations!r}")
    lo, hi = exposure_limits
    h, w = camera.size.shape
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != (h, w):
            raise ShapeError(f"mask: expected shape ({h}, {w}) like the camera, got {mask.shape}")
        if not mask.any():
            raise InputError("mask: expected at least one object pixel, got none")
    full = float(2 ** int(camera.bit_depth) - 1)
    size = projector.size
    white = np.full(size.shape, 255, np.uint8)
    black = np.zeros(size.shape, np.uint8)

    def pixels(image: np.ndarray) -> np.ndarray:
        return image[mask] if mask is not None else image.ravel()

    exposure = float(camera.exposure)  # type: ignore[attr-defined]
    history: list[tuple[float, float, float]] = []
    _show(projector, white, "white")
    done = False
    for _ in range(max_iterations):
        camera.exposure = exposure  # type: ignore[attr-defined]
        values = pixels(_fresh_frame(camera, timeout_s)).astype(np.float64)
        level = float(np.percentile(values, percentile))
        saturated = float(np.mean(values >= full))
        history.append((exposure, level, saturated))
        if saturated > max_saturated_fraction:
            factor = 0.5
        elif abs(level / full - target) <= tolerance:
            done = True
            break
        else:
            factor = float(np.clip(target * full / max(level, 1.0), 1.0 / _MAX_STEP, _MAX_STEP))
        new = exposure * factor
        if lo is not None:
            new = max(new, float(lo))
        if hi is not None:
            new = min(new, float(hi))
        if new == exposure:
            break
        exposure = new
    if not done:
        last = history[-1]
        raise DeviceError(
            f"exposure: no exposure within {exposure_limits} puts the bright object pixels at {100 * target:.0f} % "
            f"of full scale without saturation (last: exposure {last[0]:.4g}, level {last[1]:.1f} DN of {full:.0f}, "
            f"{100 * last[2]:.2f} % saturated)"
        )
    _show(projector, black, "black")
    black_dn = float(np.median(pixels(_fresh_frame(camera, timeout_s))))
    white_dn = history[-1][1]
    if white_dn - black_dn < min_contrast * full:
        raise DeviceError(
            f"exposure: white ({white_dn:.1f} DN) and black ({black_dn:.1f} DN) are less than {100 * min_contrast:g} % "
            "of full scale apart; reduce the ambient light or bring the projector closer"
        )
    return ExposureResult(exposure, white_dn, black_dn, history[-1][2], len(history), tuple(history))


@dataclass(frozen=True)
class HdrCapture:
    """A sequence merged from several exposures.

    Attributes
    ----------
    stack : (T, H, W) float32
        Black-subtracted DN at ``reference_exposure``: ``(dn - black_level_dn) *
        reference_exposure / exposure`` of the exposure chosen for the pixel.
    exposures : tuple of float
        The exposures captured (as given).
    reference_exposure : float
    chosen : (H, W) int
        Index into ``exposures`` of the exposure used per pixel.
    saturated : (H, W) bool
        Pixels saturated in some frame even at the shortest exposure (its values used).
    """

    stack: np.ndarray
    exposures: tuple[float, ...]
    reference_exposure: float
    chosen: np.ndarray
    saturated: np.ndarray


def merge_hdr(
    stacks: Sequence[np.ndarray],
    exposures: Sequence[float],
    *,
    max_dn: float | None = None,
    black_level_dn: float = 0.0,
    reference_exposure: float | None = None,
) -> HdrCapture:
    """Merge one sequence captured at several exposures, per pixel (see the module docstring).

    Parameters
    ----------
    stacks : sequence of (T, H, W) arrays
        The same sequence at each exposure (integer DN).
    exposures : sequence of float
        Exposure of each stack (any linear unit), all different.
    max_dn : float, optional
        Saturation level (default: the dtype's maximum).
    black_level_dn : float
        Camera offset removed before scaling (DN).
    reference_exposure : float, optional
        Unit of the result (default: the longest exposure).

    Returns
    -------
    HdrCapture

    Raises
    ------
    ShapeError
        Stacks of different shapes, or not (T, H, W).
    InputError
        Counts differ, exposures not positive or repeated.
    """
    arrays = [np.asarray(s) for s in stacks]
    exps = tuple(check_positive(e, f"exposures[{i}]") for i, e in enumerate(exposures))
    if not arrays or len(arrays) != len(exps):
        raise InputError(f"stacks, exposures: expected one stack per exposure, got {len(arrays)} and {len(exps)}")
    if len(set(exps)) != len(exps):
        raise InputError(f"exposures: expected different values, got {exps}")
    shape = arrays[0].shape
    for i, a in enumerate(arrays):
        if a.ndim != 3:
            raise ShapeError(f"stacks[{i}]: expected (T, H, W), got {a.shape}")
        if a.shape != shape:
            raise ShapeError(f"stacks[{i}]: expected shape {shape} like stacks[0], got {a.shape}")
    if max_dn is None:
        dtype = arrays[0].dtype
        if dtype.kind not in "ui":
            raise InputError(f"max_dn: expected a value for {dtype} stacks (no integer full scale)")
        max_dn = float(np.iinfo(dtype).max)
    ref = max(exps) if reference_exposure is None else check_positive(reference_exposure, "reference_exposure")
    order = np.argsort(exps)[::-1]  # longest first
    chosen = np.full(shape[1:], -1, dtype=np.int64)
    for i in order:
        ok = (arrays[i] < max_dn).all(axis=0) & (chosen < 0)
        chosen[ok] = i
    saturated = chosen < 0
    chosen[saturated] = int(np.argmin(exps))
    out = np.empty(shape, dtype=np.float32)
    for i, a in enumerate(arrays):
        sel = chosen == i
        if sel.any():
            scale = np.float32(ref / exps[i])
            out[:, sel] = (a[:, sel].astype(np.float32) - np.float32(black_level_dn)) * scale
    return HdrCapture(out, exps, float(ref), chosen, saturated)


def capture_hdr(
    projector: Projector,
    camera: Camera,
    frames: np.ndarray,
    exposures: Sequence[float],
    *,
    sync: SyncStrategy | None = None,
    black_level_dn: float = 0.0,
    **sequencer_options: Any,
) -> HdrCapture:
    """Capture ``frames`` at each exposure and merge them with :func:`merge_hdr`.

    Parameters
    ----------
    projector, camera
        The camera needs an ``exposure`` control; it is left at the last exposure.
    frames : (T, Hp, Wp) uint8
    exposures : sequence of float
    sync : SyncStrategy, optional
    black_level_dn : float
    **sequencer_options
        Further :class:`~lightscan.rig.sequencer.Sequencer` options (retries, timeouts...).

    Raises
    ------
    InputError
        The camera has no exposure control.
    DeviceError
        A capture failed.
    """
    from lightscan.rig.sequencer import Sequencer

    if not _has_exposure(camera):
        raise InputError(f"camera: expected a camera with an 'exposure' control, got {type(camera).__name__}")
    sequencer = Sequencer(projector, [camera], sync=sync, **sequencer_options)
    stacks = []
    for e in exposures:
        camera.exposure = float(e)  # type: ignore[attr-defined]
        stack = sequencer.run(frames).stacks[0]
        if stack.ndim == 4:
            raise ShapeError("camera: HDR capture needs a grey camera; got colour frames")
        stacks.append(stack)
    full = float(2 ** int(camera.bit_depth) - 1)
    return merge_hdr(stacks, exposures, max_dn=full, black_level_dn=black_level_dn)
