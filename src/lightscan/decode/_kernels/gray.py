"""Numba kernels for binary / Gray-code decoding: one pass over the stack, masks fused.

The batch kernel :func:`gray_batch_kernel` works on blocks of rows (one ``prange``
iteration per block, so both cores share the image). Inside a block the rows go
through a rolling pipeline of ring buffers ``RING`` rows deep, so every intermediate
lives in cache and no full-size temporary is made:

- stage A (row ``i``): contrast and the contrast mask, the horizontal 5-pixel maximum
  of the masked contrast (first half of the separable 5x5 dilation of
  :func:`lightscan.decode.filters.spill_mask`), classification of every bit frame, the
  code, its range check and the stripe centre per axis;
- stage B (row ``i - 2``): vertical maximum -> spill mask -> ``valid0``;
- jump stages (rows ``i - 3`` and, with two axes, ``i - 4``): the jump mask of the
  first, then the second axis (sequential like :meth:`GrayCodeCodec.decode`, which
  masks with the first axis's result before testing the second); the last one writes
  the outputs: coordinates (NaN where invalid), valid, contrast, uncertainty.

Blocks recompute ``2 + A`` rows of stage A on each side (``A`` decoded axes), so
blocks are independent.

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

import numpy as np
from numba import njit, prange, types
from numba.extending import overload

__all__ = [
    "BOUNDS",
    "GLOBAL",
    "HALO",
    "INVERSE",
    "PER_PIXEL",
    "gray_batch_kernel",
    "gray_stream_bit_kernel",
    "gray_stream_finalize_kernel",
]

INVERSE = 0
PER_PIXEL = 1
GLOBAL = 2
BOUNDS = 3

RING = 8  # power of two >= 6 (rows alive in the pipeline)
MASK = RING - 1
HALO = 4  # most rows of stage A a block computes beyond each of its ends (two axes)
SPILL_HALF = 2  # half the spill window (5 px)
GROUP = 8  # bit frames per 8-bit accumulator
_INT32_MAX = 2147483647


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
def _classify(x, inv, w, b, method, has_inverse, thr, m32, hi32, lo32):
    """``(bit, uncertain)`` of one pixel, exactly as :func:`lightscan.decode.binarize.classify`."""
    if method == INVERSE:
        return x > inv, False
    if method == GLOBAL:
        return x > thr, False
    w32 = np.float32(w)
    b32 = np.float32(b)
    if method == PER_PIXEL:
        t32 = (w32 + b32) * np.float32(0.5)
        return np.float64(x) > np.float64(t32), False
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
def _contrast_row(wsrc, wi, bsrc, bi, i, con, ok, s, mrow, min_c32, W):
    """Contrast ``white - black`` (float32) of row ``i``, its mask, and the masked contrast ``where(ok, con, 0)``.

    ``wsrc[wi, i]`` / ``bsrc[bi, i]`` are the white / black rows (3-D indexing: no row views in hot loops).
    """
    for c in range(W):
        cv = np.float32(wsrc[wi, i, c]) - np.float32(bsrc[bi, i, c])
        okc = cv >= min_c32
        con[s, c] = cv
        ok[s, c] = np.uint8(okc)
        mrow[c] = cv if okc else np.float32(0.0)


@njit(cache=True, error_model="numpy")
def _hmax_row(mrow, hm, s, W):
    """Horizontal max over 5 px (clipped) of the masked contrast into ``hm[s]``."""
    # indices written as c + offset with c >= 0 (a negative offset would make numba's wraparound check a gather)
    for c in range(W - 2 * SPILL_HALF):
        hm[s, c + 2] = max(max(max(mrow[c], mrow[c + 1]), max(mrow[c + 2], mrow[c + 3])), mrow[c + 4])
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


# The folds: bits of frames ``f1, f2, ...`` (row ``i``) against ``ys[y1, iy]``, ... (the inverse frames of the
# stack, or a threshold row) shifted into the 8-bit accumulator ``acc[q]`` (MSB first). Gray code: each new bit
# is XORed with the previous binary bit (the accumulator's LSB), so the accumulator holds the binary code.


@njit(cache=True, error_model="numpy")
def _fold4(stack, i, ys, iy, f1, y1, f2, y2, f3, y3, f4, y4, acc, q, is_gray, W):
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
def _fold2(stack, i, ys, iy, f1, y1, f2, y2, acc, q, is_gray, W):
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
def _fold1_bounds(stack, i, f, g, white_i, black_i, m32, hi32, lo32, acc, q, ok, s, is_gray, W):
    """One frame by the "bounds" classification: the bit into ``acc[q]``, uncertain pixels out of ``ok[s]``."""
    has_inv = g >= 0
    gg = g if has_inv else f
    for c in range(W):
        bit, unc = _classify(stack[f, i, c], stack[gg, i, c], stack[white_i, i, c], stack[black_i, i, c], BOUNDS,
                             has_inv, 0.0, m32, hi32, lo32)  # fmt: skip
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
def _fold_axis(stack, i, fidx, gidx, nb, method, ys, is_gray, check_finite, white_i, black_i, m32, hi32, lo32,
               acc, ok, s, W):  # fmt: skip
    """Every bit frame of one axis (row ``i``) into the accumulators ``acc[0 .. (nb + 7) // 8 - 1]``.

    ``ys`` is the stack ("inverse") or a (1, 1, W) threshold row ("per_pixel", "global"); unused for "bounds".
    Group ``q`` holds bits ``8 q .. 8 q + 7``; it starts from the previous group's LSB (the running binary bit of
    the Gray decoding). The shifts push that bit out of a full group; in a short last group of ``g`` bits it
    stays at bit ``g``, where merging (``prev << g | acc``) puts the same bit: no mask needed.
    """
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
                _fold1_bounds(stack, i, fidx[k], gidx[k], white_i, black_i, m32, hi32, lo32, acc, q, ok, s,
                              is_gray, W)  # fmt: skip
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
                    _fold4(stack, i, ys, iy, f1, y1, f2, y2, f3, y3, f4, y4, acc, q, is_gray, W)
                    n = 4
                elif r >= 2:
                    f2 = fidx[k + 1]
                    y2 = (gidx[k + 1] if gidx[k + 1] >= 0 else f2) if from_stack else 0
                    _fold2(stack, i, ys, iy, f1, y1, f2, y2, acc, q, is_gray, W)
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
def _finish_acc(acc, ngroups, g_last, size, drop, s2, a, s, ok, wd, want_wd, first, W):
    """Range check, ``start + end`` (twice the stripe centre, int32) and (``want_wd``) the stripe width, the
    maximum over the axes, from one or two accumulators."""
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
def _row_from_stack(
    stack, i, W, white_i, black_i, bit_idx, inv_idx, nbits, sizes, method, is_gray, drop, m32, hi32, lo32,
    min_c32, check_finite, spill_on, want_wd, s, con, ok, hm, s2, wd, acc, code, thr_pp, thr_g, mrow,
):  # fmt: skip
    """Stage A from the capture stack (row ``i`` into ring slot ``s``)."""
    _contrast_row(stack, white_i, stack, black_i, i, con, ok, s, mrow, min_c32, W)
    if spill_on:
        _hmax_row(mrow, hm, s, W)
    if method == PER_PIXEL:
        _thr_fill(stack, white_i, black_i, i, thr_pp, W)
    A = nbits.shape[0]
    for a in range(A):
        nb = nbits[a]
        if method == PER_PIXEL:
            _fold_axis(stack, i, bit_idx[a], inv_idx[a], nb, method, thr_pp, is_gray, check_finite, white_i,
                       black_i, m32, hi32, lo32, acc, ok, s, W)  # fmt: skip
        elif method == GLOBAL:
            _fold_axis(stack, i, bit_idx[a], inv_idx[a], nb, method, thr_g, is_gray, check_finite, white_i,
                       black_i, m32, hi32, lo32, acc, ok, s, W)  # fmt: skip
        else:
            _fold_axis(stack, i, bit_idx[a], inv_idx[a], nb, method, stack, is_gray, check_finite, white_i,
                       black_i, m32, hi32, lo32, acc, ok, s, W)  # fmt: skip
        ngroups = (nb + GROUP - 1) // GROUP
        g_last = nb - GROUP * (ngroups - 1)
        if ngroups <= 2:
            _finish_acc(acc, ngroups, g_last, sizes[a], drop, s2, a, s, ok, wd, want_wd, a == 0, W)
        else:
            _acc_to_code(acc, ngroups, g_last, code, W)
            _finish_axis(code, sizes[a], drop, s2[a, s], ok[s], wd[s], want_wd, a == 0, W)


@njit(cache=True, error_model="numpy")
def _row_from_state(white3, black3, code_acc, ok_acc, i, W, sizes, drop, min_c32, spill_on, want_wd,
                    s, con, ok, hm, s2, wd, mrow):  # fmt: skip
    """Stage A of the streaming decoder: the (binary) codes are accumulated already."""
    _contrast_row(white3, 0, black3, 0, i, con, ok, s, mrow, min_c32, W)
    if spill_on:
        _hmax_row(mrow, hm, s, W)
    for c in range(W):
        ok[s, c] = ok[s, c] & ok_acc[i, c]
    A = code_acc.shape[0]
    for a in range(A):
        _finish_axis(code_acc[a, i], sizes[a], drop, s2[a, s], ok[s], wd[s], want_wd, a == 0, W)


# --- stage B: spill mask ----------------------------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def _stage_b(j, H, W, con, ok, hm, v0, spill_on, ratio32, vrow):
    """``valid0`` of row ``j``: per-pixel ok and not spill-lit (``con < ratio * max5x5(masked con)``)."""
    s = j & MASK
    if not spill_on:
        for c in range(W):
            v0[s, c] = ok[s, c]
        return
    lo = max(0, j - SPILL_HALF)
    hi = min(H, j + SPILL_HALF + 1)
    if hi - lo == 2 * SPILL_HALF + 1:
        s0 = lo & MASK
        s1 = (lo + 1) & MASK
        s2 = (lo + 2) & MASK
        s3 = (lo + 3) & MASK
        s4 = (lo + 4) & MASK
        for c in range(W):
            m = max(max(max(hm[s0, c], hm[s1, c]), max(hm[s2, c], hm[s3, c])), hm[s4, c])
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
def _stage_final(m, H, W, A, vin, s2, active, t2, vf, con, wd, coord_out, valid_out, contrast_out, unc_out,
                 unc_k32):  # fmt: skip
    """The jump mask of the last axis on row ``m`` (as :func:`_stage_jump`) fused with writing the output rows."""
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
    halo = 2 + A
    return r0, r1, max(0, r0 - halo), min(H, r1 + halo), max(0, r0 - A), min(H, r1 + A), halo


@njit(cache=True, error_model="numpy")
def _pipeline_buffers(A, W):
    """One block's ring buffers of the pipeline (``RING`` rows each) and its row scratch.

    ``(con, ok, hm, s2, wd, v0, v1, vf, mrow, vrow)``: contrast, per-pixel ok, the horizontal
    max of the masked contrast, the stripe sums per axis, the stripe widths, the masks after
    the spill and the first jump stage, the final mask row, and two float rows of scratch.
    """
    return (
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
def _stages_after_a(
    i, H, W, A, r0, r1, b_lo, b_hi, halo, con, ok, hm, v0, v1, vf, s2, wd, vrow, spill_on, ratio32, jump_on, t2,
    coord_out, valid_out, contrast_out, unc_out, unc_k32,
):  # fmt: skip
    """The pipeline behind stage A once row ``i`` is in: spill (row ``i - 2``), jumps, outputs (row ``i - halo``)."""
    j = i - 2
    if b_lo <= j < b_hi:
        _stage_b(j, H, W, con, ok, hm, v0, spill_on, ratio32, vrow)
    k = i - 3
    m = i - halo
    if A == 1:
        if r0 <= m < r1:
            _stage_final(m, H, W, A, v0, s2, jump_on, t2, vf, con, wd, coord_out, valid_out, contrast_out,
                         unc_out, unc_k32)  # fmt: skip
    else:
        if r0 - 1 <= k < r1 + 1 and 0 <= k < H:
            _stage_jump(k, H, W, v0, v1, s2, 0, jump_on, t2)
        if r0 <= m < r1:
            _stage_final(m, H, W, A, v1, s2, jump_on, t2, vf, con, wd, coord_out, valid_out, contrast_out,
                         unc_out, unc_k32)  # fmt: skip


@njit(parallel=True, cache=True, error_model="numpy")
def gray_batch_kernel(
    stack, white_i, black_i, bit_idx, inv_idx, nbits, sizes, method, is_gray, drop, thr, m32, hi32, lo32, min_c32,
    check_finite, spill_on, ratio32, jump_on, limit, unc_k32, nblocks, coord_out, valid_out, contrast_out, unc_out,
):  # fmt: skip
    """Decode a (T, H, W) stack into ``coord_out (A, H, W)``, ``valid_out (H, W)`` and optional maps.

    ``A`` is 1 or 2. ``contrast_out`` / ``unc_out`` of shape (0, 0) are not written.
    """
    H = stack.shape[1]
    W = stack.shape[2]
    A = nbits.shape[0]
    t2 = _jump_limit2(limit)
    want_wd = unc_out.shape[0] > 0
    n_groups = (max(nbits.max(), 1) + GROUP - 1) // GROUP
    for blk in prange(nblocks):
        r0, r1, a_lo, a_hi, b_lo, b_hi, halo = _block_rows(blk, nblocks, H, A)
        con, ok, hm, s2, wd, v0, v1, vf, mrow, vrow = _pipeline_buffers(A, W)
        acc = np.empty((n_groups, W), np.uint8)
        code = np.empty(W, np.int32)
        thr_pp = np.empty((1, 1, W), np.float32)
        thr_g = np.full((1, 1, W), thr)
        for i in range(a_lo, r1 + halo):
            if i < a_hi:
                _row_from_stack(
                    stack, i, W, white_i, black_i, bit_idx, inv_idx, nbits, sizes, method, is_gray, drop,
                    m32, hi32, lo32, min_c32, check_finite, spill_on, want_wd, i & MASK, con, ok, hm, s2, wd,
                    acc, code, thr_pp, thr_g, mrow,
                )  # fmt: skip
            _stages_after_a(
                i, H, W, A, r0, r1, b_lo, b_hi, halo, con, ok, hm, v0, v1, vf, s2, wd, vrow, spill_on, ratio32,
                jump_on, t2, coord_out, valid_out, contrast_out, unc_out, unc_k32,
            )  # fmt: skip


@njit(parallel=True, cache=True, error_model="numpy")
def gray_stream_finalize_kernel(
    white, black, code_acc, ok_acc, sizes, drop, min_c32, spill_on, ratio32, jump_on, limit, unc_k32, nblocks,
    coord_out, valid_out, contrast_out, unc_out,
):  # fmt: skip
    """The streaming decoder's last step: contrast, masks and outputs from the accumulated (binary) codes."""
    H = white.shape[0]
    W = white.shape[1]
    A = code_acc.shape[0]
    t2 = _jump_limit2(limit)
    want_wd = unc_out.shape[0] > 0
    white3 = white.reshape((1, H, W))
    black3 = black.reshape((1, H, W))
    for blk in prange(nblocks):
        r0, r1, a_lo, a_hi, b_lo, b_hi, halo = _block_rows(blk, nblocks, H, A)
        con, ok, hm, s2, wd, v0, v1, vf, mrow, vrow = _pipeline_buffers(A, W)
        for i in range(a_lo, r1 + halo):
            if i < a_hi:
                _row_from_state(white3, black3, code_acc, ok_acc, i, W, sizes, drop, min_c32, spill_on, want_wd,
                                i & MASK, con, ok, hm, s2, wd, mrow)  # fmt: skip
            _stages_after_a(
                i, H, W, A, r0, r1, b_lo, b_hi, halo, con, ok, hm, v0, v1, vf, s2, wd, vrow, spill_on, ratio32,
                jump_on, t2, coord_out, valid_out, contrast_out, unc_out, unc_k32,
            )  # fmt: skip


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
def _fold_bounds(x_row, inv_row, w_row, b_row, has_inv, m32, hi32, lo32, code, ok_row, W, is_gray):
    for c in range(W):
        bit, unc = _classify(x_row[c], inv_row[c], w_row[c], b_row[c], BOUNDS, has_inv, 0.0, m32, hi32, lo32)
        b = np.int32(bit)
        if is_gray:
            b ^= code[c] & 1
        code[c] = np.int32(code[c] << 1) | b
        if unc:
            ok_row[c] = 0


@njit(cache=True, error_model="numpy")
def _fold_frame(x_row, inv_row, w_row, b_row, thr_row, has_inv, method, thr, m32, hi32, lo32, check_finite,
                code, ok_row, W, is_gray):  # fmt: skip
    """Fold one bit frame (row) into the running binary codes, by method."""
    if method == INVERSE:
        _fold_bits(x_row, inv_row, code, W, is_gray)
    elif method == PER_PIXEL:
        _fold_bits(x_row, thr_row, code, W, is_gray)
    elif method == GLOBAL:
        _fold_scalar(x_row, thr, code, W, is_gray)
    else:
        _fold_bounds(x_row, inv_row, w_row, b_row, has_inv, m32, hi32, lo32, code, ok_row, W, is_gray)
    if check_finite:
        _finite_and_row(x_row, inv_row, has_inv, ok_row, W)


@njit(parallel=True, cache=True, error_model="numpy")
def gray_stream_bit_kernel(
    frame, inverse, white, black, has_inverse, method, is_gray, thr, m32, hi32, lo32, check_finite, code, ok
):  # fmt: skip
    """Fold one bit frame into the accumulators ``code`` (running binary codes) and ``ok`` (per-pixel ok), (H, W)."""
    H = frame.shape[0]
    W = frame.shape[1]
    nb = max(1, min(64, H // 8))
    for blk in prange(nb):
        thr_row = np.empty(W, np.float32)
        for r in range(blk * H // nb, (blk + 1) * H // nb):
            if method == PER_PIXEL:
                for c in range(W):
                    thr_row[c] = (np.float32(white[r, c]) + np.float32(black[r, c])) * np.float32(0.5)
            _fold_frame(frame[r], inverse[r], white[r], black[r], thr_row, has_inverse, method, thr, m32, hi32, lo32,
                        check_finite, code[r], ok[r], W, is_gray)  # fmt: skip
