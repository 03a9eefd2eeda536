"""De Bruijn sequences and the alignment of observed stripe edges to them (compiled).

:func:`de_bruijn` builds the classic cyclic sequence of any alphabet ``k`` and window
``n`` (every length-``n`` word appears exactly once cyclically). :func:`align_edges`
matches a row's observed stripe edges (the colours left and right of each edge) to the
projected edge sequence by local dynamic-programming alignment with substitution,
insertion (a spurious observed edge) and deletion (a projected edge not seen) costs, so
that a broken window (a misread or a missing stripe) costs a few matches instead of the
whole row.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from lightscan._core.errors import InputError

__all__ = ["align_edges", "de_bruijn"]

#: Alignment scores: a matched edge, a substituted one (both colours read wrong), an observed edge with no projected
#: one (insertion) and a projected edge not observed (deletion).
MATCH_SCORE = 2.0
SUBSTITUTION_SCORE = -2.0
INSERTION_SCORE = -2.0
DELETION_SCORE = -1.0
#: Half a match: an edge whose colour on one side only is right.
HALF_MATCH_SCORE = 0.0


def de_bruijn(k: int, n: int) -> np.ndarray:
    """The cyclic De Bruijn sequence B(k, n): ``k**n`` symbols in ``0..k-1``, every length-``n`` word once.

    Built from the Lyndon words of length dividing ``n`` in lexicographic order (the
    FKM algorithm), so it starts with ``n`` zeros.

    Raises
    ------
    InputError
        If ``k < 1``, ``n < 1`` or ``k**n`` exceeds 2**20.

    Examples
    --------
    >>> de_bruijn(2, 3).tolist()
    [0, 0, 0, 1, 0, 1, 1, 1]
    """
    for value, name in ((k, "k"), (n, "n")):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise InputError(f"{name}: expected an integer >= 1, got {value!r}")
    k, n = int(k), int(n)
    if k**n > 2**20:
        raise InputError(f"k, n: expected k**n <= 2**20, got {k}**{n} = {k**n}")
    if k == 1:
        return np.zeros(1, dtype=np.int64)
    a = [0] * (k * n)
    out: list[int] = []

    def db(t: int, p: int) -> None:
        if t > n:
            if n % p == 0:
                out.extend(a[1 : p + 1])
            return
        a[t] = a[t - p]
        db(t + 1, p)
        for j in range(a[t - p] + 1, k):
            a[t] = j
            db(t + 1, t)

    db(1, 1)
    return np.asarray(out, dtype=np.int64)


@njit(cache=True)
def _align(
    obs_left: np.ndarray, obs_right: np.ndarray, proj_left: np.ndarray, proj_right: np.ndarray
) -> np.ndarray:  # pragma: no cover - compiled
    m, n = len(obs_left), len(proj_left)
    score = np.zeros((m + 1, n + 1))
    move = np.zeros((m + 1, n + 1), dtype=np.int8)  # 0 start, 1 diagonal, 2 insertion (up), 3 deletion (left)
    best, bi, bj = 0.0, 0, 0
    for i in range(1, m + 1):
        for j in range(1, n + 1):
            same = (obs_left[i - 1] == proj_left[j - 1]) + (obs_right[i - 1] == proj_right[j - 1])
            if same == 2:
                s = MATCH_SCORE
            elif same == 1:
                s = HALF_MATCH_SCORE
            else:
                s = SUBSTITUTION_SCORE
            d = score[i - 1, j - 1] + s
            up = score[i - 1, j] + INSERTION_SCORE
            left = score[i, j - 1] + DELETION_SCORE
            v, mv = 0.0, 0
            if d > v:
                v, mv = d, 1
            if up > v:
                v, mv = up, 2
            if left > v:
                v, mv = left, 3
            score[i, j] = v
            move[i, j] = mv
            if v > best:
                best, bi, bj = v, i, j
    out = np.full(m, -1, dtype=np.int64)
    i, j = bi, bj
    while i > 0 and j > 0 and move[i, j] != 0:
        mv = move[i, j]
        if mv == 1:
            if obs_left[i - 1] == proj_left[j - 1] and obs_right[i - 1] == proj_right[j - 1]:
                out[i - 1] = j - 1
            i -= 1
            j -= 1
        elif mv == 2:
            i -= 1
        else:
            j -= 1
    return out


def align_edges(
    obs_left: np.ndarray, obs_right: np.ndarray, proj_left: np.ndarray, proj_right: np.ndarray, min_matches: int
) -> np.ndarray:
    """Projected edge index of each observed edge of one run of edges (``-1``: not matched).

    Parameters
    ----------
    obs_left, obs_right : (m,) int
        Colour codes left and right of the observed edges, in camera order.
    proj_left, proj_right : (L,) int
        Colour codes left and right of the projected edges, in projector order.
    min_matches : int
        Fewest consecutive matched edges kept (the code's window: a run of that many
        consecutive edges is unique in the sequence, fewer may fit elsewhere as well).

    Returns
    -------
    (m,) int64
        Index into the projected edges for edges matched with both colours right inside a
        run of ``min_matches`` consecutive matches, ``-1`` for the others (substituted,
        inserted, isolated or outside the alignment).
    """
    ol = np.ascontiguousarray(obs_left, dtype=np.int64)
    orr = np.ascontiguousarray(obs_right, dtype=np.int64)
    if len(ol) == 0:
        return np.zeros(0, dtype=np.int64)
    out = _align(
        ol, orr, np.ascontiguousarray(proj_left, dtype=np.int64), np.ascontiguousarray(proj_right, dtype=np.int64)
    )
    # keep matches in runs of at least min_matches consecutive edges (consecutive observed and projected): such a run
    # is a full window of the code, unique in the sequence; isolated matches amid substitutions may be chance
    keep = np.zeros(len(out), dtype=bool)
    start = 0
    for i in range(1, len(out) + 1):
        if i == len(out) or out[i] < 0 or out[i - 1] < 0 or out[i] != out[i - 1] + 1:
            if i - start >= min_matches and out[start] >= 0:
                keep[start:i] = True
            start = i
    return np.where(keep, out, -1)
