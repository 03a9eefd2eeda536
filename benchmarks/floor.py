"""The memory floor: the least time a task can take just to read its inputs and write its outputs.

A kernel that only moves its bytes once is bounded below by this time, whatever it
computes. Both halves are measured with the fastest of several ways, so the floor is
not flattered by a slow copy loop:

- read: a parallel OR-reduction over the bytes viewed as 64-bit words (both cores) and
  ``np.max`` over the same words; the faster of the two.
- write: a parallel fill of preallocated arrays of the outputs' sizes through 64-bit
  words (ordinary, cache-allocating stores, as every kernel here writes) and
  ``ndarray.fill``; the faster of the two.

Non-temporal (streaming) stores can write faster still, since they skip reading the
destination's cache lines first; no kernel here uses them (numba cannot vectorize them),
so they are reported separately by :func:`write_time_streaming` rather than folded in.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np
from numba import njit, prange, types
from numba.core import cgutils
from numba.extending import intrinsic

__all__ = ["floor_steps", "memory_floor", "read_time", "timed_with_floor", "write_time", "write_time_streaming"]

_BLOCKS = 64


@njit(parallel=True, cache=True)
def _or_words(words):
    n = words.size
    acc = np.zeros(_BLOCKS, np.uint64)
    for b in prange(_BLOCKS):
        m = np.uint64(0)
        for i in range(b * n // _BLOCKS, (b + 1) * n // _BLOCKS):
            m |= words[i]
        acc[b] = m
    r = np.uint64(0)
    for b in range(_BLOCKS):
        r |= acc[b]
    return r


@njit(parallel=True, cache=True)
def _fill_words(words, value):
    n = words.size
    for b in prange(_BLOCKS):
        for i in range(b * n // _BLOCKS, (b + 1) * n // _BLOCKS):
            words[i] = value


@intrinsic
def _store_streaming(typingctx, arr, idx, val):
    """``arr[idx] = val`` as a non-temporal store (LLVM ``!nontemporal``)."""
    sig = types.void(arr, idx, val)

    def codegen(context, builder, signature, args):
        from llvmlite import ir

        a, i, v = args
        aryty = signature.args[0]
        ary = context.make_array(aryty)(context, builder, a)
        ptr = cgutils.get_item_pointer(context, builder, aryty, ary, [i])
        v = context.cast(builder, v, signature.args[2], aryty.dtype)
        store = builder.store(v, ptr)
        store.set_metadata("nontemporal", builder.module.add_metadata([ir.Constant(ir.IntType(32), 1)]))
        return context.get_dummy_value()

    return sig, codegen


@njit(parallel=True, cache=True)
def _fill_words_streaming(words, value):
    n = words.size
    for b in prange(_BLOCKS):
        for i in range(b * n // _BLOCKS, (b + 1) * n // _BLOCKS):
            _store_streaming(words, i, value)


def _words(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(64-bit words, tail bytes)`` of a contiguous array's memory."""
    flat = np.ascontiguousarray(a).reshape(-1).view(np.uint8)
    n = flat.size // 8 * 8
    return flat[:n].view(np.uint64), flat[n:]


def _best(fn, repeat: int) -> float:
    fn()
    best = math.inf
    for _ in range(max(repeat, 1)):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def _read_ways(inputs: list[np.ndarray]) -> tuple[Callable[[], None], Callable[[], None]]:
    """Two ways to read every byte of ``inputs``: a parallel OR over 64-bit words, and ``np.max``."""
    parts = [_words(a) for a in inputs]

    def by_numba() -> None:
        for w, tail in parts:
            _or_words(w)
            if tail.size:
                tail.max()

    def by_numpy() -> None:
        for w, tail in parts:
            if w.size:
                w.max()
            if tail.size:
                tail.max()

    return by_numba, by_numpy


def _write_ways(outputs: list[np.ndarray]) -> tuple[Callable[[], None], Callable[[], None]]:
    """Two ways to write every byte of ``outputs``: a parallel fill of 64-bit words, and ``ndarray.fill``."""
    parts = [_words(a) for a in outputs]
    flats = [np.ascontiguousarray(a).reshape(-1).view(np.uint8) for a in outputs]

    def by_numba() -> None:
        for w, tail in parts:
            _fill_words(w, np.uint64(0x0101010101010101))
            tail[:] = 1

    def by_numpy() -> None:
        for a in flats:
            a.fill(1)

    return by_numba, by_numpy


def read_time(inputs: list[np.ndarray], repeat: int = 20) -> float:
    """Best time (s) to read every byte of ``inputs`` (the faster of a parallel OR and ``np.max``)."""
    return min(_best(fn, repeat) for fn in _read_ways(inputs))


def write_time(outputs: list[np.ndarray], repeat: int = 20) -> float:
    """Best time (s) to write every byte of ``outputs`` with ordinary stores (parallel fill or ``ndarray.fill``)."""
    return min(_best(fn, repeat) for fn in _write_ways(outputs))


def write_time_streaming(outputs: list[np.ndarray], repeat: int = 20) -> float:
    """Best time (s) to write ``outputs`` with non-temporal stores (for reference; no kernel uses them)."""
    parts = [_words(a) for a in outputs]

    def run() -> None:
        for w, tail in parts:
            _fill_words_streaming(w, np.uint64(0x0101010101010101))
            tail[:] = 1

    return _best(run, repeat)


def memory_floor(inputs: list[np.ndarray], outputs: list[np.ndarray], repeat: int = 20) -> float:
    """Best read time of ``inputs`` plus best write time of ``outputs`` (s); outputs are overwritten."""
    return read_time(inputs, repeat) + write_time(outputs, repeat)


def floor_steps(inputs: list[np.ndarray], outputs: list[np.ndarray]) -> tuple[Callable[[], None], Callable[[], None]]:
    """``(read, write)``: the faster way of each (by a quick trial) as a callable, for interleaved timing."""
    read = min(_read_ways(inputs), key=lambda fn: _best(fn, 5))
    write = min(_write_ways(outputs), key=lambda fn: _best(fn, 5))
    return read, write


def timed_with_floor(
    fn: Callable[[], object], inputs: list[np.ndarray], outputs: list[np.ndarray], rounds: int = 30
) -> tuple[float, float]:
    """``(best time of fn, floor)`` (s), measured in alternation round by round.

    A shared or throttled machine runs slower for seconds at a time; alternating the
    task with the two halves of its floor lets such spells slow both alike. The floor
    is also measured on its own (each half alone, as :func:`memory_floor`) and the lower
    of the two is returned: reading right after the task can be slower than reading
    alone, and the floor must not be flattered. ``fn`` must write the same ``outputs``
    (they are overwritten by the floor's write).
    """
    read, write = floor_steps(inputs, outputs)
    fn()
    best = [math.inf, math.inf, math.inf]
    for _ in range(max(rounds, 1)):
        for i, step in enumerate((fn, read, write)):
            t = time.perf_counter()
            step()
            best[i] = min(best[i], time.perf_counter() - t)
    alone = _best(read, rounds) + _best(write, rounds)
    return best[0], min(best[1] + best[2], alone)
