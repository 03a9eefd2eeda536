"""Small validation helpers whose messages name the parameter and the expectation."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from lightscan._core.errors import InputError, ShapeError

__all__ = ["as_rng", "check_choice", "check_int", "check_positive", "check_range", "check_shape"]


def as_rng(rng: np.random.Generator | int | None) -> np.random.Generator:
    """Return a ``numpy.random.Generator`` from a generator, a seed or ``None``."""
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None or isinstance(rng, (int, np.integer)):
        return np.random.default_rng(rng)
    raise InputError(f"rng: expected a numpy.random.Generator, an int seed or None, got {type(rng).__name__}")


def check_choice(value: Any, choices: Iterable[Any], name: str) -> Any:
    """Raise :class:`InputError` unless ``value`` is one of ``choices``."""
    options = list(choices)
    if value not in options:
        listed = ", ".join(repr(c) for c in options)
        raise InputError(f"{name}: expected one of {listed}, got {value!r}")
    return value


def check_positive(value: float, name: str, *, allow_zero: bool = False) -> float:
    """Raise :class:`InputError` unless ``value`` is a finite number > 0 (or >= 0)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a number, got {value!r}") from None
    ok = np.isfinite(v) and (v >= 0 if allow_zero else v > 0)
    if not ok:
        bound = ">= 0" if allow_zero else "> 0"
        raise InputError(f"{name}: expected a finite number {bound}, got {value!r}")
    return v


def check_range(value: float, lo: float, hi: float, name: str) -> float:
    """Raise :class:`InputError` unless ``lo <= value <= hi``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a number in [{lo}, {hi}], got {value!r}") from None
    if not (lo <= v <= hi):
        raise InputError(f"{name}: expected a number in [{lo}, {hi}], got {value!r}")
    return v


def check_shape(array: np.ndarray, expected: Sequence[int | None], name: str) -> np.ndarray:
    """Check ``array.shape`` against ``expected``; ``None`` matches any length.

    A leading ``...`` is not supported: give the full shape.
    """
    arr = np.asarray(array)
    shape = arr.shape
    ok = len(shape) == len(expected) and all(e is None or e == s for e, s in zip(expected, shape, strict=False))
    if not ok:
        want = "(" + ", ".join("*" if e is None else str(e) for e in expected) + ")"
        raise ShapeError(f"{name}: expected shape {want}, got {shape}")
    return arr


def check_int(value: Any, name: str, lo: int | None = None, hi: int | None = None) -> int:
    """``value`` as an int if it is an integer (not a bool) within ``lo..hi`` (either bound optional).

    Raises
    ------
    InputError
        Naming ``name``, the bounds and the value given.
    """
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, np.integer))
        or (lo is not None and value < lo)
        or (hi is not None and value > hi)
    ):
        if lo is not None and hi is not None:
            bound = f" in {lo}..{hi}"
        elif lo is not None:
            bound = f" >= {lo}"
        elif hi is not None:
            bound = f" <= {hi}"
        else:
            bound = ""
        raise InputError(f"{name}: expected an integer{bound}, got {value!r}")
    return int(value)
