"""The codec interface: a parameters object, ``generate()`` and ``decode()``."""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

from lightscan._core.correspondence import Correspondence
from lightscan._core.types import ImageSize

__all__ = ["Codec"]


@runtime_checkable
class Codec(Protocol):
    """A structured-light code: frames to project and how to decode their captures."""

    @property
    def name(self) -> str:
        """Registry name of the codec, e.g. ``"gray"``."""
        ...

    @property
    def projector_size(self) -> ImageSize: ...

    @property
    def n_frames(self) -> int: ...

    def generate(self) -> np.ndarray:
        """The frames to project, ``(T, Hp, Wp)`` uint8, in projection order."""
        ...

    def decode(self, captures: np.ndarray) -> Correspondence:
        """Decode a capture stack ``(T, H, W)`` (any dtype, same order as generate)."""
        ...

    def to_dict(self) -> dict[str, Any]:
        """Parameters as JSON-ready data (with ``"name"``), inverse of the registry's ``codec_from_dict``."""
        ...
