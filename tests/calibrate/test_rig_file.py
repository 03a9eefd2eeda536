"""Tests of lightscan's rig calibration JSON file: round trips, atomic writes, clear format errors."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

import lightscan.calibrate as calibrate
from lightscan._core.errors import FileFormatError, InputError, MissingFileError, OutputExistsError
from lightscan._core.types import ImageSize
from lightscan.calibrate import RigCalibration, load_rig_calibration, rig_file, save_rig_calibration
from lightscan.geometry import CameraModel, Pose, RigModel


def _rig(n_cameras: int = 2) -> RigModel:
    rng = np.random.default_rng(99)
    proj = CameraModel(ImageSize(1280, 800), [[1400.1, 0.3, 640.7], [0, 1399.2, 790.1], [0, 0, 1]], [-0.03, 0.01])
    cams = tuple(
        CameraModel.from_fov(ImageSize(640 + 16 * i, 480), 0.7 + 0.1 * i, distortion=rng.normal(0, 0.01, 5))
        for i in range(n_cameras)
    )
    others = [Pose.from_rvec_tvec(rng.normal(0, 0.2, 3), rng.uniform(-200, 200, 3)) for _ in range(n_cameras - 1)]
    poses = (Pose.identity(), *others)
    return RigModel(proj, cams, Pose.from_rvec_tvec([0.01, 0.2, -0.03], [-151.25, 3.5, 20.125]), poses)


def _calib(**kwargs) -> RigCalibration:
    args = {
        "model": _rig(),
        "camera_rms_px": (0.21, 0.3),
        "projector_rms_px": 0.45,
        "stereo_rms_px": 0.4,
        "source": "test rig, 12 poses — ünïcode",
    }
    args.update(kwargs)
    return RigCalibration(**args)


def _assert_same_model(a: RigModel, b: RigModel) -> None:
    for ca, cb in zip((a.projector, *a.cameras), (b.projector, *b.cameras), strict=True):
        assert ca.size == cb.size
        np.testing.assert_array_equal(ca.matrix, cb.matrix)
        np.testing.assert_array_equal(ca.distortion, cb.distortion)
    for pa, pb in zip((a.proj_from_world, *a.cams_from_world), (b.proj_from_world, *b.cams_from_world), strict=True):
        np.testing.assert_array_equal(pa.rotation, pb.rotation)
        np.testing.assert_array_equal(pa.translation_mm, pb.translation_mm)


def test_public_names():
    assert set(calibrate.__all__) >= {"RigCalibration", "load_rig_calibration", "save_rig_calibration"}
    for name in calibrate.__all__:
        assert hasattr(calibrate, name)


def test_save_load_round_trip_is_exact(tmp_path):
    calib = _calib()
    path = save_rig_calibration(tmp_path / "rig.json", calib)
    back = load_rig_calibration(path)
    assert back == calib
    _assert_same_model(back.model, calib.model)
    assert back.camera_rms_px == (0.21, 0.3) and back.source == calib.source
    assert [p.name for p in tmp_path.iterdir()] == ["rig.json"]  # no temporary file left behind


def test_round_trip_without_errors(tmp_path):
    calib = RigCalibration(_rig(1))
    back = load_rig_calibration(save_rig_calibration(tmp_path / "rig.JSON", calib))
    assert back == calib
    assert back.camera_rms_px is None and back.projector_rms_px is None and back.stereo_rms_px is None


def test_document_layout():
    doc = _calib().to_dict()
    assert doc["format"] == "lightscan-rig" and doc["version"] == 1
    assert doc["units"] == {"length": "mm", "image": "px"}
    assert doc["errors"] == {"camera_rms_px": [0.21, 0.3], "projector_rms_px": 0.45, "stereo_rms_px": 0.4}
    assert set(doc["rig"]) == {"projector", "proj_from_world", "cameras"}
    json.dumps(doc, allow_nan=False)  # plain JSON types only


def test_hand_written_example_of_the_docstring_loads(tmp_path):
    match = re.search(r"::\n\n(\s+\{.*?\n    \})\n", rig_file.__doc__, re.S)
    assert match, "the module docstring must hold an example document"
    (tmp_path / "hand.json").write_text(match.group(1), encoding="utf-8")
    calib = load_rig_calibration(tmp_path / "hand.json")
    assert calib.model.cameras[0].size == ImageSize(1688, 1352)
    assert calib.camera_rms_px == (0.282,) and calib.stereo_rms_px == 0.422


def test_overwrite_protection_and_atomic_replace(tmp_path):
    path = tmp_path / "rig.json"
    save_rig_calibration(path, _calib())
    before = path.read_text(encoding="utf-8")
    with pytest.raises(OutputExistsError, match="overwrite"):
        save_rig_calibration(path, _calib(source="second"))
    assert path.read_text(encoding="utf-8") == before
    save_rig_calibration(path, _calib(source="second"), overwrite=True)
    assert load_rig_calibration(path).source == "second"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rig.json"]


def test_failed_write_leaves_nothing(tmp_path, monkeypatch):
    def boom(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(rig_file.os, "replace", boom)
    monkeypatch.setattr(rig_file.os, "link", boom)
    with pytest.raises(RuntimeError):
        save_rig_calibration(tmp_path / "rig.json", _calib())
    assert list(tmp_path.iterdir()) == []


def test_missing_files_and_folders(tmp_path):
    with pytest.raises(MissingFileError):
        load_rig_calibration(tmp_path / "absent.json")
    with pytest.raises(MissingFileError, match="folder"):
        save_rig_calibration(tmp_path / "no" / "rig.json", _calib())


def test_unsupported_suffix(tmp_path):
    with pytest.raises(InputError, match=r"\.json"):
        save_rig_calibration(tmp_path / "rig.txt", _calib())
    (tmp_path / "rig.txt").write_text("{}")
    with pytest.raises(InputError, match=r"\.json"):
        load_rig_calibration(tmp_path / "rig.txt")


def test_bad_json_reports_the_line(tmp_path):
    path = tmp_path / "rig.json"
    path.write_text('{\n  "format": "lightscan-rig",\n  "version": 1,,\n}\n', encoding="utf-8")
    with pytest.raises(FileFormatError, match=r"line 3, column"):
        load_rig_calibration(path)


def test_not_utf8(tmp_path):
    path = tmp_path / "rig.json"
    path.write_bytes(b'{"format": "\xff"}')
    with pytest.raises(FileFormatError, match="UTF-8"):
        load_rig_calibration(path)


def _write_doc(tmp_path, doc) -> object:
    path = tmp_path / "rig.json"
    path.write_text(json.dumps(doc), encoding="utf-8")
    return path


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda d: d.update(format="slstudio"), r"'format': expected 'lightscan-rig', got 'slstudio'"),
        (lambda d: d.pop("format"), r"'format'"),
        (lambda d: d.update(version=2), r"newer"),
        (lambda d: d.update(version="1"), r"'version'"),
        (lambda d: d.update(version=0), r"'version'"),
        (lambda d: d.update(units={"length": "m", "image": "px"}), r"'units'"),
        (lambda d: d.update(colour="red"), r"unknown key\(s\) \['colour'\]"),
        (lambda d: d.pop("rig"), r"'rig'"),
        (lambda d: d["rig"].pop("projector"), r"'rig'"),
        (lambda d: d["rig"]["cameras"][0]["model"].update(matrix=[[1, 0], [0, 1]]), r"'rig'"),
        (lambda d: d["rig"]["proj_from_world"].update(rotation=[[2, 0, 0], [0, 1, 0], [0, 0, 1]]), r"orthonormal"),
        (lambda d: d["errors"].update(camera_rms_px=[0.1]), r"one per camera"),
        (lambda d: d["errors"].update(camera_rms_px=0.1), r"camera_rms_px"),
        (lambda d: d["errors"].update(stereo_rms_px=-1), r"stereo_rms_px"),
        (lambda d: d["errors"].update(rms=0.3), r"'errors': unknown key"),
        (lambda d: d.update(source=5), r"source"),
    ],
)
def test_format_errors_name_the_field(tmp_path, change, message):
    doc = _calib().to_dict()
    change(doc)
    path = _write_doc(tmp_path, doc)
    with pytest.raises(FileFormatError, match=message) as info:
        load_rig_calibration(path)
    assert str(path) in str(info.value)


def test_top_level_must_be_an_object(tmp_path):
    with pytest.raises(FileFormatError, match="JSON object"):
        load_rig_calibration(_write_doc(tmp_path, [1, 2, 3]))


def test_units_may_be_omitted(tmp_path):
    doc = _calib().to_dict()
    del doc["units"], doc["errors"], doc["source"]
    back = load_rig_calibration(_write_doc(tmp_path, doc))
    assert back.source == "" and back.camera_rms_px is None


@pytest.mark.parametrize(
    "kwargs",
    [
        {"model": "rig"},
        {"camera_rms_px": (0.2,)},
        {"camera_rms_px": 0.2},
        {"camera_rms_px": (0.2, float("nan"))},
        {"projector_rms_px": -0.1},
        {"stereo_rms_px": float("inf")},
        {"stereo_rms_px": True},
        {"source": None},
    ],
)
def test_bad_calibration_values_raise_input_error(kwargs):
    with pytest.raises(InputError):
        _calib(**kwargs)


def test_equality_and_values_are_normalised():
    a = _calib(camera_rms_px=[0.21, 0.3], projector_rms_px=1)
    assert a.camera_rms_px == (0.21, 0.3) and isinstance(a.projector_rms_px, float)
    assert a == _calib(camera_rms_px=(0.21, 0.3), projector_rms_px=1.0)
    assert a != _calib(source="other")
    with pytest.raises(TypeError):
        hash(a)


def test_save_with_opencv_suffix_dispatches(tmp_path):
    calib = RigCalibration(RigModel.single(_rig(1).cameras[0], _rig(1).projector, _rig(1).proj_from_world), (0.2,))
    path = save_rig_calibration(tmp_path / "rig.xml", calib)
    assert "<Kc" in path.read_text()
    back = load_rig_calibration(path)
    _assert_same_model(back.model, calib.model)
    assert back.camera_rms_px == (0.2,)
