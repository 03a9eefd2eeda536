"""Rendering what a camera of the virtual rig sees of a projected pattern, and the ground truth.

The geometry is computed once per :class:`Renderer` (one ray per camera pixel, a shadow
ray to the projector, the exact projector coordinates of every surface point, a shading
factor); each :meth:`Renderer.render` then only samples the pattern and applies the
photometric chain:

1. projector gamma and black level per projector pixel (a 256-entry table),
2. exact bilinear sampling at the true projector coordinates (pixel centres at integers),
3. shading (Lambert or flat) and exposure, plus ambient room light on every surface,
4. camera defocus (Gaussian blur),
5. shot noise (Gaussian approximation of Poisson in electrons) and read noise,
6. rounding to integer DN and saturation at ``2**bit_depth - 1``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Literal

import cv2
import numpy as np

from lightscan._core.errors import InputError, ShapeError
from lightscan._core.types import ImageSize
from lightscan._core.validation import as_rng, check_choice, check_positive, check_range
from lightscan.geometry.rig_model import RigModel
from lightscan.sim.scene import Scene, _apply, _rotate

__all__ = ["GroundTruth", "RenderSettings", "Renderer"]

SHADINGS = ("lambert", "flat")
SHADOW_REL_TOL = 1e-6  # shadow ray: an occluder must be closer than d - (1e-6 d + 1e-6 mm)
SHADOW_ABS_TOL_MM = 1e-6
_GREY_WEIGHTS_RGB = np.array([0.299, 0.587, 0.114], dtype=np.float32)  # mono sensor response to R, G, B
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
    full_well_electrons         e-      electrons at the maximum DN (sets the shot noise)
    read_noise_dn               DN      read noise standard deviation
    shading                     --      ``"lambert"``: albedo * cos(normal, to projector);
                                        ``"flat"``: albedo only
    falloff_reference_mm        mm      if set, irradiance also scales by
                                        ``(falloff_reference_mm / distance to projector) ** 2``
    noise                       --      ``False`` switches shot and read noise off
    =========================== ======= ==========================================================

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
    full_well_electrons: float = 10_000.0
    read_noise_dn: float = 0.5
    shading: Literal["lambert", "flat"] = "lambert"
    falloff_reference_mm: float | None = None
    noise: bool = True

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
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RenderSettings:
        known = set(cls.__dataclass_fields__)
        unknown = set(data) - known
        if unknown:
            raise InputError(f"RenderSettings: unknown keys {sorted(unknown)}, expected some of {sorted(known)}")
        return cls(**data)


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

    def __post_init__(self) -> None:
        shape = np.shape(self.hit)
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
        Photometric model (defaults: 8-bit industrial camera).

    Raises
    ------
    InputError
        Bad ``camera_index`` or argument types.

    Examples
    --------
    >>> from lightscan.sim import make_scene, scaled_rig_model
    >>> r = Renderer(make_scene("plane", working_distance_mm=500), scaled_rig_model(0.25))
    >>> img = r.render(np.full((200, 320), 255, np.uint8), rng=0)
    >>> img.shape, img.dtype
    ((256, 320), dtype('uint8'))
    """

    def __init__(
        self, scene: Scene, rig: RigModel, camera_index: int = 0, settings: RenderSettings | None = None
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
        self.scene = scene
        self.rig = rig
        self.camera_index = int(camera_index)
        self.settings = settings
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
        if s.shading == "lambert":
            shading[rows] *= np.clip(cos_incidence, 0.0, None)
        if s.falloff_reference_mm is not None:
            shading[rows] *= (s.falloff_reference_mm / dist) ** 2
        self._lit_index = np.flatnonzero(lit)
        self._lit_gain = (s.exposure * shading[self._lit_index]).astype(np.float32)
        self._offset = (s.exposure * s.ambient * albedo).astype(np.float32).reshape(h, w)
        self._prepare_sampling(u_proj[self._lit_index], v_proj[self._lit_index])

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
        )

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
    def _pattern_light(self, pattern: np.ndarray) -> np.ndarray:
        """Relative projector light ``(Hp*Wp,)`` float32 of a pattern (gamma, black level, grey conversion)."""
        p = np.asarray(pattern)
        hp, wp = self.projector_size.shape
        if p.dtype != np.uint8:
            raise InputError(f"pattern: expected dtype uint8, got {p.dtype}")
        if p.shape not in ((hp, wp), (hp, wp, 3)):
            raise ShapeError(
                f"pattern: expected shape ({hp}, {wp}) or ({hp}, {wp}, 3) (projector {self.projector_size}), got {p.shape}"
            )
        if p.ndim == 2:
            return self._lut[p.reshape(-1)]
        return self._lut[p.reshape(-1, 3)] @ _GREY_WEIGHTS_RGB

    def expected(self, pattern: np.ndarray) -> np.ndarray:
        """Noise-free camera signal (DN, float32, before rounding and saturation) for ``pattern``.

        Parameters
        ----------
        pattern : (Hp, Wp) or (Hp, Wp, 3) uint8
            The projector image (colour is RGB, seen by a mono sensor).

        Returns
        -------
        (H, W) float32

        Raises
        ------
        ShapeError, InputError
            Wrong pattern shape or dtype.
        """
        light = self._pattern_light(pattern)
        i00, i01, i10, i11 = self._idx
        w00, w01, w10, w11 = self._w
        sampled = w00 * light[i00]
        sampled += w01 * light[i01]
        sampled += w10 * light[i10]
        sampled += w11 * light[i11]
        image = self._offset.copy()
        image.reshape(-1)[self._lit_index] += self._lit_gain * sampled
        if self.settings.blur_sigma_px > 0:
            blurred = cv2.GaussianBlur(image, (0, 0), self.settings.blur_sigma_px, borderType=cv2.BORDER_REFLECT)
            return np.asarray(blurred, dtype=np.float32)
        return image

    def render(self, pattern: np.ndarray, rng: np.random.Generator | int | None = None) -> np.ndarray:
        """One camera frame of ``pattern``: signal, noise, rounding, saturation.

        Parameters
        ----------
        pattern : (Hp, Wp) or (Hp, Wp, 3) uint8
            The projector image.
        rng : numpy.random.Generator or int or None
            Noise source (ignored when ``settings.noise`` is False).

        Returns
        -------
        (H, W) uint8 (bit depth <= 8) or uint16

        Raises
        ------
        ShapeError, InputError
            Wrong pattern shape or dtype, bad ``rng``.
        """
        image = self.expected(pattern)
        s = self.settings
        if s.noise:
            gen = as_rng(rng)
            variance = np.maximum(image, 0.0) * np.float32(1.0 / s.electrons_per_dn)
            variance += np.float32(s.read_noise_dn**2)
            image += np.sqrt(variance) * gen.standard_normal(image.shape, dtype=np.float32)
        np.rint(image, out=image)
        np.clip(image, 0, s.max_dn, out=image)
        return image.astype(s.dtype)
