"""The product path: captures in memory -> point map through the compiled decode and the cached grid table."""

from __future__ import annotations

import dataclasses
from typing import Literal

import numpy as np
import pytest

from lightscan._core.correspondence import Correspondence
from lightscan._core.errors import InputError
from lightscan.geometry.grid_triangulate import FAST_TRIANGULATION_TOLERANCE_MM, cached_table, triangulate_fast
from lightscan.geometry.triangulate import triangulate
from lightscan.patterns.registry import codec_from_name
from lightscan.rig.sequencer import Sequencer
from lightscan.scan.workflow import captures_to_maps, captures_to_pointmap
from lightscan.sim.default_rig import make_virtual_rig, scaled_rig_model


@pytest.fixture(scope="module")
def rig():
    return make_virtual_rig("sphere", model=scaled_rig_model(0.5), rng=2)


@pytest.mark.parametrize(
    ("name", "kw"),
    [("phase_cue", {"n_steps": 3}), ("heterodyne", {"n_steps": 4, "axes": "uv"}), ("gray_phase", {"axes": "u"})],
)
def test_product_points_within_tolerance_of_exact_triangulation(rig, name, kw) -> None:
    codec = codec_from_name(name, rig.model.projector.size, **kw)
    stack = Sequencer(rig.projector, rig.cameras).run(codec.generate()).stacks[0]
    view = captures_to_maps(codec, stack, rig.model)
    corr = view.correspondence
    method: Literal["u", "v"] = "u" if corr.u_proj is not None else "v"
    exact = triangulate(corr, rig.model, 0, method=method, projector_distortion="exact")
    pm = view.pointmap
    assert (pm.residual_mm is not None) == (corr.axes == "uv")  # "auto": both coordinates when decoded
    if corr.axes == "uv":  # the single-coordinate path against the exact plane (uv: the tests below)
        pm = triangulate_fast(corr, rig.model, method="u")
    assert pm.frame == "world" and pm.points_mm.dtype == np.float64
    assert pm.valid.mean() > 0.3
    assert (pm.valid != exact.valid).sum() <= 1e-4 * pm.valid.size
    both = pm.valid & exact.valid
    err = np.linalg.norm(pm.points_mm[both] - exact.points_mm[both], axis=-1)
    assert err.max() <= FAST_TRIANGULATION_TOLERANCE_MM
    assert np.isnan(pm.points_mm[~pm.valid]).all()
    np.testing.assert_array_equal(captures_to_pointmap(codec, stack, rig.model).valid, view.pointmap.valid)


def test_tables_are_cached_per_calibration(rig) -> None:
    a = cached_table(rig.model, 0, "u")
    assert cached_table(rig.model, 0, "u") is a
    assert cached_table(scaled_rig_model(0.5), 0, "u") is a  # equal parameters, same table
    assert cached_table(rig.model, 0, "v") is not a
    assert cached_table(scaled_rig_model(0.25), 0, "u") is not a
    assert a._grid.flags.writeable is False


def test_triangulate_fast_checks_the_calibration(rig) -> None:
    codec = codec_from_name("phase_cue", rig.model.projector.size)
    stack = Sequencer(rig.projector, rig.cameras).run(codec.generate()).stacks[0]
    corr = codec.decode(stack)
    with pytest.raises(ValueError, match=r"camera|size|calibration"):
        triangulate_fast(corr, scaled_rig_model(0.25), 0)


# -- u + v on the product path ------------------------------------------------------------------------------------

#: Bound on the noise-free residual (mm): the grid's ray and correction errors move z_u by up to the tolerance and
#: z_v by up to DEGENERATE_SENSITIVITY_RATIO times as much (its sensitivity); measured 0.07 mm on this rig.
NOISE_FREE_RESIDUAL_MM = 10 * FAST_TRIANGULATION_TOLERANCE_MM
#: Error added to v_proj in the corrupted patch (projector px), ~100x the heterodyne decode's noise.
V_ERROR_PX = 5.0


@pytest.fixture(scope="module")
def uv_scan(rig):
    codec = codec_from_name("heterodyne", rig.model.projector.size, n_steps=4, axes="uv")
    stack = Sequencer(rig.projector, rig.cameras).run(codec.generate()).stacks[0]
    return captures_to_maps(codec, stack, rig.model)


def _truth_correspondence(rig) -> Correspondence:
    truth = rig.truth()
    ok = np.isfinite(truth.u_proj) & np.isfinite(truth.v_proj)
    u = np.where(ok, truth.u_proj, np.nan)
    v = np.where(ok, truth.v_proj, np.nan)
    return Correspondence(u, v, ok, rig.model.projector.size)


def _rms_mm(pm, truth, mask) -> float:
    err = np.linalg.norm(pm.points_mm[mask] - truth.points_mm[mask], axis=-1)
    return float(np.sqrt(np.mean(err**2)))


def test_uv_noise_free_points_equal_the_truth(rig) -> None:
    corr = _truth_correspondence(rig)
    pm = triangulate_fast(corr, rig.model)
    assert pm.residual_mm is not None and pm.residual_mm.dtype == np.float64
    assert pm.valid.sum() >= 0.999 * corr.valid.sum()
    err = np.linalg.norm(pm.points_mm[pm.valid] - rig.truth().points_mm[pm.valid], axis=-1)
    assert err.max() <= FAST_TRIANGULATION_TOLERANCE_MM
    both = pm.valid & np.isfinite(pm.residual_mm)
    assert both.mean() > 0.5 * pm.valid.mean()  # most pixels combine both coordinates
    assert pm.residual_mm[both].max() <= NOISE_FREE_RESIDUAL_MM
    assert np.isnan(pm.residual_mm[~pm.valid]).all()


def test_uv_product_path_is_at_least_as_accurate_as_u_only_and_ray_ray(rig, uv_scan) -> None:
    corr, pm = uv_scan.correspondence, uv_scan.pointmap
    assert corr.axes == "uv" and pm.residual_mm is not None
    u_only = triangulate_fast(corr, rig.model, method="u")
    ray_ray = triangulate(corr, rig.model, 0, method="uv")
    truth = rig.truth()
    mask = pm.valid & u_only.valid & ray_ray.valid & np.isfinite(truth.points_mm[..., 0])
    assert mask.mean() > 0.3
    rms_uv, rms_u, rms_rr = (_rms_mm(p, truth, mask) for p in (pm, u_only, ray_ray))
    print(f"RMS vs truth (mm): uv fast {rms_uv:.5f}, u-only fast {rms_u:.5f}, triangulate uv {rms_rr:.5f}")
    assert rms_uv <= rms_u
    assert rms_uv <= 1.1 * rms_rr


def test_max_residual_masks_a_corrupted_v_patch(rig, uv_scan) -> None:
    corr = uv_scan.correspondence
    assert corr.v_proj is not None
    patch = np.zeros(corr.shape, bool)
    h, w = corr.shape
    patch[h // 3 : h // 3 + 40, w // 2 - 40 : w // 2 + 40] = True
    clean = triangulate_fast(corr, rig.model)
    assert clean.residual_mm is not None
    two = patch & clean.valid & np.isfinite(clean.residual_mm)
    assert two.sum() > 1000
    limit = 3 * float(np.percentile(clean.residual_mm[two], 99))
    bad = dataclasses.replace(corr, v_proj=np.where(patch, corr.v_proj + V_ERROR_PX, corr.v_proj))
    masked = triangulate_fast(bad, rig.model, max_residual_mm=limit)
    assert masked.residual_mm is not None
    assert (~masked.valid[two]).mean() >= 0.95  # the corrupted pixels go
    assert np.isnan(masked.points_mm[~masked.valid]).all()
    kept = triangulate_fast(corr, rig.model, max_residual_mm=limit)
    assert (~kept.valid[two]).mean() <= 0.02  # clean ones stay
    np.testing.assert_array_equal(masked.valid[~patch], kept.valid[~patch])


def test_method_choices_and_errors(rig, uv_scan) -> None:
    corr = uv_scan.correspondence
    for method in ("u", "v"):
        pm = triangulate_fast(corr, rig.model, method=method)
        assert pm.residual_mm is None
        ref = cached_table(rig.model, 0, method).points(
            corr.u_proj if method == "u" else corr.v_proj, corr.valid, dtype=np.float64
        )
        np.testing.assert_array_equal(pm.valid, ref.valid)
    auto = triangulate_fast(corr, rig.model)
    np.testing.assert_array_equal(auto.points_mm, triangulate_fast(corr, rig.model, method="uv").points_mm)
    u_only = dataclasses.replace(corr, v_proj=None)
    assert triangulate_fast(u_only, rig.model).residual_mm is None  # auto -> "u"
    with pytest.raises(InputError, match=r"method.*'u' only.*expected one of 'auto', 'u'.*got 'v'"):
        triangulate_fast(u_only, rig.model, method="v")
    with pytest.raises(InputError, match=r"method.*expected one of"):
        triangulate_fast(corr, rig.model, method="ray")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="max_residual_mm"):
        triangulate_fast(corr, rig.model, method="u", max_residual_mm=1.0)
    with pytest.raises(ValueError, match="max_residual_mm"):
        triangulate_fast(corr, rig.model, max_residual_mm=-1.0)
