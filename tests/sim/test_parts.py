"""Test parts of the virtual rig: the geometry the scene ray casts is the truth the parts report."""

from __future__ import annotations

import numpy as np
import pytest

from lightscan._core.errors import InputError
from lightscan.sim.default_rig import make_virtual_rig
from lightscan.sim.parts import (
    BENCH_WORKING_DISTANCE_MM,
    DEFAULT_RAISED_PIN,
    BlockPart,
    PcbPart,
    StepGauge,
    bench_rig_model,
    facing_camera,
)
from lightscan.sim.scene import SCENE_NAMES, make_scene

#: Exact ray casting in float64: hit points lie on their surface to rounding.
RAY_TOL_MM = 1e-9
RAISE_MM = 0.050


def _hit_z(scene, xy_world: np.ndarray) -> np.ndarray:
    """Depth of the first surface hit by rays from the camera centre through world points (x, y, 100)."""
    dirs = np.column_stack([xy_world, np.full(len(xy_world), 100.0)])
    return scene.intersect(np.zeros(3), dirs).points_mm[:, 2]


@pytest.mark.parametrize("shape", ["square", "round"])
def test_pcb_pin_tops_are_where_the_truth_says(shape: str) -> None:
    part = PcbPart.with_raised_pin(3, RAISE_MM, pin_shape=shape)
    truth = part.truth()
    assert truth.n_pins == 20
    z = _hit_z(part.scene(), truth.pin_top_centres_mm[:, :2] * 100.0 / truth.pin_top_centres_mm[:, 2:3])
    np.testing.assert_allclose(z, truth.pin_top_centres_mm[:, 2], atol=RAY_TOL_MM)
    # part frame +z is toward the camera: the raised pin is nearer
    assert truth.pin_top_centres_mm[3, 2] == pytest.approx(BENCH_WORKING_DISTANCE_MM - part.pin_height_mm - RAISE_MM)
    assert truth.common_normal[2] < 0


def test_pcb_truth_coplanarity_of_one_raised_pin() -> None:
    truth = PcbPart.with_raised_pin(DEFAULT_RAISED_PIN, RAISE_MM).truth()
    # least squares through 20 tops, one raised: its deviation is the raise times (1 - its leverage) of the
    # vertical regression; the orthogonal fit differs at second order in the tilt (< 1e-8 mm here)
    xy1 = np.column_stack([truth.pin_top_centres_mm[:, :2], np.ones(20)])
    leverage = (xy1 @ np.linalg.inv(xy1.T @ xy1) @ xy1.T)[DEFAULT_RAISED_PIN, DEFAULT_RAISED_PIN]
    assert truth.deviations_mm[DEFAULT_RAISED_PIN] == pytest.approx(RAISE_MM * (1 - leverage), abs=1e-8)
    assert truth.coplanarity_mm == pytest.approx(truth.deviations_mm.max() - truth.deviations_mm.min())
    # the others sit slightly below the tilted plane: the range stays within 10 % of the raise
    assert truth.coplanarity_mm == pytest.approx(RAISE_MM, rel=0.1)
    flat = PcbPart().truth()
    assert flat.coplanarity_mm == pytest.approx(0.0, abs=1e-9)


def test_step_gauge_lands_and_volume() -> None:
    gauge = StepGauge(step_mm=2.0)
    t = gauge.truth()
    z = _hit_z(
        gauge.scene(), np.array([t.lower_point_mm[:2], t.upper_point_mm[:2]]) * 100.0 / BENCH_WORKING_DISTANCE_MM
    )
    # the lower land at the working distance; rays through its centre hit it exactly
    assert z[0] == pytest.approx(BENCH_WORKING_DISTANCE_MM, abs=RAY_TOL_MM)
    assert (t.lower_point_mm - t.upper_point_mm) @ t.normal == pytest.approx(-2.0)
    assert t.upper_volume_mm3 == pytest.approx(15.0 * 20.0 * 2.0)


def test_block_truth() -> None:
    t = BlockPart((10.0, 6.0, 2.5)).truth()
    assert t.volume_mm3 == pytest.approx(150.0)
    assert t.perimeter_mm == pytest.approx(32.0)


def test_scenes_by_name_and_on_the_bench_rig() -> None:
    assert {"pcb", "step_gauge"} <= set(SCENE_NAMES)
    scene = make_scene("pcb", working_distance_mm=200.0)
    assert len(scene.objects) == 1 + 20 + 1  # board, pins, table
    rig = make_virtual_rig("step_gauge", model=bench_rig_model(0.125), rng=0)
    truth = rig.truth(0)
    # the gauge fills the centre of the bench camera's view at 150 mm
    h, w = truth.lit.shape
    centre_z = truth.points_mm[h // 2, w // 2 - 2 : w // 2 + 3, 2]
    assert np.all(np.isfinite(centre_z))
    assert np.nanmin(truth.points_mm[..., 2]) == pytest.approx(BENCH_WORKING_DISTANCE_MM - 2.0, abs=1e-6)


def test_bad_parts_are_refused() -> None:
    with pytest.raises(InputError, match="pin_offsets_mm"):
        PcbPart(pin_offsets_mm=(0.0, 1.0))
    with pytest.raises(InputError, match="pin_size_mm"):
        PcbPart(pin_size_mm=7.0)
    with pytest.raises(InputError, match="pin_shape"):
        PcbPart(pin_shape="hex")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="index"):
        PcbPart.with_raised_pin(20)
    with pytest.raises(InputError, match="step_mm"):
        StepGauge(step_mm=0.0)
    with pytest.raises(InputError, match="world_from_part"):
        StepGauge(world_from_part="here")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="distance_mm"):
        facing_camera(-1.0)
