"""Road scenes for the virtual LED rig, with their ground truth.

A :class:`LedScene` holds, on the camera's pixel grid, the height of the surface above
the reference plane (mm, negative below), its RGB albedo, a gloss weight (0 = Lambertian)
and truth masks of paint and specular (wet) pixels. :func:`led_scene` builds the named
scenes of the two-colour LED method:

=========== =================================================================================
name        what it holds
=========== =================================================================================
flat        the empty road (the normalisation surface)
block       a 5 cm block: flat top ``0.12 W`` square, chamfered sides at ``side_deg`` (30°)
gutter      a 2.7 cm deep gutter along ``y`` (parallel to the arrays): flat bottom
            ``0.12 W`` wide, walls at ``side_deg`` (30°)
bump        a 1.9 cm rock-like bump (an irregular rounded mound, ``0.05 W`` radius scale)
potholes    four elliptical potholes (mean radius ``0.05 W`` to ``0.09 W``, aspect 0.75 to
            1.3), 8 mm to ``0.35`` radius deep (up to 16 mm with the default field), smooth cosine walls
            (slopes <= 0.63)
cracks      three meandering V-shaped cracks, 3-8 mm wide and 2-5 mm deep
paint       red and blue paint marks on the flat road
wet         six wet spots (gloss 1, darker albedo) on the flat road, two on each array's
            mirror line (where the camera sees the array reflected) and two near the axis;
            their highlights saturate the camera
=========== =================================================================================

``W`` is the width of the rig's field at the reference plane; lateral sizes are fractions
of it and heights are in mm, and everything lies inside the ``0.5625 W`` high band that
every preset resolution sees (16:9 is the flattest aspect), so every resolution of a rig
(:meth:`~lightscan.sim.led_rig.LedRig.with_size`) sees the same physical scene. The road is
a grey asphalt-like texture (albedo about 0.30 with fine and coarse variation of a few
per cent, ±1 % independent variation per band) and a slight surface roughness
(:data:`ASPHALT_ROUGHNESS_MM` RMS); it is drawn on a fixed 0.5 mm lattice and sampled at the
pixels, so it too is the same at every resolution. The road depends only on ``rng``: two
scenes made with the same ``rng`` share it, as if the object had been put on the road that
the normalisation frame saw (use another ``rng`` for a normalisation frame of another patch).

The block's and the gutter's sides are chamfers, not steps: the method measures slopes
that both arrays light. A side steeper than an array's elevation (about 34-49° over the
default field) is dark in that array's light and casts a shadow behind it (the published method's
"tails"); ``side_deg`` up to 85° builds such a block or gutter.

Examples
--------
>>> from lightscan.sim.led_rig import LedRig
>>> rig = LedRig.preset("800x600")
>>> scene = led_scene("block", rig)
>>> round(float(scene.height_mm[300, 400]))  # the top, at the image centre
50
"""

from __future__ import annotations

import itertools
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from lightscan._core.errors import FileFormatError, InputError, MissingFileError, ShapeError
from lightscan._core.files import atomic_path
from lightscan._core.validation import as_rng, check_choice, check_positive, check_range
from lightscan.sim.led_rig import LedRig

__all__ = [
    "ASPHALT_ALBEDO",
    "ASPHALT_ROUGHNESS_MM",
    "BLOCK_HEIGHT_MM",
    "BUMP_HEIGHT_MM",
    "GUTTER_DEPTH_MM",
    "LED_SCENE_FILE_VERSION",
    "LED_SCENE_NAMES",
    "PAINT_BLUE_RGB",
    "PAINT_RED_RGB",
    "LedScene",
    "ground_truth_height",
    "led_scene",
    "slope_truth",
]

#: Height of the block, mm.
BLOCK_HEIGHT_MM = 50.0
#: Depth of the gutter, mm.
GUTTER_DEPTH_MM = 27.0
#: Height of the rock-like bump, mm.
BUMP_HEIGHT_MM = 19.0
#: Mean albedo of the asphalt (grey, all bands).
ASPHALT_ALBEDO = 0.30
#: RMS height of the road's roughness, mm (correlation length ~2 mm).
ASPHALT_ROUGHNESS_MM = 0.03
#: Albedo of the red and blue road paint (R, G, B bands).
PAINT_RED_RGB = (0.70, 0.10, 0.08)
PAINT_BLUE_RGB = (0.08, 0.15, 0.65)
#: Albedo factor of wet asphalt and the gloss exponent of the water film.
WET_DARKENING = 0.55
WET_SHININESS = 30.0

#: Version of the scene file written by :meth:`LedScene.save`.
LED_SCENE_FILE_VERSION = 1

LED_SCENE_NAMES = ("flat", "block", "gutter", "bump", "potholes", "cracks", "paint", "wet")

_LATTICE_MM = 0.5
_BAND_ASPECT = 1080 / 1920  # the flattest preset: every preset sees this band around the axis
_DEFAULT_SIDE_DEG = 30.0
_EDGE_ROUNDING_MM = 2.0


def _check_map(value: Any, shape: tuple[int, ...] | None, name: str, dtype: Any) -> np.ndarray:
    arr = np.asarray(value)
    if dtype is bool:
        if arr.dtype != np.bool_:
            raise InputError(f"LedScene.{name}: expected a boolean array, got dtype {arr.dtype}")
    else:
        try:
            arr = np.asarray(arr, dtype=np.float64)
        except (TypeError, ValueError):
            raise InputError(f"LedScene.{name}: expected an array of numbers, got {type(value).__name__}") from None
        if not np.all(np.isfinite(arr)):
            raise InputError(f"LedScene.{name}: expected finite values (NaN or inf found)")
    if shape is not None and arr.shape != shape:
        raise ShapeError(f"LedScene.{name}: expected shape {shape}, got {arr.shape}")
    arr = np.array(arr, copy=True)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class LedScene:
    """A road scene on the camera's pixel grid, with its ground truth.

    ============== ========= ============================================================
    field          unit      meaning
    ============== ========= ============================================================
    height_mm      mm        (H, W) height above the reference plane (negative below)
    albedo_rgb     --        (H, W, 3) diffuse albedo in the R, G, B bands, in [0, 1]
    gloss          --        (H, W) specular (Blinn-Phong) weight, >= 0; 0 = Lambertian
    paint_mask     --        (H, W) bool: paint (coloured albedo) pixels
    specular_mask  --        (H, W) bool: glossy (wet) pixels
    pixel_mm       mm/px     ground sampling of the grid (the rig's ``pixel_mm``)
    name           --        the scene's name
    shininess      --        Blinn-Phong exponent of the glossy pixels, > 0
    ============== ========= ============================================================

    Arrays are stored as read-only copies (height, albedo and gloss in float64);
    :meth:`save` and :meth:`load` keep a scene in an NPZ file.

    Raises
    ------
    InputError
        Non-finite values, albedo outside [0, 1], negative gloss, masks that are not boolean,
        a non-positive ``pixel_mm`` or ``shininess``.
    ShapeError
        Maps whose shapes do not agree with ``height_mm``.
    """

    height_mm: np.ndarray
    albedo_rgb: np.ndarray
    gloss: np.ndarray
    paint_mask: np.ndarray
    specular_mask: np.ndarray
    pixel_mm: float
    name: str = "scene"
    shininess: float = WET_SHININESS

    def __post_init__(self) -> None:
        height = _check_map(self.height_mm, None, "height_mm", float)
        if height.ndim != 2 or min(height.shape) < 1:
            raise ShapeError(f"LedScene.height_mm: expected shape (H, W), got {height.shape}")
        shape = height.shape
        object.__setattr__(self, "height_mm", height)
        albedo = _check_map(self.albedo_rgb, (*shape, 3), "albedo_rgb", float)
        if albedo.min() < 0 or albedo.max() > 1:
            raise InputError(
                f"LedScene.albedo_rgb: expected values in [0, 1], got [{albedo.min():.3g}, {albedo.max():.3g}]"
            )
        object.__setattr__(self, "albedo_rgb", albedo)
        gloss = _check_map(self.gloss, shape, "gloss", float)
        if gloss.min() < 0:
            raise InputError(f"LedScene.gloss: expected values >= 0, got minimum {gloss.min():.3g}")
        object.__setattr__(self, "gloss", gloss)
        object.__setattr__(self, "paint_mask", _check_map(self.paint_mask, shape, "paint_mask", bool))
        object.__setattr__(self, "specular_mask", _check_map(self.specular_mask, shape, "specular_mask", bool))
        object.__setattr__(self, "pixel_mm", check_positive(self.pixel_mm, "LedScene.pixel_mm"))
        if not isinstance(self.name, str) or not self.name:
            raise InputError(f"LedScene.name: expected a non-empty string, got {self.name!r}")
        object.__setattr__(self, "shininess", check_positive(self.shininess, "LedScene.shininess"))

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)`` of the maps."""
        return (int(self.height_mm.shape[0]), int(self.height_mm.shape[1]))

    def save(self, path: str | os.PathLike[str], *, overwrite: bool = False) -> Path:
        """Write the scene to ``path`` as a compressed NPZ file (atomically); return the path.

        The file holds the five maps and a JSON header (``version``, ``pixel_mm``, ``name``,
        ``shininess``); :meth:`load` reads it back exactly.

        Raises
        ------
        OutputExistsError
            ``path`` exists and ``overwrite`` is false.
        MissingFileError
            The folder of ``path`` does not exist.
        """
        header = {
            "version": LED_SCENE_FILE_VERSION,
            "pixel_mm": self.pixel_mm,
            "name": self.name,
            "shininess": self.shininess,
        }
        dest = Path(path)
        with atomic_path(dest, overwrite=overwrite) as tmp, open(tmp, "wb") as fh:
            np.savez_compressed(
                fh,
                header=np.array(json.dumps(header)),
                height_mm=self.height_mm,
                albedo_rgb=self.albedo_rgb,
                gloss=self.gloss,
                paint_mask=self.paint_mask,
                specular_mask=self.specular_mask,
            )
        return dest

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> LedScene:
        """Read a scene written by :meth:`save`.

        Raises
        ------
        MissingFileError
            ``path`` does not exist.
        FileFormatError
            Not a scene file, or one of another version.
        """
        src = Path(path)
        if not src.is_file():
            raise MissingFileError(f"path: expected an LED scene file, {src} does not exist")
        keys = ("height_mm", "albedo_rgb", "gloss", "paint_mask", "specular_mask")
        try:
            with np.load(src, allow_pickle=False) as data:
                header = json.loads(str(data["header"]))
                maps = {key: np.array(data[key]) for key in keys}
        except (OSError, ValueError, KeyError) as exc:
            raise FileFormatError(f"path: expected an LED scene NPZ file, cannot read {src}: {exc}") from None
        if not isinstance(header, dict) or header.get("version") != LED_SCENE_FILE_VERSION:
            raise FileFormatError(
                f"path: expected an LED scene file of version {LED_SCENE_FILE_VERSION}, got header {header!r} in {src}"
            )
        try:
            return cls(
                **maps,
                pixel_mm=header["pixel_mm"],
                name=header["name"],
                shininess=header["shininess"],
            )
        except (KeyError, InputError) as exc:
            raise FileFormatError(f"path: invalid LED scene in {src}: {exc}") from None


def ground_truth_height(scene: LedScene) -> np.ndarray:
    """``(H, W)`` float64 height above the reference plane, mm (a writable copy).

    Raises
    ------
    InputError
        ``scene`` is not a :class:`LedScene`.
    """
    if not isinstance(scene, LedScene):
        raise InputError(f"scene: expected a LedScene, got {type(scene).__name__}")
    return np.array(scene.height_mm, copy=True)


def slope_truth(scene: LedScene) -> tuple[np.ndarray, np.ndarray]:
    """``(dz/dx, dz/dy)``, each ``(H, W)`` float64, mm per mm: the height map's slopes.

    Central differences on the pixel grid (one-sided at the borders), ``x`` along the
    columns and ``y`` along the rows: the slopes from which the renderer takes its normals.

    Raises
    ------
    InputError
        ``scene`` is not a :class:`LedScene`.
    """
    if not isinstance(scene, LedScene):
        raise InputError(f"scene: expected a LedScene, got {type(scene).__name__}")
    h = scene.height_mm
    if h.shape[0] < 2 or h.shape[1] < 2:
        return np.zeros_like(h), np.zeros_like(h)
    dzdy, dzdx = np.gradient(h, scene.pixel_mm)
    return dzdx, dzdy


# --- the road ------------------------------------------------------------------------


class _Lattice:
    """Smooth random fields on fixed mm lattices, sampled at a rig's pixel centres.

    A field of correlation ``sigma`` is drawn on a lattice of spacing ``sigma / 3`` (0.5 mm
    to 2 mm) centred on the camera's axis and covering a square of side ``width_mm``: its
    values do not depend on the resolution, only on ``rng``.
    """

    def __init__(self, rig: LedRig, width_mm: float, rng: np.random.Generator) -> None:
        self.width_mm = width_mm
        self.rng = rng
        self.x, self.y = rig.ground_xy_mm()

    def field(self, sigma_mm: float) -> np.ndarray:
        """A zero-mean, unit-RMS Gaussian-correlated field ``(H, W)`` (one draw from ``rng``)."""
        spacing = min(max(sigma_mm / 3.0, _LATTICE_MM), 4 * _LATTICE_MM)
        n = math.ceil(self.width_mm / spacing) + 4
        white = self.rng.standard_normal((n, n), dtype=np.float32)
        smooth = np.asarray(
            cv2.GaussianBlur(white, (0, 0), sigma_mm / spacing, borderType=cv2.BORDER_REFLECT), np.float32
        )
        smooth -= smooth.mean()
        smooth /= smooth.std()
        half = (n - 1) / 2.0
        cols = (self.x / spacing + half).astype(np.float32)
        rows = (self.y / spacing + half).astype(np.float32)
        map_x = np.ascontiguousarray(np.broadcast_to(cols[None, :], (rows.size, cols.size)))
        map_y = np.ascontiguousarray(np.broadcast_to(rows[:, None], (rows.size, cols.size)))
        # bilinear sampling at the pixel centres
        sampled = cv2.remap(smooth, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        return np.asarray(sampled, dtype=np.float64)


@dataclass
class _Road:
    height: np.ndarray
    albedo: np.ndarray
    fine: np.ndarray


def _road(rig: LedRig, width_mm: float, rng: np.random.Generator) -> _Road:
    lattice = _Lattice(rig, width_mm, rng)
    fine = lattice.field(0.7)
    coarse = lattice.field(6.0)
    grey = ASPHALT_ALBEDO * (1.0 + 0.08 * fine + 0.05 * coarse)
    bands = np.stack([1.0 + 0.01 * lattice.field(3.0) for _ in range(3)], axis=-1)
    albedo = np.clip(grey[..., None] * bands, 0.02, 0.95)
    height = ASPHALT_ROUGHNESS_MM * lattice.field(2.0)
    return _Road(height=height, albedo=albedo, fine=fine)


def _round_edges(height: np.ndarray, pixel_mm: float) -> np.ndarray:
    sigma = _EDGE_ROUNDING_MM / pixel_mm
    return np.asarray(cv2.GaussianBlur(height, (0, 0), sigma, borderType=cv2.BORDER_REPLICATE), dtype=np.float64)


# --- the objects ---------------------------------------------------------------------


def _block(x: np.ndarray, y: np.ndarray, width_mm: float, side_deg: float, pixel_mm: float) -> np.ndarray:
    half_top = 0.06 * width_mm
    d = np.maximum(np.abs(x)[None, :], np.abs(y)[:, None]) - half_top
    h = np.clip(BLOCK_HEIGHT_MM - np.maximum(d, 0.0) * math.tan(math.radians(side_deg)), 0.0, BLOCK_HEIGHT_MM)
    return _round_edges(h, pixel_mm)


def _gutter(x: np.ndarray, shape: tuple[int, int], width_mm: float, side_deg: float, pixel_mm: float) -> np.ndarray:
    half_bottom = 0.06 * width_mm
    d = np.abs(x) - half_bottom
    row = -np.clip(GUTTER_DEPTH_MM - np.maximum(d, 0.0) * math.tan(math.radians(side_deg)), 0.0, GUTTER_DEPTH_MM)
    h = np.broadcast_to(row[None, :], shape).copy()
    return _round_edges(h, pixel_mm)


def _bump(x: np.ndarray, y: np.ndarray, width_mm: float, rng: np.random.Generator) -> np.ndarray:
    sigma0 = 0.05 * width_mm
    a2, a3 = 0.12 * rng.uniform(0.6, 1.0), 0.06 * rng.uniform(0.6, 1.0)
    p2, p3 = rng.uniform(0, 2 * math.pi, size=2)
    xx, yy = x[None, :], y[:, None]
    theta = np.arctan2(yy, xx)
    sigma = sigma0 * (1.0 + a2 * np.cos(2 * theta + p2) + a3 * np.cos(3 * theta + p3))
    rho2 = (xx * xx + yy * yy) / (sigma * sigma)
    return np.asarray(BUMP_HEIGHT_MM * np.exp(-0.5 * rho2))


def _potholes(x: np.ndarray, y: np.ndarray, width_mm: float, rng: np.random.Generator) -> np.ndarray:
    h = np.zeros((y.size, x.size))
    half_w, half_h = 0.5 * width_mm, 0.5 * _BAND_ASPECT * width_mm
    placed: list[tuple[float, float, float]] = []
    for _ in range(1000):  # four that do not overlap (fewer in a field too small for them)
        if len(placed) == 4:
            break
        radius = rng.uniform(0.05, 0.09) * width_mm
        cx = rng.uniform(-half_w + 1.2 * radius, half_w - 1.2 * radius)
        cy = rng.uniform(-half_h + 1.2 * radius, half_h - 1.2 * radius)
        if any(math.hypot(cx - px, cy - py) < 1.1 * (radius + pr) for px, py, pr in placed):
            continue
        placed.append((cx, cy, radius))
        depth = rng.uniform(8.0, max(8.0, 0.35 * radius))  # walls at most pi/2 * 0.35 * sqrt(1.3) = 0.63 steep
        aspect = rng.uniform(0.75, 1.3)
        angle = rng.uniform(0, math.pi)
        cols = np.flatnonzero(np.abs(x - cx) < 1.4 * radius)
        rows = np.flatnonzero(np.abs(y - cy) < 1.4 * radius)
        if cols.size == 0 or rows.size == 0:
            continue
        dx = x[cols][None, :] - cx
        dy = y[rows][:, None] - cy
        u = (dx * math.cos(angle) + dy * math.sin(angle)) * math.sqrt(aspect)
        v = (-dx * math.sin(angle) + dy * math.cos(angle)) / math.sqrt(aspect)
        rho = np.sqrt(u * u + v * v) / radius
        bowl = np.where(rho < 1.0, -depth * 0.5 * (1.0 + np.cos(math.pi * np.minimum(rho, 1.0))), 0.0)
        h[np.ix_(rows, cols)] = np.minimum(h[np.ix_(rows, cols)], bowl)
    return h


def _polyline_distance(x: np.ndarray, y: np.ndarray, pts: np.ndarray, reach: float) -> np.ndarray:
    """Distance (mm) from every grid point to a polyline, ``inf`` farther than ``reach``."""
    dist = np.full((y.size, x.size), np.inf)
    for (ax, ay), (bx, by) in itertools.pairwise(pts):
        cols = np.flatnonzero((x >= min(ax, bx) - reach) & (x <= max(ax, bx) + reach))
        rows = np.flatnonzero((y >= min(ay, by) - reach) & (y <= max(ay, by) + reach))
        if cols.size == 0 or rows.size == 0:
            continue
        sx, sy = bx - ax, by - ay
        if sx * sx + sy * sy < 1e-12:  # a repeated vertex (clipped at the border)
            continue
        px = x[cols][None, :] - ax
        py = y[rows][:, None] - ay
        t = np.clip((px * sx + py * sy) / (sx * sx + sy * sy), 0.0, 1.0)
        d = np.hypot(px - t * sx, py - t * sy)
        block = np.ix_(rows, cols)
        dist[block] = np.minimum(dist[block], d)
    return dist


def _cracks(x: np.ndarray, y: np.ndarray, width_mm: float, rng: np.random.Generator) -> np.ndarray:
    h = np.zeros((y.size, x.size))
    half_w, half_h = 0.45 * width_mm, 0.45 * _BAND_ASPECT * width_mm
    for _ in range(3):
        crack_w = rng.uniform(3.0, 8.0)
        depth = rng.uniform(2.0, 5.0)
        start = np.array([rng.uniform(-half_w, half_w), rng.uniform(-half_h, half_h)])
        heading = rng.uniform(0, 2 * math.pi)
        pts = [start]
        for _ in range(7):
            heading += rng.normal(0.0, 0.5)
            step = rng.uniform(0.04, 0.08) * width_mm
            nxt = pts[-1] + step * np.array([math.cos(heading), math.sin(heading)])
            nxt = np.clip(nxt, [-half_w, -half_h], [half_w, half_h])
            pts.append(nxt)
        dist = _polyline_distance(x, y, np.array(pts), crack_w)
        groove = -depth * np.clip(1.0 - dist / (0.5 * crack_w), 0.0, 1.0)
        h = np.minimum(h, groove)
    return h


def _paint_masks(x: np.ndarray, y: np.ndarray, width_mm: float) -> tuple[np.ndarray, np.ndarray]:
    xx, yy = x[None, :], y[:, None]
    w = width_mm
    red = (np.abs(xx + 0.12 * w) < 0.15 * w) & (np.abs(yy + 0.12 * w) < 0.03 * w)
    red |= np.hypot(xx - 0.25 * w, yy + 0.1 * w) < 0.05 * w
    blue = (np.abs(xx - 0.08 * w) < 0.15 * w) & (np.abs(yy - 0.13 * w) < 0.03 * w)
    blue |= np.hypot(xx + 0.3 * w, yy - 0.1 * w) < 0.05 * w
    return red, blue


def _wet_mask(rig: LedRig, x: np.ndarray, y: np.ndarray, width_mm: float) -> np.ndarray:
    xx, yy = x[None, :], y[:, None]
    w = width_mm
    half_w = 0.5 * w
    radius = 0.05 * w
    centres: list[tuple[float, float]] = []
    for arr in (rig.blue, rig.red):
        ax, _, az = arr.position_mm
        mirror_x = ax * rig.camera_height_mm / (rig.camera_height_mm + az)  # where a flat mirror shows the array
        mirror_x = float(np.clip(mirror_x, -half_w + radius, half_w - radius))
        centres += [(mirror_x, -0.12 * w), (mirror_x, 0.12 * w)]
    centres += [(-0.06 * w, 0.0), (0.07 * w, 0.02 * w)]
    mask = np.zeros((y.size, x.size), bool)
    for cx, cy in centres:
        mask |= ((xx - cx) / radius) ** 2 + ((yy - cy) / (0.8 * radius)) ** 2 < 1.0
    return mask


def led_scene(
    name: str,
    rig: LedRig,
    *,
    rng: np.random.Generator | int | None = 0,
    side_deg: float | None = None,
) -> LedScene:
    """A named road scene for ``rig`` (see the module docstring for the list).

    Parameters
    ----------
    name : str
        One of :data:`LED_SCENE_NAMES`.
    rig : LedRig
        The rig whose camera grid (shape, ``pixel_mm``) the maps are made for.
    rng : numpy.random.Generator or int or None
        Draws the road texture (first) and the random objects (potholes, cracks, the bump's
        outline); the same seed gives the same scene at every resolution of the rig.
    side_deg : float, optional
        Slope of the block's or the gutter's sides in degrees, (0, 85]; default 30. Only
        for ``"block"`` and ``"gutter"``.

    Returns
    -------
    LedScene

    Raises
    ------
    InputError
        An unknown name (the message lists the names), ``side_deg`` out of range or given
        for another scene, a bad ``rng``, a rig that is not a :class:`LedRig`.

    Examples
    --------
    >>> from lightscan.sim.led_rig import LedRig
    >>> rig = LedRig.preset("800x600")
    >>> bottom = led_scene("gutter", rig).height_mm[:, 400]  # a column at the image centre
    >>> round(float(np.median(bottom)))
    -27
    """
    check_choice(name, LED_SCENE_NAMES, "name")
    if not isinstance(rig, LedRig):
        raise InputError(f"rig: expected a LedRig, got {type(rig).__name__}")
    if side_deg is not None:
        if name not in ("block", "gutter"):
            raise InputError(f"side_deg: only for the 'block' and 'gutter' scenes, got it for {name!r}")
        side_deg = check_range(side_deg, 1e-6, 85.0, "side_deg")
    side = _DEFAULT_SIDE_DEG if side_deg is None else float(side_deg)
    gen = as_rng(rng)
    texture_rng, object_rng = (np.random.default_rng(s) for s in gen.integers(0, 2**63 - 1, size=2))
    width_mm = rig.field_mm[0]
    p = rig.pixel_mm
    x, y = rig.ground_xy_mm()
    shape = rig.image_size.shape
    road = _road(rig, width_mm, texture_rng)

    height = np.zeros(shape)
    albedo = road.albedo
    gloss = np.zeros(shape)
    paint = np.zeros(shape, bool)
    specular = np.zeros(shape, bool)
    if name == "block":
        height = _block(x, y, width_mm, side, p)
    elif name == "gutter":
        height = _gutter(x, shape, width_mm, side, p)
    elif name == "bump":
        height = _bump(x, y, width_mm, object_rng)
    elif name == "potholes":
        height = _potholes(x, y, width_mm, object_rng)
    elif name == "cracks":
        height = _cracks(x, y, width_mm, object_rng)
    elif name == "paint":
        red, blue = _paint_masks(x, y, width_mm)
        texture = (1.0 + 0.03 * road.fine)[..., None]
        albedo = albedo.copy()
        albedo[red] = np.clip(np.asarray(PAINT_RED_RGB) * texture[red], 0.0, 1.0)
        albedo[blue] = np.clip(np.asarray(PAINT_BLUE_RGB) * texture[blue], 0.0, 1.0)
        paint = red | blue
    elif name == "wet":
        specular = _wet_mask(rig, x, y, width_mm)
        albedo = albedo.copy()
        albedo[specular] *= WET_DARKENING
        gloss = specular.astype(np.float64)
    return LedScene(
        height_mm=height + road.height,
        albedo_rgb=albedo,
        gloss=gloss,
        paint_mask=paint,
        specular_mask=specular,
        pixel_mm=p,
        name=name,
    )
