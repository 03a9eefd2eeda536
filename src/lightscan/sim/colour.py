"""The colour response of the virtual RGB camera: channel cross-talk and white balance.

Light in the virtual rig is described in three bands, those of the projector's red, green
and blue primaries; surface albedos and light-source colours are given in the same bands.
A colour camera's channel ``c`` responds to band ``k`` with ``crosstalk[c][k]`` (real
colour filters pass some light of the neighbouring bands), and each channel is then
multiplied by its white-balance gain. With ``white_balance=None`` the gains are chosen so
that the projector's white (all three primaries at full drive) gives the same signal in
every channel: a white surface under white light reads white, as after a camera's white
balance on the all-white frame.

Examples
--------
>>> cc = CameraColour()
>>> response = cc.response((1.0, 1.0, 1.0))
>>> np.allclose(response.sum(axis=1), 1.0)  # white balanced for a white projector
True
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from lightscan._core.errors import InputError

__all__ = ["DEFAULT_CROSSTALK", "CameraColour"]

#: Cross-talk of a typical Bayer-filter industrial camera behind a DLP projector: row = camera
#: channel (R, G, B), column = projector primary (R, G, B); relative response, diagonal dominant.
DEFAULT_CROSSTALK: tuple[tuple[float, float, float], ...] = (
    (0.90, 0.10, 0.02),
    (0.12, 0.85, 0.15),
    (0.03, 0.10, 0.80),
)


def _matrix3(value: Any, name: str) -> tuple[tuple[float, float, float], ...]:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a 3x3 matrix of numbers >= 0, got {value!r}") from None
    if arr.shape != (3, 3) or not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise InputError(f"{name}: expected a 3x3 matrix of finite numbers >= 0, got {value!r}")
    if np.any(arr.sum(axis=1) <= 0):
        raise InputError(f"{name}: every camera channel (row) must respond to some band, got {arr.tolist()}")
    if abs(np.linalg.det(arr)) < 1e-9:
        raise InputError(f"{name}: expected an invertible matrix (three distinct channels), got {arr.tolist()}")
    return tuple((float(r[0]), float(r[1]), float(r[2])) for r in arr)


@dataclass(frozen=True)
class CameraColour:
    """Spectral response of an RGB camera in the projector's primary bands.

    =============== ======= =================================================================
    field           unit    meaning
    =============== ======= =================================================================
    crosstalk       --      3x3: response of camera channel ``c`` (row, R G B) to light of
                            projector primary / band ``k`` (column, R G B), relative
    white_balance   --      gain per camera channel (R, G, B), > 0; ``None``: balanced for
                            the projector's white (see :meth:`gains`)
    =============== ======= =================================================================

    Noise, quantization and saturation are those of
    :class:`~lightscan.sim.renderer.RenderSettings`, applied to every channel on its own
    (each channel's photosites are separate pixels with the same full well and read noise).

    Raises
    ------
    InputError
        A matrix that is not 3x3, negative, non-invertible, or gains that are not > 0.
    """

    crosstalk: tuple[tuple[float, float, float], ...] = DEFAULT_CROSSTALK
    white_balance: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "crosstalk", _matrix3(self.crosstalk, "CameraColour.crosstalk"))
        if self.white_balance is not None:
            try:
                gains = np.asarray(self.white_balance, dtype=np.float64)
            except (TypeError, ValueError):
                gains = np.zeros(0)
            if gains.shape != (3,) or not np.all(np.isfinite(gains)) or np.any(gains <= 0):
                raise InputError(
                    f"CameraColour.white_balance: expected three gains > 0 (R, G, B) or None, got {self.white_balance!r}"
                )
            object.__setattr__(self, "white_balance", (float(gains[0]), float(gains[1]), float(gains[2])))

    def gains(self, primaries: Any) -> np.ndarray:
        """``(3,)`` white-balance gains: the given ones, or ``1 / (crosstalk @ primaries)``.

        Parameters
        ----------
        primaries : (3,) array_like
            Relative output of the projector's R, G, B primaries at full drive.
        """
        if self.white_balance is not None:
            return np.asarray(self.white_balance, dtype=np.float64)
        white = np.asarray(self.crosstalk) @ np.asarray(primaries, dtype=np.float64)
        return 1.0 / white

    def response(self, primaries: Any) -> np.ndarray:
        """``(3, 3)`` white-balanced response: ``diag(gains) @ crosstalk`` (row = channel, column = band)."""
        return self.gains(primaries)[:, None] * np.asarray(self.crosstalk)

    def to_dict(self) -> dict[str, Any]:
        return {
            "crosstalk": [list(r) for r in self.crosstalk],
            "white_balance": None if self.white_balance is None else list(self.white_balance),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> CameraColour:
        """Inverse of :meth:`to_dict` (lists are accepted where tuples are stored).

        Raises
        ------
        InputError
            Unknown keys or invalid values.
        """
        known = {"crosstalk", "white_balance"}
        if not isinstance(data, dict) or set(data) - known:
            extra = sorted(set(data) - known) if isinstance(data, dict) else data
            raise InputError(f"CameraColour: unknown keys {extra}, expected some of {sorted(known)}")
        wb = data.get("white_balance")
        return cls(
            crosstalk=data.get("crosstalk", DEFAULT_CROSSTALK),
            white_balance=None if wb is None else tuple(wb),
        )
