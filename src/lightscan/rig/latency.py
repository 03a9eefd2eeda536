"""Latency calibration: how long after ``show`` a camera frame can show the new image.

The projector flashes white after black, :func:`measure_latency` grabs frames until one is
bright, and the time from ``show`` returning to that grab is one delay sample. The delay
sums the display latency (driver, compositor, the projector's processing), the wait for
the camera's next exposure and the camera's transfer; its spread comes from the exposure
phase and jitter. :attr:`LatencyReport.recommended_wait_s` is what
:class:`~lightscan.rig.sync.SoftwareTriggerSync` should wait.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from lightscan._core.errors import DeviceError, InputError
from lightscan._core.validation import check_positive, check_range
from lightscan.decode.reorder import frame_brightness
from lightscan.rig.devices import Camera, Projector
from lightscan.rig.sync import Flushable, call_with_timeout, presented_time

__all__ = ["LATENCY_REPORT_VERSION", "LatencyReport", "measure_latency"]

LATENCY_REPORT_VERSION = 1
#: Smallest white - black difference (fraction of the camera's full scale) that counts as a visible flash.
MIN_FLASH_CONTRAST = 0.05


@dataclass(frozen=True)
class LatencyReport:
    """Display-to-capture delays measured by flashing frames.

    Attributes
    ----------
    delays_s : tuple of float
        One delay per flash that was seen (s): ``show`` returning to the grab of the first
        bright frame.
    n_flashes : int
        Flashes tried.
    frame_interval_s : float or None
        Median time between consecutive grabs while waiting (s): the camera's frame period
        for a streaming camera.
    black_level_dn, white_level_dn : float
        Trimmed mean brightness of the black and the white frame (camera DN).
    """

    delays_s: tuple[float, ...]
    n_flashes: int
    frame_interval_s: float | None
    black_level_dn: float
    white_level_dn: float

    def __post_init__(self) -> None:
        delays = tuple(float(x) for x in self.delays_s)
        if any(not np.isfinite(x) or x < 0 for x in delays):
            raise InputError(f"delays_s: expected finite delays >= 0 (s), got {delays!r}")
        object.__setattr__(self, "delays_s", delays)
        if isinstance(self.n_flashes, bool) or not isinstance(self.n_flashes, int) or self.n_flashes < len(delays):
            raise InputError(
                f"n_flashes: expected an integer >= {len(delays)} (the delays seen), got {self.n_flashes!r}"
            )
        if self.frame_interval_s is not None:
            check_positive(self.frame_interval_s, "frame_interval_s", allow_zero=True)

    @property
    def n_missed(self) -> int:
        """Flashes not seen within the timeout."""
        return self.n_flashes - len(self.delays_s)

    def _stat(self, fn: Callable[[np.ndarray], float]) -> float:
        if not self.delays_s:
            return float("nan")
        return float(fn(np.asarray(self.delays_s)))

    @property
    def median_s(self) -> float:
        return self._stat(np.median)

    @property
    def min_s(self) -> float:
        return self._stat(np.min)

    @property
    def max_s(self) -> float:
        return self._stat(np.max)

    @property
    def spread_s(self) -> float:
        """Interquartile range of the delays (s)."""
        return self._stat(lambda d: np.percentile(d, 75) - np.percentile(d, 25))

    @property
    def recommended_wait_s(self) -> float:
        """Wait for :class:`~lightscan.rig.sync.SoftwareTriggerSync`: the longest delay seen plus one frame interval."""
        return self.max_s + (self.frame_interval_s or 0.0)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready, with the statistics (``version`` field)."""
        return {
            "format": "lightscan-latency",
            "version": LATENCY_REPORT_VERSION,
            "delays_s": list(self.delays_s),
            "n_flashes": self.n_flashes,
            "frame_interval_s": self.frame_interval_s,
            "black_level_dn": float(self.black_level_dn),
            "white_level_dn": float(self.white_level_dn),
            "median_s": self.median_s if self.delays_s else None,
            "spread_s": self.spread_s if self.delays_s else None,
            "min_s": self.min_s if self.delays_s else None,
            "max_s": self.max_s if self.delays_s else None,
            "recommended_wait_s": self.recommended_wait_s if self.delays_s else None,
            "n_missed": self.n_missed,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> LatencyReport:
        """Inverse of :meth:`to_dict` (the statistics are recomputed)."""
        try:
            version = int(data.get("version", LATENCY_REPORT_VERSION))
            if version > LATENCY_REPORT_VERSION:
                raise InputError(f"version: expected at most {LATENCY_REPORT_VERSION}, got {version}")
            return cls(
                delays_s=tuple(data["delays_s"]),
                n_flashes=int(data["n_flashes"]),
                frame_interval_s=None if data.get("frame_interval_s") is None else float(data["frame_interval_s"]),
                black_level_dn=float(data["black_level_dn"]),
                white_level_dn=float(data["white_level_dn"]),
            )
        except (KeyError, TypeError, ValueError) as exc:
            if isinstance(exc, InputError):
                raise
            raise InputError(f"LatencyReport: expected the fields of to_dict(), got {dict(data)!r} ({exc})") from None


def _brightness(image: np.ndarray) -> float:
    arr = np.asarray(image)
    return float(frame_brightness(arr[None, ::2, ::2])[0])


def measure_latency(
    projector: Projector,
    camera: Camera,
    *,
    n_flashes: int = 10,
    threshold: float = 0.5,
    settle_s: float = 0.1,
    timeout_s: float = 2.0,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
) -> LatencyReport:
    """Flash black/white frames and measure the display-to-capture delay of each.

    Parameters
    ----------
    projector : Projector
    camera : Camera
        Looking at the projected area (a white wall is enough).
    n_flashes : int
        Flashes to time.
    threshold : float, in (0, 1)
        A frame is "bright" above ``black + threshold * (white - black)``.
    settle_s : float
        Wait after showing the reference black and white frames (s).
    timeout_s : float
        Longest wait for one grab and for one flash to appear (s).
    clock, sleep : callables
        ``time.monotonic`` and ``time.sleep`` by default (injectable for tests).

    Returns
    -------
    LatencyReport

    Raises
    ------
    DeviceError
        The camera sees no difference between black and white (not looking at the
        projection, lens cap, exposure), no flash was seen, or a device failed or timed out.
    """
    if isinstance(n_flashes, bool) or not isinstance(n_flashes, int) or n_flashes < 1:
        raise InputError(f"n_flashes: expected an integer >= 1, got {n_flashes!r}")
    check_range(threshold, 0.0, 1.0, "threshold")
    if not 0 < threshold < 1:
        raise InputError(f"threshold: expected a number in (0, 1), got {threshold!r}")
    check_positive(settle_s, "settle_s", allow_zero=True)
    check_positive(timeout_s, "timeout_s")
    size = projector.size
    black = np.zeros(size.shape, np.uint8)
    white = np.full(size.shape, 255, np.uint8)

    def show(image: np.ndarray, what: str) -> float:
        try:
            projector.show(image)
        except Exception as exc:
            raise DeviceError(f"latency: the projector failed to show the {what} frame: {exc}") from exc
        return presented_time(projector, clock)

    def grab(what: str) -> np.ndarray:
        try:
            return np.asarray(call_with_timeout(camera.grab, timeout_s, "latency grab"))
        except Exception as exc:
            raise DeviceError(f"latency: the camera failed to grab ({what}): {exc}") from exc

    def settled(image: np.ndarray, what: str) -> float:
        show(image, what)
        sleep(settle_s)
        if isinstance(camera, Flushable):
            camera.flush()
        grab(what)
        return _brightness(grab(what))

    black_dn = settled(black, "black")
    white_dn = settled(white, "white")
    full_scale = float(2 ** int(camera.bit_depth) - 1)
    if white_dn - black_dn < MIN_FLASH_CONTRAST * full_scale:
        raise DeviceError(
            f"latency: the camera sees white at {white_dn:.1f} DN and black at {black_dn:.1f} DN, less than "
            f"{100 * MIN_FLASH_CONTRAST:g} % of its full scale apart; point it at the projected area and check "
            "the exposure"
        )
    level = black_dn + threshold * (white_dn - black_dn)
    delays: list[float] = []
    intervals: list[float] = []
    for _ in range(n_flashes):
        show(black, "black")
        start = clock()
        while _brightness(grab("waiting for black")) >= level:
            if clock() - start > timeout_s:
                raise DeviceError(f"latency: the black frame did not appear within {timeout_s:g} s")
        t0 = show(white, "white")
        last = None
        while True:
            image = grab("waiting for the flash")
            now = clock()
            if last is not None:
                intervals.append(now - last)
            last = now
            if _brightness(image) > level:
                delays.append(max(0.0, now - t0))
                break
            if now - t0 > timeout_s:
                break
    if not delays:
        raise DeviceError(f"latency: none of the {n_flashes} flashes was seen within {timeout_s:g} s")
    return LatencyReport(
        delays_s=tuple(delays),
        n_flashes=n_flashes,
        frame_interval_s=float(np.median(intervals)) if intervals else None,
        black_level_dn=black_dn,
        white_level_dn=white_dn,
    )
