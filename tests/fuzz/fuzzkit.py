"""Input mutation and the fuzz loop shared by the fuzz tests.

Inputs are valid files mutated with a NumPy generator (byte flips, interesting values,
inserts, deletes, truncation, duplication, splicing of two seeds; and for JSON files
field mutations: values replaced with values of other types or out of range, keys
dropped or added). Only lightscan's documented errors may escape a reader; anything
else, and any input taking longer than :data:`PER_INPUT_LIMIT_S`, is a failure.
"""

from __future__ import annotations

import copy
import json
import signal
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lightscan._core.errors import LightscanError

#: Inputs per reader or decoder (the issue asks for at least ten thousand).
N_INPUTS = 10_000
#: A single input taking longer than this is a hang (the largest seeds are a few kB).
PER_INPUT_LIMIT_S = 5.0
_INTERESTING = (0, 1, 0x7F, 0x80, 0xFF, 0x20, 0x0A, 0x30, 0x39, 0x2D)
_JSON_VALUES: tuple[Any, ...] = (
    None,
    True,
    False,
    0,
    -1,
    1,
    2**31,
    2**63,
    -(2**63),
    1e308,
    -1e308,
    1e-308,
    0.5,
    "",
    "x",
    "nan",
    "inf",
    "-1",
    [],
    [0],
    [[1, 2], [3]],
    {},
    {"a": 1},
    "\u00e9\u0000",
    "../../etc",
    "NaN",
)


class _Timeout(Exception):
    pass


def _alarm(signum: int, frame: Any) -> None:
    raise _Timeout


def write_input(path: Path, data: bytes) -> None:
    """Write ``data`` to a fresh file at ``path`` (no truncate-in-place: ext4 flushes those)."""
    path.unlink(missing_ok=True)
    path.write_bytes(data)


def mutate_bytes(data: bytes, rng: np.random.Generator, pool: Sequence[bytes] = ()) -> bytes:
    """One to four random byte-level mutations of ``data``."""
    buf = bytearray(data)
    for _ in range(int(rng.integers(1, 5))):
        op = int(rng.integers(0, 9))
        n = len(buf)
        if op == 0 and n:  # flip bits
            for i in rng.integers(0, n, int(rng.integers(1, 9))):
                buf[i] ^= 1 << int(rng.integers(0, 8))
        elif op == 1 and n:  # interesting byte values
            for i in rng.integers(0, n, int(rng.integers(1, 5))):
                buf[i] = _INTERESTING[int(rng.integers(0, len(_INTERESTING)))]
        elif op == 2:  # insert random bytes
            i = int(rng.integers(0, n + 1))
            buf[i:i] = rng.integers(0, 256, int(rng.integers(1, 17)), dtype=np.uint8).tobytes()
        elif op == 3 and n:  # delete a range
            i = int(rng.integers(0, n))
            del buf[i : i + int(rng.integers(1, max(2, n // 4)))]
        elif op == 4 and n:  # truncate
            del buf[int(rng.integers(0, n)) :]
        elif op == 5 and n:  # duplicate a range
            i = int(rng.integers(0, n))
            j = min(n, i + int(rng.integers(1, 65)))
            buf[i:i] = buf[i:j]
        elif op == 6 and pool:  # splice with another seed
            other = pool[int(rng.integers(0, len(pool)))]
            if other:
                cut = int(rng.integers(0, len(buf) + 1))
                buf = buf[:cut] + other[int(rng.integers(0, len(other))) :]
        elif op == 7 and n:  # overwrite a run of digits with a large or negative number
            i = int(rng.integers(0, n))
            num = str(int(rng.choice([-1, 0, 2**31, 2**64, 10**40]))).encode()
            buf[i : i + len(num)] = num
        elif op == 8 and rng.random() < 0.1:  # all random
            buf = bytearray(rng.integers(0, 256, int(rng.integers(0, 256)), dtype=np.uint8).tobytes())
    return bytes(buf)


def _paths(obj: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = [prefix]
    if isinstance(obj, dict):
        for k, v in obj.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj[:8]):
            out += _paths(v, (*prefix, i))
    return out


def mutate_json(obj: Any, rng: np.random.Generator) -> Any:
    """One to three field-level mutations of JSON data (a deep copy)."""
    obj = copy.deepcopy(obj)
    for _ in range(int(rng.integers(1, 4))):
        paths = [p for p in _paths(obj) if p]
        if not paths:
            return _JSON_VALUES[int(rng.integers(0, len(_JSON_VALUES)))]
        path = paths[int(rng.integers(0, len(paths)))]
        parent = obj
        for k in path[:-1]:
            parent = parent[k]
        key = path[-1]
        op = int(rng.integers(0, 5))
        if op == 0:  # delete
            del parent[key]
        elif op == 1:  # a value of another kind
            parent[key] = copy.deepcopy(_JSON_VALUES[int(rng.integers(0, len(_JSON_VALUES)))])
        elif op == 2 and isinstance(parent[key], (int, float)) and not isinstance(parent[key], bool):
            parent[key] = parent[key] * float(rng.choice([-1.0, 0.0, 1e6, -1e9, 1e-9]))
        elif op == 3 and isinstance(parent, dict):  # an unknown key
            parent[f"extra{int(rng.integers(0, 9))}"] = 1
        elif op == 4 and isinstance(parent[key], list) and parent[key]:
            lst = parent[key]
            if rng.random() < 0.5:
                lst.pop()
            else:
                lst.append(copy.deepcopy(lst[0]))
        else:
            parent[key] = copy.deepcopy(_JSON_VALUES[int(rng.integers(0, len(_JSON_VALUES)))])
    return obj


def json_inputs(seeds: Sequence[Any], n: int, rng: np.random.Generator) -> Iterable[bytes]:
    """``n`` inputs from JSON seeds: half field mutations, half byte mutations of the text."""
    texts = [json.dumps(s, indent=1).encode() for s in seeds]
    for i in range(n):
        k = int(rng.integers(0, len(seeds)))
        if i % 2 == 0:
            try:
                yield json.dumps(mutate_json(seeds[k], rng)).encode()
            except (TypeError, ValueError):
                yield texts[k]
        else:
            yield mutate_bytes(texts[k], rng, texts)


def byte_inputs(seeds: Sequence[bytes], n: int, rng: np.random.Generator) -> Iterable[bytes]:
    """``n`` byte mutations of the seeds (the seeds themselves first)."""
    yield from seeds
    for _ in range(n - len(seeds)):
        yield mutate_bytes(seeds[int(rng.integers(0, len(seeds)))], rng, seeds)


@dataclass
class FuzzReport:
    """What a fuzz run saw: inputs, accepted ones, documented errors, failures."""

    name: str
    n_inputs: int = 0
    accepted: int = 0
    refused: int = 0
    failures: list[str] = field(default_factory=list)
    slowest_s: float = 0.0

    def line(self) -> str:
        return (
            f"fuzz {self.name}: {self.n_inputs} inputs, {self.accepted} accepted, {self.refused} refused with "
            f"lightscan errors, {len(self.failures)} unexpected, slowest {self.slowest_s * 1e3:.1f} ms"
        )


def fuzz(
    name: str,
    call: Callable[[Any], object],
    inputs: Iterable[Any],
    *,
    expected: tuple[type[BaseException], ...] = (LightscanError,),
    after: Callable[[Any], None] | None = None,
) -> FuzzReport:
    """Feed every input to ``call``; return the report (printed).

    ``after(input)`` runs after each input (e.g. to check nothing was left on disk).
    """
    report = FuzzReport(name)
    old = signal.signal(signal.SIGALRM, _alarm)
    try:
        for item in inputs:
            report.n_inputs += 1
            start = time.perf_counter()
            signal.setitimer(signal.ITIMER_REAL, PER_INPUT_LIMIT_S)
            try:
                call(item)
                report.accepted += 1
            except expected:
                report.refused += 1
            except _Timeout:
                report.failures.append(f"hang (> {PER_INPUT_LIMIT_S} s) on {item!r:.300}")
            except Exception as exc:
                tb = traceback.extract_tb(exc.__traceback__)[-1]
                report.failures.append(
                    f"{type(exc).__name__}: {exc!s:.200} at {tb.filename}:{tb.lineno} on {item!r:.300}"
                )
            finally:
                signal.setitimer(signal.ITIMER_REAL, 0)
            report.slowest_s = max(report.slowest_s, time.perf_counter() - start)
            if after is not None:
                after(item)
    finally:
        signal.signal(signal.SIGALRM, old)
    print(report.line())
    return report


def assert_clean(report: FuzzReport, *, min_inputs: int = N_INPUTS) -> None:
    """No unexpected exception, and at least ``min_inputs`` inputs were tried."""
    assert report.n_inputs >= min_inputs, report.line()
    unique = sorted(set(f.split(" on ")[0] for f in report.failures))
    assert not report.failures, f"{report.line()}\n" + "\n".join(unique[:15]) + "\nfirst: " + report.failures[0]
