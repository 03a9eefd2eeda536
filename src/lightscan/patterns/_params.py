"""JSON conversion and field checks shared by the codecs' frozen parameter dataclasses."""

from __future__ import annotations

from dataclasses import fields
from typing import Any, TypeVar

import numpy as np

from lightscan._core.errors import InputError
from lightscan._core.types import ImageSize

__all__ = ["check_colour_response", "check_flag", "check_optional_level", "params_from_dict", "params_to_dict"]

P = TypeVar("P")


def params_to_dict(params: Any) -> dict[str, Any]:
    """JSON-ready fields of a params dataclass: ImageSize as a dict, tuples as lists, NumPy scalars as Python."""
    out: dict[str, Any] = {}
    for f in fields(params):
        value = getattr(params, f.name)
        if isinstance(value, ImageSize):
            value = value.to_dict()
        elif isinstance(value, tuple):
            value = list(value)
        elif isinstance(value, np.generic):
            value = value.item()
        out[f.name] = value
    return out


def params_from_dict(cls: type[P], data: Any, tuple_fields: tuple[str, ...] = ()) -> P:
    """Inverse of :func:`params_to_dict` for the dataclass ``cls``.

    Raises
    ------
    InputError
        If ``data`` is not a mapping, ``projector_size`` is missing, or a key is
        unknown (the message lists the valid keys).
    """
    name = cls.__name__
    if not isinstance(data, dict):
        raise InputError(f"data: expected a mapping of {name} fields, got {type(data).__name__}")
    names = [f.name for f in fields(cls)]  # type: ignore[arg-type]
    unknown = sorted(set(data) - set(names))
    if unknown:
        raise InputError(f"{name}: unknown keys {unknown}; expected some of {names}")
    if "projector_size" not in data:
        raise InputError(f"{name}: expected key 'projector_size', got none")
    kwargs = dict(data)
    size = kwargs["projector_size"]
    kwargs["projector_size"] = size if isinstance(size, ImageSize) else ImageSize.from_dict(size)
    for key in tuple_fields:
        if isinstance(kwargs.get(key), list):
            kwargs[key] = tuple(kwargs[key])
    return cls(**kwargs)


def check_flag(value: Any, name: str) -> bool:
    """``value`` as a bool if it is one (Python or NumPy); otherwise an InputError naming ``name``."""
    if not isinstance(value, (bool, np.bool_)):
        raise InputError(f"{name}: expected True or False, got {value!r}")
    return bool(value)


def check_colour_response(value: Any, name: str = "colour_response") -> tuple[tuple[float, ...], ...]:
    """A camera colour response: an invertible 3x3 matrix (camera RGB per projected primary), as nested tuples.

    Raises
    ------
    InputError
        For anything that is not a finite invertible 3x3 matrix.
    """
    try:
        m = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        m = np.zeros(0)
    if m.shape != (3, 3) or not np.all(np.isfinite(m)) or abs(np.linalg.det(m)) < 1e-9:
        raise InputError(f"{name}: expected an invertible 3x3 matrix, got {value!r}")
    return tuple(tuple(float(x) for x in row) for row in m)


def check_optional_level(value: Any, name: str) -> None:
    """``None`` or a number > 0 (a grey level in DN); otherwise an InputError naming ``name``."""
    if value is not None and (
        isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) or not value > 0
    ):
        raise InputError(f"{name}: expected a number > 0 or None, got {value!r}")
