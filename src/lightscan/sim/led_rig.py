"""The virtual two-colour LED rig: a downward RGB camera between a red and a blue area light.

One RGB camera looks straight down on a road surface from ``camera_height_mm``; a blue LED
array on one side and a red one on the other, each tilted (45° by default) toward the
camera's axis, light it. A surface sloping toward one array reflects more of its colour,
so the ratio of the red and blue channels in each pixel carries the slope along the line
between the arrays. :func:`render_led_frame` renders what the camera sees of an
:class:`~lightscan.sim.led_scenes.LedScene` with a chosen set of arrays on.

Frame and units
---------------
World frame: ``x`` along the image columns (``u``), ``y`` along the image rows (``v``), ``z``
up, in mm, with the reference plane (the road) at ``z = 0`` and the camera's axis through
``x = y = 0`` at the image centre. The arrays lie on either side in ``x`` and are long in
``y``. Pixel ``(u, v)`` sees the surface above the ground point
``((u - cx) * pixel_mm, (v - cy) * pixel_mm)`` with ``cx = (W - 1) / 2``, ``cy = (H - 1) / 2``:
the height map is sampled on the camera's footprint at the reference plane, and the
parallax of raised surfaces (a relative scale change of ``z / camera_height_mm``, 8 % at
5 cm with the default 600 mm) is not modelled. The viewing direction used for gloss is the
true one, from each surface point to the camera centre.

The photometric chain (per pixel, per array that is on)
-------------------------------------------------------
1. Surface normals from the height map by central finite differences in mm
   (``numpy.gradient``).
2. Irradiance from the area light, sampled as a grid of point emitters
   (``LedArray.samples``): ``E = sum_e power / N * cos_led**m * max(0, n . l) * (R0 / r)**2``
   with ``r`` the distance to the emitter, ``l`` the unit direction to it, ``cos_led`` the
   angle off the array's normal (emitters behind the array give nothing), ``m`` the
   array's ``pattern_exponent`` (1 = Lambertian diffuser) and ``R0`` =
   :data:`REFERENCE_DISTANCE_MM`.
3. Cast shadows (optional): each image row is tested in its vertical ``x``-``z`` plane
   against the array's axis (one line of the array per across-sample), exactly, with a
   running maximum of the elevation angle seen from the light; the array is taken as
   infinitely long in ``y``, so an occluder is taken to extend along the array (exact for
   ridges and gutters parallel to the arrays, shadows of compact objects are slightly
   too long at their ends). The lit fraction of the across-samples weighs the
   irradiance (soft shadow edges from the array's width).
4. Reflection: Lambertian ``albedo * E`` in each band, plus Blinn-Phong gloss
   ``gloss * (s + 8) / 8 * (n . h)**s * E_point`` (``s`` the scene's shininess, ``h`` the
   half vector between the directions to the emitter and to the camera), white (it keeps
   the light's colour), plus ambient daylight ``albedo * ambient_rgb``.
5. The camera: band ``k`` of the light reaches channel ``c`` with ``crosstalk[c][k]``;
   ``DN = exposure * crosstalk @ radiance``. Exposure is fixed (auto-exposure off).
6. Shot noise (Gaussian approximation of Poisson statistics in electrons,
   ``full_well_electrons`` at the maximum DN), read noise, rounding, saturation at
   ``2**bit_depth - 1``.

The per-pixel work runs in numba kernels (single-threaded, one pass per array); the tests
check them against the model above written out in NumPy emitter by emitter (agreement to
1e-5 relative, float32 rounding) and the shadow test against a brute-force ray march along
the rows (exact agreement).

Light is carried in three bands (R, G, B); the red array emits only in the R band and the
blue one only in the B band, so everything a camera channel sees of the other array's
light comes from the cross-talk matrix (the camera's filters), as the published method's single-LED
histograms show: a little of the red light in the blue channel and slightly more of the
blue light in the red channel.

Examples
--------
>>> from lightscan.sim.led_rig import LedRig, render_led_frame
>>> from lightscan.sim.led_scenes import led_scene
>>> rig = LedRig.preset("800x600")
>>> frame = render_led_frame(rig, led_scene("block", rig), rng=0)
>>> frame.shape, frame.dtype
((600, 800, 3), dtype('uint8'))
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numba import njit

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.types import ImageSize
from lightscan._core.validation import as_rng, check_choice, check_positive, check_range

if TYPE_CHECKING:
    from lightscan.sim.led_scenes import LedScene

__all__ = [
    "DEFAULT_LED_CROSSTALK",
    "LED_EMISSION_RGB",
    "LED_RIG_FILE_VERSION",
    "LED_RIG_PRESETS",
    "REFERENCE_DISTANCE_MM",
    "LedArray",
    "LedRig",
    "led_frame_signal",
    "render_led_frame",
]

#: Distance (mm) at which an array's ``power`` is its irradiance on a surface facing it.
REFERENCE_DISTANCE_MM = 500.0

#: Version of the JSON form of :class:`LedRig` (``to_dict``).
LED_RIG_FILE_VERSION = 1

#: Emission of each LED colour in the R, G, B bands (narrow-band LEDs: one band each).
LED_EMISSION_RGB: dict[str, tuple[float, float, float]] = {
    "red": (1.0, 0.0, 0.0),
    "blue": (0.0, 0.0, 1.0),
}

#: Camera cross-talk: row = camera channel (R, G, B), column = light band (R, G, B).
#: 2.5 % of the red light's red-channel signal appears in the blue channel (0.02 / 0.80),
#: 5 % of the blue light's blue-channel signal in the red channel (0.05 / 1.00); the red
#: channel is less sensitive than the blue one, so equal intensities need more red power.
DEFAULT_LED_CROSSTALK: tuple[tuple[float, float, float], ...] = (
    (0.80, 0.10, 0.05),
    (0.10, 0.85, 0.15),
    (0.02, 0.10, 1.00),
)

#: The published method's four camera resolutions (name -> size); the aliases are the usual names.
LED_RIG_PRESETS: dict[str, ImageSize] = {
    "800x600": ImageSize(800, 600),
    "1360x768": ImageSize(1360, 768),
    "1920x1080": ImageSize(1920, 1080),
    "1920x1200": ImageSize(1920, 1200),
}
_PRESET_ALIASES = {"svga": "800x600", "hd": "1360x768", "fhd": "1920x1080", "wuxga": "1920x1200"}

_DEFAULT_SIZE = ImageSize(1920, 1080)
#: Default ground sampling: a 500 mm wide field at the reference plane.
_DEFAULT_FIELD_WIDTH_MM = 500.0
_DEFAULT_CAMERA_HEIGHT_MM = 600.0
_DEFAULT_FOCAL_PX = _DEFAULT_CAMERA_HEIGHT_MM * _DEFAULT_SIZE.width / _DEFAULT_FIELD_WIDTH_MM


def _vector3(value: Any, name: str) -> tuple[float, float, float]:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        arr = np.zeros(0)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: expected three finite numbers, got {value!r}")
    return (float(arr[0]), float(arr[1]), float(arr[2]))


def _rgb_nonneg(value: Any, name: str) -> tuple[float, float, float]:
    vec = _vector3(value, name)
    if min(vec) < 0:
        raise InputError(f"{name}: expected three finite numbers >= 0 (R, G, B), got {value!r}")
    return vec


def _matrix3(value: Any, name: str) -> tuple[tuple[float, float, float], ...]:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        arr = np.zeros(0)
    if arr.shape != (3, 3) or not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise InputError(f"{name}: expected a 3x3 matrix of finite numbers >= 0, got {value!r}")
    if abs(np.linalg.det(arr)) < 1e-9:
        raise InputError(f"{name}: expected an invertible matrix (three distinct channels), got {arr.tolist()}")
    return tuple((float(r[0]), float(r[1]), float(r[2])) for r in arr)


def _int_pair(value: Any, name: str) -> tuple[int, int]:
    try:
        a, b = value
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected two positive integers, got {value!r}") from None
    out = []
    for v in (a, b):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise InputError(f"{name}: expected two positive integers, got {value!r}")
        out.append(int(v))
    return (out[0], out[1])


def _pos_pair(value: Any, name: str) -> tuple[float, float]:
    try:
        a, b = value
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected two numbers > 0 (mm), got {value!r}") from None
    return (check_positive(a, name), check_positive(b, name))


@dataclass(frozen=True)
class LedArray:
    """One diffuse LED array: a rectangle long in ``y``, tilted toward the camera's axis.

    ================= ======= ==============================================================
    field             unit    meaning
    ================= ======= ==============================================================
    colour            --      ``"red"`` or ``"blue"``
    position_mm       mm      centre of the emitting face (x, y, z); ``x != 0``
    tilt_deg          deg     angle of the array's normal from straight down, turned toward
                              the camera's axis (0 = facing down, 90 = facing sideways)
    size_mm           mm      (length along ``y``, width across, in the tilted face)
    power             --      irradiance on a surface facing the array on its axis at
                              :data:`REFERENCE_DISTANCE_MM` (relative units, ``>= 0``)
    pattern_exponent  --      angular pattern ``cos(angle off the normal) ** m``; 1 is a
                              Lambertian diffuser
    samples           --      (along, across) grid of point emitters sampling the area
    emission_rgb      --      relative emission in the R, G, B bands; ``None``:
                              :data:`LED_EMISSION_RGB` of the colour
    ================= ======= ==============================================================

    Raises
    ------
    InputError
        A colour other than ``"red"``/``"blue"``, an array on the camera's axis
        (``x == 0``), below the reference plane, a tilt outside [0, 90], non-positive sizes
        or samples, a negative power or emission.
    """

    colour: Literal["red", "blue"]
    position_mm: tuple[float, float, float]
    tilt_deg: float = 45.0
    size_mm: tuple[float, float] = (400.0, 20.0)
    power: float = 1.0
    pattern_exponent: float = 1.0
    samples: tuple[int, int] = (6, 2)
    emission_rgb: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        check_choice(self.colour, LED_EMISSION_RGB, "LedArray.colour")
        pos = _vector3(self.position_mm, "LedArray.position_mm")
        if pos[0] == 0.0 or pos[2] <= 0.0:
            raise InputError(
                f"LedArray.position_mm: expected an array beside the camera's axis (x != 0) and above the "
                f"reference plane (z > 0), got {self.position_mm!r}"
            )
        object.__setattr__(self, "position_mm", pos)
        object.__setattr__(self, "tilt_deg", check_range(self.tilt_deg, 0.0, 90.0, "LedArray.tilt_deg"))
        object.__setattr__(self, "size_mm", _pos_pair(self.size_mm, "LedArray.size_mm"))
        object.__setattr__(self, "power", check_positive(self.power, "LedArray.power", allow_zero=True))
        object.__setattr__(self, "pattern_exponent", check_positive(self.pattern_exponent, "LedArray.pattern_exponent"))
        object.__setattr__(self, "samples", _int_pair(self.samples, "LedArray.samples"))
        emission = LED_EMISSION_RGB[self.colour] if self.emission_rgb is None else self.emission_rgb
        object.__setattr__(self, "emission_rgb", _rgb_nonneg(emission, "LedArray.emission_rgb"))

    @property
    def side(self) -> int:
        """``-1`` if the array is on the ``-x`` side (left in the image), ``+1`` on the right."""
        return -1 if self.position_mm[0] < 0 else 1

    @property
    def normal(self) -> np.ndarray:
        """``(3,)`` unit normal of the emitting face (pointing down and toward the axis)."""
        t = math.radians(self.tilt_deg)
        return np.array([-self.side * math.sin(t), 0.0, -math.cos(t)])

    def emitters_mm(self) -> np.ndarray:
        """``(N, 3)`` positions of the point emitters (cell centres of the sampling grid), mm."""
        n_along, n_across = self.samples
        length, width = self.size_mm
        t = math.radians(self.tilt_deg)
        across = np.array([math.cos(t), 0.0, -self.side * math.sin(t)])  # in the face, perpendicular to y
        s = (np.arange(n_along) + 0.5) / n_along - 0.5
        w = (np.arange(n_across) + 0.5) / n_across - 0.5
        ss, ww = np.meshgrid(s * length, w * width, indexing="ij")
        centre = np.asarray(self.position_mm)
        pts = centre + ss.reshape(-1, 1) * np.array([0.0, 1.0, 0.0]) + ww.reshape(-1, 1) * across
        return pts

    def axis_lines_xz(self) -> np.ndarray:
        """``(n_across, 2)`` (x, z) of the lines along ``y`` that the shadow test uses, mm."""
        pts = self.emitters_mm().reshape(self.samples[0], self.samples[1], 3)[0]
        return pts[:, [0, 2]]

    def to_dict(self) -> dict[str, Any]:
        return {
            "colour": self.colour,
            "position_mm": list(self.position_mm),
            "tilt_deg": self.tilt_deg,
            "size_mm": list(self.size_mm),
            "power": self.power,
            "pattern_exponent": self.pattern_exponent,
            "samples": list(self.samples),
            "emission_rgb": None if self.emission_rgb is None else list(self.emission_rgb),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LedArray:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        InputError
            Not a mapping, unknown or missing keys, invalid values.
        """
        known = {"colour", "position_mm", "tilt_deg", "size_mm", "power", "pattern_exponent", "samples", "emission_rgb"}
        if not isinstance(data, dict) or set(data) - known or not {"colour", "position_mm"} <= set(data):
            raise InputError(f"LedArray: expected a mapping with keys among {sorted(known)}, got {data!r}")
        kwargs = dict(data)
        for key in ("position_mm", "size_mm", "samples", "emission_rgb"):
            if kwargs.get(key) is not None:
                kwargs[key] = tuple(kwargs[key])
        return cls(**kwargs)


def _default_array(colour: Literal["red", "blue"], side: int) -> LedArray:
    return LedArray(colour=colour, position_mm=(side * 350.0, 0.0, 400.0))


@dataclass(frozen=True)
class LedRig:
    """The virtual LED rig: camera, the two arrays and the camera's photometric model.

    ===================== ======= ==========================================================
    field                 unit    meaning
    ===================== ======= ==========================================================
    image_size            px      camera resolution (default 1920x1080)
    camera_height_mm      mm      height of the camera centre above the reference plane
    focal_px              px      focal length; ``pixel_mm = camera_height_mm / focal_px``
    blue                  --      the blue :class:`LedArray` (default on the left, ``x < 0``)
    red                   --      the red :class:`LedArray` (default on the right, ``x > 0``)
    crosstalk             --      3x3: response of camera channel ``c`` (row, R G B) to light
                                  of band ``k`` (column, R G B)
    ambient_rgb           --      daylight reaching the surface under the shield, irradiance
                                  per band in the arrays' units
    exposure              DN      signal of an albedo-1 surface under irradiance 1 in a
                                  channel of response 1 (fixed, auto-exposure off)
    read_noise_dn         DN      read noise standard deviation
    shot_noise            --      photon shot noise on (``True``) or off
    full_well_electrons   e-      electrons at the maximum DN (sets the shot noise)
    bit_depth             bit     ADC depth, 1..16; uint8 frames up to 8, else uint16
    ===================== ======= ==========================================================

    The default field is 500 mm wide at the reference plane (``pixel_mm`` 0.26 mm at
    1920 px); the default arrays are 400 mm long, 350 mm to each side of the axis, 400 mm
    up, tilted 45°, with equal power (the red channel is less sensitive, so an LED balance
    calibration turns the blue one down, see :meth:`with_power`).

    Raises
    ------
    InputError
        Invalid values (the message names the field), arrays of the wrong colour, both
        arrays on the same side.
    """

    image_size: ImageSize = _DEFAULT_SIZE
    camera_height_mm: float = _DEFAULT_CAMERA_HEIGHT_MM
    focal_px: float = _DEFAULT_FOCAL_PX
    blue: LedArray = field(default_factory=lambda: _default_array("blue", -1))
    red: LedArray = field(default_factory=lambda: _default_array("red", 1))
    crosstalk: tuple[tuple[float, float, float], ...] = DEFAULT_LED_CROSSTALK
    ambient_rgb: tuple[float, float, float] = (0.01, 0.01, 0.01)
    exposure: float = 440.0
    read_noise_dn: float = 0.5
    shot_noise: bool = True
    full_well_electrons: float = 10_000.0
    bit_depth: int = 8

    def __post_init__(self) -> None:
        if not isinstance(self.image_size, ImageSize):
            raise InputError(f"LedRig.image_size: expected an ImageSize, got {self.image_size!r}")
        object.__setattr__(self, "camera_height_mm", check_positive(self.camera_height_mm, "LedRig.camera_height_mm"))
        object.__setattr__(self, "focal_px", check_positive(self.focal_px, "LedRig.focal_px"))
        for name in ("blue", "red"):
            arr = getattr(self, name)
            if not isinstance(arr, LedArray) or arr.colour != name:
                raise InputError(f"LedRig.{name}: expected a LedArray of colour {name!r}, got {arr!r}")
        if self.blue.side == self.red.side:
            raise InputError(
                f"LedRig: expected the red and blue arrays on opposite sides of the camera (x of opposite "
                f"sign), got x = {self.red.position_mm[0]} and {self.blue.position_mm[0]}"
            )
        object.__setattr__(self, "crosstalk", _matrix3(self.crosstalk, "LedRig.crosstalk"))
        object.__setattr__(self, "ambient_rgb", _rgb_nonneg(self.ambient_rgb, "LedRig.ambient_rgb"))
        object.__setattr__(self, "exposure", check_positive(self.exposure, "LedRig.exposure"))
        object.__setattr__(
            self, "read_noise_dn", check_positive(self.read_noise_dn, "LedRig.read_noise_dn", allow_zero=True)
        )
        if not isinstance(self.shot_noise, (bool, np.bool_)):
            raise InputError(f"LedRig.shot_noise: expected True or False, got {self.shot_noise!r}")
        object.__setattr__(self, "shot_noise", bool(self.shot_noise))
        object.__setattr__(
            self, "full_well_electrons", check_positive(self.full_well_electrons, "LedRig.full_well_electrons")
        )
        bd = self.bit_depth
        if isinstance(bd, bool) or not isinstance(bd, (int, np.integer)) or not 1 <= bd <= 16:
            raise InputError(f"LedRig.bit_depth: expected an integer in 1..16, got {bd!r}")
        object.__setattr__(self, "bit_depth", int(bd))

    # --- derived geometry -------------------------------------------------------------

    @property
    def pixel_mm(self) -> float:
        """Ground sampling at the reference plane, mm per pixel."""
        return self.camera_height_mm / self.focal_px

    @property
    def field_mm(self) -> tuple[float, float]:
        """(width, height) of the camera's footprint at the reference plane, mm."""
        return (self.image_size.width * self.pixel_mm, self.image_size.height * self.pixel_mm)

    @property
    def max_dn(self) -> int:
        """Saturation level ``2**bit_depth - 1``."""
        return (1 << self.bit_depth) - 1

    @property
    def dtype(self) -> type[np.unsignedinteger[Any]]:
        """``numpy.uint8`` up to 8 bits, else ``numpy.uint16``."""
        return np.uint8 if self.bit_depth <= 8 else np.uint16

    def array(self, colour: str) -> LedArray:
        """The array of ``colour`` (``"red"`` or ``"blue"``).

        Raises
        ------
        InputError
            Another colour.
        """
        check_choice(colour, ("red", "blue"), "colour")
        return self.red if colour == "red" else self.blue

    def ground_xy_mm(self) -> tuple[np.ndarray, np.ndarray]:
        """``x (W,)`` and ``y (H,)`` ground coordinates of the pixel centres, mm (float64)."""
        w, h = self.image_size.width, self.image_size.height
        p = self.pixel_mm
        return (np.arange(w) - (w - 1) / 2.0) * p, (np.arange(h) - (h - 1) / 2.0) * p

    # --- variants ---------------------------------------------------------------------

    def with_size(self, size: ImageSize) -> LedRig:
        """The same rig at another resolution, keeping the field's width (``focal_px`` scales).

        The footprint's width in mm stays the same; its height follows the new aspect ratio.

        Raises
        ------
        InputError
            ``size`` is not an :class:`ImageSize`.
        """
        if not isinstance(size, ImageSize):
            raise InputError(f"size: expected an ImageSize, got {size!r}")
        return replace(self, image_size=size, focal_px=self.focal_px * size.width / self.image_size.width)

    def with_power(self, *, red: float | None = None, blue: float | None = None) -> LedRig:
        """The rig with the arrays' power changed (the dimmers); ``None`` keeps a power.

        Raises
        ------
        InputError
            A negative power.
        """
        rig = self
        if red is not None:
            rig = replace(rig, red=replace(rig.red, power=red))
        if blue is not None:
            rig = replace(rig, blue=replace(rig.blue, power=blue))
        return rig

    @classmethod
    def preset(cls, name: str) -> LedRig:
        """The default rig at one of the published method's resolutions, same field of view.

        Parameters
        ----------
        name : str
            ``"800x600"``, ``"1360x768"``, ``"1920x1080"``, ``"1920x1200"`` (or ``"svga"``,
            ``"hd"``, ``"fhd"``, ``"wuxga"``).

        Raises
        ------
        InputError
            An unknown name (the message lists the names).

        Examples
        --------
        >>> LedRig.preset("svga").image_size.width
        800
        """
        key = _PRESET_ALIASES.get(str(name).lower(), str(name).lower())
        check_choice(key, LED_RIG_PRESETS, "name")
        return cls().with_size(LED_RIG_PRESETS[key])

    # --- serialisation ----------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        return {
            "version": LED_RIG_FILE_VERSION,
            "image_size": self.image_size.to_dict(),
            "camera_height_mm": self.camera_height_mm,
            "focal_px": self.focal_px,
            "blue": self.blue.to_dict(),
            "red": self.red.to_dict(),
            "crosstalk": [list(r) for r in self.crosstalk],
            "ambient_rgb": list(self.ambient_rgb),
            "exposure": self.exposure,
            "read_noise_dn": self.read_noise_dn,
            "shot_noise": self.shot_noise,
            "full_well_electrons": self.full_well_electrons,
            "bit_depth": self.bit_depth,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LedRig:
        """Inverse of :meth:`to_dict`.

        Raises
        ------
        InputError
            Not a mapping, another version, unknown keys, invalid values.
        """
        if not isinstance(data, dict):
            raise InputError(f"LedRig: expected a mapping, got {type(data).__name__}")
        version = data.get("version")
        if version != LED_RIG_FILE_VERSION:
            raise InputError(f"LedRig: expected version {LED_RIG_FILE_VERSION}, got {version!r}")
        known = set(cls().to_dict())
        extra = set(data) - known
        if extra:
            raise InputError(f"LedRig: unknown keys {sorted(extra)}, expected some of {sorted(known)}")
        kwargs: dict[str, Any] = {k: v for k, v in data.items() if k != "version"}
        if "image_size" in kwargs:
            kwargs["image_size"] = ImageSize.from_dict(kwargs["image_size"])
        for key in ("blue", "red"):
            if key in kwargs:
                kwargs[key] = LedArray.from_dict(kwargs[key])
        if "crosstalk" in kwargs:
            kwargs["crosstalk"] = tuple(tuple(r) for r in kwargs["crosstalk"])
        if "ambient_rgb" in kwargs:
            kwargs["ambient_rgb"] = tuple(kwargs["ambient_rgb"])
        return cls(**kwargs)


# --- rendering -----------------------------------------------------------------------


def _check_scene(rig: LedRig, scene: LedScene) -> None:
    from lightscan.sim.led_scenes import LedScene

    if not isinstance(scene, LedScene):
        raise InputError(f"scene: expected a LedScene, got {type(scene).__name__}")
    if scene.height_mm.shape != rig.image_size.shape:
        raise ShapeError(
            f"scene: expected maps of shape {rig.image_size.shape} (the rig's {rig.image_size}), "
            f"got {scene.height_mm.shape}"
        )
    if not math.isclose(scene.pixel_mm, rig.pixel_mm, rel_tol=1e-9):
        raise InputError(
            f"scene.pixel_mm: expected the rig's ground sampling {rig.pixel_mm:.6g} mm, got {scene.pixel_mm:.6g}"
        )


@njit(cache=True, error_model="numpy")
def _row_normals(h: np.ndarray, r: int, inv_p: float, nx: np.ndarray, ny: np.ndarray, nz: np.ndarray) -> None:
    """Unit normals of row ``r`` from slopes as ``numpy.gradient`` (central, one-sided at the borders)."""
    hh, ww = h.shape
    r0 = max(r - 1, 0)
    r1 = min(r + 1, hh - 1)
    fy = inv_p / (r1 - r0) if r1 > r0 else 0.0
    for c in range(ww):
        c0 = max(c - 1, 0)
        c1 = min(c + 1, ww - 1)
        sx = (h[r, c1] - h[r, c0]) * inv_p / (c1 - c0) if c1 > c0 else 0.0
        sy = (h[r1, c] - h[r0, c]) * fy
        inv_n = 1.0 / np.sqrt(1.0 + sx * sx + sy * sy)
        nx[c] = -sx * inv_n
        ny[c] = -sy * inv_n
        nz[c] = inv_n


@njit(cache=True, error_model="numpy")
def _row_lit(h: np.ndarray, r: int, x: np.ndarray, lines: np.ndarray, walk: int, lit: np.ndarray) -> None:
    """Fraction of the axis ``lines`` (x, z) each point of row ``r`` sees (running maximum of elevation)."""
    ww = h.shape[1]
    nl = lines.shape[0]
    for c in range(ww):
        lit[c] = 0.0
    for k in range(nl):
        lx, lz = lines[k, 0], lines[k, 1]
        best = -np.inf
        for j in range(ww):
            c = j if walk > 0 else ww - 1 - j
            g = (h[r, c] - lz) / abs(x[c] - lx)
            if g >= best:
                best = g
                lit[c] += 1.0
    for c in range(ww):
        lit[c] /= nl


@njit(cache=True, error_model="numpy", fastmath=True)
def _row_irradiance(
    h: np.ndarray,
    r: int,
    x: np.ndarray,
    yr: float,
    emitters: np.ndarray,
    led_normal: np.ndarray,
    exponent: float,
    nx: np.ndarray,
    ny: np.ndarray,
    nz: np.ndarray,
    acc: np.ndarray,
) -> None:
    """``acc[c] = sum_e cos_led**m * max(0, n . l) / r**2`` over the emitters, for row ``r``."""
    ww = h.shape[1]
    anx, any_, anz = led_normal[0], led_normal[1], led_normal[2]
    for c in range(ww):
        acc[c] = 0.0
    for e in range(emitters.shape[0]):
        ex, ey, ez = emitters[e, 0], emitters[e, 1], emitters[e, 2]
        dy = ey - yr
        if exponent == 1.0:  # Lambertian diffuser: cos_led * cos_s / r**2 = (a . d)(n . d) / r**4
            for c in range(ww):
                dx = ex - x[c]
                dz = ez - h[r, c]
                ndl = max(nx[c] * dx + ny[c] * dy + nz[c] * dz, 0.0)
                cl = max(-(anx * dx + any_ * dy + anz * dz), 0.0)
                r2 = dx * dx + dy * dy + dz * dz
                acc[c] += cl * ndl / (r2 * r2)
        else:
            for c in range(ww):
                dx = ex - x[c]
                dz = ez - h[r, c]
                ndl = max(nx[c] * dx + ny[c] * dy + nz[c] * dz, 0.0)
                cl = max(-(anx * dx + any_ * dy + anz * dz), 0.0)
                r2 = dx * dx + dy * dy + dz * dz
                inv_r = 1.0 / np.sqrt(r2)
                acc[c] += (cl * inv_r) ** exponent * ndl * inv_r * inv_r * inv_r


@njit(cache=True, error_model="numpy")
def _array_irradiance_kernel(
    h: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    pixel_mm: float,
    emitters: np.ndarray,
    led_normal: np.ndarray,
    exponent: float,
    lines: np.ndarray,
    walk: int,
    shadows: bool,
    irradiance: np.ndarray,
    lit: np.ndarray,
) -> None:
    """Diffuse irradiance per unit emitter weight and lit fraction of one array (row by row).

    ``irradiance[r, c] = lit * sum_e cos_led**m * max(0, n . l) / r**2`` over the emitters;
    ``lit[r, c]`` the fraction of the array's axis ``lines`` (x, z) that the point sees in its
    row's vertical plane (1 without shadows). ``walk`` is +1 when the array is on the ``-x``
    side (rows are walked away from the light), -1 otherwise.
    """
    hh, ww = h.shape
    inv_p = 1.0 / pixel_mm
    nx = np.empty(ww)
    ny = np.empty(ww)
    nz = np.empty(ww)
    acc = np.empty(ww)
    row_lit = np.ones(ww)
    for r in range(hh):
        _row_normals(h, r, inv_p, nx, ny, nz)
        if shadows:
            _row_lit(h, r, x, lines, walk, row_lit)
        _row_irradiance(h, r, x, y[r], emitters, led_normal, exponent, nx, ny, nz, acc)
        for c in range(ww):
            lit[r, c] = row_lit[c]
            irradiance[r, c] = acc[c] * row_lit[c]


@njit(cache=True, error_model="numpy", fastmath=True)
def _specular_kernel(
    h: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    pixel_mm: float,
    rows: np.ndarray,
    cols: np.ndarray,
    emitters: np.ndarray,
    led_normal: np.ndarray,
    exponent: float,
    camera_height_mm: float,
    shininess: float,
    out: np.ndarray,
) -> None:
    """Blinn-Phong ``sum_e cos_led**m * (n . h)**s / r**2`` (where ``n . l > 0``) at the listed pixels."""
    hh, ww = h.shape
    inv_p = 1.0 / pixel_mm
    anx, any_, anz = led_normal[0], led_normal[1], led_normal[2]
    for i in range(rows.size):
        r, c = rows[i], cols[i]
        c0, c1 = max(c - 1, 0), min(c + 1, ww - 1)
        r0, r1 = max(r - 1, 0), min(r + 1, hh - 1)
        sx = (h[r, c1] - h[r, c0]) * inv_p / (c1 - c0) if c1 > c0 else 0.0
        sy = (h[r1, c] - h[r0, c]) * inv_p / (r1 - r0) if r1 > r0 else 0.0
        inv_n = 1.0 / np.sqrt(1.0 + sx * sx + sy * sy)
        nx, ny, nz = -sx * inv_n, -sy * inv_n, inv_n
        px, py, pz = x[c], y[r], h[r, c]
        vx, vy, vz = -px, -py, camera_height_mm - pz
        vn = np.sqrt(vx * vx + vy * vy + vz * vz)
        vx, vy, vz = vx / vn, vy / vn, vz / vn
        acc = 0.0
        for e in range(emitters.shape[0]):
            lx, ly, lz = emitters[e, 0] - px, emitters[e, 1] - py, emitters[e, 2] - pz
            lr = np.sqrt(lx * lx + ly * ly + lz * lz)
            lx, ly, lz = lx / lr, ly / lr, lz / lr
            if nx * lx + ny * ly + nz * lz <= 0.0:
                continue
            cl = -(anx * lx + any_ * ly + anz * lz)
            if cl <= 0.0:
                continue
            hx, hy, hz = lx + vx, ly + vy, lz + vz
            hn = np.sqrt(hx * hx + hy * hy + hz * hz)
            ndh = (nx * hx + ny * hy + nz * hz) / hn
            if ndh <= 0.0:
                continue
            acc += cl**exponent * ndh**shininess / (lr * lr)
        out[i] = acc


def _array_light(rig: LedRig, array: LedArray, scene: LedScene, shadows: bool) -> tuple[np.ndarray, np.ndarray | None]:
    """Diffuse irradiance ``(H, W)`` float32 and glossy radiance factor ``(M,)`` (gloss pixels) of one array."""
    x64, y64 = rig.ground_xy_mm()
    h = scene.height_mm
    emitters = array.emitters_mm()
    weight = array.power / len(emitters) * REFERENCE_DISTANCE_MM**2
    irradiance = np.empty(h.shape, np.float64)
    lit = np.empty(h.shape, np.float64)
    _array_irradiance_kernel(
        h,
        x64,
        y64,
        float(scene.pixel_mm),
        emitters,
        array.normal,
        float(array.pattern_exponent),
        np.ascontiguousarray(array.axis_lines_xz()),
        1 if array.side < 0 else -1,
        bool(shadows),
        irradiance,
        lit,
    )
    irradiance *= weight
    gloss_idx = np.flatnonzero(scene.gloss > 0)
    if not gloss_idx.size:
        return irradiance.astype(np.float32), None
    rows, cols = np.unravel_index(gloss_idx, h.shape)
    spec = np.empty(gloss_idx.size)
    _specular_kernel(
        h,
        x64,
        y64,
        float(scene.pixel_mm),
        rows.astype(np.int64),
        cols.astype(np.int64),
        emitters,
        array.normal,
        float(array.pattern_exponent),
        float(rig.camera_height_mm),
        float(scene.shininess),
        spec,
    )
    shin = scene.shininess
    spec *= weight * (shin + 8.0) / 8.0 * scene.gloss.ravel()[gloss_idx] * lit.ravel()[gloss_idx]
    return irradiance.astype(np.float32), spec


def led_frame_signal(
    rig: LedRig,
    scene: LedScene,
    *,
    lights: Sequence[str] = ("red", "blue"),
    shadows: bool = True,
) -> np.ndarray:
    """``(H, W, 3)`` float32: the noise-free camera signal in DN, before rounding and saturation.

    The expected value of :func:`render_led_frame` where it does not saturate (see the
    module docstring for the model).

    Parameters
    ----------
    rig : LedRig
        The virtual rig.
    scene : LedScene
        The scene, made for this rig (same shape and ``pixel_mm``).
    lights : sequence of str
        The arrays that are on: any of ``"red"``, ``"blue"`` (empty: ambient light only).
    shadows : bool
        Cast shadows from the height map (row-plane test, see the module docstring).

    Returns
    -------
    (H, W, 3) float32, DN (channels R, G, B)

    Raises
    ------
    InputError
        An unknown light, a scene of another rig (shape or ``pixel_mm``).
    ShapeError
        The scene's maps do not have the rig's image shape.
    """
    _check_scene(rig, scene)
    names = list(lights) if not isinstance(lights, str) else [lights]
    for name in names:
        check_choice(name, ("red", "blue"), "lights")
    if len(set(names)) != len(names):
        raise InputError(f"lights: expected each of 'red', 'blue' at most once, got {names!r}")
    if not isinstance(shadows, (bool, np.bool_)):
        raise InputError(f"shadows: expected True or False, got {shadows!r}")
    gloss_idx = np.flatnonzero(scene.gloss > 0)
    on = [rig.array(name) for name in names if rig.array(name).power > 0.0]
    irradiance = np.zeros((len(on), *scene.shape), np.float32)
    emission = np.zeros((len(on), 3))
    spec_rgb = np.zeros((gloss_idx.size, 3))
    for i, arr in enumerate(on):
        irr, spec = _array_light(rig, arr, scene, bool(shadows))
        irradiance[i] = irr
        emission[i] = arr.emission_rgb
        if spec is not None:
            spec_rgb += spec[:, None] * np.asarray(arr.emission_rgb)
    response = rig.exposure * np.asarray(rig.crosstalk)
    signal = np.empty((*scene.shape, 3), np.float32)
    _signal_kernel(scene.albedo_rgb, irradiance, emission, np.asarray(rig.ambient_rgb), response, signal)
    if gloss_idx.size:
        flat = signal.reshape(-1, 3)
        flat[gloss_idx] += (spec_rgb @ response.T).astype(np.float32)
    return signal


@njit(cache=True, error_model="numpy", fastmath=True)
def _signal_kernel(
    albedo: np.ndarray,
    irradiance: np.ndarray,
    emission: np.ndarray,
    ambient: np.ndarray,
    response: np.ndarray,
    out: np.ndarray,
) -> None:
    """``out[r, c] = response @ (albedo[r, c] * (ambient + sum_a irradiance[a, r, c] * emission[a]))``."""
    na = irradiance.shape[0]
    hh, ww = albedo.shape[0], albedo.shape[1]
    band = np.empty(3)
    for r in range(hh):
        for c in range(ww):
            for k in range(3):
                v = ambient[k]
                for a in range(na):
                    v += irradiance[a, r, c] * emission[a, k]
                band[k] = albedo[r, c, k] * v
            for ch in range(3):
                out[r, c, ch] = response[ch, 0] * band[0] + response[ch, 1] * band[1] + response[ch, 2] * band[2]


def render_led_frame(
    rig: LedRig,
    scene: LedScene,
    *,
    lights: Sequence[str] = ("red", "blue"),
    shadows: bool = True,
    rng: np.random.Generator | int | None = 0,
) -> np.ndarray:
    """What the RGB camera sees of ``scene`` with the chosen LED arrays on.

    Both arrays on is a measurement frame; the normalisation frame of the empty surface is
    ``render_led_frame(rig, led_scene("flat", rig))``.

    Parameters
    ----------
    rig : LedRig
        The virtual rig.
    scene : LedScene
        The scene, made for this rig (same shape and ``pixel_mm``).
    lights : sequence of str
        The arrays that are on: any of ``"red"``, ``"blue"`` (empty: ambient light only).
    shadows : bool
        Cast shadows from the height map (row-plane test, see the module docstring).
    rng : numpy.random.Generator or int or None
        Noise source; the same seed gives the same frame.

    Returns
    -------
    (H, W, 3) uint8 (``bit_depth`` <= 8) or uint16, channels R, G, B

    Raises
    ------
    InputError
        An unknown light, a scene of another rig, a bad ``rng``.
    ShapeError
        The scene's maps do not have the rig's image shape.

    Examples
    --------
    >>> from lightscan.sim.led_scenes import led_scene
    >>> rig = LedRig.preset("800x600")
    >>> reference = render_led_frame(rig, led_scene("flat", rig))
    >>> int(reference[..., 0].mean()) > int(reference[..., 1].mean())  # red light, little green
    True
    """
    gen = as_rng(rng)
    image = led_frame_signal(rig, scene, lights=lights, shadows=shadows)
    noise = gen.standard_normal(image.shape, dtype=np.float32)
    out = np.empty(image.shape, rig.dtype)
    gain = rig.max_dn / rig.full_well_electrons if rig.shot_noise else 0.0
    _quantise_kernel(image, noise, float(rig.read_noise_dn**2), gain, float(rig.max_dn), out)
    return out


@njit(cache=True, error_model="numpy", fastmath=True)
def _quantise_kernel(
    signal: np.ndarray, noise: np.ndarray, read_var: float, gain: float, max_dn: float, out: np.ndarray
) -> None:
    """``out = clip(rint(signal + sqrt(read_var + gain * signal) * noise), 0, max_dn)`` (shot + read noise)."""
    flat_s = signal.reshape(-1)
    flat_n = noise.reshape(-1)
    flat_o = out.reshape(-1)
    for i in range(flat_s.size):
        s = flat_s[i]
        v = s + np.sqrt(read_var + gain * max(s, 0.0)) * flat_n[i]
        flat_o[i] = min(max(np.rint(v), 0.0), max_dn)
