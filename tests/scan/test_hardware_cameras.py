"""scan_with_devices with several cameras: the four-camera virtual rig through the device path."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lightscan._core.errors import CalibrationError, InputError
from lightscan.calibrate.rig_file import RigCalibration
from lightscan.scan.folder import ScanFolder
from lightscan.scan.hardware import scan_with_devices
from lightscan.scan.workflow import FUSED_CLOUD_NAME
from lightscan.sim.default_rig import make_virtual_rig, scaled_rig_model

RIG_SCALE = 0.125
#: On the eighth-scale rig a camera pixel covers 1.6 mm at 500 mm and a projector pixel 2.3 mm;
#: a working phase-shift reconstruction's median error stays well below both.
MEDIAN_ERROR_MAX_MM = 0.5


def test_four_cameras_through_the_device_path(tmp_path) -> None:
    model = scaled_rig_model(RIG_SCALE, n_cameras=4)
    rig = make_virtual_rig("steps", model=model, rng=0)
    summary = scan_with_devices(
        tmp_path / "scan",
        projector=rig.projector,
        camera=list(rig.cameras),
        codec="phase_cue",
        codec_params={"axes": "uv"},
        calibration=RigCalibration(model, source="virtual rig"),
        sync="direct",
    )
    folder = ScanFolder.open(summary.folder)
    manifest = folder.read_manifest()
    assert len(manifest.cameras) == 4 and len(summary.per_camera) == 4
    assert (summary.folder / FUSED_CLOUD_NAME).is_file()
    assert json.loads((summary.folder / "capture.json").read_text())["format"] == "lightscan-capture"
    for i in range(4):
        maps = folder.read_maps(f"cam{i}/pointmap")
        truth = rig.truth(i)
        both = maps["valid"] & truth.lit
        err = np.linalg.norm(maps["points_mm"][both] - truth.points_mm[both], axis=-1)
        print(f"camera {i}: {int(both.sum())} points, median error {np.median(err):.3f} mm")
        assert both.sum() > 0.5 * truth.lit.sum()
        assert np.median(err) < MEDIAN_ERROR_MAX_MM


def test_camera_lists_checked_against_the_calibration(tmp_path) -> None:
    model = scaled_rig_model(RIG_SCALE, n_cameras=2)
    rig = make_virtual_rig("plane", model=model, rng=0)
    calib = RigCalibration(model)
    with pytest.raises(InputError, match="camera"):
        scan_with_devices(tmp_path / "a", projector=rig.projector, camera=[], codec="gray", calibration=calib)
    with pytest.raises(InputError, match="2 camera"):
        scan_with_devices(
            tmp_path / "b", projector=rig.projector, camera=[*rig.cameras, rig.cameras[0]], codec="gray",
            calibration=calib,
        )  # fmt: skip
    # a camera above the projector cannot triangulate with columns only
    four = scaled_rig_model(RIG_SCALE, n_cameras=3)
    rig3 = make_virtual_rig("plane", model=four, rng=0)
    with pytest.raises(CalibrationError, match="axes='uv'"):
        scan_with_devices(
            tmp_path / "c", projector=rig3.projector, camera=list(rig3.cameras), codec="phase_cue",
            calibration=RigCalibration(four), sync="direct",
        )  # fmt: skip
