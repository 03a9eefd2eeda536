"""Numba kernels for binary / Gray-code decoding: one pass over the stack, masks fused.

The batch kernel :func:`gray_batch_kernel` works on blocks of rows (one ``prange``
iteration per block, so both cores share the image). Inside a block the rows go
through a rolling pipeline of ring buffers ``RING`` rows deep, so every intermediate
lives in cache and no full-size temporary is made:

- stage A (row ``i``): contrast and the contrast mask, the horizontal maximum over the
  spill window (:data:`~lightscan.decode.filters.SPILL_WINDOW_PX`, first half of the
  separable square dilation of :func:`lightscan.decode.filters.spill_mask`) of the masked
  contrast, classification of every bit frame, the code, its range check and the stripe
  centre per axis;
- stage B (row ``i - SPILL_HALF``): vertical maximum -> spill mask -> ``valid0``;
- jump stages (rows ``i - SPILL_HALF - 1`` and, with two axes, ``i - SPILL_HALF - 2``):
  the jump mask of the first, then the second axis (sequential like
  :meth:`GrayCodeCodec.decode`, which masks with the first axis's result before testing
  the second); the last one writes the outputs: coordinates (NaN where invalid), valid,
  contrast, uncertainty.

Blocks recompute ``SPILL_HALF + A`` rows of stage A on each side (``A`` decoded axes),
so blocks are independent.

Parameters travel in a few named bundles (numba named tuples): :class:`Layout` (which
frame carries what), :class:`Classify` (the bit classification), :class:`Masks` (contrast,
spill and jump masks, uncertainty), :class:`Outputs` (the arrays written) and, inside a
block, :class:`Ring` (the pipeline's ring buffers). Every function unpacks the fields it
uses before its pixel loops: a field read is a reference-count update, which must stay
out of the loops; and inside a ``prange`` body bundles are only passed on to functions
(numba 0.68 loses writes made through a bundle's field directly in a ``prange`` body).

How it stays fast (every inner loop is a plain loop over the columns of one row, which
LLVM vectorizes; branches on the method are per row, never per pixel; pixels are read
and written with 2-D / 3-D indexing, not through row views: a view costs reference-count
updates, and ``x[c - 1]`` a wraparound check that turns vector loads into gathers, so
neighbours are indexed ``x[c0 + k]`` with ``c0 >= 0``):

- the bits are folded into 8-bit accumulators (up to 8 frames each, four frames per
  pass: ``acc = acc << 4 | b1 << 3 | ... | b4``, 32 pixels per 256-bit vector for uint8
  frames); for Gray codes each new bit is XORed with the previous binary bit (the
  accumulator's LSB, carried into the next accumulator), so the accumulators hold the
  binary code, equal to the reference's running XOR;
- code, range check and ``start + end`` (twice the stripe centre) are int32 with every
  step cast back to int32 and shifts written as multiplications (numba computes
  int32 shifts in int64, which LLVM vectorizes at half the width);
- the ring keeps ``start + end`` instead of the float64 centre: the jump test
  ``|c1 - c2| > limit`` on centres (multiples of 0.5) is ``|s1 - s2| > floor(2 limit)``
  on these integers, exact; the centre is ``s * 0.5`` in the output precision (exact; a
  float32 centre equals the rounded float64 one);
- the last jump stage and the output writes are one loop.

Every comparison and every float32 operation on the pixel values is the one of the
NumPy reference (``patterns/gray.py`` + ``decode/binarize.py`` + ``decode/filters.py``),
in the same precision and order, without ``fastmath`` (no FMA contraction), and the
integer arithmetic of the codes is int32 like the reference's, so the result is
identical bit for bit (the integer jump test assumes projector sizes below 2**30 px, where
``start + end`` of a valid pixel fits in int32).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit, prange, types
from numba.extending import overload

from lightscan.decode.filters import SPILL_WINDOW_PX

__all__ = [
    "BOUNDS",
    "GLOBAL",
    "HALO",
    "INVERSE",
    "PER_PIXEL",
    "Classify",
    "Layout",
    "Masks",
    "Outputs",
    "gray_batch_kernel",
    "gray_stream_bit_kernel",
    "gray_stream_finalize_kernel",
]

INVERSE = 0
PER_PIXEL = 1
GLOBAL = 2
BOUNDS = 3

SPILL_HALF = SPILL_WINDOW_PX // 2  # rows / columns of the spill window on each side of its centre
MAX_AXES = 2
#: Most rows of stage A a block computes beyond each of its ends (two axes).
HALO = SPILL_HALF + MAX_AXES
#: Ring rows: a power of two above the rows alive in the pipeline (the spill window plus the jump stages).
RING = 1 << (2 * SPILL_HALF + MAX_AXES).bit_length()
MASK = RING - 1
GROUP = 8  # bit frames per 8-bit accumulator
_INT32_MAX = 2147483647
assert SPILL_WINDOW_PX % 2 == 1 and RING > 2 * SPILL_HALF + MAX_AXES


# --- parameter bundles ----------------------------------------------------------------------------------------


class Layout(NamedTuple):
    """Which frame of the stack carries what (``A`` decoded axes, at most ``B`` bits each)."""

    white: int  # index of the all-white frame
    black: int  # index of the all-black frame
    bit_idx: np.ndarray  # (A, B) int64: frame of each projected bit, MSB first, -1 padded
    inv_idx: np.ndarray  # (A, B) int64: frame of its inverse, -1 without inverse frames
    nbits: np.ndarray  # (A,) int64: projected bits per axis
    sizes: np.ndarray  # (A,) int64: projector extent per axis (px)
    drops: np.ndarray  # (A,) int64: dropped least significant bits per axis


class Classify(NamedTuple):
    """How a bit frame's pixels become bits."""

    method: int  # INVERSE, PER_PIXEL, GLOBAL or BOUNDS
    is_gray: bool  # reflected Gray code (else plain binary)
    threshold: float  # GLOBAL threshold (DN), float32 for float32 frames, else float64
    margin32: np.float32  # BOUNDS with inverse frames: the uncertain band is |x - inv| <= margin * contrast
    hi32: np.float32  # BOUNDS without inverse frames: one above black + hi * contrast (0.5 + margin)
    lo32: np.float32  # ... zero below black + lo * contrast (0.5 - margin)
    check_finite: bool  # float frames: pixels not finite in a bit frame are invalid


class Masks(NamedTuple):
    """The pixel masks and the uncertainty."""

    min_contrast32: np.float32  # smallest accepted white - black (DN)
    spill_on: bool  # spill mask on
    ratio32: np.float32  # its smallest accepted contrast / max(contrast in the spill window)
    jump_on: bool  # jump mask on
    jump_limit_px: float  # its largest accepted change of a coordinate between 4-neighbours (px)
    uncertainty_k32: np.float32  # uncertainty per px of stripe width


class Outputs(NamedTuple):
    """The arrays written; a (0, 0) ``contrast`` or ``uncertainty`` is not written."""

    coords: np.ndarray  # (A, H, W) float32 or float64: stripe centres (px), NaN where invalid
    valid: np.ndarray  # (H, W) bool
    contrast: np.ndarray  # (H, W) float32: white - black (DN)
    uncertainty: np.ndarray  # (H, W) float32: stripe width * uncertainty_k32 (px), NaN where invalid


class Ring(NamedTuple):
    """One block's ring buffers (``RING`` rows each) and row scratch."""

    con: np.ndarray  # (RING, W) float32: contrast
    ok: np.ndarray  # (RING, W) uint8: per-pixel ok
    hm: np.ndarray  # (RING, W) float32: horizontal max of the masked contrast over the spill window
    s2: np.ndarray  # (A, RING, W) int32: start + end of the stripe (twice its centre) per axis
    wd: np.ndarray  # (RING, W) int32: stripe width, max over the axes
    v0: np.ndarray  # (RING, W) uint8: mask after the spill stage
    v1: np.ndarray  # (RING, W) uint8: mask after the first jump stage
    vf: np.ndarray  # (W,) uint8: the final mask row
    mrow: np.ndarray  # (W,) float32 scratch
    vrow: np.ndarray  # (W,) float32 scratch


# --- type-dispatched scalar helpers (resolved at compile time) -----------------------------------------------


def _gt(x, y):  # pragma: no cover - replaced by the overload in compiled code
    """``x > y`` in the precision NumPy compares a frame with a threshold row."""
    return x > y


@overload(_gt)
def _gt_impl(x, y):
    if x == y:
        return lambda x, y: x > y
    if y == types.float32 and x == types.float64:
        return lambda x, y: x > np.float64(y)
    if y == types.float32:  # uint8 / uint16 / float32 frame against a float32 threshold: a float32 comparison
        return lambda x, y: np.float32(x) > y
    return lambda x, y: x > y


def _centre(s2, like):  # pragma: no cover - replaced by the overload in compiled code
    """``s2 * 0.5`` in the dtype of the array ``like``."""
    return s2 * 0.5


@overload(_centre)
def _centre_impl(s2, like):
    if isinstance(like, types.Array) and like.dtype == types.float32:
        return lambda s2, like: np.float32(s2) * np.float32(0.5)
    return lambda s2, like: np.float64(s2) * 0.5


def _nan(like):  # pragma: no cover - replaced by the overload in compiled code
    """NaN in the dtype of the array ``like``."""
    return np.nan


@overload(_nan)
def _nan_impl(like):
    if isinstance(like, types.Array) and like.dtype == types.float32:
        return lambda like: np.float32(np.nan)
    return lambda like: np.nan


# --- per-pixel classification (reference semantics) -----------------------------------------------------------


@njit(cache=True, error_model="numpy")
def _classify_bounds(x, inv, w, b, has_inverse, m32, hi32, lo32):
    """``(bit, uncertain)`` of one pixel by the "bounds" classification, exactly as
    :func:`lightscan.decode.binarize.classify` (the other methods are folded a row at a time)."""
    w32 = np.float32(w)
    b32 = np.float32(b)
    con = w32 - b32
    if has_inverse:
        value = np.float32(x) - np.float32(inv)
        hi = m32 * con
        lo = -hi
    else:
        value = np.float32(x)
        hi = b32 + hi32 * con
        lo = b32 + lo32 * con
    one = value > hi
    zero = value < lo
    unc = (one == zero) or not (con > np.float32(0.0))
    return one and not unc, unc


# --- stage A: contrast, spill pre-pass, bits, codes -------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def _contrast_row(wsrc, wi, bsrc, bi, i, s, ring, min_c32, W):
    """Contrast ``white - black`` (float32) of row ``i`` into ring slot ``s``, its mask, and the masked
    contrast ``where(ok, con, 0)`` into ``ring.mrow``.

    ``wsrc[wi, i]`` / ``bsrc[bi, i]`` are the white / black rows (3-D indexing: no row views in hot loops).
    """
    con = ring.con
    ok = ring.ok
    mrow = ring.mrow
    for c in range(W):
        cv = np.float32(wsrc[wi, i, c]) - np.float32(bsrc[bi, i, c])
        okc = cv >= min_c32
        con[s, c] = cv
        ok[s, c] = np.uint8(okc)
        mrow[c] = cv if okc else np.float32(0.0)


@njit(cache=True, error_model="numpy")
def _hmax_row(mrow, hm, s, W):
    """Horizontal max over the spill window (clipped) of the masked contrast into ``hm[s]``."""
    # indices written as c + offset with c >= 0 (a negative offset would make numba's wraparound check a gather);
    # the window loop has a compile-time trip count and is unrolled
    for c in range(W - 2 * SPILL_HALF):
        m = mrow[c]
        for k in range(1, 2 * SPILL_HALF + 1):
            m = max(m, mrow[c + k])
        hm[s, c + SPILL_HALF] = m
    for c in range(min(SPILL_HALF, W)):
        _hmax_edge(mrow, hm, s, c, W)
    for c in range(max(SPILL_HALF, W - SPILL_HALF), W):
        _hmax_edge(mrow, hm, s, c, W)


@njit(cache=True, error_model="numpy")
def _hmax_edge(mrow, hm, s, c, W):
    lo = max(0, c - SPILL_HALF)
    hi = min(W, c + SPILL_HALF + 1)
    m = mrow[lo]
    for q in range(lo + 1, hi):
        m = max(m, mrow[q])
    hm[s, c] = m


@njit(cache=True, error_model="numpy")
def _thr_fill(stack, white_i, black_i, i, thr3, W):
    """The per-pixel threshold ``(white + black) * 0.5`` (float32) of row ``i`` into ``thr3[0, 0]``."""
    for c in range(W):
        thr3[0, 0, c] = (np.float32(stack[white_i, i, c]) + np.float32(stack[black_i, i, c])) * np.float32(0.5)


# The folds: bits of frames ``fs = (f1, f2, ...)`` (row ``i``) against ``ys[y1, iy]``, ... (``yk`` from ``yk_s``;
# the inverse frames of the stack, or a threshold row) shifted into the 8-bit accumulator ``acc[q]`` (MSB first).
# Gray code: each new bit is XORed with the previous binary bit (the accumulator's LSB), so the accumulator holds
# the binary code.


@njit(cache=True, error_model="numpy")
def _fold4(stack, i, ys, iy, fs, yk_s, acc, q, is_gray, W):
    f1, f2, f3, f4 = fs
    y1, y2, y3, y4 = yk_s
    one = np.uint8(1)
    if is_gray:
        for c in range(W):
            a = acc[q, c]
            b1 = np.uint8(np.uint8(_gt(stack[f1, i, c], ys[y1, iy, c])) ^ (a & one))
            b2 = np.uint8(np.uint8(_gt(stack[f2, i, c], ys[y2, iy, c])) ^ b1)
            b3 = np.uint8(np.uint8(_gt(stack[f3, i, c], ys[y3, iy, c])) ^ b2)
            b4 = np.uint8(np.uint8(_gt(stack[f4, i, c], ys[y4, iy, c])) ^ b3)
            acc[q, c] = (a << 4) | (b1 << 3) | (b2 << 2) | (b3 << 1) | b4
    else:
        for c in range(W):
            acc[q, c] = (
                (acc[q, c] << 4)
                | (np.uint8(_gt(stack[f1, i, c], ys[y1, iy, c])) << 3)
                | (np.uint8(_gt(stack[f2, i, c], ys[y2, iy, c])) << 2)
                | (np.uint8(_gt(stack[f3, i, c], ys[y3, iy, c])) << 1)
                | np.uint8(_gt(stack[f4, i, c], ys[y4, iy, c]))
            )


@njit(cache=True, error_model="numpy")
def _fold2(stack, i, ys, iy, fs, yk_s, acc, q, is_gray, W):
    f1, f2 = fs
    y1, y2 = yk_s
    one = np.uint8(1)
    if is_gray:
        for c in range(W):
            a = acc[q, c]
            b1 = np.uint8(np.uint8(_gt(stack[f1, i, c], ys[y1, iy, c])) ^ (a & one))
            b2 = np.uint8(np.uint8(_gt(stack[f2, i, c], ys[y2, iy, c])) ^ b1)
            acc[q, c] = (a << 2) | (b1 << 1) | b2
    else:
        for c in range(W):
            acc[q, c] = (
                (acc[q, c] << 2)
                | (np.uint8(_gt(stack[f1, i, c], ys[y1, iy, c])) << 1)
                | np.uint8(_gt(stack[f2, i, c], ys[y2, iy, c]))
            )


@njit(cache=True, error_model="numpy")
def _fold1(stack, i, ys, iy, f1, y1, acc, q, is_gray, W):
    one = np.uint8(1)
    if is_gray:
        for c in range(W):
            a = acc[q, c]
            acc[q, c] = (a << 1) | np.uint8(np.uint8(_gt(stack[f1, i, c], ys[y1, iy, c])) ^ (a & one))
    else:
        for c in range(W):
            acc[q, c] = (acc[q, c] << 1) | np.uint8(_gt(stack[f1, i, c], ys[y1, iy, c]))


@njit(cache=True, error_model="numpy")
def _fold1_bounds(stack, i, f, g, white_i, black_i, cls, acc, q, ok, s, W):
    """One frame by the "bounds" classification: the bit into ``acc[q]``, uncertain pixels out of ``ok[s]``."""
    is_gray = cls.is_gray
    m32 = cls.margin32
    hi32 = cls.hi32
    lo32 = cls.lo32
    has_inv = g >= 0
    gg = g if has_inv else f
    for c in range(W):
        bit, unc = _classify_bounds(stack[f, i, c], stack[gg, i, c], stack[white_i, i, c], stack[black_i, i, c],
                                    has_inv, m32, hi32, lo32)  # fmt: skip
        a = acc[q, c]
        b = np.uint8(bit)
        if is_gray:
            b = np.uint8(b ^ (a & np.uint8(1)))
        acc[q, c] = (a << 1) | b
        ok[s, c] = ok[s, c] & np.uint8(not unc)


@njit(cache=True, error_model="numpy")
def _finite_and(stack, i, f, g, ok, s, W):
    """``ok[s] &= isfinite(frame f)`` (and of its inverse ``g`` if ``g >= 0``), row ``i``."""
    if g >= 0:
        for c in range(W):
            ok[s, c] = ok[s, c] & np.uint8(np.isfinite(stack[f, i, c]) & np.isfinite(stack[g, i, c]))
    else:
        for c in range(W):
            ok[s, c] = ok[s, c] & np.uint8(np.isfinite(stack[f, i, c]))


@njit(cache=True, error_model="numpy")
def _fold_axis(stack, i, a, layout, cls, ys, acc, ok, s, W):
    """Every bit frame of axis ``a`` (row ``i``) into the accumulators ``acc[0 .. (nb + 7) // 8 - 1]``.

    ``ys`` is the stack ("inverse") or a (1, 1, W) threshold row ("per_pixel", "global"); unused for "bounds".
    Group ``q`` holds bits ``8 q .. 8 q + 7``; it starts from the previous group's LSB (the running binary bit of
    the Gray decoding). The shifts push that bit out of a full group; in a short last group of ``g`` bits it
    stays at bit ``g``, where merging (``prev << g | acc``) puts the same bit: no mask needed.
    """
    fidx = layout.bit_idx[a]
    gidx = layout.inv_idx[a]
    nb = layout.nbits[a]
    white_i = layout.white
    black_i = layout.black
    method = cls.method
    is_gray = cls.is_gray
    check_finite = cls.check_finite
    from_stack = method == INVERSE
    iy = i if from_stack else 0
    for q in range((nb + GROUP - 1) // GROUP):
        if q == 0:
            for c in range(W):
                acc[0, c] = 0
        else:
            for c in range(W):
                acc[q, c] = acc[q - 1, c] & np.uint8(1)
        k = q * GROUP
        k_end = min(nb, k + GROUP)
        while k < k_end:
            r = k_end - k
            if method == BOUNDS:
                _fold1_bounds(stack, i, fidx[k], gidx[k], white_i, black_i, cls, acc, q, ok, s, W)
                n = 1
            else:
                f1 = fidx[k]
                y1 = (gidx[k] if gidx[k] >= 0 else f1) if from_stack else 0
                if r >= 4:
                    f2 = fidx[k + 1]
                    f3 = fidx[k + 2]
                    f4 = fidx[k + 3]
                    y2 = (gidx[k + 1] if gidx[k + 1] >= 0 else f2) if from_stack else 0
                    y3 = (gidx[k + 2] if gidx[k + 2] >= 0 else f3) if from_stack else 0
                    y4 = (gidx[k + 3] if gidx[k + 3] >= 0 else f4) if from_stack else 0
                    _fold4(stack, i, ys, iy, (f1, f2, f3, f4), (y1, y2, y3, y4), acc, q, is_gray, W)
                    n = 4
                elif r >= 2:
                    f2 = fidx[k + 1]
                    y2 = (gidx[k + 1] if gidx[k + 1] >= 0 else f2) if from_stack else 0
                    _fold2(stack, i, ys, iy, (f1, f2), (y1, y2), acc, q, is_gray, W)
                    n = 2
                else:
                    _fold1(stack, i, ys, iy, f1, y1, acc, q, is_gray, W)
                    n = 1
            if check_finite:
                for kk in range(k, k + n):
                    _finite_and(stack, i, fidx[kk], gidx[kk], ok, s, W)
            k += n


@njit(cache=True, error_model="numpy")
def _s2_ok(b, dmul, extra32, top32, size32, ok):
    """``(start + end, ok & (start < size))`` of a binary code, int32 like the reference."""
    start = np.int32(b * dmul)
    end = min(np.int32(start + extra32), top32)
    return np.int32(start + end), ok & np.uint8(start < size32)


@njit(cache=True, error_model="numpy")
def _width(b, dmul, extra32, top32):
    """Stripe width ``end - start + 1`` (int32) of a binary code."""
    start = np.int32(b * dmul)
    end = min(np.int32(start + extra32), top32)
    return np.int32(np.int32(end - start) + np.int32(1))


@njit(cache=True, error_model="numpy")
def _finish_acc(acc, ngroups, g_last, size, drop, ring, a, s, want_wd, W):
    """Range check, ``start + end`` (twice the stripe centre, int32) and (``want_wd``) the stripe width, the
    maximum over the axes, of axis ``a`` from one or two accumulators into ring slot ``s``."""
    s2 = ring.s2
    ok = ring.ok
    wd = ring.wd
    first = a == 0
    gmul = np.int32(1 << g_last)  # shifts as int32 multiplications: numba shifts in int64 (4 lanes, not 8)
    size32 = np.int32(size)
    top32 = np.int32(size - 1)
    extra32 = np.int32((1 << drop) - 1)
    dmul = np.int32(1 << drop)
    keep = np.int32(0 if first else 1)  # widths >= 1: max(0 * previous, width) is the width of the first axis
    if ngroups == 1 and not want_wd:
        for c in range(W):
            b = np.int32(acc[0, c])
            s2[a, s, c], ok[s, c] = _s2_ok(b, dmul, extra32, top32, size32, ok[s, c])
    elif not want_wd:
        for c in range(W):
            b = np.int32(np.int32(np.int32(acc[0, c]) * gmul) | np.int32(acc[1, c]))
            s2[a, s, c], ok[s, c] = _s2_ok(b, dmul, extra32, top32, size32, ok[s, c])
    elif ngroups == 1:
        for c in range(W):
            b = np.int32(acc[0, c])
            s2[a, s, c], ok[s, c] = _s2_ok(b, dmul, extra32, top32, size32, ok[s, c])
            wd[s, c] = max(np.int32(wd[s, c] * keep), _width(b, dmul, extra32, top32))
    else:
        for c in range(W):
            b = np.int32(np.int32(np.int32(acc[0, c]) * gmul) | np.int32(acc[1, c]))
            s2[a, s, c], ok[s, c] = _s2_ok(b, dmul, extra32, top32, size32, ok[s, c])
            wd[s, c] = max(np.int32(wd[s, c] * keep), _width(b, dmul, extra32, top32))


@njit(cache=True, error_model="numpy")
def _acc_to_code(acc, ngroups, g_last, code, W):
    """The binary codes (int32) from the accumulators (any count)."""
    for c in range(W):
        code[c] = np.int32(acc[0, c])
    for q in range(1, ngroups):
        gmul = np.int32(1 << (GROUP if q < ngroups - 1 else g_last))
        for c in range(W):
            code[c] = np.int32(np.int32(code[c] * gmul) | np.int32(acc[q, c]))


@njit(cache=True, error_model="numpy")
def _finish_axis(code, size, drop, s2_row, ok_row, wd_row, want_wd, first, W):
    """Range check, ``start + end`` and (``want_wd``) the stripe width (max over axes) from binary codes, int32."""
    size32 = np.int32(size)
    top32 = np.int32(size - 1)
    extra32 = np.int32((1 << drop) - 1)
    dmul = np.int32(1 << drop)
    for c in range(W):
        s2_row[c], ok_row[c] = _s2_ok(code[c], dmul, extra32, top32, size32, ok_row[c])
    if want_wd:
        for c in range(W):
            start = np.int32(code[c] * dmul)
            end = min(np.int32(start + extra32), top32)
            width = np.int32(np.int32(end - start) + np.int32(1))
            if first:
                wd_row[c] = width
            else:
                wd_row[c] = max(wd_row[c], width)


@njit(cache=True, error_model="numpy")
def _block_scratch(layout, W):
    """One block's stage-A scratch: ``(acc, code, thr_pp)``: the bit accumulators (``GROUP`` bits each), one
    row of codes and the per-pixel threshold row."""
    n_groups = (max(layout.nbits.max(), 1) + GROUP - 1) // GROUP
    return np.empty((n_groups, W), np.uint8), np.empty(W, np.int32), np.empty((1, 1, W), np.float32)


@njit(cache=True, error_model="numpy")
def _row_from_stack(stack, i, s, layout, cls, masks, want_wd, ring, scratch, thr_g, W):
    """Stage A from the capture stack (row ``i`` into ring slot ``s``); ``thr_g`` is the (1, 1, W) global
    threshold row."""
    acc, code, thr_pp = scratch
    white_i = layout.white
    black_i = layout.black
    nbits = layout.nbits
    sizes = layout.sizes
    drops = layout.drops
    method = cls.method
    _contrast_row(stack, white_i, stack, black_i, i, s, ring, masks.min_contrast32, W)
    if masks.spill_on:
        _hmax_row(ring.mrow, ring.hm, s, W)
    if method == PER_PIXEL:
        _thr_fill(stack, white_i, black_i, i, thr_pp, W)
    ok = ring.ok
    A = nbits.shape[0]
    for a in range(A):
        nb = nbits[a]
        if method == PER_PIXEL:
            _fold_axis(stack, i, a, layout, cls, thr_pp, acc, ok, s, W)
        elif method == GLOBAL:
            _fold_axis(stack, i, a, layout, cls, thr_g, acc, ok, s, W)
        else:
            _fold_axis(stack, i, a, layout, cls, stack, acc, ok, s, W)
        ngroups = (nb + GROUP - 1) // GROUP
        g_last = nb - GROUP * (ngroups - 1)
        if ngroups <= 2:
            _finish_acc(acc, ngroups, g_last, sizes[a], drops[a], ring, a, s, want_wd, W)
        else:
            _acc_to_code(acc, ngroups, g_last, code, W)
            _finish_axis(code, sizes[a], drops[a], ring.s2[a, s], ok[s], ring.wd[s], want_wd, a == 0, W)


@njit(cache=True, error_model="numpy")
def _row_from_state(white3, black3, code_acc, ok_acc, i, s, layout, masks, want_wd, ring, W):
    """Stage A of the streaming decoder: the (binary) codes are accumulated already."""
    _contrast_row(white3, 0, black3, 0, i, s, ring, masks.min_contrast32, W)
    if masks.spill_on:
        _hmax_row(ring.mrow, ring.hm, s, W)
    ok = ring.ok
    s2 = ring.s2
    wd = ring.wd
    sizes = layout.sizes
    drops = layout.drops
    for c in range(W):
        ok[s, c] = ok[s, c] & ok_acc[i, c]
    A = code_acc.shape[0]
    for a in range(A):
        _finish_axis(code_acc[a, i], sizes[a], drops[a], s2[a, s], ok[s], wd[s], want_wd, a == 0, W)


# --- stage B: spill mask ----------------------------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def _stage_b(j, H, W, ring, masks):
    """``valid0`` of row ``j``: per-pixel ok and not spill-lit (``con < ratio * max over the square spill window
    of the masked con``)."""
    con = ring.con
    ok = ring.ok
    hm = ring.hm
    v0 = ring.v0
    vrow = ring.vrow
    ratio32 = masks.ratio32
    s = j & MASK
    if not masks.spill_on:
        for c in range(W):
            v0[s, c] = ok[s, c]
        return
    lo = max(0, j - SPILL_HALF)
    hi = min(H, j + SPILL_HALF + 1)
    if hi - lo == 2 * SPILL_HALF + 1:
        # the window's rows are ring slots (lo + k) & MASK; the k loop has a compile-time trip count (unrolled)
        for c in range(W):
            m = hm[lo & MASK, c]
            for k in range(1, 2 * SPILL_HALF + 1):
                m = max(m, hm[(lo + k) & MASK, c])
            v0[s, c] = ok[s, c] & np.uint8(not (con[s, c] < ratio32 * m))
        return
    s0 = lo & MASK
    for c in range(W):
        vrow[c] = hm[s0, c]
    for q in range(lo + 1, hi):
        sq = q & MASK
        for c in range(W):
            vrow[c] = max(vrow[c], hm[sq, c])
    for c in range(W):
        v0[s, c] = ok[s, c] & np.uint8(not (con[s, c] < ratio32 * vrow[c]))


# --- jump stages and outputs ------------------------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def _jump_limit2(limit):
    """``floor(2 limit)`` as int32: ``|c1 - c2| > limit`` <=> ``|s1 - s2| > floor(2 limit)`` for s = 2 c integer."""
    lim2 = 2.0 * limit
    if not (lim2 < 2147483647.0):  # also NaN: never a jump
        return np.int32(_INT32_MAX)
    if lim2 < -1.0:
        return np.int32(-1)
    return np.int32(math.floor(lim2))


@njit(cache=True, error_model="numpy")
def _jump_bad(vin, s2, axis, s, su, sd, c, cl, cr, t2):
    """Whether pixel ``c`` of ring row ``s`` has a valid 4-neighbour (rows ``su``, ``sd``, columns ``cl``, ``cr``)
    whose ``start + end`` differs by more than ``t2`` (a missing neighbour is the pixel itself: never)."""
    x = s2[axis, s, c]
    return (
        ((vin[su, c] != 0) & (abs(np.int32(s2[axis, su, c] - x)) > t2))
        | ((vin[sd, c] != 0) & (abs(np.int32(s2[axis, sd, c] - x)) > t2))
        | ((vin[s, cl] != 0) & (abs(np.int32(s2[axis, s, cl] - x)) > t2))
        | ((vin[s, cr] != 0) & (abs(np.int32(s2[axis, s, cr] - x)) > t2))
    )


@njit(cache=True, error_model="numpy")
def _neighbour_slots(k, H):
    s = k & MASK
    return s, ((k - 1) & MASK if k > 0 else s), ((k + 1) & MASK if k + 1 < H else s)


@njit(cache=True, error_model="numpy")
def _stage_jump(k, H, W, vin, vout, s2, axis, active, t2):
    """``vout[k] = vin[k] & ~jump_mask(centres[axis], vin, limit)`` (ring rows)."""
    s, su, sd = _neighbour_slots(k, H)
    if not active:
        for c in range(W):
            vout[s, c] = vin[s, c]
        return
    # t2 >= 0 here (limit > 0), so a pixel compared with itself is never a jump
    for c0 in range(W - 2):  # pixel c0 + 1 (offsets >= 0: no wraparound check, see _hmax_row)
        c = c0 + 1
        vout[s, c] = vin[s, c] & np.uint8(not _jump_bad(vin, s2, axis, s, su, sd, c, c0, c0 + 2, t2))
    for c in (0, W - 1):
        if 0 <= c < W:
            vout[s, c] = vin[s, c] & np.uint8(not _jump_bad(vin, s2, axis, s, su, sd, c, max(c - 1, 0),
                                                            min(c + 1, W - 1), t2))  # fmt: skip


@njit(cache=True, error_model="numpy")
def _stage_final(m, H, W, A, vin, ring, active, t2, out, unc_k32):
    """The jump mask of the last axis on row ``m`` (as :func:`_stage_jump`) fused with writing the output rows."""
    s2 = ring.s2
    vf = ring.vf
    con = ring.con
    wd = ring.wd
    coord_out = out.coords
    valid_out = out.valid
    contrast_out = out.contrast
    unc_out = out.uncertainty
    s, su, sd = _neighbour_slots(m, H)
    nan = _nan(coord_out)
    if not active:
        for c in range(W):
            v = vin[s, c] != 0
            vf[c] = vin[s, c]
            valid_out[m, c] = v
            coord_out[0, m, c] = _centre(s2[0, s, c], coord_out) if v else nan
    else:
        axis = A - 1
        for c0 in range(W - 2):  # pixel c0 + 1 (offsets >= 0: no wraparound check, see _hmax_row)
            c = c0 + 1
            v = (vin[s, c] != 0) & (not _jump_bad(vin, s2, axis, s, su, sd, c, c0, c0 + 2, t2))
            vf[c] = np.uint8(v)
            valid_out[m, c] = v
            coord_out[0, m, c] = _centre(s2[0, s, c], coord_out) if v else nan
        for c in (0, W - 1):
            if 0 <= c < W:
                v = (vin[s, c] != 0) & (not _jump_bad(vin, s2, axis, s, su, sd, c, max(c - 1, 0), min(c + 1, W - 1),
                                                      t2))  # fmt: skip
                vf[c] = np.uint8(v)
                valid_out[m, c] = v
                coord_out[0, m, c] = _centre(s2[0, s, c], coord_out) if v else nan
    for a in range(1, A):
        for c in range(W):
            coord_out[a, m, c] = _centre(s2[a, s, c], coord_out) if vf[c] != 0 else nan
    if contrast_out.shape[0] > 0:
        for c in range(W):
            contrast_out[m, c] = con[s, c]
    if unc_out.shape[0] > 0:
        for c in range(W):
            unc_out[m, c] = np.float32(wd[s, c]) * unc_k32 if vf[c] != 0 else np.float32(np.nan)


# --- the kernels ------------------------------------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def _block_rows(blk, nblocks, H, A):
    """Row ranges of one block: outputs ``[r0, r1)``, stage A ``[a_lo, a_hi)``, ``valid0`` ``[b_lo, b_hi)``."""
    r0 = blk * H // nblocks
    r1 = (blk + 1) * H // nblocks
    halo = SPILL_HALF + A
    return r0, r1, max(0, r0 - halo), min(H, r1 + halo), max(0, r0 - A), min(H, r1 + A), halo


@njit(cache=True, error_model="numpy")
def _pipeline_buffers(A, W):
    """One block's :class:`Ring`: the ring buffers of the pipeline (``RING`` rows each) and its row scratch."""
    return Ring(
        np.empty((RING, W), np.float32),
        np.empty((RING, W), np.uint8),
        np.empty((RING, W), np.float32),
        np.empty((A, RING, W), np.int32),
        np.empty((RING, W), np.int32),
        np.empty((RING, W), np.uint8),
        np.empty((RING, W), np.uint8),
        np.empty(W, np.uint8),
        np.empty(W, np.float32),
        np.empty(W, np.float32),
    )


@njit(cache=True, error_model="numpy")
def _stages_after_a(i, H, W, A, rows, ring, masks, t2, out):
    """The pipeline behind stage A once row ``i`` is in: spill (row ``i - SPILL_HALF``), jumps, outputs (row
    ``i - halo``); ``rows`` is the block's :func:`_block_rows`."""
    r0, r1, _, _, b_lo, b_hi, halo = rows
    jump_on = masks.jump_on
    j = i - SPILL_HALF
    if b_lo <= j < b_hi:
        _stage_b(j, H, W, ring, masks)
    k = j - 1
    m = i - halo
    if A == 1:
        if r0 <= m < r1:
            _stage_final(m, H, W, A, ring.v0, ring, jump_on, t2, out, masks.uncertainty_k32)
    else:
        if r0 - 1 <= k < r1 + 1 and 0 <= k < H:
            _stage_jump(k, H, W, ring.v0, ring.v1, ring.s2, 0, jump_on, t2)
        if r0 <= m < r1:
            _stage_final(m, H, W, A, ring.v1, ring, jump_on, t2, out, masks.uncertainty_k32)


@njit(parallel=True, cache=True, error_model="numpy")
def gray_batch_kernel(stack, layout, cls, masks, nblocks, out):
    """Decode a (T, H, W) stack into ``out`` (:class:`Outputs`) in ``nblocks`` blocks of rows.

    ``layout`` (:class:`Layout`) has 1 or 2 axes; ``cls`` is a :class:`Classify`, ``masks`` a :class:`Masks`.
    """
    H = stack.shape[1]
    W = stack.shape[2]
    A = layout.nbits.shape[0]
    t2 = _jump_limit2(masks.jump_limit_px)
    want_wd = out.uncertainty.shape[0] > 0
    thr = cls.threshold
    for blk in prange(nblocks):
        rows = _block_rows(blk, nblocks, H, A)
        a_lo, a_hi, halo = rows[2], rows[3], rows[6]
        ring = _pipeline_buffers(A, W)
        scratch = _block_scratch(layout, W)
        thr_g = np.full((1, 1, W), thr)
        for i in range(a_lo, rows[1] + halo):
            if i < a_hi:
                _row_from_stack(stack, i, i & MASK, layout, cls, masks, want_wd, ring, scratch, thr_g, W)
            _stages_after_a(i, H, W, A, rows, ring, masks, t2, out)


@njit(parallel=True, cache=True, error_model="numpy")
def gray_stream_finalize_kernel(white, black, code_acc, ok_acc, layout, masks, nblocks, out):
    """The streaming decoder's last step: contrast, masks and outputs from the accumulated (binary) codes.

    ``code_acc (A, H, W)`` int32 and ``ok_acc (H, W)`` uint8 are the accumulators of
    :func:`gray_stream_bit_kernel`; ``layout`` gives the axes' sizes and dropped bits.
    """
    H = white.shape[0]
    W = white.shape[1]
    A = code_acc.shape[0]
    t2 = _jump_limit2(masks.jump_limit_px)
    want_wd = out.uncertainty.shape[0] > 0
    white3 = white.reshape((1, H, W))
    black3 = black.reshape((1, H, W))
    for blk in prange(nblocks):
        rows = _block_rows(blk, nblocks, H, A)
        a_lo, a_hi, halo = rows[2], rows[3], rows[6]
        ring = _pipeline_buffers(A, W)
        for i in range(a_lo, rows[1] + halo):
            if i < a_hi:
                _row_from_state(white3, black3, code_acc, ok_acc, i, i & MASK, layout, masks, want_wd, ring, W)
            _stages_after_a(i, H, W, A, rows, ring, masks, t2, out)


# --- streaming: one bit frame into (H, W) accumulators ----------------------------------------------------------


@njit(cache=True, error_model="numpy")
def _finite_and_row(x_row, inv_row, has_inv, ok_row, W):
    if has_inv:
        for c in range(W):
            ok_row[c] = ok_row[c] & np.uint8(np.isfinite(x_row[c]) & np.isfinite(inv_row[c]))
    else:
        for c in range(W):
            ok_row[c] = ok_row[c] & np.uint8(np.isfinite(x_row[c]))


@njit(cache=True, error_model="numpy")
def _fold_bits(x_row, inv_row, code, W, is_gray):
    """``code = code << 1 | bit`` with ``bit = x > inv`` (Gray: xor with the previous binary bit)."""
    if is_gray:
        for c in range(W):
            b = np.int32(_gt(x_row[c], inv_row[c]))
            code[c] = np.int32(code[c] << 1) | (b ^ (code[c] & np.int32(1)))
    else:
        for c in range(W):
            code[c] = np.int32(code[c] << 1) | np.int32(_gt(x_row[c], inv_row[c]))


@njit(cache=True, error_model="numpy")
def _fold_scalar(x_row, thr, code, W, is_gray):
    """Like :func:`_fold_bits` against one global threshold."""
    if is_gray:
        for c in range(W):
            b = np.int32(x_row[c] > thr)
            code[c] = np.int32(code[c] << 1) | (b ^ (code[c] & np.int32(1)))
    else:
        for c in range(W):
            code[c] = np.int32(code[c] << 1) | np.int32(x_row[c] > thr)


@njit(cache=True, error_model="numpy")
def _fold_bounds(x_row, inv_row, w_row, b_row, has_inv, cls, code, ok_row, W):
    is_gray = cls.is_gray
    m32 = cls.margin32
    hi32 = cls.hi32
    lo32 = cls.lo32
    for c in range(W):
        bit, unc = _classify_bounds(x_row[c], inv_row[c], w_row[c], b_row[c], has_inv, m32, hi32, lo32)
        b = np.int32(bit)
        if is_gray:
            b ^= code[c] & 1
        code[c] = np.int32(code[c] << 1) | b
        if unc:
            ok_row[c] = 0


@njit(cache=True, error_model="numpy")
def _fold_frame(x_row, inv_row, w_row, b_row, thr_row, has_inv, cls, code, ok_row, W):
    """Fold one bit frame (row) into the running binary codes, by method."""
    method = cls.method
    is_gray = cls.is_gray
    if method == INVERSE:
        _fold_bits(x_row, inv_row, code, W, is_gray)
    elif method == PER_PIXEL:
        _fold_bits(x_row, thr_row, code, W, is_gray)
    elif method == GLOBAL:
        _fold_scalar(x_row, cls.threshold, code, W, is_gray)
    else:
        _fold_bounds(x_row, inv_row, w_row, b_row, has_inv, cls, code, ok_row, W)
    if cls.check_finite:
        _finite_and_row(x_row, inv_row, has_inv, ok_row, W)


@njit(parallel=True, cache=True, error_model="numpy")
def gray_stream_bit_kernel(frame, inverse, white, black, has_inverse, cls, code, ok):
    """Fold one bit frame into the accumulators ``code`` (running binary codes) and ``ok`` (per-pixel ok), (H, W).

    ``inverse`` (used when ``has_inverse``), ``white`` and ``black`` are (H, W) frames (any frame where unused);
    ``cls`` is a :class:`Classify`.
    """
    H = frame.shape[0]
    W = frame.shape[1]
    nb = max(1, min(64, H // 8))
    per_pixel = cls.method == PER_PIXEL
    for blk in prange(nb):
        thr_row = np.empty(W, np.float32)
        for r in range(blk * H // nb, (blk + 1) * H // nb):
            if per_pixel:
                for c in range(W):
                    thr_row[c] = (np.float32(white[r, c]) + np.float32(black[r, c])) * np.float32(0.5)
            _fold_frame(frame[r], inverse[r], white[r], black[r], thr_row, has_inverse, cls, code[r], ok[r], W)
