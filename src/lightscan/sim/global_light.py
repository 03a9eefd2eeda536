"""Global illumination on the virtual rig: interreflections and subsurface scattering.

The :class:`~lightscan.sim.renderer.Renderer` models direct light only: each camera pixel
sees the projector pixel that lights its surface point. :class:`GlobalLightRenderer` adds,
after the direct render and before the noise,

1. **interreflections** between diffuse (Lambertian) surfaces, ``bounces`` times: the
   light a surface patch ``j`` reflects lights patch ``i`` with the form factor kernel

   ``DN_i += albedo_i / pi * sum_j DN_j * cos(theta_i) * cos(theta_j) * A_j / r_ij**2``

   where ``DN_j`` is the camera signal of patch ``j`` (proportional to its radiance, so
   the camera's gain cancels), ``theta`` the angles between the normals and the line
   joining the patches, ``r_ij`` their distance and ``A_j`` the area of patch ``j`` (mm²).
   Patches are blocks of ``patch_px`` x ``patch_px`` camera pixels (their mean point,
   normal, albedo and summed area); the indirect light is computed per block and
   interpolated back to the pixels. Only what the camera sees takes part, and patches are
   assumed to see each other (no occlusion test): right for a concave corner, an
   approximation for other scenes.
2. **subsurface scattering**: a fraction of the light entering the surface leaves it
   blurred by a Gaussian of ``subsurface_sigma_px`` camera px.

``concave_corner_scene`` is the classic test: two planes at 90 degrees opening toward
the rig; each lights the other, most strongly near the fold.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from lightscan._core.errors import InputError
from lightscan._core.types import ImageSize
from lightscan._core.validation import as_rng, check_positive, check_range
from lightscan.sim.renderer import GroundTruth, Renderer
from lightscan.sim.scene import Plane, Scene

__all__ = ["GlobalLight", "GlobalLightRenderer", "concave_corner_scene"]

#: Patches closer than this (mm) do not exchange light (the kernel's 1/r² has no meaning there).
MIN_PATCH_DISTANCE_MM = 1e-3


def concave_corner_scene(
    *, working_distance_mm: float = 500.0, fold_behind_mm: float = 60.0, albedo: float = 0.9, yaw_deg: float = 0.0
) -> Scene:
    """Two unbounded planes at 90 degrees meeting in a vertical fold, opening toward the rig.

    The fold is the line ``x = 0, z = d + fold_behind_mm`` (camera 0 at the origin looking
    along +z); the planes are ``z = d + fold_behind_mm - |x|``, each at 45 degrees to the
    camera's axis, the left one facing +x (toward the projector of the default rig), the
    right one facing -x. ``yaw_deg`` turns the corner about the fold (a vertical axis): positive
    angles turn both normals toward -x, so that the right plane meets the light of the
    default rig's projector (on the +x side) at a grazing angle and is lit mostly by the
    left plane's reflection.

    Parameters
    ----------
    working_distance_mm : float
        ``d``, the rig's working distance (mm).
    fold_behind_mm : float
        How far behind the working distance the fold lies (mm, >= 0).
    albedo : float
        Albedo of both planes, in [0, 1] (high albedo: strong interreflections).
    yaw_deg : float
        Turn of the corner about the fold, degrees in [-40, 40].

    Raises
    ------
    InputError
        For a non-positive distance, a negative ``fold_behind_mm`` or an albedo outside [0, 1].
    """
    d = check_positive(working_distance_mm, "working_distance_mm")
    behind = check_positive(fold_behind_mm, "fold_behind_mm", allow_zero=True)
    a = check_range(albedo, 0.0, 1.0, "albedo")
    yaw = np.deg2rad(check_range(yaw_deg, -40.0, 40.0, "yaw_deg"))
    fold = np.array([0.0, 0.0, d + behind])
    normals = []
    for side in (1.0, -1.0):  # left plane faces +x, right plane -x, both toward the rig
        angle = side * np.pi / 4 - yaw
        normals.append(np.array([np.sin(angle), 0.0, -np.cos(angle)]))
    return Scene(tuple(Plane(fold, n, albedo=a) for n in normals))


@dataclass(frozen=True)
class GlobalLight:
    """How much global light the virtual rig adds.

    ====================== ====== ===============================================================
    parameter              unit   meaning
    ====================== ====== ===============================================================
    bounces                --     interreflection bounces (0: none; each is one more reflection)
    patch_px               px     side of the camera-pixel blocks that exchange light (>= 1);
                                  ``None``: chosen so that there are at most ``max_patches``
    max_patches            --     largest number of patches when ``patch_px`` is ``None``
    subsurface_fraction    --     fraction of the light that scatters under the surface, [0, 1]
    subsurface_sigma_px    px     Gaussian sigma of the subsurface blur (camera px)
    ====================== ====== ===============================================================
    """

    bounces: int = 2
    patch_px: int | None = None
    max_patches: int = 2500
    subsurface_fraction: float = 0.0
    subsurface_sigma_px: float = 3.0

    def __post_init__(self) -> None:
        if isinstance(self.bounces, bool) or not isinstance(self.bounces, (int, np.integer)) or not 0 <= self.bounces:
            raise InputError(f"GlobalLight.bounces: expected an integer >= 0, got {self.bounces!r}")
        if self.patch_px is not None and (
            isinstance(self.patch_px, bool) or not isinstance(self.patch_px, (int, np.integer)) or self.patch_px < 1
        ):
            raise InputError(f"GlobalLight.patch_px: expected an integer >= 1 or None, got {self.patch_px!r}")
        if (
            isinstance(self.max_patches, bool)
            or not isinstance(self.max_patches, (int, np.integer))
            or self.max_patches < 1
        ):
            raise InputError(f"GlobalLight.max_patches: expected an integer >= 1, got {self.max_patches!r}")
        object.__setattr__(
            self,
            "subsurface_fraction",
            check_range(self.subsurface_fraction, 0.0, 1.0, "GlobalLight.subsurface_fraction"),
        )
        object.__setattr__(
            self, "subsurface_sigma_px", check_positive(self.subsurface_sigma_px, "GlobalLight.subsurface_sigma_px")
        )

    def block_px(self, camera_size: ImageSize) -> int:
        """The patch side (camera px) used for a camera of ``camera_size``."""
        if self.patch_px is not None:
            return int(self.patch_px)
        h, w = camera_size.shape
        return max(1, int(np.ceil(np.sqrt(h * w / self.max_patches))))


class GlobalLightRenderer:
    """A :class:`~lightscan.sim.renderer.Renderer` with interreflections and subsurface scattering.

    Parameters
    ----------
    renderer : Renderer
        The direct-light renderer (its scene, rig, camera and photometric settings).
    light : GlobalLight, optional
        The global-light model (default: two bounces, no subsurface scattering).

    Raises
    ------
    InputError
        For arguments of the wrong type.

    Examples
    --------
    >>> from lightscan.sim import Renderer, scaled_rig_model
    >>> rig = scaled_rig_model(0.25)
    >>> glr = GlobalLightRenderer(Renderer(concave_corner_scene(), rig))
    >>> white = np.full((200, 320), 255, np.uint8)
    >>> bool((glr.expected(white) >= glr.renderer.expected(white)).all())
    True
    """

    def __init__(self, renderer: Renderer, light: GlobalLight | None = None) -> None:
        if not isinstance(renderer, Renderer):
            raise InputError(f"renderer: expected a Renderer, got {type(renderer).__name__}")
        light = GlobalLight() if light is None else light
        if not isinstance(light, GlobalLight):
            raise InputError(f"light: expected a GlobalLight, got {type(light).__name__}")
        if renderer.channels != 1:
            raise InputError("renderer: expected a monochrome camera (settings.colour=None), got an RGB camera")
        self.renderer = renderer
        self.light = light
        self._block = light.block_px(renderer.camera_size)
        self._prepare_transfer()

    @property
    def truth(self) -> GroundTruth:
        """The direct renderer's ground truth (global light changes no geometry)."""
        return self.renderer.truth

    @property
    def camera_size(self) -> ImageSize:
        return self.renderer.camera_size

    @property
    def projector_size(self) -> ImageSize:
        return self.renderer.projector_size

    # -- the transfer between patches (once) -----------------------------------------------------------------------------
    def _blocks(self, values: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """Weighted block means ``(bh, bw, ...)`` of ``values (H, W, ...)`` (weights (H, W), 0 outside)."""
        b = self._block
        h, w = weights.shape
        bh, bw = -(-h // b), -(-w // b)
        pad = ((0, bh * b - h), (0, bw * b - w))
        wt = np.pad(weights, pad)
        extra = values.shape[2:]
        v = np.pad(values, pad + ((0, 0),) * len(extra))
        wt_b = wt.reshape(bh, b, bw, b)
        if extra:
            v_b = v.reshape(bh, b, bw, b, *extra)
            num = (v_b * wt_b[..., None]).sum(axis=(1, 3))
        else:
            num = (v.reshape(bh, b, bw, b) * wt_b).sum(axis=(1, 3))
        den = wt_b.sum(axis=(1, 3))
        with np.errstate(invalid="ignore", divide="ignore"):
            return num / (den[..., None] if extra else den)

    def _prepare_transfer(self) -> None:
        truth = self.renderer.truth
        hit = np.asarray(truth.hit)
        self._hit = hit
        self._hit_f = hit.astype(np.float64)
        cam = self.renderer.rig.cameras[self.renderer.camera_index]
        h, w = hit.shape
        fx, fy = float(cam.matrix[0, 0]), float(cam.matrix[1, 1])
        points = np.where(hit[..., None], truth.points_mm, 0.0)
        normals = np.where(hit[..., None], truth.normals, 0.0)
        assert truth.albedo_rgb is not None  # the renderer always fills it
        albedo = np.where(hit, np.nan_to_num(truth.albedo_rgb).mean(axis=2), 0.0)
        rays_cam = cam.pixel_rays().reshape(h, w, 3)  # unit rays, camera frame
        world_from_cam = self.renderer.rig.cams_from_world[self.renderer.camera_index].inverse()
        rays = rays_cam @ world_from_cam.rotation.T
        cos_view = np.abs(np.einsum("hwc,hwc->hw", rays, normals))
        depth = np.where(hit, truth.depth_mm, 0.0)
        # a pixel's solid angle is cos(a)**3 / (fx fy) at off-axis angle a, its ray length depth / cos(a)
        with np.errstate(invalid="ignore", divide="ignore"):
            area = np.where(
                hit & (cos_view > 1e-6), depth**2 * rays_cam[..., 2] / (fx * fy) / cos_view, 0.0
            )  # mm² per pixel
        self._blocks_shape = (-(-h // self._block), -(-w // self._block))
        p_b = self._blocks(points, self._hit_f).reshape(-1, 3)
        n_b = self._blocks(normals, self._hit_f).reshape(-1, 3)
        a_b = self._blocks(albedo, self._hit_f).reshape(-1)
        area_b = np.pad(
            area, ((0, self._blocks_shape[0] * self._block - h), (0, self._blocks_shape[1] * self._block - w))
        )
        area_b = area_b.reshape(self._blocks_shape[0], self._block, self._blocks_shape[1], self._block).sum(axis=(1, 3))
        area_b = area_b.reshape(-1)
        ok = np.isfinite(p_b).all(axis=1) & (area_b > 0)
        self._patch = np.flatnonzero(ok)
        p, n = p_b[ok], n_b[ok]
        n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        diff = p[None, :, :] - p[:, None, :]  # (i, j): from receiver i to source j
        r2 = np.einsum("ijc,ijc->ij", diff, diff)
        r = np.sqrt(r2)
        far = r > MIN_PATCH_DISTANCE_MM
        with np.errstate(invalid="ignore", divide="ignore"):
            cos_i = np.where(far, np.einsum("ijc,ic->ij", diff, n) / r, 0.0)
            cos_j = np.where(far, -np.einsum("ijc,jc->ij", diff, n) / r, 0.0)
            kernel = np.where(far, np.clip(cos_i, 0, None) * np.clip(cos_j, 0, None) / r2, 0.0)
        transfer = (a_b[ok][:, None] / np.pi) * kernel * area_b[ok][None, :]
        self._transfer = transfer.astype(np.float32)

    # -- per frame --------------------------------------------------------------------------------------------------------
    def global_part(self, direct: np.ndarray) -> np.ndarray:
        """The interreflected light ``(H, W)`` float32 (DN) for a direct image ``(H, W)`` (DN)."""
        h, w = self._hit.shape
        if self.light.bounces == 0 or self._patch.size == 0:
            return np.zeros((h, w), np.float32)
        blocks = self._blocks(np.asarray(direct, dtype=np.float64), self._hit_f).reshape(-1)
        source = blocks[self._patch].astype(np.float32)
        total = np.zeros_like(source)
        for _ in range(self.light.bounces):
            source = self._transfer @ source
            total += source
        grid = np.zeros(self._blocks_shape[0] * self._blocks_shape[1], np.float32)
        grid[self._patch] = total
        grid = grid.reshape(self._blocks_shape)
        b = self._block
        big = cv2.resize(grid, (grid.shape[1] * b, grid.shape[0] * b), interpolation=cv2.INTER_LINEAR)[:h, :w]
        return np.where(self._hit, big, 0.0).astype(np.float32)

    def expected(self, pattern: np.ndarray) -> np.ndarray:
        """Noise-free camera signal (DN, float32): direct + interreflections, then subsurface blur.

        Parameters
        ----------
        pattern : (Hp, Wp) or (Hp, Wp, 3) uint8
            The projector image.

        Raises
        ------
        ShapeError, InputError
            As :meth:`Renderer.expected`.
        """
        direct = self.renderer.expected(pattern)
        image = direct + self.global_part(direct)
        f = self.light.subsurface_fraction
        if f > 0:
            blurred = cv2.GaussianBlur(image, (0, 0), self.light.subsurface_sigma_px, borderType=cv2.BORDER_REFLECT)
            image = (np.float32(1 - f) * image + np.float32(f) * blurred).astype(np.float32)
        return image

    def render(self, pattern: np.ndarray, rng: np.random.Generator | int | None = None) -> np.ndarray:
        """One camera frame of ``pattern`` with global light: signal, noise, rounding, saturation.

        The noise model is the direct renderer's (shot noise and read noise of its settings).

        Raises
        ------
        ShapeError, InputError
            As :meth:`Renderer.render`.
        """
        image = self.expected(pattern)
        s = self.renderer.settings
        if s.noise:
            gen = as_rng(rng)
            variance = np.maximum(image, 0.0) * np.float32(1.0 / s.electrons_per_dn)
            variance += np.float32(s.read_noise_dn**2)
            image += np.sqrt(variance) * gen.standard_normal(image.shape, dtype=np.float32)
        np.rint(image, out=image)
        np.clip(image, 0, s.max_dn, out=image)
        return image.astype(s.dtype)

    def render_sequence(self, frames: np.ndarray, rng: np.random.Generator | int | None = None) -> np.ndarray:
        """Camera frames ``(T, H, W)`` of projector frames ``(T, Hp, Wp)``, one noise source for all.

        Raises
        ------
        ShapeError, InputError
            As :meth:`render`.
        """
        gen = as_rng(rng)
        return np.stack([self.render(f, gen) for f in np.asarray(frames)])
