"""The improved two-colour depth: calibrated slopes, masks, anchored least squares, compiled.

Differences from the published algorithm (:mod:`lightscan.photometric.rowwise`):

===========================  ===============================================================
published                    here
===========================  ===============================================================
slope = ratio - row mean,    slope = the calibrated curve of ``q = (b - r) / (b + r)``
linear                       (:class:`~lightscan.photometric.calibrate.SlopeCurve`), exact
                             for the rig's geometry, cross-talk and ambient light
flat level estimated per     the reference level is where the surface is known to be: the
row from the ratio values    border columns of every row (anchors), not a statistic of the
                             row that a large object drags away
slopes under ``tau1``        every slope counts (no dead band: small slopes add up)
dropped
sum from the first slope,    least squares ``z' = p`` with the anchors at 0 (offset and
two directions averaged      drift removed, :func:`lightscan.photometric.integrate.integrate_rows`)
paint and glare integrated   masked: paint is brighter than any slope of its ratio can be
as slopes                    (brightness test against the calibration plates; marks grow
                             from their strong pixels into the weaker ones connected to
                             them), glare is clipped
                             (:func:`lightscan.photometric.masks.specular_mask`); their slope
                             is taken as 0, the height carried across
===========================  ===============================================================

The slope of a pixel comes from a per-column table over ``q`` of the curve's slope at
the reference height and its change per mm of height (a line in height fitted to the
calibration's height layers), read at the height reached along the row.

:func:`measure_height` runs it after OpenCV's 5x5 Gaussian as two compiled passes (per
row: ``q`` and the table look-ups without any dependence from pixel to pixel, then the
walk giving the slope steps and the paint codes; then, after OpenCV has made the paint
marks, the shadow runs and the anchored sum); :func:`measure_height_numpy` is the NumPy
reference it is tested against (same masks, heights within float32 rounding).
"""

from __future__ import annotations

import itertools
import threading
from dataclasses import dataclass
from typing import NamedTuple

import cv2
import numpy as np
from numba import njit

from lightscan._core.errors import InputError, ShapeError
from lightscan.photometric.calibrate import LedCalibration
from lightscan.photometric.integrate import anchor_line, integrate_rows_numpy
from lightscan.photometric.masks import specular_mask

__all__ = ["DEFAULT_BORDER_PX", "HeightResult", "measure_height", "measure_height_numpy"]

#: Width (px) of the reference-level anchors at each end of a row.
DEFAULT_BORDER_PX = 8
#: Gaussian filter on the frame (px), as the published 5x5.
KERNEL_PX = 5
#: Samples of the slope look-up table over q in [-1, 1].
LUT_SIZE = 33
#: A pixel whose q is beyond this fraction of its band's calibrated extreme is in a cast
#: shadow of one array (the other array alone lights it).
SHADOW_FRACTION = 0.97
#: Fraction of the paint tolerance (ln) above which a pixel joins a paint mark it touches.
PAINT_WEAK_FRACTION = 0.5
#: Smallest paint mark (mm^2): fewer closed seeds together are the road's texture.
PAINT_MIN_AREA_MM2 = 100.0
#: Growth (px) of the paint pixels: the 5x5 filter blends a mark's edge over 2 px.
PAINT_GROW_PX = 5
#: Closing (px) of the paint hits: fills pixels inside a mark that the test missed.
PAINT_CLOSE_PX = 11
#: Stretch (px) of a row over which the height the slope model uses is held.
Z_STRIDE_PX = 8
#: Dilation (px) of the saturated pixels.
SPECULAR_GROW_PX = 3
_MIN_DN = 1.0


@dataclass(frozen=True)
class HeightResult:
    """A measured height map.

    ==============  ======  ===============================================
    field           unit    meaning
    ==============  ======  ===============================================
    height_mm       mm      height above the reference level, float32
    paint           bool    pixels masked as paint (slope taken as 0)
    specular        bool    pixels masked as glare (slope taken as 0)
    ==============  ======  ===============================================
    """

    height_mm: np.ndarray
    paint: np.ndarray
    specular: np.ndarray

    def __post_init__(self) -> None:
        shape = np.asarray(self.height_mm).shape
        for name in ("paint", "specular"):
            if np.asarray(getattr(self, name)).shape != shape:
                raise ShapeError(
                    f"HeightResult.{name}: expected shape {shape}, got {np.asarray(getattr(self, name)).shape}"
                )

    @property
    def valid(self) -> np.ndarray:
        """Pixels whose height comes from their own slope (not masked)."""
        return ~(self.paint | self.specular)


def _check(frame: np.ndarray, calibration: LedCalibration) -> np.ndarray:
    arr = np.asarray(frame)
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise ShapeError(f"frame: expected an RGB frame of shape (H, W, 3), got {arr.shape}")
    if arr.shape[:2] != calibration.shape:
        raise ShapeError(f"frame: expected the calibration's size {calibration.shape}, got {arr.shape[:2]}")
    if arr.dtype != np.uint8:
        raise InputError(f"frame: expected 8-bit levels (uint8), got dtype {arr.dtype}")
    return arr


def _border(border_px: int, width: int) -> int:
    if isinstance(border_px, bool) or not isinstance(border_px, (int, np.integer)) or not 1 <= border_px <= width // 2:
        raise InputError(f"border_px: expected an integer in [1, {width // 2}], got {border_px!r}")
    return int(border_px)


class _Tables(NamedTuple):
    """What the kernel reads, built once per calibration (see :func:`_tables`)."""

    norm_red: np.ndarray  # (H, W) float32
    norm_blue: np.ndarray  # (H, W) float32
    coef: np.ndarray  # (W, n_q, 4) float32: per column and q, slope at 0, its change per mm, the same of brightness
    q_lo: np.ndarray  # (W,) float32: q at or below is the blue array's shadow
    q_hi: np.ndarray  # (W,) float32: q at or above is the red array's shadow
    inv_paint_factor: float  # brightness * this above the expected one is paint (a seed)
    inv_weak_factor: float  # brightness * this above the expected one may be paint (grown from seeds)
    inv_level: float  # 1 / (2 * the empty surface's level)
    z_lo_mm: float  # the heights the curve was sampled over (the linear model is held beyond)
    z_hi_mm: float
    pixel_mm: float
    blue_left: bool


@njit(cache=True, error_model="numpy", fastmath=True, inline="always")
def _row_ratio(
    red: np.ndarray,
    blue: np.ndarray,
    norm_red: np.ndarray,
    norm_blue: np.ndarray,
    t: _Tables,
    q: np.ndarray,
    bright: np.ndarray,
    kind: np.ndarray,
) -> None:
    """One row's ``q``, brightness (units of the empty surface's level) and shadow class."""
    one = np.float32(1.0)
    level = np.float32(t.inv_level)
    q_lo = t.q_lo
    q_hi = t.q_hi
    for j in range(q.shape[0]):
        r = max(np.float32(red[j]), one) * norm_red[j]
        b = max(np.float32(blue[j]), one) * norm_blue[j]
        q[j] = (b - r) / (b + r)
        bright[j] = (r + b) * level
    for j in range(q.shape[0]):
        kind[j] = np.int8(q[j] >= q_hi[j]) - np.int8(q[j] <= q_lo[j])


@njit(cache=True, error_model="numpy", fastmath=True, inline="always")
def _row_lookup(q: np.ndarray, coef: np.ndarray, iq: np.ndarray, fq: np.ndarray, out: np.ndarray) -> None:
    """One row's four model values (slope, its change per mm, brightness, its change per mm), linear in ``q``."""
    n_q = coef.shape[1]
    half = np.float32(0.5 * (n_q - 1))
    one = np.float32(1.0)
    top = np.int32(n_q - 2)
    for j in range(q.shape[0]):
        f = (q[j] + one) * half
        k = min(np.int32(f), top)
        iq[j] = k
        fq[j] = f - np.float32(k)
    for j in range(q.shape[0]):
        k = iq[j]
        f = fq[j]
        for c in range(4):
            out[j, c] = coef[j, k, c] + f * (coef[j, k + 1, c] - coef[j, k, c])


@njit(cache=True, error_model="numpy", fastmath=True, inline="always")
def _row_walk(
    model: np.ndarray, bright: np.ndarray, specular: np.ndarray, t: _Tables, codes: np.ndarray, steps: np.ndarray
) -> None:
    """The walk along one row: slope steps (mm) at the height reached, paint codes."""
    w = bright.shape[0]
    zero = np.float32(0.0)
    strong = np.float32(t.inv_paint_factor)
    weak = np.float32(t.inv_weak_factor)
    px = np.float32(t.pixel_mm)
    z_lo = np.float32(t.z_lo_mm)
    z_hi = np.float32(t.z_hi_mm)
    z = zero
    full = w - w % Z_STRIDE_PX
    for j0 in range(0, full, Z_STRIDE_PX):
        zl = min(max(z, z_lo), z_hi)
        acc = zero
        for k in range(Z_STRIDE_PX):
            j = j0 + k
            expected = model[j, 2] + max(zl * model[j, 3], zero)
            code = np.uint8(bright[j] * strong > expected) + np.uint8(bright[j] * weak > expected)
            codes[j] = code
            step = (model[j, 0] + zl * model[j, 1]) * px
            steps[j] = step
            acc += step if (code == 0) & (specular[j] == 0) else zero
        z += acc
    zl = min(max(z, z_lo), z_hi)
    for j in range(full, w):
        expected = model[j, 2] + max(zl * model[j, 3], zero)
        codes[j] = np.uint8(bright[j] * strong > expected) + np.uint8(bright[j] * weak > expected)
        steps[j] = (model[j, 0] + zl * model[j, 1]) * px


@njit(cache=True, error_model="numpy")
def _walk_kernel(
    red: np.ndarray,
    blue: np.ndarray,
    specular: np.ndarray,
    t: _Tables,
    codes: np.ndarray,
    steps: np.ndarray,
    kind: np.ndarray,
) -> None:
    """Walk every row once: the slope steps (mm), the paint code, the shadow class.

    ``red`` and ``blue`` are the filtered frame's red and blue channels. Per row, first passes without any dependence from pixel to pixel: ``q``, its
    brightness and shadow class, then from the per-column tables the slope and the
    plates' brightness at the reference height and their change per mm of height.
    Then the walk: the slope at the height reached (held over :data:`Z_STRIDE_PX`
    pixels, so that no look-up waits for the one before it) and the paint test. A
    pixel is a paint seed (code 2) when it is brighter than the plates of its ``q`` by
    the calibrated factor both at the height reached and at the reference height (a
    raised slope nearer the arrays is not paint, and neither is the road after a walk
    gone astray); code 1 when it is brighter by the smaller factor, a candidate that
    joins the paint where it touches a seed. Paint candidates and glare do not move the
    height the walk uses. ``steps`` holds every pixel's step; ``kind`` is -1 where
    ``q`` is at the red-only extreme (the blue array's shadow), +1 at the blue-only
    one, else 0.
    """
    h, w = specular.shape
    q = np.empty(w, dtype=np.float32)
    bright = np.empty(w, dtype=np.float32)
    iq = np.empty(w, dtype=np.int32)
    fq = np.empty(w, dtype=np.float32)
    model = np.empty((w, 4), dtype=np.float32)
    for i in range(h):
        _row_ratio(red[i], blue[i], t.norm_red[i], t.norm_blue[i], t, q, bright, kind[i])
        _row_lookup(q, t.coef, iq, fq, model)
        _row_walk(model, bright, specular[i], t, codes[i], steps[i])


@njit(cache=True, error_model="numpy", inline="always")
def _place_run(steps: np.ndarray, start: int, end: int, at_start: bool, total: float) -> None:
    """Put a shadow run's height change at the edge that casts it (the run's end toward its array)."""
    if at_start:
        steps[max(start - 1, 0)] += total
    else:
        steps[end] += total


@njit(cache=True, error_model="numpy", fastmath=True, inline="always")
def _row_has_shadow(kinds: np.ndarray, masked: np.ndarray) -> bool:
    """Whether an unmasked pixel of the row is in a cast shadow."""
    seen = np.uint8(0)
    kv = kinds.view(np.uint8)
    for j in range(kv.shape[0]):
        seen |= kv[j] & (masked[j] - np.uint8(1))  # masked pixels (1) count as 0
    return seen != 0


@njit(cache=True, error_model="numpy", inline="always")
def _row_steps(kinds: np.ndarray, masked: np.ndarray, raw: np.ndarray, steps: np.ndarray, kept: np.ndarray) -> None:
    """One row's steps and shadow classes with the final masks (masked: 0)."""
    for j in range(steps.shape[0]):
        free = masked[j] == 0
        steps[j] = raw[j] if free else 0.0
        kept[j] = kinds[j] if free else 0


@njit(cache=True, error_model="numpy")
def _row_runs(kept: np.ndarray, blue_left: bool, steps: np.ndarray) -> None:
    """Move the height change of each shadow run of a row to the edge that casts it (its end toward its array)."""
    w = steps.shape[0]
    run_start = 0
    run_kind = 0  # -1: q at the red-only extreme (the blue array's shadow), +1: the blue-only one
    run_sum = np.float32(0.0)
    for j in range(w + 1):
        kind = kept[j] if j < w else 0
        if kind != run_kind:
            if run_kind != 0:
                if (run_kind < 0) == blue_left:
                    steps[max(run_start - 1, 0)] += run_sum
                else:
                    steps[j - 1] += run_sum
            run_kind = kind
            run_start = j
            run_sum = np.float32(0.0)
        if kind != 0:
            run_sum += steps[j]
            steps[j] = 0.0


@njit(cache=True, error_model="numpy", fastmath=True, inline="always")
def _anchored_cumsum(steps: np.ndarray, masked: np.ndarray, border_px: int, sum_all: bool, out: np.ndarray) -> None:
    """``out[j] = sum_{k<j} steps[k]``, minus the line that best zeroes the unmasked border pixels.

    The sum is over the unmasked steps, or over all of them with ``sum_all``. It runs as four independent chains over the four quarters of the row, joined after.
    """
    w = steps.shape[0]
    seg = w // 4
    zero = np.float32(0.0)
    keep = np.uint8(1) if sum_all else np.uint8(0)
    a0 = zero
    a1 = zero
    a2 = zero
    a3 = zero
    for j in range(seg):
        out[j] = a0
        a0 += steps[j] if masked[j] <= keep else zero
        out[seg + j] = a1
        a1 += steps[seg + j] if masked[seg + j] <= keep else zero
        out[2 * seg + j] = a2
        a2 += steps[2 * seg + j] if masked[2 * seg + j] <= keep else zero
        out[3 * seg + j] = a3
        a3 += steps[3 * seg + j] if masked[3 * seg + j] <= keep else zero
    for j in range(4 * seg, w):
        out[j] = a3
        a3 += steps[j] if masked[j] <= keep else zero
    for j in range(seg, 2 * seg):
        out[j] += a0
    a1 += a0
    for j in range(2 * seg, 3 * seg):
        out[j] += a1
    a2 += a1
    for j in range(3 * seg, w):
        out[j] += a2
    n = 0.0
    sx = 0.0
    sz = 0.0
    sxx = 0.0
    sxz = 0.0
    for side in range(2):
        for j in range(w - border_px if side else 0, w if side else border_px):
            if masked[j] == 0:
                x = float(j)
                v = float(out[j])
                n += 1.0
                sx += x
                sz += v
                sxx += x * x
                sxz += x * v
    a, c = anchor_line(n, sx, sz, sxx, sxz, w)
    fa = np.float32(a)
    fc = np.float32(c)
    for j in range(w):
        out[j] = out[j] - (fa + fc * np.float32(j))


@njit(cache=True, error_model="numpy")
def _height_kernel(
    kinds: np.ndarray, masked: np.ndarray, raw: np.ndarray, t: _Tables, border_px: int, height: np.ndarray
) -> None:
    h, w = kinds.shape
    steps = np.empty(w, dtype=np.float32)
    kept = np.empty(w, dtype=np.int8)
    for i in range(h):
        if _row_has_shadow(kinds[i], masked[i]):
            _row_steps(kinds[i], masked[i], raw[i], steps, kept)
            _row_runs(kept, t.blue_left, steps)
            _anchored_cumsum(steps, masked[i], border_px, True, height[i])
        else:
            _anchored_cumsum(raw[i], masked[i], border_px, False, height[i])


def _linear_in_height(heights_mm: np.ndarray, table: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares ``value = a + c * z`` over the table's height layers: (a, c), each (n_bins, n_q).

    Over the curve's heights the slope at a given ``q`` changes almost linearly with the
    height (the arrays' elevation changes slowly): a line in ``z`` per band and ``q``
    departs from the sampled layers by a few thousandths of a slope.
    """
    z = np.asarray(heights_mm, dtype=np.float64)
    v = np.asarray(table, dtype=np.float64)  # (n_bins, n_heights, n_q)
    if z.size == 1:
        return v[:, 0], np.zeros_like(v[:, 0])
    zc = z - z.mean()
    c = np.einsum("h,bhq->bq", zc, v) / float(zc @ zc)
    a = v.mean(axis=1) - c * z.mean()
    return a, c


def _per_column(table: np.ndarray, k0: np.ndarray, wt: np.ndarray) -> np.ndarray:
    """Blend a per-band table (n_bins, ...) into one per column (W, ...)."""
    k1 = np.minimum(k0 + 1, table.shape[0] - 1)
    shape = (-1,) + (1,) * (table.ndim - 1)
    w = wt.reshape(shape)
    return np.ascontiguousarray(table[k0] * (1 - w) + table[k1] * w, dtype=np.float32)


def _tables(calibration: LedCalibration) -> _Tables:
    """The kernel's look-up tables for a calibration, built once and cached in its ``meta``."""
    cached = calibration.meta.get("_tables")
    if isinstance(cached, _Tables):
        return cached
    curve = calibration.curve
    w = calibration.shape[1]
    k0, wt = curve.column_weights(w)
    heights = np.asarray(curve.heights_mm)
    s0, s1 = _linear_in_height(heights, curve.table(LUT_SIZE))
    b0, b1 = _linear_in_height(heights, curve.table(LUT_SIZE, of="brightness"))
    coef = _per_column(np.stack([s0, s1, b0, b1], axis=-1), k0, wt)  # (W, n_q, 4)
    ref = int(np.argmin(np.abs(heights)))
    lo, hi = curve.limits()
    q_lo = _per_column(lo[:, ref], k0, wt) * SHADOW_FRACTION
    q_hi = _per_column(hi[:, ref], k0, wt) * SHADOW_FRACTION
    tol = float(calibration.paint_log_tolerance)
    tables = _Tables(
        norm_red=np.ascontiguousarray(calibration.normalization.red, dtype=np.float32),
        norm_blue=np.ascontiguousarray(calibration.normalization.blue, dtype=np.float32),
        coef=coef,
        q_lo=q_lo.astype(np.float32),
        q_hi=q_hi.astype(np.float32),
        inv_paint_factor=float(np.exp(-tol)),
        inv_weak_factor=float(np.exp(-PAINT_WEAK_FRACTION * tol)),
        inv_level=1.0 / (2.0 * float(calibration.normalization.level_dn)),
        z_lo_mm=float(heights[0]),
        z_hi_mm=float(heights[-1]),
        pixel_mm=float(calibration.pixel_mm),
        blue_left=calibration.blue_side == "left",
    )
    calibration.meta["_tables"] = tables
    return tables


def _grow_paint(codes: np.ndarray, pixel_mm: float) -> np.ndarray:
    """The paint mask from the walk's codes (uint8 (H, W), 1 = paint).

    The seeds (code 2) are closed over gaps, and those closed groups that cover at
    least :data:`PAINT_MIN_AREA_MM2` are marks (the road's texture makes a few scattered
    seeds, never a mark). The candidates (code >= 1) connected to a mark join it
    (hysteresis: a mark's end where the arrays make its colour look less out of place
    than in its middle); the result is closed again and grown over the filter's blend.
    """
    _, seeds = cv2.threshold(codes, 1, 1, cv2.THRESH_BINARY)
    min_px = PAINT_MIN_AREA_MM2 / pixel_mm**2
    if cv2.countNonZero(seeds) < min_px:  # no mark: the common frame
        return np.zeros_like(seeds)
    close = np.ones((PAINT_CLOSE_PX, PAINT_CLOSE_PX), np.uint8)
    closed = cv2.morphologyEx(seeds, cv2.MORPH_CLOSE, close)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(closed, connectivity=8, ltype=cv2.CV_32S)
    big = stats[:, cv2.CC_STAT_AREA] >= min_px
    big[0] = False
    if not big.any():
        return np.zeros_like(seeds)
    marks = big.astype(np.uint8)[labels]
    _, cand = cv2.threshold(codes, 0, 1, cv2.THRESH_BINARY)
    cand = cv2.bitwise_or(marks, cand)
    n, labels = cv2.connectedComponents(cand, connectivity=8, ltype=cv2.CV_32S)
    keep = np.zeros(n, np.uint8)
    keep[labels[marks.view(bool)]] = 1
    keep[0] = 0
    grow = np.ones((2 * PAINT_GROW_PX + 1, 2 * PAINT_GROW_PX + 1), np.uint8)
    return cv2.dilate(cv2.morphologyEx(keep[labels], cv2.MORPH_CLOSE, close), grow)


def _specular(frame: np.ndarray, saturation_dn: float, grow_px: int) -> np.ndarray:
    """Clipped pixels grown by ``grow_px`` (uint8 (H, W) view), with OpenCV on the interleaved frame."""
    h, w = frame.shape[:2]
    flat = np.ascontiguousarray(frame).reshape(h, w * 3)
    level = int(np.ceil(saturation_dn)) - 1
    if cv2.minMaxLoc(flat)[1] <= level:  # nothing clipped: the common frame
        return np.zeros((h, w), np.uint8)
    _, clipped = cv2.threshold(flat, level, 1, cv2.THRESH_BINARY)
    size = 2 * grow_px + 1
    grown = cv2.dilate(clipped, np.ones((size, 3 * size), np.uint8))
    return grown[:, 1::3]


_SCRATCH = threading.local()


def _scratch(shape: tuple[int, int]) -> tuple[np.ndarray, ...]:
    """This thread's working arrays for frames of ``shape``.

    Red and blue channel, the same filtered, codes, steps, shadow classes.

    Kept from one frame to the next (fresh arrays of a video frame's size cost page faults
    every frame); nothing returned to the caller refers to them.
    """
    bufs = getattr(_SCRATCH, "bufs", None)
    if bufs is None or bufs[0].shape != shape:
        h, w = shape
        bufs = (
            np.empty((h, w), np.uint8),
            np.empty((h, w), np.uint8),
            np.empty((h, w), np.uint8),
            np.empty((h, w), np.uint8),
            np.empty((h, w), np.uint8),
            np.empty((h, w), np.float32),
            np.empty((h, w), np.int8),
        )
        _SCRATCH.bufs = bufs
    return bufs


def measure_height(
    frame: np.ndarray, calibration: LedCalibration, *, border_px: int = DEFAULT_BORDER_PX
) -> HeightResult:
    """Height map of one frame (the fast path: OpenCV filters and compiled row passes).

    Parameters
    ----------
    frame : ndarray, uint8 (H, W, 3)
        RGB frame (R, G, B) with both arrays on, the calibration's size.
    calibration : LedCalibration
        From :meth:`LedCalibration.from_frames` or :func:`load_calibration`.
    border_px : int
        Width (px) of the reference-level anchors at both ends of every row: the
        frame must show the reference surface there (the road beside an object).

    Returns
    -------
    HeightResult

    Raises
    ------
    ShapeError
        If the frame is not (H, W, 3) of the calibration's size.
    InputError
        If the frame is not uint8 or ``border_px`` is out of range.

    Examples
    --------
    >>> from lightscan.photometric.virtual import virtual_calibration, virtual_frame
    >>> from lightscan.sim.led_rig import LedRig
    >>> rig = LedRig.preset("800x600")
    >>> cal = virtual_calibration(rig)
    >>> res = measure_height(virtual_frame(rig, "flat"), cal)
    >>> bool(abs(float(res.height_mm.mean())) < 1.0)
    True
    """
    arr = _check(frame, calibration)
    bpx = _border(border_px, arr.shape[1])
    red, blue, red_f, blue_f, codes, raw, kinds = _scratch(arr.shape[:2])
    # one channel at a time: OpenCV filters single channels several times faster than interleaved ones
    cv2.extractChannel(arr, 0, dst=red)
    cv2.extractChannel(arr, 2, dst=blue)
    cv2.GaussianBlur(red, (KERNEL_PX, KERNEL_PX), 0, dst=red_f)
    cv2.GaussianBlur(blue, (KERNEL_PX, KERNEL_PX), 0, dst=blue_f)
    spec_u8 = _specular(arr, calibration.saturation_dn, SPECULAR_GROW_PX)
    t = _tables(calibration)
    spec_c = np.ascontiguousarray(spec_u8)
    _walk_kernel(red_f, blue_f, spec_c, t, codes, raw, kinds)
    paint_u8 = _grow_paint(codes, calibration.pixel_mm)
    masked = cv2.bitwise_or(paint_u8, spec_c)
    height = np.empty(arr.shape[:2], dtype=np.float32)
    _height_kernel(kinds, masked, raw, t, bpx, height)
    return HeightResult(height_mm=height, paint=paint_u8.view(bool), specular=spec_c.view(bool))


def _columns_at(coef: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Linear look-up in ``q`` of one column's (n_q, 4) table, vectorised over rows: (n, 4) float64 (the kernel's)."""
    n_q = coef.shape[0]
    fq = (q + 1.0) * (0.5 * (n_q - 1))
    iq = np.minimum(fq.astype(np.int64), n_q - 2)
    fq = (fq - iq)[:, None]
    col = coef.astype(np.float64)
    return col[iq] + fq * (col[iq + 1] - col[iq])


def measure_height_numpy(
    frame: np.ndarray, calibration: LedCalibration, *, border_px: int = DEFAULT_BORDER_PX
) -> HeightResult:
    """NumPy reference of :func:`measure_height`: the same steps, column by column over all rows.

    The slope of a pixel depends on the height reached so far along its row (the curve's
    height dependence), so the walk along the row is sequential; here it runs over the
    columns with each step vectorised over the rows. The walk's steps, with the paint
    marks and glare set to 0, are the measurement's steps.
    """
    arr = _check(frame, calibration)
    bpx = _border(border_px, arr.shape[1])
    h, w = arr.shape[:2]
    blurred = cv2.GaussianBlur(arr, (KERNEL_PX, KERNEL_PX), 0).astype(np.float64)
    spec = specular_mask(arr, calibration.saturation_dn, SPECULAR_GROW_PX)
    r = np.maximum(blurred[..., 0], _MIN_DN) * calibration.normalization.red
    b = np.maximum(blurred[..., 2], _MIN_DN) * calibration.normalization.blue
    q = ((b - r) / (b + r)).astype(np.float32)  # the kernel's q and brightness are float32 too
    bright = ((r + b) * (1.0 / (2.0 * float(calibration.normalization.level_dn)))).astype(np.float32)
    t = _tables(calibration)
    codes = np.zeros((h, w), dtype=np.uint8)
    raw = np.zeros((h, w), dtype=np.float32)
    z = np.zeros(h)
    zl = z.copy()
    for j in range(w):
        if j % Z_STRIDE_PX == 0:
            zl = np.clip(z, t.z_lo_mm, t.z_hi_mm)
        s0, s1, b0, b1 = _columns_at(t.coef[j], q[:, j].astype(np.float64)).T
        expected = b0 + np.maximum(zl * b1, 0.0)
        code = (bright[:, j] * t.inv_paint_factor > expected).astype(np.uint8)
        code += bright[:, j] * t.inv_weak_factor > expected
        codes[:, j] = code
        raw[:, j] = ((s0 + zl * s1) * t.pixel_mm).astype(np.float32)
        z += np.where((code == 0) & ~spec[:, j], raw[:, j], 0.0)
    paint = _grow_paint(codes, calibration.pixel_mm).astype(bool)
    masked = paint | spec
    lo, hi = t.q_lo.astype(np.float64), t.q_hi.astype(np.float64)
    steps = np.where(masked, 0.0, raw.astype(np.float64))
    kind = np.where(masked, 0, np.where(q <= lo[None, :], -1, np.where(q >= hi[None, :], 1, 0))).astype(np.int8)
    blue_left = calibration.blue_side == "left"
    for i in range(h):
        k = kind[i]
        edges = np.flatnonzero(np.diff(np.concatenate([[0], k, [0]])) != 0)
        row = steps[i]
        for start, stop in itertools.pairwise(edges):
            if k[start] == 0:
                continue
            total = row[start:stop].sum()
            row[start:stop] = 0.0
            if (k[start] < 0) == blue_left:
                row[max(start - 1, 0)] += total
            else:
                row[stop - 1] += total
    anchors = np.zeros((h, w), dtype=bool)
    anchors[:, :bpx] = True
    anchors[:, w - bpx :] = True
    anchors &= ~masked
    height = integrate_rows_numpy((steps / calibration.pixel_mm).astype(np.float32), calibration.pixel_mm, anchors)
    return HeightResult(height_mm=height, paint=paint, specular=spec)
