"""Stripe-boundary detection along camera rows (compiled): where the binary code of a pixel changes.

:func:`find_row_boundaries` scans each camera row of normalized frames
``n_t = (I_t - I_black) / (I_white - I_black)`` (bit ``t`` of a pixel's code is
``n_t > 0.5``) for transitions between two runs of constant code at least ``min_run`` px
long, with no unlit pixel between them. Each transition is reported with the codes of the
runs on its left and right and the sub-pixel column where the frames that change across it
cross 0.5 (linear interpolation between the two pixels where their bit flips, averaged over
those frames).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["boundary_sigma_px", "find_row_boundaries"]


@njit(cache=True, error_model="numpy")
def _scan(norm: np.ndarray, lit: np.ndarray, min_run: int, out: np.ndarray) -> int:  # pragma: no cover - compiled
    n_frames, h, w = norm.shape
    count = 0
    codes = np.empty(w, dtype=np.int64)
    starts = np.empty(w + 1, dtype=np.int64)
    for y in range(h):
        for x in range(w):
            if not lit[y, x]:
                codes[x] = -1
                continue
            c = 0
            for t in range(n_frames):
                if norm[t, y, x] > 0.5:
                    c |= 1 << t
            codes[x] = c
        # runs
        n_runs = 0
        for x in range(w):
            if x == 0 or codes[x] != codes[x - 1]:
                starts[n_runs] = x
                n_runs += 1
        starts[n_runs] = w
        prev_end = -1
        prev_code = -1
        for r in range(n_runs):
            s, e = starts[r], starts[r + 1] - 1
            c = codes[s]
            if c < 0:
                prev_end = -1
                continue
            if e - s + 1 < min_run:
                continue
            if prev_end >= 0 and c != prev_code:
                # no unlit pixel in between
                gap_ok = True
                for x in range(prev_end + 1, s):
                    if codes[x] < 0:
                        gap_ok = False
                if gap_ok and count < out.shape[0]:
                    diff = c ^ prev_code
                    total = 0.0
                    n_cross = 0
                    for t in range(n_frames):
                        if not (diff >> t) & 1:
                            continue
                        left_on = (prev_code >> t) & 1
                        for x in range(prev_end, s):
                            a = norm[t, y, x] > 0.5
                            b = norm[t, y, x + 1] > 0.5
                            if a == (left_on == 1) and b != a:
                                na, nb = norm[t, y, x], norm[t, y, x + 1]
                                total += x + (0.5 - na) / (nb - na)
                                n_cross += 1
                                break
                    if n_cross > 0:
                        out[count, 0] = y
                        out[count, 1] = total / n_cross
                        out[count, 2] = prev_code
                        out[count, 3] = c
                        out[count, 4] = n_cross
                        count += 1
            prev_end = e
            prev_code = c
    return count


def find_row_boundaries(norm: np.ndarray, lit: np.ndarray, min_run: int = 2) -> np.ndarray:
    """Code transitions along the rows of normalized frames.

    Parameters
    ----------
    norm : (T, H, W) float32
        ``(I_t - I_black) / (I_white - I_black)`` per frame (T <= 62).
    lit : (H, W) bool
        Pixels to use (others break runs).
    min_run : int
        Shortest run of constant code (px) on either side of a transition.

    Returns
    -------
    (n, 5) float64
        Per transition: row, sub-pixel column (px, pixel centres at integers), left code,
        right code (bit ``t`` = frame ``t`` on), frames that cross there.
    """
    norm = np.ascontiguousarray(norm, dtype=np.float32)
    lit = np.ascontiguousarray(lit, dtype=np.bool_)
    out = np.empty((norm.shape[1] * norm.shape[2] // 2 + 1, 5), dtype=np.float64)
    n = _scan(norm, lit, int(min_run), out)
    return out[:n].copy()


def boundary_sigma_px(
    frames: np.ndarray,
    white: np.ndarray,
    black: np.ndarray,
    found: np.ndarray,
    electrons_per_dn: float,
    read_noise_dn: float,
) -> np.ndarray:
    """First-order standard deviation (camera px) of each boundary column of :func:`find_row_boundaries`.

    Each frame that changes across the boundary gives ``x_t = x0 + (0.5 - n_a) / (n_b - n_a)``
    between the pixels ``x0 = floor(x)`` and ``x0 + 1``; the boundary column is their mean.
    The frames' own noise averages over them, the references' noise is shared; the noise of
    a pixel at level ``L`` DN is ``L / electrons_per_dn + read_noise_dn**2 + 1/12`` DN^2.

    Parameters
    ----------
    frames : (T, H, W) float
        The code frames (DN).
    white, black : (H, W) float
        The references (DN).
    found : (n, 5) float
        Transitions from :func:`find_row_boundaries`.
    electrons_per_dn, read_noise_dn : float
        The camera's conversion gain (e-/DN) and read noise (DN).

    Returns
    -------
    (n,) float64
        NaN where a crossing pair has no contrast.
    """
    rows = found[:, 0].astype(np.int64)
    xc = found[:, 1]
    diff = found[:, 2].astype(np.int64) ^ found[:, 3].astype(np.int64)
    w = frames.shape[2]
    x0 = np.clip(np.floor(xc).astype(np.int64), 0, w - 2)

    def var(level: np.ndarray) -> np.ndarray:
        return np.maximum(level, 0.0) / electrons_per_dn + read_noise_dn**2 + 1.0 / 12.0

    ca = white[rows, x0] - black[rows, x0]
    cb = white[rows, x0 + 1] - black[rows, x0 + 1]
    m = np.zeros(len(xc))
    own = np.zeros(len(xc))
    wa = np.zeros(len(xc))
    ba = np.zeros(len(xc))
    wb = np.zeros(len(xc))
    bb = np.zeros(len(xc))
    with np.errstate(divide="ignore", invalid="ignore"):
        for t in range(frames.shape[0]):
            on = ((diff >> t) & 1).astype(bool)
            ia, ib = frames[t, rows, x0], frames[t, rows, x0 + 1]
            na, nb = (ia - black[rows, x0]) / ca, (ib - black[rows, x0 + 1]) / cb
            delta = nb - na
            f = (0.5 - na) / delta
            da = np.where(on, -(1.0 - f) / delta, 0.0)
            db = np.where(on, -f / delta, 0.0)
            m += on
            own += da**2 * var(ia) / ca**2 + db**2 * var(ib) / cb**2
            wa += da * (-na / ca)
            ba += da * ((na - 1.0) / ca)
            wb += db * (-nb / cb)
            bb += db * ((nb - 1.0) / cb)
        shared = (
            wa**2 * var(white[rows, x0])
            + ba**2 * var(black[rows, x0])
            + wb**2 * var(white[rows, x0 + 1])
            + bb**2 * var(black[rows, x0 + 1])
        )
        sigma = np.sqrt(own + shared) / m
    return np.where(np.isfinite(sigma), sigma, np.nan)
