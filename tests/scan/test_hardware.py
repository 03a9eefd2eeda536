"""Scanning with devices: the threaded virtual rig and a replayed capture folder through scan_with_devices."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lightscan._core.errors import CalibrationError, InputError, OutputExistsError
from lightscan._core.images import write_image_stack
from lightscan._core.types import ImageSize
from lightscan.calibrate.rig_file import RigCalibration, save_rig_calibration
from lightscan.geometry.triangulate import triangulate
from lightscan.patterns.registry import codec_from_name
from lightscan.rig.cameras import ImageFolderCamera, VideoFileCamera
from lightscan.rig.sequencer import Sequencer
from lightscan.scan.folder import ScanFolder
from lightscan.scan.hardware import open_camera, open_projector, scan_with_devices
from lightscan.scan.workflow import reconstruct_captures
from lightscan.sim import default_rig_model, make_virtual_rig, scaled_rig_model
from lightscan.sim.devices import VirtualProjector
from lightscan.sim.threaded import make_threaded_rig

#: As in tests/sim/test_threaded.py: both rigs' errors are dominated by the same Gray-code quantization.
SAME_ACCURACY_REL = 0.02


def _median_error(pointmap, truth) -> float:
    both = pointmap.valid & truth.lit
    return float(np.median(np.linalg.norm(pointmap.points_mm[both] - truth.points_mm[both], axis=-1)))


@pytest.fixture(scope="module")
def model():
    return scaled_rig_model(0.25)


def test_scan_with_threaded_devices_measures_latency_and_matches_the_direct_rig(model, tmp_path) -> None:
    codec = codec_from_name("gray", model.projector.size)
    direct = make_virtual_rig("sphere", model=model, rng=1)
    reference = triangulate(
        codec.decode(Sequencer(direct.projector, direct.cameras).run(codec.generate()).stacks[0]), model, 0
    )
    calib = RigCalibration(model, source="virtual rig")
    with make_threaded_rig("sphere", model=model, rng=2, projector_latency_s=0.006, projector_jitter_s=0.002) as rig:
        summary = scan_with_devices(
            tmp_path / "scan",
            projector=rig.projector,
            camera=rig.cameras[0],
            codec="gray",
            calibration=calib,
            sync="software",
        )
        truth = rig.truth(0)
    folder = ScanFolder.open(summary.folder)
    manifest = folder.read_manifest()
    assert manifest.codec["name"] == "gray"
    record = json.loads((summary.folder / "capture.json").read_text())
    assert record["capture"]["sync"]["name"] == "software"
    assert record["latency"]["n_missed"] == 0
    assert record["capture"]["sync"]["latency_s"] == pytest.approx(record["latency"]["recommended_wait_s"])
    assert summary.outputs["capture"] == "capture.json"
    maps = folder.read_maps("cam0/pointmap")
    from lightscan.geometry.pointmap import PointMap

    pmap = PointMap(maps["points_mm"], maps["valid"], frame="cam0")
    assert abs(
        _median_error(pmap, truth) - _median_error(reference, direct.truth(0))
    ) <= SAME_ACCURACY_REL * _median_error(reference, direct.truth(0))


def test_scan_from_a_replayed_capture_folder_equals_reconstruct(model, tmp_path) -> None:
    """An image folder is a camera: replaying a capture gives the same reconstruction as reading it from disk."""
    codec = codec_from_name("gray", model.projector.size)
    vrig = make_virtual_rig("steps", model=model, rng=3)
    stack = Sequencer(vrig.projector, vrig.cameras).run(codec.generate()).stacks[0]
    write_image_stack(tmp_path / "caps", stack)
    calib_path = tmp_path / "rig.json"
    save_rig_calibration(calib_path, RigCalibration(model))
    replayed = scan_with_devices(
        tmp_path / "replayed",
        projector=VirtualProjector(model.projector.size),
        camera=ImageFolderCamera(tmp_path / "caps"),
        codec=codec,
        calibration=calib_path,
        sync="direct",
    )
    from_disk = reconstruct_captures(tmp_path / "caps", calib_path, codec, tmp_path / "from_disk")
    a = ScanFolder.open(replayed.folder).read_maps("cam0/pointmap")
    b = ScanFolder.open(from_disk.folder).read_maps("cam0/pointmap")
    np.testing.assert_array_equal(a["valid"], b["valid"])
    np.testing.assert_array_equal(a["points_mm"][a["valid"]], b["points_mm"][b["valid"]])


def test_mismatches_are_refused_before_any_capture(model, tmp_path) -> None:
    projector = VirtualProjector(model.projector.size)
    other = RigCalibration(default_rig_model(camera_size=ImageSize(64, 48), projector_size=ImageSize(64, 40)))
    with make_threaded_rig("plane", model=model, rng=0) as rig:
        with pytest.raises(CalibrationError, match="projector"):
            scan_with_devices(
                tmp_path / "a", projector=projector, camera=rig.cameras[0], codec="gray", calibration=other
            )
        (tmp_path / "b").mkdir()
        (tmp_path / "b" / "keep.txt").write_text("x")
        with pytest.raises(OutputExistsError):
            scan_with_devices(
                tmp_path / "b",
                projector=projector,
                camera=rig.cameras[0],
                codec="gray",
                calibration=RigCalibration(model),
            )
        with pytest.raises(InputError, match="sync"):
            scan_with_devices(
                tmp_path / "c",
                projector=projector,
                camera=rig.cameras[0],
                codec="gray",
                calibration=RigCalibration(model),
                sync="nope",
            )
    assert projector.frames_shown == 0


def test_device_specifications(tmp_path) -> None:
    write_image_stack(tmp_path / "caps", np.zeros((2, 4, 6), np.uint8))
    assert isinstance(open_camera(str(tmp_path / "caps")), ImageFolderCamera)
    import cv2

    writer = cv2.VideoWriter(str(tmp_path / "v.avi"), cv2.VideoWriter_fourcc(*"FFV1"), 5.0, (8, 6), False)
    writer.write(np.zeros((6, 8), np.uint8))
    writer.release()
    assert isinstance(open_camera(str(tmp_path / "v.avi")), VideoFileCamera)
    with pytest.raises(InputError, match="camera"):
        open_camera(str(tmp_path / "missing"))
    with pytest.raises(InputError, match="genicam"):
        open_camera("genicam:x")
    with pytest.raises(InputError, match="projector"):
        open_projector("left")


def test_a_colour_camera_keeps_its_colour_through_the_scan(model, tmp_path) -> None:
    """An RGB camera's frames stay RGB in the scan folder; the points get the white frame's colours."""
    from lightscan.cloud.io import read_ply
    from lightscan.sim import CameraColour, RenderSettings

    codec = codec_from_name("gray", model.projector.size)
    vrig = make_virtual_rig("textured", model=model, settings=RenderSettings(colour=CameraColour()), rng=4)
    stack = Sequencer(vrig.projector, vrig.cameras).run(codec.generate()).stacks[0]
    assert stack.ndim == 4 and stack.shape[-1] == 3
    write_image_stack(tmp_path / "caps", stack)
    summary = scan_with_devices(
        tmp_path / "scan",
        projector=VirtualProjector(model.projector.size),
        camera=ImageFolderCamera(tmp_path / "caps", grey=False),
        codec=codec,
        calibration=RigCalibration(model),
        sync="direct",
    )
    folder = ScanFolder.open(summary.folder)
    assert folder.read_manifest().cameras[0]["channels"] == 3
    valid = folder.read_maps("cam0/pointmap")["valid"]
    cloud = read_ply(summary.folder / "cloud.ply")
    assert cloud.colors is not None
    np.testing.assert_array_equal(cloud.colors, stack[codec.white_index][valid])
