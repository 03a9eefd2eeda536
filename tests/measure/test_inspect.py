"""Inspections: exact values on synthetic geometry, uncertainties against Monte Carlo, and the virtual rig's parts.

Virtual-rig tests scan on the bench rig (``bench_rig_model(0.5)``: 640x512 camera pixels of
0.12 mm at 150 mm, 45 mm baseline) with the 4-step heterodyne codec (16 px fringes); Gray
code's stripe quantisation (a projector pixel, ~0.09 mm of depth here) is too coarse for
the 0.010 mm targets.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from lightscan._core.errors import InputError, ShapeError
from lightscan.measure.fit import fit_cylinder, fit_line, fit_plane, fit_sphere
from lightscan.measure.inspect import (
    DEFAULT_EXCLUDE_FRACTION,
    angle,
    detect_pins,
    distance,
    flatness,
    pin_coplanarity,
    step_height,
    volume_above,
)
from lightscan.measure.roi import BoxROI, ScanPoints
from lightscan.patterns.registry import codec_from_name
from lightscan.rig.sequencer import Sequencer
from lightscan.scan.workflow import captures_to_maps
from lightscan.sim.default_rig import make_virtual_rig
from lightscan.sim.parts import DEFAULT_RAISED_PIN, BlockPart, PcbPart, StepGauge, bench_rig_model

#: Brief targets.
COPLANARITY_TOL_MM = 0.010
STEP_TOL_MM = 0.02
RAISE_MM = 0.050
#: A pin is flagged beyond half the raise: the raised pin's LSQ deviation is ~0.047, the others' < 0.005.
FLAG_TOL_MM = RAISE_MM / 2
#: Monte-Carlo check of a propagated standard uncertainty: the spread of 200 draws is known to ~5 %
#: (1/sqrt(2 * 200)); 25 % leaves room for the linearization.
MC_DRAWS = 200
MC_RATIO_TOL = 0.25
BENCH_SCALE = 0.5
PIXEL_FOOTPRINT_MM = 150.0 / (2500.0 * BENCH_SCALE)  # at the bench distance


def _scan(scene, seed: int = 1) -> tuple[ScanPoints, object]:
    rig = make_virtual_rig(scene, model=bench_rig_model(BENCH_SCALE), rng=seed)
    codec = codec_from_name("heterodyne", rig.model.projector.size, n_steps=4, pitch_px=16.0)
    stack = Sequencer(rig.projector, rig.cameras).run(codec.generate()).stacks[0]
    pm = captures_to_maps(codec, stack, rig.model, 0).pointmap
    return ScanPoints.from_pointmap(pm), rig


def _plane_points(rng: np.random.Generator, n: int, z: float, sigma: float, centre=(0.0, 0.0), half=5.0) -> np.ndarray:
    xy = rng.uniform(-half, half, (n, 2)) + np.asarray(centre)
    return np.column_stack([xy, z + rng.normal(0, sigma, n)])


# --- step height ---------------------------------------------------------------------------------------------------
def test_step_height_value_angle_and_uncertainty_against_monte_carlo() -> None:
    rng = np.random.default_rng(0)
    values, reported = [], []
    for _ in range(MC_DRAWS):
        base = _plane_points(rng, 300, 150.0, 0.01)
        top = _plane_points(rng, 300, 148.0, 0.01, centre=(15.0, 0.0))
        r = step_height(base, top)
        values.append(r.value)
        reported.append(r.uncertainty)
    values_arr = np.array(values)
    # the top is 2 mm nearer the camera: positive
    assert np.mean(values_arr) == pytest.approx(2.0, abs=3 * np.std(values_arr) / math.sqrt(MC_DRAWS))
    ratio = float(np.std(values_arr) / np.mean(reported))
    print(f"\nstep height: MC spread {np.std(values_arr) * 1e3:.2f} um vs reported {np.mean(reported) * 1e3:.2f} um")
    assert abs(ratio - 1) < MC_RATIO_TOL
    assert r.angle_rad < 0.01
    d = r.to_dict()
    assert d["quantity"] == "step_height" and d["unit"] == "mm" and len(d["fits"]) == 2
    assert "residuals_mm" not in d["fits"][0]


def test_step_height_of_tilted_planes_reports_the_angle() -> None:
    rng = np.random.default_rng(1)
    base = _plane_points(rng, 200, 150.0, 0.0)
    top = _plane_points(rng, 200, 148.0, 0.0, centre=(15.0, 0.0))
    top[:, 2] += math.tan(0.02) * (top[:, 0] - 15.0)
    r = step_height(base, top)
    assert r.angle_rad == pytest.approx(0.02, rel=1e-6)
    # measured at the top's centroid, where the top is 150 - z(centroid) above the base
    assert r.at_mm == pytest.approx(top.mean(axis=0))
    assert r.value == pytest.approx(150.0 - top[:, 2].mean(), abs=1e-9)


# --- distance and angle --------------------------------------------------------------------------------------------
def _sphere_points(rng: np.random.Generator, centre, radius: float, n: int, sigma: float) -> np.ndarray:
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d[:, 2] = -np.abs(d[:, 2])  # the cap facing the camera
    return np.asarray(centre) + (radius + rng.normal(0, sigma, n))[:, None] * d


def test_distance_between_sphere_centres_with_monte_carlo_uncertainty() -> None:
    rng = np.random.default_rng(2)
    values, reported = [], []
    for _ in range(MC_DRAWS):
        a = fit_sphere(_sphere_points(rng, (0.0, 0.0, 150.0), 10.0, 400, 0.01))
        b = fit_sphere(_sphere_points(rng, (60.0, 0.0, 150.0), 10.0, 400, 0.01))
        r = distance(a, b)
        values.append(r.value)
        reported.append(r.uncertainty)
    assert np.mean(values) == pytest.approx(60.0, abs=0.002)
    ratio = float(np.std(values) / np.mean(reported))
    print(f"\nsphere distance: MC spread {np.std(values) * 1e3:.2f} um vs reported {np.mean(reported) * 1e3:.2f} um")
    assert abs(ratio - 1) < MC_RATIO_TOL
    assert r.kinds == ("point", "point")


def test_distances_between_feature_kinds() -> None:
    rng = np.random.default_rng(3)
    plane = fit_plane(_plane_points(rng, 200, 150.0, 0.0))
    point = np.array([1.0, 2.0, 140.0])
    r = distance(point, plane)
    assert r.value == pytest.approx(10.0, abs=1e-9)
    assert r.signed_mm == pytest.approx(10.0, abs=1e-9)  # nearer the camera: positive
    assert distance(plane, point).value == pytest.approx(10.0, abs=1e-9)
    assert r.uncertainty == pytest.approx(0.0, abs=1e-9)  # a noise-free plane
    # a line parallel to x at y = 3, z = 145 and the point
    t = np.linspace(-10, 10, 50)
    line = fit_line(np.column_stack([t, np.full(50, 3.0), np.full(50, 145.0)]))
    assert distance(point, line).value == pytest.approx(math.hypot(1.0, 5.0), abs=1e-9)
    # two skew lines: along x at z = 145 and along y at z = 150
    line2 = fit_line(np.column_stack([np.zeros(50), t, np.full(50, 150.0)]))
    assert distance(line, line2).value == pytest.approx(5.0, abs=1e-9)
    # plane to a parallel plane and to a line lying in the parallel plane
    other = fit_plane(_plane_points(rng, 200, 148.0, 0.0, centre=(20.0, 0.0)))
    assert distance(plane, other).value == pytest.approx(2.0, abs=1e-9)
    assert distance(line, plane).value == pytest.approx(5.0, abs=1e-9)
    # cylinder axis to a point
    ang = rng.uniform(-2.0, 2.0, 600)
    zz = rng.uniform(-10, 10, 600)
    cyl_pts = np.column_stack([5.0 * np.sin(ang), zz, 150.0 - 5.0 * np.cos(ang)])
    cyl = fit_cylinder(cyl_pts)
    assert distance(cyl, np.array([0.0, 0.0, 140.0])).value == pytest.approx(10.0, abs=1e-6)


def test_angles() -> None:
    rng = np.random.default_rng(4)
    flat = fit_plane(_plane_points(rng, 200, 150.0, 0.0))
    tilted_pts = _plane_points(rng, 200, 150.0, 0.0)
    tilted_pts[:, 2] += math.tan(math.radians(10.0)) * tilted_pts[:, 0]
    tilted = fit_plane(tilted_pts)
    assert math.degrees(angle(flat, tilted).value) == pytest.approx(10.0, abs=1e-6)
    t = np.linspace(-10, 10, 50)
    line = fit_line(np.column_stack([t, np.zeros(50), 150.0 + math.tan(math.radians(30.0)) * t]))
    r = angle(line, flat)
    assert math.degrees(r.value) == pytest.approx(30.0, abs=1e-6)
    assert r.kinds == ("line", "plane")
    with pytest.raises(InputError, match="direction"):
        angle(np.zeros(3), flat)
    sphere = fit_sphere(_sphere_points(rng, (0.0, 0.0, 150.0), 10.0, 200, 0.0))
    with pytest.raises(InputError, match="sphere"):
        angle(sphere, flat)


def test_angle_uncertainty_against_monte_carlo() -> None:
    rng = np.random.default_rng(5)
    values, reported = [], []
    for _ in range(MC_DRAWS):
        a = fit_plane(_plane_points(rng, 200, 150.0, 0.01))
        pts = _plane_points(rng, 200, 150.0, 0.01, centre=(20.0, 0.0))
        pts[:, 2] += math.tan(0.1) * (pts[:, 0] - 20.0)
        r = angle(a, fit_plane(pts))
        values.append(r.value)
        reported.append(r.uncertainty)
    assert np.mean(values) == pytest.approx(0.1, abs=1e-4)
    assert abs(float(np.std(values) / np.mean(reported)) - 1) < MC_RATIO_TOL


# --- flatness ------------------------------------------------------------------------------------------------------
def test_flatness_range_and_the_03_percent_exclusion() -> None:
    rng = np.random.default_rng(6)
    # a symmetric grid with a form of +-0.004 mm orthogonal to any tilt: the LSQ plane is z = mean
    g = np.arange(-20.0, 20.01, 0.5)
    x, y = (a.ravel() for a in np.meshgrid(g, g))
    pts = np.column_stack([x, y, 150.0 + 0.004 * np.cos(2 * np.pi * x / 10.0)])
    spikes = rng.choice(len(pts), 15, replace=False)
    pts[spikes, 2] -= 0.5
    raw = flatness(pts)
    assert raw.value > 0.5 and raw.n_excluded == 0
    f = flatness(pts, exclude_fraction=DEFAULT_EXCLUDE_FRACTION)
    assert f.n_excluded == math.ceil(0.003 * len(pts)) == 20
    assert not np.any(f.kept[spikes])
    # the 5 further points dropped sit at the form's extremes, where many others remain; the kept set is
    # no longer exactly symmetric, so the refit tilts by O(n_excluded / N) of the form (< 1e-4 mm here)
    assert f.value == pytest.approx(0.008, abs=1e-4)
    assert f.uncertainty is None
    nan_pts = np.vstack([pts, [np.nan, 0, 0]])
    assert flatness(nan_pts, exclude_fraction=0.003).n_points == len(pts)
    with pytest.raises(InputError, match="exclude_fraction"):
        flatness(pts, exclude_fraction=0.6)


# --- volume --------------------------------------------------------------------------------------------------------
def test_grid_volume_of_a_sampled_box() -> None:
    # a 4 x 3 mm block 2 mm high on a plane z = 150, sampled on a 0.05 mm grid
    g = np.arange(-5.0, 5.0, 0.05) + 0.025
    x, y = np.meshgrid(g, g)
    inside = (np.abs(x) < 2.0) & (np.abs(y) < 1.5)
    z = np.where(inside, 148.0, 150.0)
    pts = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
    plane = fit_plane(pts[~inside.ravel()])
    v = volume_above(pts, plane, cell_mm=0.1)
    assert v.method == "grid"
    assert v.value == pytest.approx(24.0, abs=1e-6)
    assert v.below_mm3 == pytest.approx(0.0, abs=1e-9)


# --- error handling ------------------------------------------------------------------------------------------------
def test_bad_inputs() -> None:
    with pytest.raises(InputError, match="base"):
        step_height(np.zeros((2, 3)), np.zeros((10, 3)))
    with pytest.raises(ShapeError, match="top"):
        step_height(np.zeros((10, 3)), np.zeros((10, 2)))
    with pytest.raises(InputError, match="a:"):
        distance("here", np.zeros(3))
    with pytest.raises(InputError, match="reference_plane"):
        volume_above(np.zeros((10, 3)), "plane")  # type: ignore[arg-type]
    plane = fit_plane(_plane_points(np.random.default_rng(0), 50, 150.0, 0.01))
    with pytest.raises(InputError, match="footprint"):
        volume_above(np.zeros((10, 3)), plane, method="footprint")
    with pytest.raises(InputError, match="tolerance_mm"):
        pin_coplanarity(None, [np.zeros((20, 3))] * 3, tolerance_mm=0.0)
    with pytest.raises(InputError, match="scan_points"):
        detect_pins(np.zeros((10, 10, 3)))  # type: ignore[arg-type]
    with pytest.raises(InputError, match="at least 3 pins"):
        pin_coplanarity(None, [np.zeros((20, 3))] * 2, tolerance_mm=0.1)


# --- the virtual rig -----------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def pcb_scan():
    part = PcbPart.with_raised_pin(DEFAULT_RAISED_PIN, RAISE_MM)
    scan, _ = _scan(part.scene())
    return part, scan


def _match(centres: np.ndarray, truth_centres: np.ndarray) -> np.ndarray:
    d = np.linalg.norm(centres[:, None, :2] - truth_centres[None, :, :2], axis=2)
    return d.argmin(axis=1)


def test_pcb_detect_pins_finds_every_pin(pcb_scan) -> None:
    part, scan = pcb_scan
    det = detect_pins(scan)
    assert det.n_pins == part.n_pins
    truth = part.truth()
    centres = np.array([scan.points_mm[m].mean(axis=0) for m in det.masks])
    match = _match(centres, truth.pin_top_centres_mm)
    assert sorted(match.tolist()) == list(range(part.n_pins))
    # each mask lies on its pin's top (within the top's half side of the true centre)
    assert np.max(np.abs(centres[:, :2] - truth.pin_top_centres_mm[match, :2])) < part.pin_size_mm / 2
    # rows top to bottom in the image
    assert np.all(np.diff(det.centres_px[:: part.n_cols, 1]) > 0)


def test_pcb_coplanarity_flags_the_raised_pin(pcb_scan) -> None:
    part, scan = pcb_scan
    truth = part.truth()
    res = pin_coplanarity(scan, tolerance_mm=FLAG_TOL_MM)
    match = _match(np.array([p.centre_mm for p in res.pins]), truth.pin_top_centres_mm)
    flagged_true = [int(match[i]) for i in res.flagged]
    err = res.value - truth.coplanarity_mm
    dev_err = res.deviations_mm - truth.deviations_mm[match]
    print(
        f"\ncoplanarity {res.value:.4f} +- {res.uncertainty:.4f} mm vs truth {truth.coplanarity_mm:.4f} mm "
        f"(error {err * 1e3:+.1f} um); deviation errors RMS {np.sqrt(np.mean(dev_err**2)) * 1e3:.1f} um, "
        f"max {np.abs(dev_err).max() * 1e3:.1f} um; flagged {flagged_true}; "
        f"points per pin {min(p.n_points for p in res.pins)}..{max(p.n_points for p in res.pins)}"
    )
    assert flagged_true == [DEFAULT_RAISED_PIN]
    assert abs(err) < COPLANARITY_TOL_MM
    assert res.uncertainty is not None and 0 < res.uncertainty < COPLANARITY_TOL_MM
    records = res.records(upper_limit=0.1)
    assert records[0].quantity == "coplanarity" and records[0].passed is True
    assert sum(1 for r in records[1:] if r.passed is False) == 1
    # RANSAC keeps the raised pin out of the common plane: its deviation is then the full raise
    robust = pin_coplanarity(scan, tolerance_mm=FLAG_TOL_MM, method="ransac")
    raised = next(p for p, m in zip(robust.pins, match, strict=True) if m == DEFAULT_RAISED_PIN)
    assert raised.deviation_mm == pytest.approx(RAISE_MM, abs=COPLANARITY_TOL_MM)
    assert [int(match[i]) for i in robust.flagged] == [DEFAULT_RAISED_PIN]


def test_round_pins_with_given_masks() -> None:
    part = PcbPart(n_cols=3, n_rows=2, pin_shape="round", pin_offsets_mm=(0.0, 0.0, 0.08, 0.0, 0.0, 0.0))
    scan, rig = _scan(part.scene(), seed=2)
    truth = rig.truth(0)
    # masks from the truth's object index (pins are objects 1..6), eroded like detect_pins does
    from scipy import ndimage

    masks = [ndimage.binary_erosion(truth.object_index == k + 1, iterations=2) for k in range(part.n_pins)]
    res = pin_coplanarity(scan, masks, tolerance_mm=0.04)
    assert res.value == pytest.approx(part.truth().coplanarity_mm, abs=COPLANARITY_TOL_MM)
    # 6 pins: least squares lets the raised corner tilt the plane (leverage 0.58); RANSAC does not
    robust = pin_coplanarity(scan, masks, tolerance_mm=0.04, method="ransac")
    assert robust.flagged == (2,)
    assert robust.pins[2].deviation_mm == pytest.approx(0.08, abs=COPLANARITY_TOL_MM)


def test_step_gauge_step_height() -> None:
    gauge = StepGauge(step_mm=2.0)
    scan, _ = _scan(gauge.scene())
    p, v = scan.points_mm, scan.valid
    x, y = p[..., 0], p[..., 1]
    with np.errstate(invalid="ignore"):
        lower = v & (x > -13) & (x < -2) & (np.abs(y) < 8)
        upper = v & (x > 2) & (x < 13) & (np.abs(y) < 8)
    r = step_height(p[lower], p[upper])
    print(f"\nstep {r.value:.5f} +- {r.uncertainty:.5f} mm (truth 2.00000), angle {r.angle_rad * 1e3:.3f} mrad")
    assert r.value == pytest.approx(2.0, abs=STEP_TOL_MM)
    assert r.value == pytest.approx(2.0, abs=max(5 * r.uncertainty, 0.005))


def test_block_volume_within_the_edge_tolerance() -> None:
    block = BlockPart((12.0, 8.0, 3.0))
    truth = block.truth()
    scan, _ = _scan(block.scene())
    p, v = scan.points_mm, scan.valid
    x, y = p[..., 0], p[..., 1]
    with np.errstate(invalid="ignore"):
        ring = v & (np.abs(x) < 14) & (np.abs(y) < 12) & ~((np.abs(x) < 8) & (np.abs(y) < 6))
        region = v & (np.abs(x) < 10) & (np.abs(y) < 8)
    ref = fit_plane(p[ring])
    vol = volume_above(scan, ref, region=region)
    # the same region as an ROI of the scan's frame gives the same pixels
    box = BoxROI(np.array([-10.0, -8.0, 0.0]), np.array([10.0, 8.0, 1000.0]))
    assert volume_above(scan, ref, region=box).value == pytest.approx(vol.value, rel=1e-3)
    # tolerance: the edge pixels mix the top and the table (blur, partial pixels): each edge is known to
    # about a quarter of a pixel footprint, over the perimeter, times the height; plus 3 standard uncertainties
    edge_mm3 = truth.perimeter_mm * truth.height_mm * PIXEL_FOOTPRINT_MM / 4
    tol = edge_mm3 + 3 * vol.uncertainty
    print(
        f"\nvolume {vol.value:.3f} +- {vol.uncertainty:.3f} mm^3 vs truth {truth.volume_mm3:.3f} "
        f"(error {vol.value - truth.volume_mm3:+.3f}, tolerance {tol:.2f}); footprint area {vol.area_mm2:.1f} mm^2"
    )
    assert vol.method == "footprint"
    assert vol.value == pytest.approx(truth.volume_mm3, abs=tol)
