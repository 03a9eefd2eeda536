"""Numba kernels for binary / Gray-code decoding: one pass over the stack, masks fused.

The batch kernel :func:`gray_batch_kernel` works on blocks of rows (one ``prange``
iteration per block, so both cores share the image). Inside a block the rows go
through a rolling pipeline of ring buffers ``RING`` rows deep, so every intermediate
lives in cache and no full-size temporary is made:

- stage A (row ``i``): classification of every bit frame, Gray -> binary, code range,
  contrast and the contrast mask, the stripe centre per axis, and the horizontal
  5-pixel maximum of the masked contrast (first half of the separable 5x5 dilation of
  :func:`lightscan.decode.filters.spill_mask`);
- stage B (row ``i - 2``): vertical maximum -> spill mask -> ``valid0``;
- stages C1, C2 (rows ``i - 3``, ``i - 4``): the jump mask of the first, then the second
  axis (sequential like :meth:`GrayCodeCodec.decode`, which masks with the first axis's
  result before testing the second);
- output (row ``i - 4``): coordinates (NaN where invalid), valid, contrast, uncertainty.

Blocks recompute ``HALO`` rows on each side (stage A only), so blocks are independent.

Every comparison and every float32 operation is the one of the NumPy reference
(``patterns/gray.py`` + ``decode/binarize.py`` + ``decode/filters.py``), in the same
precision and order, without ``fastmath`` (no FMA contraction), so the result is
identical bit for bit.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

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
HALO = 4  # rows of stage A a block computes beyond each of its ends
SPILL_HALF = 2  # half the spill window (5 px)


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


@njit(cache=True, error_model="numpy")
def _finish_axis(code, size, drop, co_row, wd_row, ok_row, first, W):
    """Range check, stripe centre and width from the decoded codes of one row."""
    top = size - 1
    extra = (1 << drop) - 1
    for c in range(W):
        start = code[c] << drop
        end = min(start + extra, top)
        co_row[c] = (start + end) * 0.5
        width = end - start + 1
        if first:
            wd_row[c] = width
        else:
            wd_row[c] = max(wd_row[c], width)
        ok_row[c] = ok_row[c] & (start < size)


@njit(cache=True, error_model="numpy")
def _hmax_row(con_row, okc_row, mrow, hm_row, W):
    """Horizontal max over 5 px (clipped) of the masked contrast ``where(okc, con, 0)``."""
    for c in range(W):
        mrow[c] = con_row[c] if okc_row[c] != 0 else np.float32(0.0)
    for c in range(SPILL_HALF, W - SPILL_HALF):
        hm_row[c] = max(max(max(mrow[c - 2], mrow[c - 1]), max(mrow[c], mrow[c + 1])), mrow[c + 2])
    for c in (0, 1, W - 2, W - 1):
        if 0 <= c < W and (c < SPILL_HALF or c >= W - SPILL_HALF):
            lo = max(0, c - SPILL_HALF)
            hi = min(W, c + SPILL_HALF + 1)
            m = mrow[lo]
            for q in range(lo + 1, hi):
                m = max(m, mrow[q])
            hm_row[c] = m


@njit(cache=True, error_model="numpy")
def _stage_b(j, H, W, con, okc, okr, hm, v0, spill_on, ratio32, vrow):
    """``valid0`` of row ``j``: per-pixel ok and not spill-lit."""
    s = j & MASK
    if not spill_on:
        for c in range(W):
            v0[s, c] = okc[s, c] & okr[s, c]
        return
    lo = max(0, j - SPILL_HALF)
    hi = min(H, j + SPILL_HALF + 1)
    if hi - lo == 2 * SPILL_HALF + 1:
        h0 = hm[lo & MASK]
        h1 = hm[(lo + 1) & MASK]
        h2 = hm[(lo + 2) & MASK]
        h3 = hm[(lo + 3) & MASK]
        h4 = hm[(lo + 4) & MASK]
        for c in range(W):
            m = max(max(max(h0[c], h1[c]), max(h2[c], h3[c])), h4[c])
            spill = con[s, c] < ratio32 * m
            v0[s, c] = okc[s, c] & okr[s, c] & np.uint8(not spill)
        return
    for c in range(W):
        vrow[c] = hm[lo & MASK, c]
    for q in range(lo + 1, hi):
        sq = q & MASK
        for c in range(W):
            vrow[c] = max(vrow[c], hm[sq, c])
    for c in range(W):
        spill = con[s, c] < ratio32 * vrow[c]
        v0[s, c] = okc[s, c] & okr[s, c] & np.uint8(not spill)


@njit(cache=True, error_model="numpy")
def _stage_jump(k, H, W, vin, vout, co, axis, active, limit):
    """``vout = vin & ~jump_mask(co[axis], vin, limit)`` for row ``k``."""
    s = k & MASK
    if not active:
        for c in range(W):
            vout[s, c] = vin[s, c]
        return
    # a missing neighbour is replaced by the pixel itself: |x - x| = 0 never exceeds the limit
    su = (k - 1) & MASK if k > 0 else s
    sd = (k + 1) & MASK if k + 1 < H else s
    cs = co[axis, s]
    cu = co[axis, su]
    cd = co[axis, sd]
    vs = vin[s]
    vu = vin[su]
    vd = vin[sd]
    vo = vout[s]
    for c in range(W):
        x = cs[c]
        bad = ((vu[c] != 0) & (abs(cu[c] - x) > limit)) | ((vd[c] != 0) & (abs(cd[c] - x) > limit))
        vo[c] = vs[c] & np.uint8(not bad)
    for c in range(1, W - 1):
        x = cs[c]
        bad = ((vs[c - 1] != 0) & (abs(cs[c - 1] - x) > limit)) | ((vs[c + 1] != 0) & (abs(cs[c + 1] - x) > limit))
        vo[c] = vo[c] & np.uint8(not bad)
    if W > 1:
        if vs[1] != 0 and abs(cs[1] - cs[0]) > limit:
            vo[0] = 0
        if vs[W - 2] != 0 and abs(cs[W - 2] - cs[W - 1]) > limit:
            vo[W - 1] = 0


@njit(cache=True, error_model="numpy")
def _stage_out(m, W, A, v2, co, con, wd, coord_out, valid_out, contrast_out, unc_out, unc_k32):
    """Write row ``m`` of the outputs (coordinates NaN where invalid)."""
    s = m & MASK
    for c in range(W):
        valid_out[m, c] = v2[s, c] != 0
    for a in range(A):
        for c in range(W):
            coord_out[a, m, c] = co[a, s, c] if v2[s, c] != 0 else np.nan
    if contrast_out.shape[0] > 0:
        for c in range(W):
            contrast_out[m, c] = con[s, c]
    if unc_out.shape[0] > 0:
        for c in range(W):
            unc_out[m, c] = np.float32(wd[s, c]) * unc_k32 if v2[s, c] != 0 else np.float32(np.nan)


@njit(cache=True, error_model="numpy")
def _fold_bits(x_row, inv_row, code, W, is_gray):
    """``code = code << 1 | bit`` with ``bit = x > inv`` (Gray: xor with the previous binary bit)."""
    if is_gray:
        for c in range(W):
            b = np.int32(x_row[c] > inv_row[c])
            code[c] = (code[c] << 1) | (b ^ (code[c] & 1))
    else:
        for c in range(W):
            code[c] = (code[c] << 1) | np.int32(x_row[c] > inv_row[c])


@njit(cache=True, error_model="numpy")
def _fold_scalar(x_row, thr, code, W, is_gray):
    """Like :func:`_fold_bits` against one global threshold."""
    if is_gray:
        for c in range(W):
            b = np.int32(x_row[c] > thr)
            code[c] = (code[c] << 1) | (b ^ (code[c] & 1))
    else:
        for c in range(W):
            code[c] = (code[c] << 1) | np.int32(x_row[c] > thr)


@njit(cache=True, error_model="numpy")
def _fold_bounds(x_row, inv_row, w_row, b_row, has_inv, m32, hi32, lo32, code, ok_row, W, is_gray):
    for c in range(W):
        bit, unc = _classify(x_row[c], inv_row[c], w_row[c], b_row[c], BOUNDS, has_inv, 0.0, m32, hi32, lo32)
        b = np.int32(bit)
        if is_gray:
            b ^= code[c] & 1
        code[c] = (code[c] << 1) | b
        if unc:
            ok_row[c] = 0


@njit(cache=True, error_model="numpy")
def _check_finite_row(x_row, inv_row, has_inv, ok_row, W):
    for c in range(W):
        fin = np.isfinite(x_row[c]) and (not has_inv or np.isfinite(inv_row[c]))
        ok_row[c] = ok_row[c] & np.uint8(fin)


@njit(cache=True, error_model="numpy")
def _fold_frame(x_row, inv_row, w_row, b_row, thr_row, has_inv, method, thr, m32, hi32, lo32, check_finite,
                code, ok_row, W, is_gray):  # fmt: skip
    """Fold one bit frame (row) into the running codes, by method."""
    if method == INVERSE:
        _fold_bits(x_row, inv_row, code, W, is_gray)
    elif method == PER_PIXEL:
        _fold_bits(x_row, thr_row, code, W, is_gray)
    elif method == GLOBAL:
        _fold_scalar(x_row, thr, code, W, is_gray)
    else:
        _fold_bounds(x_row, inv_row, w_row, b_row, has_inv, m32, hi32, lo32, code, ok_row, W, is_gray)
    if check_finite:
        _check_finite_row(x_row, inv_row, has_inv, ok_row, W)


@njit(cache=True, error_model="numpy")
def _row_from_stack(
    stack, i, W, white_i, black_i, bit_idx, inv_idx, nbits, sizes, method, is_gray, drop, thr, m32, hi32, lo32,
    min_c32, check_finite, s, con, okc, okr, co, wd, code, thr_row,
):  # fmt: skip
    """Stage A from the capture stack (row ``i`` into ring slot ``s``)."""
    w_row = stack[white_i, i]
    b_row = stack[black_i, i]
    for c in range(W):
        w32 = np.float32(w_row[c])
        b32 = np.float32(b_row[c])
        cv = w32 - b32
        con[s, c] = cv
        okc[s, c] = np.uint8(cv >= min_c32)
        okr[s, c] = 1
        thr_row[c] = (w32 + b32) * np.float32(0.5)
    A = nbits.shape[0]
    for a in range(A):
        for c in range(W):
            code[c] = 0
        for k in range(nbits[a]):
            f = bit_idx[a, k]
            g = inv_idx[a, k]
            has_inv = g >= 0
            x_row = stack[f, i]
            inv_row = stack[g if has_inv else f, i]
            _fold_frame(x_row, inv_row, w_row, b_row, thr_row, has_inv, method, thr, m32, hi32, lo32, check_finite,
                        code, okr[s], W, is_gray)  # fmt: skip
        _finish_axis(code, sizes[a], drop, co[a, s], wd[s], okr[s], a == 0, W)


@njit(cache=True, error_model="numpy")
def _row_from_state(
    white, black, code_acc, ok_acc, i, W, sizes, drop, min_c32, s, con, okc, okr, co, wd
):  # fmt: skip
    """Stage A of the streaming decoder: the codes are accumulated already."""
    for c in range(W):
        cv = np.float32(white[i, c]) - np.float32(black[i, c])
        con[s, c] = cv
        okc[s, c] = np.uint8(cv >= min_c32)
        okr[s, c] = ok_acc[i, c]
    A = code_acc.shape[0]
    for a in range(A):
        _finish_axis(code_acc[a, i], sizes[a], drop, co[a, s], wd[s], okr[s], a == 0, W)


@njit(parallel=True, cache=True, error_model="numpy")
def gray_batch_kernel(
    stack, white_i, black_i, bit_idx, inv_idx, nbits, sizes, method, is_gray, drop, thr, m32, hi32, lo32, min_c32,
    check_finite, spill_on, ratio32, jump_on, limit, unc_k32, nblocks, coord_out, valid_out, contrast_out, unc_out,
):  # fmt: skip
    """Decode a (T, H, W) stack into ``coord_out (A, H, W)``, ``valid_out (H, W)`` and optional maps.

    ``contrast_out`` / ``unc_out`` of shape (0, 0) are not written.
    """
    H = stack.shape[1]
    W = stack.shape[2]
    A = nbits.shape[0]
    for blk in prange(nblocks):
        r0 = blk * H // nblocks
        r1 = (blk + 1) * H // nblocks
        con = np.empty((RING, W), np.float32)
        okc = np.empty((RING, W), np.uint8)
        okr = np.empty((RING, W), np.uint8)
        hm = np.empty((RING, W), np.float32)
        co = np.empty((A, RING, W), np.float64)
        wd = np.empty((RING, W), np.int32)
        v0 = np.empty((RING, W), np.uint8)
        v1 = np.empty((RING, W), np.uint8)
        v2 = np.empty((RING, W), np.uint8)
        code = np.empty(W, np.int32)
        thr_row = np.empty(W, np.float32)
        mrow = np.empty(W, np.float32)
        vrow = np.empty(W, np.float32)
        a_lo = max(0, r0 - HALO)
        a_hi = min(H, r1 + HALO)
        b_lo = max(0, r0 - 2)
        b_hi = min(H, r1 + 2)
        c_lo = max(0, r0 - 1)
        c_hi = min(H, r1 + 1)
        for i in range(a_lo, r1 + HALO):
            if i < a_hi:
                s = i & MASK
                _row_from_stack(
                    stack, i, W, white_i, black_i, bit_idx, inv_idx, nbits, sizes, method, is_gray, drop, thr,
                    m32, hi32, lo32, min_c32, check_finite, s, con, okc, okr, co, wd, code, thr_row,
                )  # fmt: skip
                if spill_on:
                    _hmax_row(con[s], okc[s], mrow, hm[s], W)
            j = i - 2
            if b_lo <= j < b_hi:
                _stage_b(j, H, W, con, okc, okr, hm, v0, spill_on, ratio32, vrow)
            k = i - 3
            if c_lo <= k < c_hi:
                _stage_jump(k, H, W, v0, v1, co, 0, jump_on, limit)
            m = i - 4
            if r0 <= m < r1:
                _stage_jump(m, H, W, v1, v2, co, 1, jump_on and A > 1, limit)
                _stage_out(m, W, A, v2, co, con, wd, coord_out, valid_out, contrast_out, unc_out, unc_k32)


@njit(parallel=True, cache=True, error_model="numpy")
def gray_stream_finalize_kernel(
    white, black, code_acc, ok_acc, sizes, drop, min_c32, spill_on, ratio32, jump_on, limit, unc_k32, nblocks,
    coord_out, valid_out, contrast_out, unc_out,
):  # fmt: skip
    """The streaming decoder's last step: contrast, masks and outputs from the accumulated codes."""
    H = white.shape[0]
    W = white.shape[1]
    A = code_acc.shape[0]
    for blk in prange(nblocks):
        r0 = blk * H // nblocks
        r1 = (blk + 1) * H // nblocks
        con = np.empty((RING, W), np.float32)
        okc = np.empty((RING, W), np.uint8)
        okr = np.empty((RING, W), np.uint8)
        hm = np.empty((RING, W), np.float32)
        co = np.empty((A, RING, W), np.float64)
        wd = np.empty((RING, W), np.int32)
        v0 = np.empty((RING, W), np.uint8)
        v1 = np.empty((RING, W), np.uint8)
        v2 = np.empty((RING, W), np.uint8)
        mrow = np.empty(W, np.float32)
        vrow = np.empty(W, np.float32)
        a_lo = max(0, r0 - HALO)
        a_hi = min(H, r1 + HALO)
        b_lo = max(0, r0 - 2)
        b_hi = min(H, r1 + 2)
        c_lo = max(0, r0 - 1)
        c_hi = min(H, r1 + 1)
        for i in range(a_lo, r1 + HALO):
            if i < a_hi:
                s = i & MASK
                _row_from_state(white, black, code_acc, ok_acc, i, W, sizes, drop, min_c32, s, con, okc, okr, co, wd)
                if spill_on:
                    _hmax_row(con[s], okc[s], mrow, hm[s], W)
            j = i - 2
            if b_lo <= j < b_hi:
                _stage_b(j, H, W, con, okc, okr, hm, v0, spill_on, ratio32, vrow)
            k = i - 3
            if c_lo <= k < c_hi:
                _stage_jump(k, H, W, v0, v1, co, 0, jump_on, limit)
            m = i - 4
            if r0 <= m < r1:
                _stage_jump(m, H, W, v1, v2, co, 1, jump_on and A > 1, limit)
                _stage_out(m, W, A, v2, co, con, wd, coord_out, valid_out, contrast_out, unc_out, unc_k32)


@njit(parallel=True, cache=True, error_model="numpy")
def gray_stream_bit_kernel(
    frame, inverse, white, black, has_inverse, method, is_gray, thr, m32, hi32, lo32, check_finite, code, ok
):  # fmt: skip
    """Fold one bit frame into the accumulators ``code`` (running codes) and ``ok`` (per-pixel ok), all (H, W)."""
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
