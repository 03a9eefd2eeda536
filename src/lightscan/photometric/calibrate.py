"""Calibration of the two-colour LED rig: LED balance, ratio -> slope curve, saved files.

===========================  ==============================================================
function                     what it gives
===========================  ==============================================================
:func:`led_balance`          the red and blue levels of a white reference (histogram middles)
                             and the power factor of the blue array that equalises them
:func:`auto_balance`         the same closed over a capture function: sets the blue power,
                             re-captures, until both peaks agree within ``tolerance_dn``
:func:`contrast_of_frame`    ``q = (b - r) / (b + r)`` of a normalized frame (median in the
                             centre): the quantity the slope curve maps
:func:`fit_slope_curve`      ``dz/du`` as an odd polynomial of ``q`` from frames of plates
                             tilted by known slopes (a ramp)
:func:`fit_slope_gain`       the published algorithm's linear "ratio -> slope" factor from the
                             same frames
===========================  ==============================================================

:class:`LedCalibration` bundles what the measurement needs and is saved as a folder:
``calibration.json`` (version, scalars, curve) and ``normalization.npz`` (the per-pixel
maps taken from the empty surface).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from lightscan._core.errors import CalibrationError, FileFormatError, InputError, MissingFileError, ShapeError
from lightscan._core.files import atomic_path, atomic_write_text, staged_dir
from lightscan._core.validation import check_choice, check_positive
from lightscan.photometric.rowwise import Normalization, normalization_from_frame

__all__ = [
    "CALIBRATION_VERSION",
    "LedBalance",
    "LedCalibration",
    "SlopeCurve",
    "auto_balance",
    "band_contrasts",
    "brightness_excess",
    "contrast_of_frame",
    "fit_slope_curve",
    "fit_slope_gain",
    "led_balance",
    "load_calibration",
    "paint_tolerance",
    "save_calibration",
]

CALIBRATION_VERSION = 1
#: Fraction of the frame (per side) left out around the centre window of a plate frame.
_CENTRE_MARGIN = 0.25
_MIN_DN = 1.0
#: Smoothing (mm, Gaussian sigma) of the empty surface for the normalization.
NORMALIZATION_SMOOTH_MM = 6.0
#: Filter on the frames before the paint test, as in the measurement (px).
_KERNEL_PX = 5


@dataclass(frozen=True)
class LedBalance:
    """Levels of a white reference under both arrays.

    ==================  ====  ===================================================
    field               unit  meaning
    ==================  ====  ===================================================
    red_level_dn        DN    middle of the red channel's histogram
    blue_level_dn       DN    middle of the blue channel's histogram
    blue_power_factor   --    multiply the blue array's power by this to match red
    ==================  ====  ===================================================
    """

    red_level_dn: float
    blue_level_dn: float
    blue_power_factor: float

    def __post_init__(self) -> None:
        check_positive(self.red_level_dn, "red_level_dn")
        check_positive(self.blue_level_dn, "blue_level_dn")
        check_positive(self.blue_power_factor, "blue_power_factor")

    @property
    def imbalance(self) -> float:
        """``blue / red`` level ratio (1 = balanced)."""
        return self.blue_level_dn / self.red_level_dn

    def to_dict(self) -> dict[str, float]:
        return {
            "red_level_dn": self.red_level_dn,
            "blue_level_dn": self.blue_level_dn,
            "blue_power_factor": self.blue_power_factor,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LedBalance:
        try:
            return cls(float(data["red_level_dn"]), float(data["blue_level_dn"]), float(data["blue_power_factor"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(
                f"LedBalance: expected red_level_dn, blue_level_dn, blue_power_factor, got {data!r}"
            ) from exc


def _histogram_level(channel: np.ndarray) -> float:
    """Middle of a channel's 256-level histogram (the level with half the pixels below), interpolated in its bin.

    The median of the histogram rather than its peak: under area lights the white
    reference's histogram is broad, and its peak moves with the noise.
    """
    values = np.clip(np.asarray(channel, dtype=np.float64).ravel(), 0, 255)
    hist, _ = np.histogram(values, bins=256, range=(-0.5, 255.5))  # one bin per level, centred on it
    cdf = np.cumsum(hist) / hist.sum()
    k = int(np.searchsorted(cdf, 0.5))
    below = cdf[k - 1] if k > 0 else 0.0
    frac = (0.5 - below) / max(cdf[k] - below, 1e-12)
    return float(k - 0.5 + frac)


def led_balance(white_frame: np.ndarray) -> LedBalance:
    """LED balance from the histograms of a white reference under both arrays.

    Each level is the middle of the channel's histogram (half of the pixels below).

    Parameters
    ----------
    white_frame : ndarray, (H, W, 3)
        RGB frame (8-bit levels) of a white plate at the reference level, both arrays on.

    Returns
    -------
    LedBalance

    Raises
    ------
    ShapeError
        If the frame is not (H, W, 3).
    CalibrationError
        If a channel is black or saturated (no usable peak).
    """
    arr = np.asarray(white_frame)
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise ShapeError(f"white_frame: expected shape (H, W, 3), got {arr.shape}")
    levels = []
    for c, name in ((0, "red"), (2, "blue")):
        ch = arr[..., c]
        usable = (ch > 0) & (ch < 255)
        if usable.mean() < 0.5:
            raise CalibrationError(
                f"white_frame: expected the {name} channel mostly between 1 and 254 DN, "
                f"got {100 * usable.mean():.0f} % of its pixels there; change the exposure or the power"
            )
        levels.append(_histogram_level(ch))
    red, blue = levels
    return LedBalance(red_level_dn=red, blue_level_dn=blue, blue_power_factor=red / blue)


def auto_balance(
    capture: Callable[[float], np.ndarray],
    *,
    start_blue_power: float = 1.0,
    tolerance_dn: float = 1.0,
    max_iterations: int = 8,
) -> tuple[float, LedBalance]:
    """Set the blue array's power until the white reference's peaks agree.

    Parameters
    ----------
    capture : callable
        ``capture(blue_power) -> frame``: a frame of the white reference with the blue
        array at ``blue_power`` (relative units) and the red one fixed.
    start_blue_power : float
        First power tried.
    tolerance_dn : float
        Largest accepted difference of the two peaks (DN).
    max_iterations : int
        Captures at most.

    Returns
    -------
    (float, LedBalance)
        The blue power found and the balance measured with it.

    Raises
    ------
    CalibrationError
        If the peaks still differ by more than ``tolerance_dn`` after ``max_iterations``.
    """
    power = check_positive(start_blue_power, "start_blue_power")
    tol = check_positive(tolerance_dn, "tolerance_dn")
    bal = led_balance(capture(power))
    for _ in range(max_iterations):
        if abs(bal.red_level_dn - bal.blue_level_dn) <= tol:
            return power, bal
        power *= bal.blue_power_factor
        bal = led_balance(capture(power))
    if abs(bal.red_level_dn - bal.blue_level_dn) <= tol:
        return power, bal
    raise CalibrationError(
        f"auto_balance: expected the red and blue peaks within {tol} DN, got {bal.red_level_dn:.1f} and "
        f"{bal.blue_level_dn:.1f} DN after {max_iterations} captures"
    )


def _normalized_rb(frame: np.ndarray, norm: Normalization) -> tuple[np.ndarray, np.ndarray]:
    arr = np.asarray(frame)
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise ShapeError(f"frame: expected shape (H, W, 3), got {arr.shape}")
    if arr.shape[:2] != norm.shape:
        raise ShapeError(f"frame: expected the normalization's size {norm.shape}, got {arr.shape[:2]}")
    f = arr.astype(np.float32)
    return np.maximum(f[..., 0], _MIN_DN) * norm.red, np.maximum(f[..., 2], _MIN_DN) * norm.blue


def _centre(a: np.ndarray) -> np.ndarray:
    h, w = a.shape
    mh, mw = int(h * _CENTRE_MARGIN), int(w * _CENTRE_MARGIN)
    return a[mh : h - mh, mw : w - mw]


def contrast_of_frame(frame: np.ndarray, normalization: Normalization) -> float:
    """Median of ``q = (b - r) / (b + r)`` over the centre half of a normalized frame.

    Raises
    ------
    ShapeError
        If the frame is not (H, W, 3) of the normalization's size.
    """
    r, b = _normalized_rb(frame, normalization)
    return float(np.median(_centre((b - r) / (b + r))))


def _ratio_of_frame(frame: np.ndarray, normalization: Normalization, valid: np.ndarray | None = None) -> float:
    r, b = _normalized_rb(frame, normalization)
    ratio = _centre(b / r)
    if valid is not None and _centre(valid).any():
        ratio = ratio[_centre(valid)]
    return float(np.median(ratio))


@dataclass(frozen=True)
class SlopeCurve:
    """``dz/du`` as a function of ``q = (b - r) / (b + r)``, the column and the height.

    The arrays are beside the field, not above it, so the ratio a slope gives depends
    on where the pixel is (the light's elevation changes across the field) and on how
    high the surface is (nearer the arrays). The curve is therefore sampled on plates
    tilted by known slopes, in ``n_bins`` bands of columns (fractions of the image
    width, so one curve serves every resolution of a rig with the same field) and at
    several plate heights; in between it is interpolated (monotone cubic in ``q``,
    linear in column and height), beyond the sampled ``q`` it is constant. A plate
    tilted until one array grazes it gives the extreme ``q``; so does a cast shadow of
    that array, whose width times that slope is the height of the edge that casts it.

    ==============  ======  ===========================================================
    field           unit    meaning
    ==============  ======  ===========================================================
    slopes          --      (n_tilts,) plate slopes dz/du, increasing
    heights_mm      mm      (n_heights,) plate heights, increasing
    q               --      (n_bins, n_heights, n_tilts) median q of each plate
    brightness      --      (n_bins, n_heights, n_tilts) median ``(r + b) / 2`` of each
                            plate, in units of the empty surface's level (1 = flat road)
    ==============  ======  ===========================================================

    A slope moves a pixel along the curve ``(q, brightness)``; a red or blue paint mark
    is brighter in its colour than any slope with its ``q`` can make it (the paint test
    of :mod:`lightscan.photometric.depth`).
    """

    slopes: tuple[float, ...]
    heights_mm: tuple[float, ...]
    q: tuple[tuple[tuple[float, ...], ...], ...]
    brightness: tuple[tuple[tuple[float, ...], ...], ...]

    def __post_init__(self) -> None:
        p = np.asarray(self.slopes, dtype=np.float64)
        z = np.asarray(self.heights_mm, dtype=np.float64)
        q = np.asarray(self.q, dtype=np.float64)
        if p.ndim != 1 or p.size < 3 or np.any(np.diff(p) <= 0) or not np.any(p < 0) or not np.any(p > 0):
            raise InputError(f"slopes: expected at least 3 increasing slopes on both sides of 0, got {self.slopes!r}")
        if z.ndim != 1 or z.size < 1 or np.any(np.diff(z) <= 0):
            raise InputError(f"heights_mm: expected increasing heights, got {self.heights_mm!r}")
        if q.ndim != 3 or q.shape[1:] != (z.size, p.size) or q.shape[0] < 1:
            raise ShapeError(f"q: expected shape (n_bins, {z.size}, {p.size}), got {q.shape}")
        if not np.all(np.isfinite(q)) or np.abs(q).max() > 1:
            raise InputError("q: expected finite values in [-1, 1]")
        br = np.asarray(self.brightness, dtype=np.float64)
        if br.shape != q.shape or not np.all(np.isfinite(br)) or np.any(br <= 0):
            raise InputError(f"brightness: expected positive values of shape {q.shape}, got shape {br.shape}")

    @property
    def n_bins(self) -> int:
        return len(self.q)

    def _runs(self, values: np.ndarray | None = None) -> list[list[tuple[np.ndarray, np.ndarray]]]:
        """Per band and height: the monotonic (q, slope) samples around the flat plate.

        With ``values`` (n_bins, n_heights, n_tilts): those instead of the slopes.
        """
        p = np.asarray(self.slopes)
        zero = int(np.argmin(np.abs(p)))
        out = []
        for kb, band in enumerate(np.asarray(self.q)):
            row = []
            for jz, qk in enumerate(band):
                hi = zero
                while hi + 1 < len(p) and qk[hi + 1] > qk[hi] + 2e-3:
                    hi += 1
                lo = zero
                while lo - 1 >= 0 and qk[lo - 1] < qk[lo] - 2e-3:
                    lo -= 1
                v = p if values is None else values[kb, jz]
                row.append((qk[lo : hi + 1], v[lo : hi + 1]))
            out.append(row)
        return out

    def table(self, n: int = 257, *, of: Literal["slope", "brightness"] = "slope") -> np.ndarray:
        """Slope (or brightness) sampled at ``n`` values of ``q`` over [-1, 1]: float32 (n_bins, n_heights, n)."""
        from scipy.interpolate import PchipInterpolator

        check_choice(of, ("slope", "brightness"), "of")
        qs = np.linspace(-1.0, 1.0, n)
        runs = self._runs(None if of == "slope" else np.asarray(self.brightness))
        out = np.empty((self.n_bins, len(self.heights_mm), n), dtype=np.float32)
        for k, row in enumerate(runs):
            for j, (qk, pk) in enumerate(row):
                f = PchipInterpolator(qk, pk, extrapolate=False)
                out[k, j] = np.nan_to_num(f(np.clip(qs, qk[0], qk[-1])), nan=0.0)
        return out

    def limits(self) -> tuple[np.ndarray, np.ndarray]:
        """(n_bins, n_heights) lowest and highest sampled ``q``."""
        runs = self._runs()
        lo = np.array([[qk[0] for qk, _ in row] for row in runs])
        hi = np.array([[qk[-1] for qk, _ in row] for row in runs])
        return lo, hi

    def column_weights(self, width_px: int) -> tuple[np.ndarray, np.ndarray]:
        """Per column: the lower band index (int64) and the weight of the next band (float32)."""
        t = (np.arange(width_px) + 0.5) / width_px * self.n_bins - 0.5
        t = np.clip(t, 0.0, self.n_bins - 1.0)
        k0 = np.minimum(np.floor(t).astype(np.int64), max(self.n_bins - 2, 0))
        return k0, (t - k0).astype(np.float32)

    def __call__(self, q: np.ndarray, u: np.ndarray, z_mm: np.ndarray | float, width_px: int) -> np.ndarray:
        """``dz/du`` at contrasts ``q`` in columns ``u`` at heights ``z_mm`` (broadcast, float64)."""
        tab = self.table().astype(np.float64)
        n = tab.shape[2]
        qq, uu, zz = np.broadcast_arrays(np.asarray(q, np.float64), np.asarray(u), np.asarray(z_mm, np.float64))
        k0, wt = self.column_weights(width_px)
        cols = np.clip(uu.astype(np.int64), 0, width_px - 1)
        kb, wb = k0[cols], wt[cols]
        kb1 = np.minimum(kb + 1, self.n_bins - 1)
        zs = np.asarray(self.heights_mm)
        if zs.size == 1:
            jz, wz = np.zeros(zz.shape, np.int64), np.zeros(zz.shape)
        else:
            tz = np.clip(np.interp(zz, zs, np.arange(zs.size)), 0, zs.size - 1)
            jz = np.minimum(np.floor(tz).astype(np.int64), zs.size - 2)
            wz = tz - jz
        jz1 = np.minimum(jz + 1, zs.size - 1)
        tq = (np.clip(qq, -1, 1) + 1) * 0.5 * (n - 1)
        iq = np.minimum(np.floor(tq).astype(np.int64), n - 2)
        fq = tq - iq

        def at(kk: np.ndarray, jj: np.ndarray) -> np.ndarray:
            return tab[kk, jj, iq] * (1 - fq) + tab[kk, jj, iq + 1] * fq

        lo_u = at(kb, jz) * (1 - wz) + at(kb, jz1) * wz
        hi_u = at(kb1, jz) * (1 - wz) + at(kb1, jz1) * wz
        return lo_u * (1 - wb) + hi_u * wb

    def to_dict(self) -> dict[str, Any]:
        return {
            "slopes": list(self.slopes),
            "heights_mm": list(self.heights_mm),
            "q": np.asarray(self.q).tolist(),
            "brightness": np.asarray(self.brightness).tolist(),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SlopeCurve:
        try:
            q = np.asarray(data["q"], dtype=np.float64)
            br = np.asarray(data["brightness"], dtype=np.float64)
            return cls(
                tuple(float(x) for x in data["slopes"]),
                tuple(float(x) for x in data["heights_mm"]),
                _nested(q),
                _nested(br),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"SlopeCurve: expected slopes, heights_mm and q, got a bad mapping ({exc})") from exc


def _nested(a: np.ndarray) -> tuple[tuple[tuple[float, ...], ...], ...]:
    return tuple(tuple(tuple(float(v) for v in r) for r in b) for b in a)


def band_contrasts(
    frame: np.ndarray, normalization: Normalization, n_bins: int, valid: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Median ``q`` and brightness of a normalized frame in ``n_bins`` bands of columns (centre half of the rows).

    The brightness is ``(r + b) / 2`` in units of the empty surface's level.

    Raises
    ------
    ShapeError
        If the frame is not (H, W, 3) of the normalization's size.
    """
    r, b = _normalized_rb(frame, normalization)
    q = (b - r) / (b + r)
    bright = (r + b) / (2.0 * normalization.level_dn)
    h, w = q.shape
    rows = slice(int(h * _CENTRE_MARGIN), h - int(h * _CENTRE_MARGIN))
    edges = np.linspace(0, w, n_bins + 1).astype(int)
    out = np.empty(n_bins)
    out_b = np.empty(n_bins)
    for k in range(n_bins):
        cols = slice(edges[k], edges[k + 1])
        sel = np.ones(q[rows, cols].shape, bool) if valid is None else valid[rows, cols]
        if not sel.any():
            sel = np.ones_like(sel)
        out[k] = float(np.median(q[rows, cols][sel]))
        out_b[k] = float(np.median(bright[rows, cols][sel]))
    return out, out_b


def fit_slope_curve(
    contrasts: np.ndarray, brightness: np.ndarray, slopes: Sequence[float], heights_mm: Sequence[float]
) -> SlopeCurve:
    """The ratio -> slope curve from the band contrasts of tilted plates.

    Parameters
    ----------
    contrasts : ndarray, (n_heights, n_tilts, n_bins)
        :func:`band_contrasts` of each plate frame (``q``).
    brightness : ndarray, (n_heights, n_tilts, n_bins)
        The brightness from :func:`band_contrasts`.
    slopes : sequence of float
        The plates' ``dz/du`` (mm per mm), positive when the height grows with u.
    heights_mm : sequence of float
        The plates' heights above the reference plane (mm).

    Returns
    -------
    SlopeCurve

    Raises
    ------
    ShapeError
        If the contrasts do not match the slopes and heights.
    CalibrationError
        If a band's ``q`` does not grow with the slope around the flat plate.
    """
    c = np.asarray(contrasts, dtype=np.float64)
    p = np.asarray(slopes, dtype=np.float64)
    z = np.asarray(heights_mm, dtype=np.float64)
    if c.ndim != 3 or c.shape[:2] != (z.size, p.size):
        raise ShapeError(f"contrasts: expected shape ({z.size}, {p.size}, n_bins), got {c.shape}")
    po, zo = np.argsort(p), np.argsort(z)
    q = c[zo][:, po].transpose(2, 0, 1)  # (n_bins, n_heights, n_tilts)
    br = np.asarray(brightness, dtype=np.float64)
    if br.shape != c.shape:
        raise ShapeError(f"brightness: expected shape {c.shape}, got {br.shape}")
    br = br[zo][:, po].transpose(2, 0, 1)
    zero = int(np.argmin(np.abs(p[po])))
    if zero == 0 or zero == p.size - 1:
        raise CalibrationError(f"slopes: expected tilts on both sides of the flat plate, got {sorted(p.tolist())}")
    bad = ~((q[..., zero + 1] > q[..., zero]) & (q[..., zero - 1] < q[..., zero]))
    if bad.any():
        k, j = np.argwhere(bad)[0]
        raise CalibrationError(
            f"contrasts: expected q to grow with the slope around the flat plate, got {np.round(q[k, j], 4)} "
            f"in column band {k} at {z[zo][j]} mm"
        )
    return SlopeCurve(
        tuple(float(x) for x in p[po]),
        tuple(float(x) for x in z[zo]),
        _nested(np.clip(q, -1.0, 1.0)),
        _nested(np.maximum(br, 1e-6)),
    )


def fit_slope_gain(
    frames: Sequence[np.ndarray],
    slopes: Sequence[float],
    normalization: Normalization,
    *,
    valid: Sequence[np.ndarray] | None = None,
    max_slope: float = 0.5,
) -> float:
    """The published algorithm's linear factor: ``dz/du = gain * (blue/red - 1)``.

    Least squares through the origin over the tilted-plate frames with
    ``|slope| <= max_slope`` (the published algorithm's linear range).

    Raises
    ------
    InputError
        If the lengths differ or no tilt is given.
    CalibrationError
        If the fitted factor is not positive (the blue array is not on the side given).
    """
    if len(frames) != len(slopes) or len(frames) == 0:
        raise InputError(f"slopes: expected one per frame ({len(frames)}) and at least one, got {len(slopes)}")
    use = [i for i, s in enumerate(slopes) if abs(s) <= max_slope]
    x = np.array([_ratio_of_frame(frames[i], normalization, None if valid is None else valid[i]) - 1.0 for i in use])
    p = np.asarray([slopes[i] for i in use], dtype=np.float64)
    gain = float((x * p).sum() / max((x * x).sum(), 1e-12))
    if gain <= 0:
        raise CalibrationError(f"frames: expected blue/red to grow with the slope, got a gain of {gain:.4g}")
    return gain


Side = Literal["left", "right"]


@dataclass(frozen=True)
class LedCalibration:
    """Everything a measurement on one LED rig needs.

    ======================  =======  ====================================================
    field                   unit     meaning
    ======================  =======  ====================================================
    pixel_mm                mm/px    pixel footprint on the reference plane
    blue_side               --       side of the blue array in the image
    curve                   --       ratio -> slope curve (:class:`SlopeCurve`)
    rowwise_gain             1/ratio  linear factor of the published algorithm
    paint_log_tolerance     --       largest brightness excess a slope shows (ln)
    saturation_dn           DN       clipped level of the specular test
    balance                 --       LED balance of the white reference, or None
    normalization           --       per-pixel factors from the empty surface, smoothed
                                     (the light's distribution without the road's texture)
    rowwise_normalization    --       the published unsmoothed matrices (eq. 3.1-3.2)
    ======================  =======  ====================================================
    """

    pixel_mm: float
    blue_side: Side
    curve: SlopeCurve
    rowwise_gain: float
    normalization: Normalization
    rowwise_normalization: Normalization
    paint_log_tolerance: float = 0.25
    saturation_dn: float = 250.0
    balance: LedBalance | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        check_positive(self.pixel_mm, "pixel_mm")
        check_choice(self.blue_side, ("left", "right"), "blue_side")
        check_positive(self.rowwise_gain, "rowwise_gain")
        check_positive(self.paint_log_tolerance, "paint_log_tolerance")
        check_positive(self.saturation_dn, "saturation_dn")

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)`` of the frames this calibration fits."""
        return self.normalization.shape

    def to_dict(self) -> dict[str, Any]:
        """The scalars and the curve (the maps go into ``normalization.npz``)."""
        return {
            "version": CALIBRATION_VERSION,
            "height": self.shape[0],
            "width": self.shape[1],
            "pixel_mm": self.pixel_mm,
            "blue_side": self.blue_side,
            "curve": self.curve.to_dict(),
            "rowwise_gain": self.rowwise_gain,
            "paint_log_tolerance": self.paint_log_tolerance,
            "saturation_dn": self.saturation_dn,
            "balance": None if self.balance is None else self.balance.to_dict(),
            "meta": {k: v for k, v in self.meta.items() if not str(k).startswith("_")},
        }

    @classmethod
    def from_dict(
        cls, data: dict[str, Any], normalization: Normalization, rowwise_normalization: Normalization
    ) -> LedCalibration:
        if not isinstance(data, dict):
            raise FileFormatError(f"calibration: expected a JSON object, got {type(data).__name__}")
        if data.get("version") != CALIBRATION_VERSION:
            raise FileFormatError(f"version: expected {CALIBRATION_VERSION}, got {data.get('version')!r}")
        try:
            return cls(
                pixel_mm=float(data["pixel_mm"]),
                blue_side=data["blue_side"],
                curve=SlopeCurve.from_dict(data["curve"]),
                rowwise_gain=float(data["rowwise_gain"]),
                normalization=normalization,
                rowwise_normalization=rowwise_normalization,
                paint_log_tolerance=float(data["paint_log_tolerance"]),
                saturation_dn=float(data["saturation_dn"]),
                balance=None if data.get("balance") is None else LedBalance.from_dict(data["balance"]),
                meta=dict(data.get("meta", {})),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise FileFormatError(f"calibration: missing or bad field ({exc})") from exc

    @classmethod
    def from_frames(
        cls,
        empty_frame: np.ndarray,
        curve: SlopeCurve,
        plate_frames: Sequence[np.ndarray],
        plate_slopes: Sequence[float],
        *,
        pixel_mm: float,
        blue_side: Side,
        white_frame: np.ndarray | None = None,
        plate_valid: Sequence[np.ndarray] | None = None,
        paint_margin: float = 2.0,
        paint_log_tolerance: float | None = None,
        saturation_dn: float = 250.0,
        meta: dict[str, Any] | None = None,
    ) -> LedCalibration:
        """Calibrate from the empty surface, a slope curve, plates at the reference height and a white reference.

        ``plate_frames`` (at the frame size of ``empty_frame``) give the published
        algorithm's linear factor and, unless ``paint_log_tolerance`` is given, the paint
        tolerance: ``paint_margin`` times the largest green-share change (ln, 99.9th
        percentile) a plate shows, at least 0.05 (see :func:`paint_tolerance`).

        Raises
        ------
        ShapeError, InputError, CalibrationError
            As for :func:`fit_slope_gain` and :func:`led_balance`.
        """
        norm = normalization_from_frame(empty_frame, smooth_px=NORMALIZATION_SMOOTH_MM / pixel_mm)
        # The published pass from the blue side counts slopes rising away from the blue array.
        away_from_blue = 1.0 if blue_side == "left" else -1.0
        gain = fit_slope_gain(plate_frames, [away_from_blue * s for s in plate_slopes], norm, valid=plate_valid)
        if paint_log_tolerance is None:
            tol = paint_tolerance(plate_frames, norm, curve, plate_valid, margin=paint_margin)
        else:
            tol = check_positive(paint_log_tolerance, "paint_log_tolerance")
        return cls(
            pixel_mm=pixel_mm,
            blue_side=blue_side,
            curve=curve,
            rowwise_gain=gain,
            normalization=norm,
            rowwise_normalization=normalization_from_frame(empty_frame),
            paint_log_tolerance=tol,
            saturation_dn=saturation_dn,
            balance=None if white_frame is None else led_balance(white_frame),
            meta=dict(meta or {}),
        )


def brightness_excess(frame: np.ndarray, normalization: Normalization, curve: SlopeCurve) -> np.ndarray:
    """``ln(brightness / expected)`` per pixel (float32 (H, W)) at the reference height.

    ``expected`` is the brightness the curve's plates show at the pixel's ``q``: a
    slope stays near 0, a red or blue paint mark is well above it.

    Raises
    ------
    ShapeError
        If the frame is not (H, W, 3) of the normalization's size.
    """
    r, b = _normalized_rb(frame, normalization)
    q = (b - r) / (b + r)
    bright = (r + b) / (2.0 * normalization.level_dn)
    _, w = q.shape
    tab = curve.table(257, of="brightness")
    ref = int(np.argmin(np.abs(np.asarray(curve.heights_mm))))
    k0, wt = curve.column_weights(w)
    k1 = np.minimum(k0 + 1, curve.n_bins - 1)
    tq = (np.clip(q, -1, 1) + 1) * 128.0
    iq = np.minimum(tq.astype(np.int64), 255)
    fq = tq - iq
    t0 = tab[:, ref]
    e0 = t0[k0[None, :], iq] * (1 - fq) + t0[k0[None, :], iq + 1] * fq
    e1 = t0[k1[None, :], iq] * (1 - fq) + t0[k1[None, :], iq + 1] * fq
    expected = e0 * (1 - wt[None, :]) + e1 * wt[None, :]
    return np.log(np.maximum(bright, 1e-6) / np.maximum(expected, 1e-6)).astype(np.float32)


def paint_tolerance(
    plate_frames: Sequence[np.ndarray],
    normalization: Normalization,
    curve: SlopeCurve,
    plate_valid: Sequence[np.ndarray] | None = None,
    *,
    margin: float = 2.0,
) -> float:
    """``margin`` times the largest brightness excess (99.9th percentile) of tilted plates, >= 0.1.

    The frames are filtered with the measurement's 5x5 Gaussian first.

    Raises
    ------
    ShapeError
        If a frame does not match the normalization.
    """
    import cv2

    changes = []
    for i, f in enumerate(plate_frames):
        blurred = cv2.GaussianBlur(np.asarray(f), (_KERNEL_PX, _KERNEL_PX), 0)
        excess = brightness_excess(blurred, normalization, curve)
        if plate_valid is not None:
            excess = excess[plate_valid[i]]
        changes.append(float(np.percentile(excess, 99.9)))
    return max(0.1, check_positive(margin, "margin") * max(changes))


PathLike = str | os.PathLike[str]


def save_calibration(folder: PathLike, calibration: LedCalibration, *, overwrite: bool = False) -> Path:
    """Write ``calibration.json`` and ``normalization.npz`` into a new folder.

    The folder is built under a temporary name beside ``folder`` and put in place whole
    (replacing the previous one in one step with ``overwrite``): an interrupted save leaves
    no folder, or the previous one.

    Raises
    ------
    OutputExistsError
        If the folder exists and is not empty and ``overwrite`` is False.
    """
    with staged_dir(folder, overwrite=overwrite) as out:
        atomic_write_text(out / "calibration.json", json.dumps(calibration.to_dict(), indent=2), overwrite=True)
        with atomic_path(out / "normalization.npz", overwrite=True) as tmp:
            np.savez_compressed(
                tmp,
                red=calibration.normalization.red,
                blue=calibration.normalization.blue,
                level_dn=np.float64(calibration.normalization.level_dn),
                rowwise_red=calibration.rowwise_normalization.red,
                rowwise_blue=calibration.rowwise_normalization.blue,
                rowwise_level_dn=np.float64(calibration.rowwise_normalization.level_dn),
            )
    return Path(folder)


def load_calibration(folder: PathLike) -> LedCalibration:
    """Read a folder written by :func:`save_calibration`.

    Raises
    ------
    MissingFileError
        If a file is missing.
    FileFormatError
        If a file cannot be read or has the wrong version.
    """
    base = Path(folder)
    jpath, npath = base / "calibration.json", base / "normalization.npz"
    for p in (jpath, npath):
        if not p.is_file():
            raise MissingFileError(f"folder: expected {p.name} in {str(base)!r}, it does not exist")
    try:
        data = json.loads(jpath.read_text())
        with np.load(npath) as z:
            norm = Normalization(red=z["red"], blue=z["blue"], level_dn=float(z["level_dn"]))
            rowwise = Normalization(red=z["rowwise_red"], blue=z["rowwise_blue"], level_dn=float(z["rowwise_level_dn"]))
    except (OSError, ValueError, KeyError) as exc:
        raise FileFormatError(f"folder: cannot read the calibration in {str(base)!r}: {exc}") from exc
    return LedCalibration.from_dict(data, norm, rowwise)
