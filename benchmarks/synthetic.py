"""Synthetic captures for the benchmarks: the codecs' own frames seen through a simple camera model.

No rendering: the default rig (``lightscan.sim.default_rig_model``) at the requested
camera size looks at a tilted plane carrying a spherical bump; for every camera pixel
the projector coordinate ``(u, v)`` of the surface point is computed once. A capture
is then ``ambient + albedo * gain * pattern(u, v) + noise`` (nearest projector pixel for
binary frames, the analytic fringe for sinusoids), quantized to uint8; pixels whose
point is off the projector see the ambient light only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lightscan._core.types import ImageSize
from lightscan.geometry import RigModel
from lightscan.sim.default_rig import default_rig_model

__all__ = ["SyntheticView", "capture_binary", "capture_fringes", "make_view"]

AMBIENT_DN = 12.0
GAIN_DN = 200.0
NOISE_DN = 1.5


@dataclass(frozen=True)
class SyntheticView:
    """What one camera sees of the projector.

    Attributes
    ----------
    rig : RigModel
        The rig (world frame = the camera's frame).
    u_map, v_map : (H, W) float64
        Projector coordinates of each camera pixel's surface point (px).
    lit : (H, W) bool
        The point is on the projector image.
    albedo : (H, W) float32
        Surface reflectance in (0, 1].
    """

    rig: RigModel
    u_map: np.ndarray
    v_map: np.ndarray
    lit: np.ndarray
    albedo: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        return self.u_map.shape


def make_view(camera_size: ImageSize, projector_size: ImageSize, rng: np.random.Generator) -> SyntheticView:
    """The default rig at these sizes, looking at a tilted plane with a spherical bump at the working distance."""
    rig = default_rig_model(camera_size=camera_size, projector_size=projector_size)
    cam = rig.cameras[0]
    grid = cam.pixel_grid()
    h, w = camera_size.shape
    x = (grid[..., 0] - w / 2) / w
    y = (grid[..., 1] - h / 2) / h
    r2 = x * x + y * y
    depth = 600.0 + 40.0 * x + 20.0 * y - 35.0 * np.exp(-r2 / 0.02)
    points = cam.unproject(grid, depth)
    uv = rig.projector.project(rig.proj_from_cam(0).apply(points))
    lit = rig.projector.contains(uv)
    albedo = rng.uniform(0.6, 1.0, (h, w)).astype(np.float32)
    return SyntheticView(rig, uv[..., 0], uv[..., 1], lit, albedo)


def _quantize(signal: np.ndarray, rng: np.random.Generator, noise_dn: float) -> np.ndarray:
    signal += rng.normal(0.0, noise_dn, signal.shape).astype(np.float32)
    np.clip(signal, 0, 255, out=signal)
    return np.rint(signal).astype(np.uint8)


def capture_binary(
    view: SyntheticView, frames: np.ndarray, rng: np.random.Generator, noise_dn: float = NOISE_DN
) -> np.ndarray:
    """Captures ``(T, H, W)`` uint8 of projector frames ``(T, Hp, Wp)`` (0..255), nearest projector pixel."""
    hp, wp = frames.shape[1:]
    ui = np.clip(np.rint(view.u_map), 0, wp - 1).astype(np.intp)
    vi = np.clip(np.rint(view.v_map), 0, hp - 1).astype(np.intp)
    flat = vi * wp + ui
    gain = np.where(view.lit, view.albedo * np.float32(GAIN_DN / 255.0), np.float32(0)).astype(np.float32)
    out = np.empty((frames.shape[0], *view.shape), np.uint8)
    for t, frame in enumerate(frames):
        seen = frame.reshape(-1)[flat].astype(np.float32)
        out[t] = _quantize(AMBIENT_DN + gain * seen, rng, noise_dn)
    return out


def capture_fringes(
    view: SyntheticView,
    pitch_px: float,
    n_steps: int,
    rng: np.random.Generator,
    *,
    axis: str = "u",
    noise_dn: float = NOISE_DN,
) -> np.ndarray:
    """Captures ``(N, H, W)`` uint8 of ``I_k = A + B cos(2 pi u / p - 2 pi k / N)`` (the kernels' convention)."""
    coord = view.u_map if axis == "u" else view.v_map
    phi = (2 * np.pi / pitch_px) * np.where(view.lit, coord, 0.0)
    amp = np.where(view.lit, view.albedo * np.float32(GAIN_DN / 2), np.float32(0)).astype(np.float32)
    base = (AMBIENT_DN + amp).astype(np.float32)
    out = np.empty((n_steps, *view.shape), np.uint8)
    for k in range(n_steps):
        out[k] = _quantize(base + amp * np.cos(phi - 2 * np.pi * k / n_steps).astype(np.float32), rng, noise_dn)
    return out
