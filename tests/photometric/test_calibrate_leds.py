"""LED balance, the slope curve, the calibration file."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lightscan._core.errors import CalibrationError, FileFormatError, MissingFileError, OutputExistsError, ShapeError
from lightscan.photometric.calibrate import (
    LedBalance,
    SlopeCurve,
    auto_balance,
    fit_slope_curve,
    led_balance,
    load_calibration,
    save_calibration,
)
from lightscan.photometric.virtual import plate_scene, virtual_frame
from lightscan.sim.led_scenes import slope_truth

#: Histogram middles of 8-bit frames of 10 000 pixels are found to a fraction of a level.
PEAK_DN = 0.2
#: Slope read back from a plate at a tilt between the calibration's samples (10 degree steps).
PLATE_SLOPE_TOL = 0.03


def test_led_balance_reads_the_histogram_peaks() -> None:
    rng = np.random.default_rng(0)
    frame = np.empty((100, 100, 3), np.uint8)
    frame[..., 0] = np.clip(rng.normal(120, 3, (100, 100)), 0, 255).round()
    frame[..., 1] = 20
    frame[..., 2] = np.clip(rng.normal(150, 3, (100, 100)), 0, 255).round()
    bal = led_balance(frame)
    assert bal.red_level_dn == pytest.approx(120, abs=PEAK_DN)
    assert bal.blue_level_dn == pytest.approx(150, abs=PEAK_DN)
    assert bal.blue_power_factor == pytest.approx(120 / 150, rel=0.01)
    assert LedBalance.from_dict(bal.to_dict()) == bal
    frame[..., 2] = 255
    with pytest.raises(CalibrationError, match="blue channel"):
        led_balance(frame)
    with pytest.raises(ShapeError):
        led_balance(frame[..., 0])


def test_auto_balance_converges_on_a_linear_light() -> None:
    """A blue channel proportional to the power: the loop lands within the tolerance."""
    rng = np.random.default_rng(1)

    def capture(blue_power: float) -> np.ndarray:
        f = np.empty((80, 80, 3), np.uint8)
        f[..., 0] = np.clip(rng.normal(100, 2, (80, 80)), 0, 255).round()
        f[..., 1] = 10
        f[..., 2] = np.clip(rng.normal(160 * blue_power, 2, (80, 80)), 0, 255).round()
        return f

    power, bal = auto_balance(capture, tolerance_dn=1.0)
    assert abs(bal.red_level_dn - bal.blue_level_dn) <= 1.0
    assert power == pytest.approx(100 / 160, rel=0.02)


def test_virtual_rig_is_balanced(small_led_calibration) -> None:
    bal = small_led_calibration.balance
    assert bal is not None and abs(bal.red_level_dn - bal.blue_level_dn) <= 1.0


def test_curve_reads_a_tilted_plate_it_was_not_fitted_on(small_led_rig, small_led_calibration) -> None:
    cal = small_led_calibration
    for angle in (-25.0, 15.0, 35.0):
        s = float(np.tan(np.radians(angle)))
        scene, valid = plate_scene(small_led_rig, s)
        frame = virtual_frame(small_led_rig, scene, rng=4)
        from lightscan.photometric.calibrate import _normalized_rb

        r, b = _normalized_rb(frame, cal.normalization)
        q = (b - r) / (b + r)
        h, w = q.shape
        v, u = np.mgrid[0:h, 0:w]
        p = cal.curve(q, u, 0.0, w)
        centre = valid & (np.abs(u - w / 2) < w / 4) & (np.abs(v - h / 2) < h / 4)
        truth, _ = slope_truth(scene)
        assert np.median(p[centre]) == pytest.approx(np.median(truth[centre]), abs=PLATE_SLOPE_TOL)


def test_curve_round_trip_and_errors(small_led_calibration) -> None:
    curve = small_led_calibration.curve
    again = SlopeCurve.from_dict(json.loads(json.dumps(curve.to_dict())))
    np.testing.assert_array_equal(again.table(), curve.table())
    c = np.zeros((1, 3, 1))
    with pytest.raises(CalibrationError, match="both sides"):
        fit_slope_curve(c, np.ones_like(c), [0.0, 0.1, 0.2], [0.0])
    good = np.array([[[-0.5], [0.0], [0.5]]])
    flat = np.array([[[0.1], [0.0], [0.1]]])
    with pytest.raises(CalibrationError, match="grow with the slope"):
        fit_slope_curve(flat, np.ones_like(flat), [-0.5, 0.0, 0.5], [0.0])
    assert fit_slope_curve(good, np.ones_like(good), [-0.5, 0.0, 0.5], [0.0]).n_bins == 1


def test_calibration_folder_round_trip(tmp_path, small_led_calibration) -> None:
    cal = small_led_calibration
    out = save_calibration(tmp_path / "cal", cal)
    back = load_calibration(out)
    assert back.to_dict() == cal.to_dict()
    np.testing.assert_array_equal(back.normalization.red, cal.normalization.red)
    np.testing.assert_array_equal(back.rowwise_normalization.blue, cal.rowwise_normalization.blue)
    with pytest.raises(OutputExistsError):
        save_calibration(out, cal)
    with pytest.raises(MissingFileError):
        load_calibration(tmp_path / "nothing")
    (out / "calibration.json").write_text(json.dumps({"version": 99}))
    with pytest.raises(FileFormatError, match="version"):
        load_calibration(out)
