"""Rendering what a camera of the virtual rig sees of a projected pattern, and the ground truth.

The geometry is computed once per :class:`Renderer` (one ray per camera pixel, a shadow
ray to the projector, the exact projector coordinates of every surface point, a shading
factor); each :meth:`Renderer.render` then only samples the pattern and applies the
photometric chain:

1. projector gamma and black level per projector pixel (a 256-entry table), then the
   projector's defocus if ``projector_blur_sigma_px`` > 0 (Gaussian on the projected light),
2. exact bilinear sampling at the true projector coordinates (pixel centres at integers),
3. shading (Lambert or flat) and exposure, plus ambient room light on every surface,
   plus the light of any coloured light source that is on (:mod:`lightscan.sim.lights`),
4. camera defocus (Gaussian blur),
5. shot noise (Gaussian approximation of Poisson in electrons) and read noise,
6. rounding to integer DN and saturation at ``2**bit_depth - 1``.

Light is carried in three bands, those of the projector's red, green and blue primaries
(``RenderSettings.projector_primaries`` scales each). A monochrome camera (the default,
``RenderSettings.colour=None``) weighs the bands with
:data:`~lightscan.sim.scene.MONO_RESPONSE_RGB` and gives ``(H, W)`` frames; an RGB camera
(``colour=CameraColour(...)``) mixes them through its cross-talk matrix and white balance
(:mod:`lightscan.sim.colour`) and gives ``(H, W, 3)`` RGB frames, every channel with its own
noise. Surfaces may be grey or coloured (RGB albedo, textures; :mod:`lightscan.sim.scene`).
A mono camera, a grey scene and no light sources take the original grey path, so existing
renders are reproduced bit for bit.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any, Literal

import cv2
import numpy as np

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.types import ImageSize
from lightscan._core.validation import as_rng, check_choice, check_positive, check_range
from lightscan.geometry.rig_model import RigModel
from lightscan.sim.colour import CameraColour
from lightscan.sim.lights import DirectionalLight, LightSpec, PointLight
from lightscan.sim.scene import MONO_RESPONSE_RGB, Scene, _apply, _dot, _rotate

__all__ = ["GroundTruth", "RenderSettings", "Renderer"]

SHADINGS = ("lambert", "flat")
SHADOW_REL_TOL = 1e-6  # shadow ray: an occluder must be closer than d - (1e-6 d + 1e-6 mm)
SHADOW_ABS_TOL_MM = 1e-6
_GREY_WEIGHTS_RGB = np.array(MONO_RESPONSE_RGB, dtype=np.float32)  # mono sensor response to R, G, B
LIGHT_SHADOW_T_MIN_MM = 1e-4  # shadow rays toward a light source start this far from the surface
_PROJECTOR_FOV_MARGIN = 1.25  # reject points far outside the projector's field (distortion fold-back)


@dataclass(frozen=True)
class RenderSettings:
    """Photometric model of the projector and an industrial camera.

    =========================== ======= ==========================================================
    parameter                   unit    meaning
    =========================== ======= ==========================================================
    bit_depth                   bit     camera ADC depth, 1..16; uint8 output up to 8, else uint16
    exposure                    DN      signal of a white projector pixel on an albedo-1 surface
                                        facing the projector (``cos = 1``, reference distance)
    ambient                     --      room light on every surface, fraction of ``exposure``
                                        (times albedo); shadowed pixels get only this
    projector_black_level       --      light of a black projector pixel, fraction of white
    projector_gamma             --      ``(value / 255) ** gamma``; 1.0 = linear patterns
    blur_sigma_px               px      camera defocus (Gaussian sigma); 0 = none
    projector_blur_sigma_px     px      projector defocus: the projected light image is blurred by a
                                        Gaussian of this sigma in projector pixels; 0 = sharp
    full_well_electrons         e-      electrons at the maximum DN (sets the shot noise)
    read_noise_dn               DN      read noise standard deviation
    shading                     --      ``"lambert"``: albedo * cos(normal, to projector);
                                        ``"flat"``: albedo only
    falloff_reference_mm        mm      if set, irradiance also scales by
                                        ``(falloff_reference_mm / distance to projector) ** 2``
    noise                       --      ``False`` switches shot and read noise off
    projector_primaries         --      relative output of the R, G, B primaries at full drive
                                        (each in (0, 1]); white is all three together
    colour                      --      ``None``: monochrome camera, ``(H, W)`` frames;
                                        a :class:`~lightscan.sim.colour.CameraColour`: RGB
                                        camera, ``(H, W, 3)`` frames
    =========================== ======= ==========================================================

    Ambient room light has the projector white's spectrum (it lights every band as a
    white projector pixel does).

    Shot noise uses the Gaussian approximation of Poisson statistics (variance = signal in
    electrons), exact in mean and variance and accurate above ~20 electrons (0.5 DN with
    the defaults).
    """

    bit_depth: int = 8
    exposure: float = 200.0
    ambient: float = 0.02
    projector_black_level: float = 0.01
    projector_gamma: float = 1.0
    blur_sigma_px: float = 0.5
    projector_blur_sigma_px: float = 0.0
    full_well_electrons: float = 10_000.0
    read_noise_dn: float = 0.5
    shading: Literal["lambert", "flat"] = "lambert"
    falloff_reference_mm: float | None = None
    noise: bool = True
    projector_primaries: tuple[float, float, float] = (1.0, 1.0, 1.0)
    colour: CameraColour | None = None

    def __post_init__(self) -> None:
        if (
            isinstance(self.bit_depth, bool)
            or not isinstance(self.bit_depth, (int, np.integer))
            or not 1 <= self.bit_depth <= 16
        ):
            raise InputError(f"RenderSettings.bit_depth: expected an integer in 1..16, got {self.bit_depth!r}")
        object.__setattr__(self, "bit_depth", int(self.bit_depth))
        object.__setattr__(self, "exposure", check_positive(self.exposure, "RenderSettings.exposure"))
        object.__setattr__(self, "ambient", check_range(self.ambient, 0.0, 1.0, "RenderSettings.ambient"))
        object.__setattr__(
            self,
            "projector_black_level",
            check_range(self.projector_black_level, 0.0, 1.0, "RenderSettings.projector_black_level"),
        )
        object.__setattr__(
            self, "projector_gamma", check_positive(self.projector_gamma, "RenderSettings.projector_gamma")
        )
        object.__setattr__(
            self, "blur_sigma_px", check_positive(self.blur_sigma_px, "RenderSettings.blur_sigma_px", allow_zero=True)
        )
        object.__setattr__(
            self,
            "projector_blur_sigma_px",
            check_positive(self.projector_blur_sigma_px, "RenderSettings.projector_blur_sigma_px", allow_zero=True),
        )
        object.__setattr__(
            self, "full_well_electrons", check_positive(self.full_well_electrons, "RenderSettings.full_well_electrons")
        )
        object.__setattr__(
            self, "read_noise_dn", check_positive(self.read_noise_dn, "RenderSettings.read_noise_dn", allow_zero=True)
        )
        check_choice(self.shading, SHADINGS, "RenderSettings.shading")
        if self.falloff_reference_mm is not None:
            object.__setattr__(
                self,
                "falloff_reference_mm",
                check_positive(self.falloff_reference_mm, "RenderSettings.falloff_reference_mm"),
            )
        if not isinstance(self.noise, (bool, np.bool_)):
            raise InputError(f"RenderSettings.noise: expected True or False, got {self.noise!r}")
        object.__setattr__(self, "noise", bool(self.noise))
        try:
            primaries = np.asarray(self.projector_primaries, dtype=np.float64)
        except (TypeError, ValueError):
            primaries = np.zeros(0)
        if primaries.shape != (3,) or not np.all((primaries > 0) & (primaries <= 1)):
            raise InputError(
                "RenderSettings.projector_primaries: expected three numbers in (0, 1] (R, G, B), "
                f"got {self.projector_primaries!r}"
            )
        object.__setattr__(self, "projector_primaries", tuple(float(x) for x in primaries))
        if self.colour is not None and not isinstance(self.colour, CameraColour):
            raise InputError(
                f"RenderSettings.colour: expected None (mono camera) or a CameraColour, got {type(self.colour).__name__}"
            )

    @property
    def channels(self) -> int:
        """Channels of a camera frame: 1 (mono, ``(H, W)``) or 3 (RGB, ``(H, W, 3)``)."""
        return 1 if self.colour is None else 3

    def channel_response(self) -> np.ndarray:
        """``(C, 3)`` response of each camera channel to each band (white balance included)."""
        if self.colour is None:
            return np.asarray(MONO_RESPONSE_RGB, dtype=np.float64)[None, :]
        return self.colour.response(self.projector_primaries)

    @property
    def max_dn(self) -> int:
        """Saturation level ``2**bit_depth - 1``."""
        return (1 << self.bit_depth) - 1

    @property
    def electrons_per_dn(self) -> float:
        """Conversion gain (e-/DN): ``full_well_electrons / max_dn``."""
        return self.full_well_electrons / self.max_dn

    @property
    def dtype(self) -> np.dtype:
        """Output dtype: uint8 up to 8 bit, uint16 above."""
        return np.dtype(np.uint8 if self.bit_depth <= 8 else np.uint16)

    def projector_lut(self) -> np.ndarray:
        """``(256,)`` float32 relative light output of each projector level (black level .. 1)."""
        levels = np.arange(256, dtype=np.float64) / 255.0
        black = self.projector_black_level
        return (black + (1.0 - black) * levels**self.projector_gamma).astype(np.float32)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready parameters (``colour`` as a dict or ``None``, tuples as lists)."""
        data = asdict(self)
        data["projector_primaries"] = list(self.projector_primaries)
        data["colour"] = None if self.colour is None else self.colour.to_dict()
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RenderSettings:
        """Inverse of :meth:`to_dict`; missing keys take their defaults.

        Raises
        ------
        InputError
            Unknown keys or invalid values.
        """
        known = set(cls.__dataclass_fields__)
        unknown = set(data) - known
        if unknown:
            raise InputError(f"RenderSettings: unknown keys {sorted(unknown)}, expected some of {sorted(known)}")
        values = dict(data)
        if "projector_primaries" in values:
            values["projector_primaries"] = tuple(values["projector_primaries"])
        if isinstance(values.get("colour"), dict):
            values["colour"] = CameraColour.from_dict(values["colour"])
        return cls(**values)


@dataclass(frozen=True)
class GroundTruth:
    """What the virtual camera really sees, per camera pixel.

    Attributes
    ----------
    depth_mm : (H, W) float64
        z of the surface point in the camera frame (mm), NaN where no surface.
    points_mm : (H, W, 3) float64
        Surface points in the world frame (mm), NaN where no surface.
    normals : (H, W, 3) float64
        Unit surface normals (world) facing the camera, NaN where no surface.
    u_proj, v_proj : (H, W) float64
        Exact projector coordinates (px, pixel centres at integers, the projector's
        distortion applied) of the surface point; NaN where the pixel is not ``lit``.
    hit : (H, W) bool
        The camera ray hits a surface.
    shadow : (H, W) bool
        A surface is hit but the projector does not light it (occluded, or the surface
        faces away from the projector).
    in_projector : (H, W) bool
        The surface point projects inside the projector image.
    object_index : (H, W) int64
        Index into the scene's objects, -1 where no surface.
    albedo_rgb : (H, W, 3) float64 or None
        True RGB albedo of the surface (three equal channels on grey surfaces), NaN where
        no surface. ``None`` only in truths built without it.
    irradiance : (H, W) float64 or None
        Irradiance of a full-white projector frame on the surface, relative to
        ``RenderSettings.exposure`` (``cos`` for Lambert shading, times the falloff if set;
        1 for flat shading), 0 where not ``lit``, NaN where no surface.
    """

    depth_mm: np.ndarray
    points_mm: np.ndarray
    normals: np.ndarray
    u_proj: np.ndarray
    v_proj: np.ndarray
    hit: np.ndarray
    shadow: np.ndarray
    in_projector: np.ndarray
    object_index: np.ndarray
    albedo_rgb: np.ndarray | None = None
    irradiance: np.ndarray | None = None

    def __post_init__(self) -> None:
        shape = np.shape(self.hit)
        if self.irradiance is not None and np.shape(self.irradiance) != shape:
            raise ShapeError(f"GroundTruth.irradiance: expected shape {shape}, got {np.shape(self.irradiance)}")
        if self.albedo_rgb is not None and np.shape(self.albedo_rgb) != (*shape, 3):
            raise ShapeError(f"GroundTruth.albedo_rgb: expected shape {(*shape, 3)}, got {np.shape(self.albedo_rgb)}")
        for name in ("depth_mm", "u_proj", "v_proj", "shadow", "in_projector", "object_index"):
            if np.shape(getattr(self, name)) != shape:
                raise ShapeError(f"GroundTruth.{name}: expected shape {shape}, got {np.shape(getattr(self, name))}")
        for name in ("points_mm", "normals"):
            if np.shape(getattr(self, name)) != (*shape, 3):
                raise ShapeError(
                    f"GroundTruth.{name}: expected shape {(*shape, 3)}, got {np.shape(getattr(self, name))}"
                )

    @property
    def lit(self) -> np.ndarray:
        """``(H, W)`` bool: surface hit, not in shadow, inside the projector image."""
        return self.hit & ~self.shadow & self.in_projector

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.hit.shape)  # type: ignore[return-value]


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


class Renderer:
    """Renders camera images of projected patterns for one camera of a rig.

    Parameters
    ----------
    scene : Scene
        What stands in front of the rig (world frame, mm).
    rig : RigModel
        Intrinsics and poses; the projector model is used with its distortion.
    camera_index : int
        Which camera of ``rig`` to render.
    settings : RenderSettings, optional
        Photometric model (defaults: 8-bit monochrome industrial camera).
    lights : sequence of PointLight or DirectionalLight
        Light sources besides the projector; each frame says how much each one sends
        (``light_rgb`` of :meth:`render`).

    Raises
    ------
    InputError
        Bad ``camera_index``, lights or argument types.

    Examples
    --------
    >>> from lightscan.sim import make_scene, scaled_rig_model
    >>> r = Renderer(make_scene("plane", working_distance_mm=500), scaled_rig_model(0.25))
    >>> img = r.render(np.full((200, 320), 255, np.uint8), rng=0)
    >>> img.shape, img.dtype
    ((256, 320), dtype('uint8'))
    """

    def __init__(
        self,
        scene: Scene,
        rig: RigModel,
        camera_index: int = 0,
        settings: RenderSettings | None = None,
        lights: Sequence[LightSpec] = (),
    ) -> None:
        if not isinstance(scene, Scene):
            raise InputError(f"scene: expected a Scene, got {type(scene).__name__}")
        if not isinstance(rig, RigModel):
            raise InputError(f"rig: expected a RigModel, got {type(rig).__name__}")
        settings = RenderSettings() if settings is None else settings
        if not isinstance(settings, RenderSettings):
            raise InputError(f"settings: expected RenderSettings, got {type(settings).__name__}")
        if isinstance(camera_index, bool) or not isinstance(camera_index, (int, np.integer)):
            raise InputError(f"camera_index: expected an integer, got {camera_index!r}")
        if not 0 <= camera_index < len(rig.cameras):
            raise InputError(f"camera_index: expected 0..{len(rig.cameras) - 1}, got {camera_index}")
        light_specs = tuple(lights)
        for i, spec in enumerate(light_specs):
            if not isinstance(spec, (PointLight, DirectionalLight)):
                raise InputError(f"lights[{i}]: expected a PointLight or DirectionalLight, got {type(spec).__name__}")
        self.scene = scene
        self.rig = rig
        self.camera_index = int(camera_index)
        self.settings = settings
        self.lights = light_specs
        self._truth = self._compute_geometry()
        self._lut = settings.projector_lut()

    # -- properties -------------------------------------------------------------------------------------------------------
    @property
    def camera_size(self) -> ImageSize:
        return self.rig.cameras[self.camera_index].size

    @property
    def projector_size(self) -> ImageSize:
        return self.rig.projector.size

    @property
    def truth(self) -> GroundTruth:
        """The exact geometry behind every camera pixel."""
        return self._truth

    @property
    def channels(self) -> int:
        """1 for a mono camera (``(H, W)`` frames), 3 for an RGB one (``(H, W, 3)``)."""
        return self.settings.channels

    def camera_albedo(self) -> np.ndarray:
        """The true albedo as the camera's channels read it, relative to the projector's white.

        ``response @ (primaries * albedo_rgb)`` per pixel, with the camera's white-balanced
        channel response: for an auto white-balanced RGB camera a white surface (albedo 1)
        reads 1 in every channel. The noise-free, unblurred white frame is
        ``exposure * (irradiance + ambient) * camera_albedo()``.

        Returns
        -------
        (H, W) float64 (mono) or (H, W, 3) float64 (RGB); NaN where no surface.
        """
        truth = self._truth
        assert truth.albedo_rgb is not None
        weights = self.settings.channel_response() * np.asarray(self.settings.projector_primaries)[None, :]
        h, w = truth.shape
        flat = truth.albedo_rgb.reshape(-1, 3)
        out = np.stack([_dot(flat, weights[c]) for c in range(weights.shape[0])], axis=1)
        return out.reshape(h, w) if self.channels == 1 else out.reshape(h, w, 3)

    def white_reference_dn(self) -> np.ndarray:
        """``(H, W)`` float64: noise-free, unblurred DN of an albedo-1 white surface in the white frame.

        ``exposure * (irradiance + ambient)`` where a surface is hit, NaN elsewhere; times
        :meth:`camera_albedo` it is the white frame the camera sees before blur and noise.
        """
        truth = self._truth
        assert truth.irradiance is not None
        s = self.settings
        return s.exposure * (truth.irradiance + s.ambient)

    # -- geometry (once) --------------------------------------------------------------------------------------------------
    def _compute_geometry(self) -> GroundTruth:
        cam = self.rig.cameras[self.camera_index]
        cam_from_world = self.rig.cams_from_world[self.camera_index]
        world_from_cam = cam_from_world.inverse()
        proj = self.rig.projector
        proj_from_world = self.rig.proj_from_world
        h, w = cam.size.shape
        n = h * w

        dirs = _rotate(world_from_cam.rotation, cam.pixel_rays().reshape(n, 3))
        origin = world_from_cam.translation_mm
        hit = self.scene.intersect(origin, dirs)
        is_hit = hit.hit
        points = hit.points_mm
        normals = hit.normals

        # shadow rays from the projector centre to each hit point
        proj_centre = proj_from_world.inverse().translation_mm
        rows = np.flatnonzero(is_hit)
        to_point = points[rows] - proj_centre
        dist = np.linalg.norm(to_point, axis=1)
        occluder = self.scene.intersect(proj_centre, to_point)
        occluded = occluder.t_mm < dist - (SHADOW_REL_TOL * dist + SHADOW_ABS_TOL_MM)
        cos_incidence = -np.einsum("ij,ij->i", normals[rows], to_point) / dist  # normals face the camera
        shadow = np.zeros(n, dtype=bool)
        shadow[rows] = occluded | (cos_incidence <= 0)

        # exact projector coordinates
        points_proj = _apply(proj_from_world, points[rows])
        uv = proj.project(points_proj)
        corners = np.array(
            [
                [-0.5, -0.5],
                [proj.size.width - 0.5, -0.5],
                [-0.5, proj.size.height - 0.5],
                [proj.size.width - 0.5, proj.size.height - 0.5],
            ]
        )
        r_max = np.linalg.norm(proj.pixel_to_normalized(corners), axis=1).max() * _PROJECTOR_FOV_MARGIN
        with np.errstate(invalid="ignore", divide="ignore"):
            r_norm = np.linalg.norm(points_proj[:, :2] / points_proj[:, 2:3], axis=1)
        inside = proj.contains(uv) & np.all(np.isfinite(uv), axis=1) & (points_proj[:, 2] > 0) & (r_norm <= r_max)
        in_projector = np.zeros(n, dtype=bool)
        in_projector[rows] = inside
        lit = is_hit & ~shadow & in_projector
        u_proj = np.full(n, np.nan)
        v_proj = np.full(n, np.nan)
        lit_sub = lit[rows]
        u_proj[rows[lit_sub]] = uv[lit_sub, 0]
        v_proj[rows[lit_sub]] = uv[lit_sub, 1]

        # photometric constants (DN): signal = gain * pattern_light + offset
        s = self.settings
        albedo = np.where(is_hit, hit.albedo, 0.0)
        shading = albedo.copy()
        irradiance = np.where(is_hit, 0.0, np.nan)
        irradiance[rows] = 1.0
        if s.shading == "lambert":
            shading[rows] *= np.clip(cos_incidence, 0.0, None)
            irradiance[rows] *= np.clip(cos_incidence, 0.0, None)
        if s.falloff_reference_mm is not None:
            shading[rows] *= (s.falloff_reference_mm / dist) ** 2
            irradiance[rows] *= (s.falloff_reference_mm / dist) ** 2
        irradiance[is_hit & ~lit] = 0.0
        self._lit_index = np.flatnonzero(lit)
        self._lit_gain = (s.exposure * shading[self._lit_index]).astype(np.float32)
        self._offset = (s.exposure * s.ambient * albedo).astype(np.float32).reshape(h, w)
        self._prepare_sampling(u_proj[self._lit_index], v_proj[self._lit_index])
        if hit.albedo_rgb is None:
            albedo_rgb = np.where(is_hit[:, None], hit.albedo[:, None], np.nan) * np.ones(3)
        else:
            albedo_rgb = np.where(is_hit[:, None], hit.albedo_rgb, np.nan)
        # the original grey path: mono camera, grey scene, no lights (bit-identical to earlier renders)
        self._grey_path = s.colour is None and hit.albedo_rgb is None and not self.lights
        if not self._grey_path:
            self._prepare_bands(np.nan_to_num(albedo_rgb), irradiance, h, w)
            self._prepare_lights(points, normals, is_hit, np.nan_to_num(albedo_rgb))

        depth = np.full(n, np.nan)
        depth[rows] = _apply(cam_from_world, points[rows])[:, 2]
        return GroundTruth(
            depth_mm=_readonly(depth.reshape(h, w)),
            points_mm=_readonly(points.reshape(h, w, 3)),
            normals=_readonly(normals.reshape(h, w, 3)),
            u_proj=_readonly(u_proj.reshape(h, w)),
            v_proj=_readonly(v_proj.reshape(h, w)),
            hit=_readonly(is_hit.reshape(h, w)),
            shadow=_readonly(shadow.reshape(h, w)),
            in_projector=_readonly(in_projector.reshape(h, w)),
            object_index=_readonly(hit.object_index.reshape(h, w)),
            albedo_rgb=_readonly(albedo_rgb.reshape(h, w, 3)),
            irradiance=_readonly(irradiance.reshape(h, w)),
        )

    def _prepare_bands(self, albedo_rgb: np.ndarray, irradiance: np.ndarray, h: int, w: int) -> None:
        """Per-band gains ``(n_lit, C, 3)`` and the ambient offset ``(H*W, C)`` of the general path."""
        s = self.settings
        weights = s.channel_response() * np.asarray(s.projector_primaries)[None, :]  # (C, 3)
        lit = self._lit_index
        base = s.exposure * irradiance[lit]
        reflect = albedo_rgb[lit]
        self._band_gain = (base[:, None, None] * weights[None, :, :] * reflect[:, None, :]).astype(np.float32)
        self._band_gain_sum = self._band_gain.sum(axis=2)
        ambient = s.exposure * s.ambient * np.stack([_dot(albedo_rgb, weights[c]) for c in range(len(weights))], 1)
        self._band_offset = ambient.astype(np.float32).reshape(h * w, -1)

    def _prepare_lights(
        self, points: np.ndarray, normals: np.ndarray, is_hit: np.ndarray, albedo_rgb: np.ndarray
    ) -> None:
        """For each light: the pixels it reaches and their per-band gains ``(m, C, 3)`` per unit power."""
        s = self.settings
        response = s.channel_response()  # (C, 3); a light's colour replaces the projector primaries
        self._light_index: list[np.ndarray] = []
        self._light_gain: list[np.ndarray] = []
        rows = np.flatnonzero(is_hit)
        for spec in self.lights:
            p = points[rows]
            if isinstance(spec, PointLight):
                to_light = np.asarray(spec.position_mm) - p
                dist = np.linalg.norm(to_light, axis=1)
                to_light = to_light / dist[:, None]
                falloff = (spec.reference_distance_mm / dist) ** 2
            else:
                to_light = np.broadcast_to(-np.asarray(spec.direction), p.shape).copy()
                dist = np.full(p.shape[0], np.inf)
                falloff = np.ones(p.shape[0])
            cos = np.einsum("ij,ij->i", normals[rows], to_light)
            facing = cos > 0
            blocker = self.scene.intersect(p[facing], to_light[facing], t_min=LIGHT_SHADOW_T_MIN_MM)
            reached = np.zeros(rows.size, dtype=bool)
            reached[np.flatnonzero(facing)] = blocker.t_mm >= dist[facing] - (
                SHADOW_REL_TOL * np.where(np.isfinite(dist[facing]), dist[facing], 0.0) + SHADOW_ABS_TOL_MM
            )
            sel = rows[reached]
            geom = s.exposure * cos[reached] * falloff[reached]
            if s.shading == "flat":
                geom = s.exposure * falloff[reached]
            gain = geom[:, None, None] * response[None, :, :] * albedo_rgb[sel][:, None, :]
            self._light_index.append(sel)
            self._light_gain.append(gain.astype(np.float32))

    def _prepare_sampling(self, u: np.ndarray, v: np.ndarray) -> None:
        """Bilinear sampling indices and weights; coordinates clamp to the outermost pixel centres."""
        wp, hp = self.projector_size.width, self.projector_size.height
        u = np.clip(u, 0.0, wp - 1.0)
        v = np.clip(v, 0.0, hp - 1.0)
        u0 = np.minimum(np.floor(u), wp - 2 if wp > 1 else 0).astype(np.intp)
        v0 = np.minimum(np.floor(v), hp - 2 if hp > 1 else 0).astype(np.intp)
        fu = u - u0
        fv = v - v0
        u1 = np.minimum(u0 + 1, wp - 1)
        v1 = np.minimum(v0 + 1, hp - 1)
        self._idx = (v0 * wp + u0, v0 * wp + u1, v1 * wp + u0, v1 * wp + u1)
        self._w = tuple(x.astype(np.float32) for x in ((1 - fu) * (1 - fv), fu * (1 - fv), (1 - fu) * fv, fu * fv))

    # -- per frame --------------------------------------------------------------------------------------------------------
    def _check_pattern(self, pattern: np.ndarray) -> np.ndarray:
        p = np.asarray(pattern)
        hp, wp = self.projector_size.shape
        if p.dtype != np.uint8:
            raise InputError(f"pattern: expected dtype uint8, got {p.dtype}")
        if p.shape not in ((hp, wp), (hp, wp, 3)):
            raise ShapeError(
                f"pattern: expected shape ({hp}, {wp}) or ({hp}, {wp}, 3) (projector {self.projector_size}), got {p.shape}"
            )
        return p

    def _pattern_light(self, pattern: np.ndarray) -> np.ndarray:
        """Relative projector light ``(Hp*Wp,)`` float32 of a pattern (gamma, black level, grey conversion)."""
        p = self._check_pattern(pattern)
        if p.ndim == 2:
            return self._defocus(self._lut[p.reshape(-1)])
        return self._defocus(self._lut[p.reshape(-1, 3)]) @ _GREY_WEIGHTS_RGB

    def _defocus(self, light: np.ndarray) -> np.ndarray:
        """Projector defocus of per-projector-pixel light ``(Hp*Wp,)`` or ``(Hp*Wp, 3)`` (Gaussian, edges reflected)."""
        sigma = self.settings.projector_blur_sigma_px
        if sigma <= 0:
            return light
        hp, wp = self.projector_size.shape
        image = light.reshape(hp, wp, -1)
        blurred = cv2.GaussianBlur(image, (0, 0), sigma, borderType=cv2.BORDER_REFLECT)
        return np.asarray(blurred, dtype=np.float32).reshape(light.shape)

    def _sample(self, light: np.ndarray) -> np.ndarray:
        """Bilinear samples ``(n_lit,)`` or ``(n_lit, 3)`` of per-projector-pixel light at the lit pixels."""
        i00, i01, i10, i11 = self._idx
        w00, w01, w10, w11 = self._w
        if light.ndim == 2:
            w00, w01, w10, w11 = (x[:, None] for x in (w00, w01, w10, w11))
        sampled = w00 * light[i00]
        sampled += w01 * light[i01]
        sampled += w10 * light[i10]
        sampled += w11 * light[i11]
        return sampled

    def _light_rgb(self, light_rgb: Any) -> np.ndarray:
        if light_rgb is None:
            return np.array([np.asarray(spec.colour_rgb) * spec.intensity for spec in self.lights]).reshape(-1, 3)
        q = np.asarray(light_rgb, dtype=np.float64).reshape(-1, 3) if np.size(light_rgb) else np.zeros((0, 3))
        if q.shape != (len(self.lights), 3) or not np.all(np.isfinite(q)) or np.any(q < 0):
            raise InputError(
                f"light_rgb: expected ({len(self.lights)}, 3) RGB powers >= 0 (one row per light), "
                f"got {np.shape(light_rgb)}"
            )
        return q

    def _expected_bands(self, pattern: np.ndarray, light_rgb: Any) -> np.ndarray:
        """The general path: per-band light, any camera response, light sources; ``(H*W, C)`` float32."""
        p = self._check_pattern(pattern)
        q = self._light_rgb(light_rgb)
        image = self._band_offset.copy()
        if p.ndim == 2:
            sampled = self._sample(self._defocus(self._lut[p.reshape(-1)]))
            image[self._lit_index] += self._band_gain_sum * sampled[:, None]
        else:
            sampled = self._sample(self._defocus(self._lut[p.reshape(-1, 3)]))
            contribution = self._band_gain[:, :, 0] * sampled[:, 0:1]
            contribution += self._band_gain[:, :, 1] * sampled[:, 1:2]
            contribution += self._band_gain[:, :, 2] * sampled[:, 2:3]
            image[self._lit_index] += contribution
        for index, gain, power in zip(self._light_index, self._light_gain, q, strict=True):
            if np.any(power > 0):
                power32 = power.astype(np.float32)
                image[index] += gain[:, :, 0] * power32[0] + gain[:, :, 1] * power32[1] + gain[:, :, 2] * power32[2]
        return image

    def expected(self, pattern: np.ndarray, light_rgb: Any = None) -> np.ndarray:
        """Noise-free camera signal (DN, float32, before rounding and saturation) for ``pattern``.

        Parameters
        ----------
        pattern : (Hp, Wp) or (Hp, Wp, 3) uint8
            The projector image (grey, or RGB: one level per primary).
        light_rgb : (L, 3) array_like, optional
            RGB power (colour times intensity; zeros = off) of each of the renderer's
            ``L`` light sources for this frame; default: each at its own colour and intensity.

        Returns
        -------
        (H, W) float32 for a mono camera, (H, W, 3) float32 (RGB) for a colour one

        Raises
        ------
        ShapeError, InputError
            Wrong pattern shape or dtype, bad ``light_rgb``.
        """
        h, w = self.camera_size.shape
        image: np.ndarray
        if self._grey_path:
            light = self._pattern_light(pattern)
            sampled = self._sample(light)
            image = self._offset.copy()
            image.reshape(-1)[self._lit_index] += self._lit_gain * sampled
            if light_rgb is not None:
                self._light_rgb(light_rgb)
        else:
            bands = self._expected_bands(pattern, light_rgb)
            image = bands.reshape(h, w) if self.channels == 1 else bands.reshape(h, w, 3)
        if self.settings.blur_sigma_px > 0:
            blurred = cv2.GaussianBlur(image, (0, 0), self.settings.blur_sigma_px, borderType=cv2.BORDER_REFLECT)
            return np.asarray(blurred, dtype=np.float32)
        return image

    def render(
        self, pattern: np.ndarray, rng: np.random.Generator | int | None = None, light_rgb: Any = None
    ) -> np.ndarray:
        """One camera frame of ``pattern``: signal, noise, rounding, saturation.

        Parameters
        ----------
        pattern : (Hp, Wp) or (Hp, Wp, 3) uint8
            The projector image.
        rng : numpy.random.Generator or int or None
            Noise source (ignored when ``settings.noise`` is False).
        light_rgb : (L, 3) array_like, optional
            RGB power of each light source (see :meth:`expected`).

        Returns
        -------
        (H, W) (mono) or (H, W, 3) (RGB), uint8 (bit depth <= 8) or uint16

        Raises
        ------
        ShapeError, InputError
            Wrong pattern shape or dtype, bad ``rng`` or ``light_rgb``.
        """
        image = self.expected(pattern, light_rgb)
        s = self.settings
        if s.noise:
            gen = as_rng(rng)
            variance = np.maximum(image, 0.0) * np.float32(1.0 / s.electrons_per_dn)
            variance += np.float32(s.read_noise_dn**2)
            image += np.sqrt(variance) * gen.standard_normal(image.shape, dtype=np.float32)
        np.rint(image, out=image)
        np.clip(image, 0, s.max_dn, out=image)
        return image.astype(s.dtype)
