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
as slopes                    (brightness test against the calibration plates), glare is
                             clipped (:func:`lightscan.photometric.masks.specular_mask`);
                             their slope is taken as 0, the height carried across
===========================  ===============================================================

:func:`measure_height` runs it after OpenCV's 5x5 Gaussian as two compiled passes (one walk
per row giving the slope steps, the paint hits and the shadow class; then, after OpenCV
closes and grows the paint mask, the shadow runs and the anchored sum);
:func:`measure_height_numpy` is the NumPy reference it is tested against (same masks,
heights within float32 rounding: 4e-6 mm measured at 800x600).
"""

from __future__ import annotations

import itertools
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
LUT_SIZE = 65
#: A pixel whose q is beyond this fraction of its band's calibrated extreme is in a cast
#: shadow of one array (the other array alone lights it).
SHADOW_FRACTION = 0.97
#: Growth (px) of the paint pixels: the 5x5 filter blends a mark's edge over 2 px.
PAINT_GROW_PX = 5
#: Closing (px) of the paint hits: fills pixels inside a mark that the test missed.
PAINT_CLOSE_PX = 11
#: Stretch (px) of a row over which the curve's height layer is held.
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
    slope_col: np.ndarray  # (n_z, n_q, W) float32: slope per height layer, q, column
    bright_col: np.ndarray  # (n_z, n_q, W) float32: plate brightness per height layer, q, column
    q_lo: np.ndarray  # (W,) float32: q at or below is the blue array's shadow
    q_hi: np.ndarray  # (W,) float32: q at or above is the red array's shadow
    inv_paint_factor: float  # brightness * this above the expected one is paint
    inv_level: float  # 1 / (2 * the empty surface's level)
    z0_mm: float  # height of the first layer
    inv_dz: float  # 1 / spacing of the layers (mm^-1)
    pixel_mm: float
    blue_left: bool


@njit(cache=True, error_model="numpy", inline="always")
def _place_run(steps: np.ndarray, start: int, end: int, at_start: bool, total: float) -> None:
    """Put a shadow run's height change at the edge that casts it (the run's end toward its array)."""
    if at_start:
        steps[max(start - 1, 0)] += total
    else:
        steps[end] += total


@njit(cache=True, error_model="numpy")
def _walk_kernel(
    blurred: np.ndarray,
    specular: np.ndarray,
    t: _Tables,
    hits: np.ndarray,
    steps: np.ndarray,
    kind: np.ndarray,
) -> None:
    """Walk every row once: ``q``, the slope steps (mm), the raw paint hits, the shadow class.

    A pixel is paint when it is brighter than the plates of its ``q`` both at the height
    reached along the row and at the reference height (a raised slope nearer the arrays
    is not paint, and neither is the road after a walk gone astray). Paint and glare
    count as flat in the walk. The height the look-ups use is the one reached at the start
    of each :data:`Z_STRIDE_PX` stretch of the row, so that no look-up waits for the one
    before it (the height changes by a few mm at most over a stretch; the curve changes
    by about 0.002 in ``q`` per mm of height). ``kind`` is -1 where ``q`` is at the
    red-only extreme (the blue array's shadow), +1 at the blue-only one, else 0.
    """
    h, w = specular.shape
    n_z = t.slope_col.shape[0]
    n_q = t.slope_col.shape[1]
    half = 0.5 * (n_q - 1)
    # the reference height's layer and weight, fixed
    f0 = (0.0 - t.z0_mm) * t.inv_dz
    i0 = min(max(int(np.floor(f0)), 0), n_z - 2)
    w0 = min(max(f0 - i0, 0.0), 1.0)
    bc = t.bright_col
    sc = t.slope_col
    for i in range(h):
        z = 0.0
        zl = 0.0
        iz = i0
        wz = w0
        for j in range(w):
            if j % Z_STRIDE_PX == 0:
                zl = z  # the height the look-ups use: no chain from one pixel's look-up to the next
                fz = (zl - t.z0_mm) * t.inv_dz
                if fz <= 0.0:
                    iz = 0
                    wz = 0.0
                else:
                    iz = int(fz)
                    if iz > n_z - 2:
                        iz = n_z - 2
                        wz = 1.0
                    else:
                        wz = fz - iz
            r = max(float(blurred[i, j, 0]), 1.0) * t.norm_red[i, j]
            b = max(float(blurred[i, j, 2]), 1.0) * t.norm_blue[i, j]
            qq = (b - r) / (b + r)
            k = 0
            if qq <= t.q_lo[j]:
                k = -1
            elif qq >= t.q_hi[j]:
                k = 1
            kind[i, j] = k
            fq = (qq + 1.0) * half
            iq = int(fq)
            if iq > n_q - 2:
                iq = n_q - 2
            elif iq < 0:
                iq = 0
            fq -= iq
            limit = (r + b) * t.inv_level * t.inv_paint_factor
            a0 = bc[i0, iq, j] + fq * (bc[i0, iq + 1, j] - bc[i0, iq, j])
            c0 = bc[i0 + 1, iq, j] + fq * (bc[i0 + 1, iq + 1, j] - bc[i0 + 1, iq, j])
            hit = limit > a0 + w0 * (c0 - a0)
            if hit:
                a1 = bc[iz, iq, j] + fq * (bc[iz, iq + 1, j] - bc[iz, iq, j])
                c1 = bc[iz + 1, iq, j] + fq * (bc[iz + 1, iq + 1, j] - bc[iz + 1, iq, j])
                hit = limit > a1 + wz * (c1 - a1)
            hits[i, j] = 1 if hit else 0
            step = 0.0
            if not hit and specular[i, j] == 0:
                a2 = sc[iz, iq, j] + fq * (sc[iz, iq + 1, j] - sc[iz, iq, j])
                c2 = sc[iz + 1, iq, j] + fq * (sc[iz + 1, iq + 1, j] - sc[iz + 1, iq, j])
                step = (a2 + wz * (c2 - a2)) * t.pixel_mm
            steps[i, j] = step
            z += step


@njit(cache=True, error_model="numpy")
def _row_runs(kinds: np.ndarray, masked: np.ndarray, raw: np.ndarray, t: _Tables, i: int, steps: np.ndarray) -> None:
    """Row ``i``'s steps with the final masks, and its shadow runs moved to their edge."""
    w = steps.shape[0]
    run_start = 0
    run_kind = 0  # -1: q at the red-only extreme (the blue array's shadow), +1: the blue-only one
    run_sum = 0.0
    for j in range(w):
        step = 0.0
        kind = 0
        if masked[i, j] == 0:
            step = raw[i, j]
            kind = kinds[i, j]
        if kind != run_kind:
            if run_kind != 0:
                _place_run(steps, run_start, j - 1, (run_kind < 0) == t.blue_left, run_sum)
            run_kind = kind
            run_start = j
            run_sum = 0.0
        if kind != 0:
            run_sum += step
            steps[j] = 0.0
        else:
            steps[j] = step
    if run_kind != 0:
        _place_run(steps, run_start, w - 1, (run_kind < 0) == t.blue_left, run_sum)


@njit(cache=True, error_model="numpy")
def _anchored_cumsum(steps: np.ndarray, masked: np.ndarray, border_px: int, out: np.ndarray) -> None:
    """``out[j] = sum_{k<j} steps[k]`` minus the line that best zeroes the unmasked border pixels."""
    w = steps.shape[0]
    acc = 0.0
    n = 0.0
    sx = 0.0
    sz = 0.0
    sxx = 0.0
    sxz = 0.0
    for j in range(w):
        out[j] = acc
        if masked[j] == 0 and (j < border_px or j >= w - border_px):
            x = float(j)
            n += 1.0
            sx += x
            sz += acc
            sxx += x * x
            sxz += x * acc
        acc += steps[j]
    a, c = anchor_line(n, sx, sz, sxx, sxz, w)
    for j in range(w):
        out[j] = out[j] - (a + c * j)


@njit(cache=True, error_model="numpy")
def _height_kernel(
    kinds: np.ndarray, masked: np.ndarray, raw: np.ndarray, t: _Tables, border_px: int, height: np.ndarray
) -> None:
    h, w = kinds.shape
    steps = np.empty(w, dtype=np.float64)
    for i in range(h):
        _row_runs(kinds, masked, raw, t, i, steps)
        _anchored_cumsum(steps, masked[i], border_px, height[i])


def _uniform_heights(curve_heights: np.ndarray, lut: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Resample the table's height layers on a uniform grid of at least two layers."""
    z = np.asarray(curve_heights, dtype=np.float64)
    if z.size == 1:
        return np.repeat(lut, 2, axis=1), float(z[0]), 1.0
    dz = float(np.min(np.diff(z)))
    grid = np.arange(z[0], z[-1] + 0.5 * dz, dz)
    idx = np.interp(grid, z, np.arange(z.size))
    i0 = np.minimum(np.floor(idx).astype(int), z.size - 2)
    f = (idx - i0)[None, :, None].astype(np.float32)
    out = lut[:, i0] * (1 - f) + lut[:, i0 + 1] * f
    return np.ascontiguousarray(out, dtype=np.float32), float(z[0]), dz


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
    lut, z0, dz = _uniform_heights(heights, curve.table(LUT_SIZE))
    ref = int(np.argmin(np.abs(heights)))
    bright, _, _ = _uniform_heights(heights, curve.table(LUT_SIZE, of="brightness"))
    lo, hi = curve.limits()
    q_lo = _per_column(lo[:, ref], k0, wt) * SHADOW_FRACTION
    q_hi = _per_column(hi[:, ref], k0, wt) * SHADOW_FRACTION
    tables = _Tables(
        norm_red=np.ascontiguousarray(calibration.normalization.red, dtype=np.float32),
        norm_blue=np.ascontiguousarray(calibration.normalization.blue, dtype=np.float32),
        slope_col=np.ascontiguousarray(_per_column(lut, k0, wt).transpose(1, 2, 0)),
        bright_col=np.ascontiguousarray(_per_column(bright, k0, wt).transpose(1, 2, 0)),
        q_lo=q_lo.astype(np.float32),
        q_hi=q_hi.astype(np.float32),
        inv_paint_factor=float(np.exp(-calibration.paint_log_tolerance)),
        inv_level=1.0 / (2.0 * float(calibration.normalization.level_dn)),
        z0_mm=z0,
        inv_dz=1.0 / dz,
        pixel_mm=float(calibration.pixel_mm),
        blue_left=calibration.blue_side == "left",
    )
    calibration.meta["_tables"] = tables
    return tables


def _grow_paint(hits: np.ndarray) -> np.ndarray:
    """Close the gaps in the raw paint hits and grow them over the filter's blend (uint8 (H, W))."""
    close = np.ones((PAINT_CLOSE_PX, PAINT_CLOSE_PX), np.uint8)
    grow = np.ones((2 * PAINT_GROW_PX + 1, 2 * PAINT_GROW_PX + 1), np.uint8)
    return cv2.dilate(cv2.morphologyEx(hits, cv2.MORPH_CLOSE, close), grow)


def _specular(frame: np.ndarray, saturation_dn: float, grow_px: int) -> np.ndarray:
    """Clipped pixels grown by ``grow_px`` (uint8 (H, W) view), with OpenCV on the interleaved frame."""
    h, w = frame.shape[:2]
    flat = np.ascontiguousarray(frame).reshape(h, w * 3)
    level = int(np.ceil(saturation_dn)) - 1
    _, clipped = cv2.threshold(flat, level, 1, cv2.THRESH_BINARY)
    size = 2 * grow_px + 1
    grown = cv2.dilate(clipped, np.ones((size, 3 * size), np.uint8))
    return grown[:, 1::3]


def measure_height(
    frame: np.ndarray, calibration: LedCalibration, *, border_px: int = DEFAULT_BORDER_PX
) -> HeightResult:
    """Height map of one frame (the fast path: OpenCV filter + one compiled pass).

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
    blurred = cv2.GaussianBlur(arr, (KERNEL_PX, KERNEL_PX), 0)
    spec_u8 = _specular(arr, calibration.saturation_dn, SPECULAR_GROW_PX)
    t = _tables(calibration)
    spec_c = np.ascontiguousarray(spec_u8)
    hits = np.empty(arr.shape[:2], dtype=np.uint8)
    raw = np.empty(arr.shape[:2], dtype=np.float32)
    kinds = np.empty(arr.shape[:2], dtype=np.int8)
    _walk_kernel(blurred, spec_c, t, hits, raw, kinds)
    paint_u8 = _grow_paint(hits)
    masked = cv2.bitwise_or(paint_u8, spec_c)
    height = np.empty(arr.shape[:2], dtype=np.float32)
    _height_kernel(kinds, masked, raw, t, bpx, height)
    return HeightResult(height_mm=height, paint=paint_u8.astype(bool), specular=spec_u8.astype(bool))


def _columns_at(table: np.ndarray, q: np.ndarray, z: np.ndarray, t: _Tables) -> np.ndarray:
    """Bilinear (height, q) look-up in one column's (n_z, n_q) table, vectorised over rows (the kernel's)."""
    n_z, n_q = table.shape
    col = table.astype(np.float64)
    fq = (q + 1.0) * 0.5 * (n_q - 1)
    iq = np.minimum(fq.astype(np.int64), n_q - 2)
    fq = fq - iq
    fz = (z - t.z0_mm) * t.inv_dz
    iz = np.clip(np.floor(fz).astype(np.int64), 0, n_z - 2)
    fz = np.clip(fz - iz, 0.0, 1.0)
    a = col[iz, iq] + fq * (col[iz, iq + 1] - col[iz, iq])
    c = col[iz + 1, iq] + fq * (col[iz + 1, iq + 1] - col[iz + 1, iq])
    return a + fz * (c - a)


def measure_height_numpy(
    frame: np.ndarray, calibration: LedCalibration, *, border_px: int = DEFAULT_BORDER_PX
) -> HeightResult:
    """NumPy reference of :func:`measure_height`: the same steps, column by column over all rows.

    The slope of a pixel depends on the height reached so far along its row (the curve's
    height dependence), so the walk along the row is sequential; here it runs over the
    columns with each step vectorised over the rows. The walk's steps, with the paint
    and glare set to 0, are the measurement's steps (the grown paint mask zeroes a few
    more without walking again).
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
    hits = np.zeros((h, w), dtype=np.uint8)
    raw = np.zeros((h, w), dtype=np.float32)
    z = np.zeros(h)
    zl = z.copy()
    for j in range(w):
        if j % Z_STRIDE_PX == 0:
            zl = z.copy()
        qj = q[:, j].astype(np.float64)
        limit = bright[:, j] * t.inv_paint_factor
        hit = (limit > _columns_at(t.bright_col[:, :, j], qj, 0.0 * z, t)) & (
            limit > _columns_at(t.bright_col[:, :, j], qj, zl, t)
        )
        hits[:, j] = hit
        step = np.where(hit | spec[:, j], 0.0, _columns_at(t.slope_col[:, :, j], qj, zl, t) * t.pixel_mm)
        raw[:, j] = step.astype(np.float32)
        z += raw[:, j]
    paint = _grow_paint(hits).astype(bool)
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
