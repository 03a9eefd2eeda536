"""Ground truth on the virtual rig: the foundation's accuracy requirements.

- plane at the working distance: RMS distance to the true plane within 2x the error
  expected from Gray-code quantization (derived below from the rig geometry);
- sphere: fitted radius within 0.5 % of the truth;
- shadowed pixels are masked, not reconstructed.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from lightscan._core.correspondence import Correspondence
from lightscan.geometry.triangulate import triangulate
from lightscan.patterns.registry import codec_from_name
from lightscan.rig.sequencer import Sequencer
from lightscan.sim.default_rig import default_rig_model, make_virtual_rig
from lightscan.sim.scene import Plane, Sphere

#: The foundation issue allows 2x the quantization error for the plane.
PLANE_RMS_FACTOR = 2.0
#: Sphere radius tolerance (relative).
SPHERE_RADIUS_REL_TOL = 0.005
#: Std of a uniform quantization error over one projector column (px).
GRAY_QUANTIZATION_STD_PX = 1.0 / np.sqrt(12.0)
#: Shadowed pixels this far (px) from any lit pixel must never be reconstructed;
#: nearer ones may catch light spilled by the camera's defocus blur.
SHADOW_MARGIN_PX = 3

CAMERA_SIZE = (640, 512)
PROJECTOR_SIZE = (640, 400)


def _small_model():
    from lightscan._core.types import ImageSize

    return default_rig_model(camera_size=ImageSize(*CAMERA_SIZE), projector_size=ImageSize(*PROJECTOR_SIZE))


def _scan(scene: str, axes: str = "u"):
    model = _small_model()
    vrig = make_virtual_rig(scene, model=model, rng=1)
    codec = codec_from_name("gray", model.projector.size, axes=axes)
    capture = Sequencer(vrig.projector, vrig.cameras).run(codec.generate())
    corr = codec.decode(capture.stacks[0])
    return vrig, corr, triangulate(corr, model, 0)


def _plane_of(vrig) -> Plane:
    planes = [o for o in vrig.scene.objects if isinstance(o, Plane)]
    assert len(planes) == 1
    return planes[0]


def test_plane_rms_within_twice_gray_quantization() -> None:
    vrig, _corr, pmap = _scan("plane")
    truth = vrig.truth(0)
    plane = _plane_of(vrig)
    normal = np.array(plane.normal, dtype=float)
    normal /= np.linalg.norm(normal)
    offset = float(normal @ np.asarray(plane.point_mm, dtype=float))

    assert pmap.valid.mean() > 0.5, "most of the view should be lit and decoded"
    dist = pmap.points_mm[pmap.valid] @ normal - offset
    measured_rms = float(np.sqrt(np.mean(dist**2)))

    # Expected error: the decoded column is the centre of the projector column the
    # surface point falls in, so the error in u_p is uniform over one pixel
    # (std 1/sqrt(12) px). Its effect along the plane normal is the sensitivity
    # d(n.X)/du_p, computed per pixel by triangulating the true column +- 0.5 px.
    model = vrig.model
    u_true = np.where(truth.lit, truth.u_proj, np.nan)
    lit = truth.lit & np.isfinite(u_true)

    def along_normal(u: np.ndarray) -> np.ndarray:
        c = Correspondence(u, None, lit.copy(), model.projector.size)
        return triangulate(c, model, 0).points_mm @ normal

    sensitivity = (along_normal(u_true + 0.5) - along_normal(u_true - 0.5))[pmap.valid & lit]
    sensitivity = sensitivity[np.isfinite(sensitivity)]
    expected_rms = float(np.sqrt(np.mean(sensitivity**2)) * GRAY_QUANTIZATION_STD_PX)

    print(f"plane: measured RMS {measured_rms:.4f} mm, quantization-limited {expected_rms:.4f} mm")
    assert measured_rms <= PLANE_RMS_FACTOR * expected_rms
    # The derivation must describe what we see, not just bound it from above.
    assert measured_rms >= 0.5 * expected_rms


def _fit_sphere(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Algebraic least-squares sphere fit refined by Gauss-Newton on the geometric distance."""
    a = np.column_stack([2 * points, np.ones(len(points))])
    b = (points**2).sum(axis=1)
    sol, *_ = np.linalg.lstsq(a, b, rcond=None)
    center = sol[:3]
    radius = float(np.sqrt(sol[3] + center @ center))
    for _ in range(10):
        diff = points - center
        dist = np.linalg.norm(diff, axis=1)
        jac = np.column_stack([-diff / dist[:, None], -np.ones(len(points))])
        step, *_ = np.linalg.lstsq(jac, -(dist - radius), rcond=None)
        center = center + step[:3]
        radius += float(step[3])
    return center, radius


def test_sphere_radius_within_half_percent() -> None:
    vrig, _corr, pmap = _scan("sphere")
    truth = vrig.truth(0)
    spheres = [o for o in vrig.scene.objects if isinstance(o, Sphere)]
    assert len(spheres) == 1
    sphere = spheres[0]
    center_true = np.asarray(sphere.center_mm, dtype=float)
    # pixels whose true surface point is on the sphere
    on_sphere = truth.hit & (np.abs(np.linalg.norm(truth.points_mm - center_true, axis=-1) - sphere.radius_mm) < 1e-6)
    sel = pmap.valid & on_sphere
    assert sel.sum() > 1000
    center, radius = _fit_sphere(pmap.points_mm[sel])
    rel = abs(radius - sphere.radius_mm) / sphere.radius_mm
    print(f"sphere: fitted radius {radius:.4f} mm, true {sphere.radius_mm} mm, rel error {rel:.2e}")
    assert rel <= SPHERE_RADIUS_REL_TOL
    assert np.linalg.norm(center - center_true) < 0.01 * sphere.radius_mm


@pytest.mark.parametrize("scene", ["sphere", "steps"])
def test_shadowed_pixels_are_masked(scene: str) -> None:
    vrig, _corr, pmap = _scan(scene)
    truth = vrig.truth(0)
    shadow = truth.hit & truth.shadow
    assert shadow.sum() > 100, "the scene must cast a shadow for this test to mean something"
    deep_shadow = ndimage.binary_erosion(shadow, iterations=SHADOW_MARGIN_PX)
    print(f"{scene}: {shadow.sum()} shadowed pixels, {(pmap.valid & shadow).sum()} reconstructed")
    assert deep_shadow.sum() > 0
    assert not np.any(pmap.valid & deep_shadow)
    # and the few edge pixels that pass are a small fraction of the shadow
    assert (pmap.valid & shadow).sum() <= 0.05 * shadow.sum()


def test_uv_ray_ray_within_twice_gray_quantization() -> None:
    vrig, _corr, pmap = _scan("steps", axes="uv")
    truth = vrig.truth(0)
    model = vrig.model
    assert pmap.residual_mm is not None
    both = pmap.valid & truth.lit
    err = np.linalg.norm(pmap.points_mm[both] - truth.points_mm[both], axis=-1)
    measured_rms = float(np.sqrt(np.mean(err**2)))

    # Independent uniform quantization of u_p and v_p (std 1/sqrt(12) px each):
    # expected 3D variance = (|dX/du_p|^2 + |dX/dv_p|^2) / 12, per pixel.
    lit = truth.lit.copy()
    u, v = truth.u_proj, truth.v_proj

    def points(du: float, dv: float) -> np.ndarray:
        return triangulate(Correspondence(u + du, v + dv, lit, model.projector.size), model, 0).points_mm

    d_u = np.linalg.norm(points(0.5, 0) - points(-0.5, 0), axis=-1)[both]
    d_v = np.linalg.norm(points(0, 0.5) - points(0, -0.5), axis=-1)[both]
    expected_rms = float(np.sqrt(np.nanmean(d_u**2 + d_v**2)) * GRAY_QUANTIZATION_STD_PX)
    print(f"steps uv: measured RMS {measured_rms:.4f} mm, quantization-limited {expected_rms:.4f} mm")
    assert measured_rms <= PLANE_RMS_FACTOR * expected_rms
    assert np.median(pmap.residual_mm[both]) > 0
