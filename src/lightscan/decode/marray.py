"""M-arrays: generation of pseudo-random arrays with unique windows, and dot-grid window decoding.

:func:`generate_marray` fills an array of ``k`` symbols cell by cell (raster order) with
random symbols such that every complete ``w x w`` window differs from every other in at
least ``d`` cells (Morano et al.'s construction; compiled). :func:`window_table` maps each
window to its array position; :func:`decode_window` finds the array window nearest to an
observed one within the code's correction radius ``(d - 1) // 2``.
"""

from __future__ import annotations

import functools
import itertools

import numpy as np
from numba import njit

from lightscan._core.errors import InputError

__all__ = ["decode_window", "generate_marray", "min_window_distance", "window_table"]

#: Random restarts of the greedy construction before it gives up.
MAX_ATTEMPTS = 5
#: Steps of the backtracking search per cell before a restart.
BUDGET = 20


@njit(cache=True)
def _fill(
    rows: int, cols: int, k: int, w: int, d: int, orders: np.ndarray, budget: int
) -> np.ndarray:  # pragma: no cover - compiled
    """Backtracking fill in raster order; ``grid[0, 0] == -1`` when the step budget runs out."""
    grid = np.full((rows, cols), -1, dtype=np.int64)
    n_win = (rows - w + 1) * (cols - w + 1)
    windows = np.zeros((n_win, w * w), dtype=np.int64)
    tried = np.zeros(rows * cols, dtype=np.int64)
    cand = np.zeros(w * w, dtype=np.int64)
    n = 0
    p = 0
    steps = 0
    while p < rows * cols:
        steps += 1
        if steps > budget:
            grid[0, 0] = -1
            return grid
        i, j = p // cols, p % cols
        if tried[p] == k:  # every symbol failed here: back to the previous cell
            tried[p] = 0
            grid[i, j] = -1
            p -= 1
            if p < 0:
                grid[0, 0] = -1
                return grid
            ip, jp = p // cols, p % cols
            if ip >= w - 1 and jp >= w - 1:
                n -= 1
            continue
        grid[i, j] = orders[p, tried[p]]
        tried[p] += 1
        if i >= w - 1 and j >= w - 1:
            q = 0
            for a in range(w):
                for b in range(w):
                    cand[q] = grid[i - w + 1 + a, j - w + 1 + b]
                    q += 1
            ok = True
            for m in range(n):
                diff = 0
                for q in range(w * w):
                    if windows[m, q] != cand[q]:
                        diff += 1
                        if diff >= d:
                            break
                if diff < d:
                    ok = False
                    break
            if not ok:
                continue
            windows[n] = cand
            n += 1
        p += 1
    return grid


def generate_marray(
    rows: int, cols: int, n_symbols: int, window: int, min_distance: int, variant: int = 0
) -> np.ndarray:
    """``(rows, cols)`` int64 array of symbols ``0..n_symbols-1`` whose ``window x window`` windows are >= ``min_distance`` apart.

    Parameters
    ----------
    rows, cols : int
        Array size (cells), each at least ``window``.
    n_symbols : int
        Alphabet size ``k`` (>= 2).
    window : int
        Window side ``w`` (>= 2).
    min_distance : int
        Least Hamming distance between any two windows (>= 1; 1 = merely unique).
    variant : int
        Which array: the construction is random, ``variant`` picks its random stream.

    Raises
    ------
    InputError
        For invalid sizes, or when no array is found (ask for fewer cells, a larger
        window, more symbols or a smaller distance).
    """
    for value, name, lo in ((rows, "rows", window), (cols, "cols", window), (n_symbols, "n_symbols", 2),
                            (window, "window", 2), (min_distance, "min_distance", 1), (variant, "variant", 0)):  # fmt: skip
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo:
            raise InputError(f"{name}: expected an integer >= {lo}, got {value!r}")
    if min_distance > window * window:
        raise InputError(f"min_distance: expected at most window**2 = {window * window}, got {min_distance}")
    return _generate_cached(int(rows), int(cols), int(n_symbols), int(window), int(min_distance), int(variant)).copy()


@functools.lru_cache(maxsize=8)
def _generate_cached(rows: int, cols: int, n_symbols: int, window: int, min_distance: int, variant: int) -> np.ndarray:
    """The search of :func:`generate_marray` (remembered: a full-size array takes seconds)."""
    gen = np.random.default_rng(variant)
    for _ in range(MAX_ATTEMPTS):
        orders = np.argsort(gen.random((rows * cols, n_symbols)), axis=1).astype(np.int64)
        grid = _fill(rows, cols, n_symbols, window, min_distance, orders, BUDGET * rows * cols)
        if grid[0, 0] >= 0:
            grid.setflags(write=False)
            return grid
    raise InputError(
        f"min_distance: no {rows}x{cols} array of {n_symbols} symbols with {window}x{window} windows "
        f"{min_distance} apart found; use fewer cells, a larger window, more symbols or a smaller distance"
    )


def _windows(grid: np.ndarray, window: int) -> np.ndarray:
    view = np.lib.stride_tricks.sliding_window_view(grid, (window, window))
    return view.reshape(view.shape[0], view.shape[1], window * window)


def min_window_distance(grid: np.ndarray, window: int) -> int:
    """Least Hamming distance between two ``window x window`` windows of ``grid`` (checks :func:`generate_marray`)."""
    flat = _windows(np.asarray(grid), window).reshape(-1, window * window)
    best = window * window
    for i in range(len(flat) - 1):
        best = min(best, int((flat[i + 1 :] != flat[i]).sum(axis=1).min()))
    return best


def window_table(grid: np.ndarray, window: int) -> dict[bytes, tuple[int, int]]:
    """Map of every window (its symbols, row-major, as bytes of int8) to its top-left cell ``(row, col)``."""
    wins = _windows(np.asarray(grid), window).astype(np.int8)
    return {wins[i, j].tobytes(): (i, j) for i in range(wins.shape[0]) for j in range(wins.shape[1])}


def decode_window(
    observed: np.ndarray, table: dict[bytes, tuple[int, int]], n_symbols: int, radius: int
) -> tuple[int, int, int] | None:
    """Top-left cell and distance ``(row, col, errors)`` of the array window nearest to ``observed``.

    Searches all words within ``radius`` symbol errors of ``observed`` (int, row-major);
    returns ``None`` when none or more than one array window lies at the smallest distance.
    """
    obs = np.asarray(observed, dtype=np.int8)
    hit = table.get(obs.tobytes())
    if hit is not None:
        return hit[0], hit[1], 0
    if radius < 1:
        return None
    for r in range(1, radius + 1):
        found: list[tuple[int, int]] = []
        for where in itertools.combinations(range(len(obs)), r):
            for values in itertools.product(range(1, n_symbols), repeat=r):
                word = obs.copy()
                for q, v in zip(where, values, strict=True):
                    word[q] = (int(obs[q]) + v) % n_symbols
                cell = table.get(word.tobytes())
                if cell is not None:
                    found.append(cell)
        if len(found) == 1:
            return found[0][0], found[0][1], r
        if len(found) > 1:
            return None
    return None
