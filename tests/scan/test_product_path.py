"""The product path: captures in memory -> point map through the compiled decode and the cached grid table."""

from __future__ import annotations

import numpy as np
import pytest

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
    method = "u" if corr.u_proj is not None else "v"
    exact = triangulate(corr, rig.model, 0, method=method, projector_distortion="exact")
    pm = view.pointmap
    assert pm.frame == "world" and pm.points_mm.dtype == np.float64
    assert pm.valid.mean() > 0.3
    assert (pm.valid != exact.valid).sum() <= 1e-4 * pm.valid.size
    both = pm.valid & exact.valid
    err = np.linalg.norm(pm.points_mm[both] - exact.points_mm[both], axis=-1)
    assert err.max() <= FAST_TRIANGULATION_TOLERANCE_MM
    assert np.isnan(pm.points_mm[~pm.valid]).all()
    np.testing.assert_array_equal(captures_to_pointmap(codec, stack, rig.model).valid, pm.valid)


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
