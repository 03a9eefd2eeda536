"""Coloured light sources of the virtual rig: point and directional lights, and their device.

A light's geometry (:class:`PointLight`, :class:`DirectionalLight`) is fixed when a
:class:`~lightscan.sim.renderer.Renderer` is built; its state (on or off, colour,
intensity) lives in a :class:`VirtualLight`, which implements the
:class:`~lightscan.rig.devices.LightSource` protocol, and is read by the virtual camera
at every grab. The renderer adds what each light that is on sends to the camera:
Lambertian reflection ``albedo * cos(normal, to light)``, with shadows (a surface that
another surface hides from the light gets nothing from it).

Colours are relative powers in the bands of the projector's red, green and blue primaries
(see :mod:`lightscan.sim.colour`); ``intensity`` is the irradiance, as a fraction of a
white projector frame's (``RenderSettings.exposure``), on a surface facing the light (at
``reference_distance_mm`` for a point light).

Examples
--------
>>> red = VirtualLight(PointLight((-200.0, 0.0, 0.0), colour_rgb=(1.0, 0.0, 0.0), intensity=0.5))
>>> red.off()
>>> red.rgb_power.tolist()
[0.0, 0.0, 0.0]
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from lightscan._core.errors import InputError
from lightscan._core.validation import check_positive
from lightscan.sim.textures import check_rgb

__all__ = ["DirectionalLight", "LightSpec", "PointLight", "VirtualLight"]


def _vector(value: Any, name: str) -> tuple[float, float, float]:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        arr = np.zeros(0)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: expected three finite numbers, got {value!r}")
    return (float(arr[0]), float(arr[1]), float(arr[2]))


@dataclass(frozen=True)
class PointLight:
    """A small source (an LED) at ``position_mm``; irradiance falls off with the distance squared.

    ===================== ======= ============================================================
    field                 unit    meaning
    ===================== ======= ============================================================
    position_mm           mm      position in the world frame
    colour_rgb            --      relative power in the R, G, B bands, each in [0, 1]
    intensity             --      irradiance on a surface facing the light at
                                  ``reference_distance_mm``, fraction of a white projector frame
    reference_distance_mm mm      distance at which ``intensity`` holds
    ===================== ======= ============================================================
    """

    position_mm: tuple[float, float, float]
    colour_rgb: tuple[float, float, float] = (1.0, 1.0, 1.0)
    intensity: float = 0.5
    reference_distance_mm: float = 500.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "position_mm", _vector(self.position_mm, "PointLight.position_mm"))
        object.__setattr__(self, "colour_rgb", check_rgb(self.colour_rgb, "PointLight.colour_rgb"))
        object.__setattr__(self, "intensity", check_positive(self.intensity, "PointLight.intensity", allow_zero=True))
        object.__setattr__(
            self,
            "reference_distance_mm",
            check_positive(self.reference_distance_mm, "PointLight.reference_distance_mm"),
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": "point",
            "position_mm": list(self.position_mm),
            "colour_rgb": list(self.colour_rgb),
            "intensity": self.intensity,
            "reference_distance_mm": self.reference_distance_mm,
        }


@dataclass(frozen=True)
class DirectionalLight:
    """A distant source: parallel light travelling along ``direction`` (world frame), no falloff.

    ============== ======= ===============================================================
    field          unit    meaning
    ============== ======= ===============================================================
    direction      --      direction the light travels (normalized), world frame
    colour_rgb     --      relative power in the R, G, B bands, each in [0, 1]
    intensity      --      irradiance on a surface facing the light, fraction of a white
                           projector frame
    ============== ======= ===============================================================
    """

    direction: tuple[float, float, float] = (0.0, 0.0, 1.0)
    colour_rgb: tuple[float, float, float] = (1.0, 1.0, 1.0)
    intensity: float = 0.5

    def __post_init__(self) -> None:
        d = np.asarray(_vector(self.direction, "DirectionalLight.direction"))
        norm = float(np.linalg.norm(d))
        if norm == 0:
            raise InputError(f"DirectionalLight.direction: expected a non-zero vector, got {self.direction!r}")
        d = d / norm
        object.__setattr__(self, "direction", (float(d[0]), float(d[1]), float(d[2])))
        object.__setattr__(self, "colour_rgb", check_rgb(self.colour_rgb, "DirectionalLight.colour_rgb"))
        object.__setattr__(
            self, "intensity", check_positive(self.intensity, "DirectionalLight.intensity", allow_zero=True)
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": "directional",
            "direction": list(self.direction),
            "colour_rgb": list(self.colour_rgb),
            "intensity": self.intensity,
        }


LightSpec = PointLight | DirectionalLight


class VirtualLight:
    """The device of a virtual light: switched on or off, colour and intensity adjustable.

    Parameters
    ----------
    spec : PointLight or DirectionalLight
        Geometry, and the initial colour and intensity.
    on : bool
        Initial state.

    Raises
    ------
    InputError
        ``spec`` is not a light specification.
    """

    def __init__(self, spec: LightSpec, *, on: bool = True) -> None:
        if not isinstance(spec, (PointLight, DirectionalLight)):
            raise InputError(f"spec: expected a PointLight or DirectionalLight, got {type(spec).__name__}")
        self.spec = spec
        self._on = bool(on)
        self._colour = spec.colour_rgb
        self._intensity = spec.intensity

    def __repr__(self) -> str:
        state = "on" if self._on else "off"
        return f"VirtualLight({type(self.spec).__name__}, {state}, colour={self._colour}, intensity={self._intensity})"

    @property
    def is_on(self) -> bool:
        return self._on

    @property
    def colour_rgb(self) -> tuple[float, float, float]:
        return self._colour

    @property
    def intensity(self) -> float:
        return self._intensity

    def on(self) -> None:
        """Switch the light on."""
        self._on = True

    def off(self) -> None:
        """Switch the light off."""
        self._on = False

    def set_colour(self, colour_rgb: Any) -> None:
        """Set the colour (R, G, B relative power, each in [0, 1]).

        Raises
        ------
        InputError
            Not an RGB triple in [0, 1].
        """
        self._colour = check_rgb(colour_rgb, "colour_rgb")

    def set_intensity(self, intensity: float) -> None:
        """Set the intensity (fraction of a white projector frame's irradiance, >= 0).

        Raises
        ------
        InputError
            Negative or not a number.
        """
        self._intensity = check_positive(intensity, "intensity", allow_zero=True)

    @property
    def rgb_power(self) -> np.ndarray:
        """``(3,)`` float64: ``colour_rgb * intensity`` when on, zeros when off."""
        if not self._on:
            return np.zeros(3)
        return np.asarray(self._colour, dtype=np.float64) * self._intensity
