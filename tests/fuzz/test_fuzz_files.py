"""Every file reader fed ten thousand mutated valid files: only lightscan's errors escape, no hang."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from fuzzkit import N_INPUTS, assert_clean, byte_inputs, fuzz, json_inputs, write_input

from lightscan._core.images import encode_image, read_image, read_image_stack
from lightscan._core.types import ImageSize
from lightscan.batch.spec import load_spec, parse_spec
from lightscan.calibrate.opencv_storage import load_opencv_calibration, save_opencv_calibration
from lightscan.calibrate.rig_file import RigCalibration, load_rig_calibration, save_rig_calibration
from lightscan.cloud.io import read_ply, read_xyz, write_ply, write_xyz
from lightscan.correct.protocol import decode_line, encode_line, parse_reply, parse_request
from lightscan.scan.folder import MANIFEST_NAME, ScanFolder, ScanManifest, camera_entry
from lightscan.sim.default_rig import scaled_rig_model

SEED = 1818
SPEC = """
version = 1
[output]
store = "out/store"
[run]
retries = 3
workers = 2
[[virtual]]
scene = "plane"
codec = "gray"
rig_scale = 0.125
seed = 10
count = 4
[[captures]]
path = "lines/part-1"
calibration = "rig.json"
codec = {name = "gray"}
[pipeline]
steps = ["decode", "reconstruct", "clean", "measure"]
clean = {std_ratio = 2.5}
measure = {inspection = "flatness", roi = "pixels:0,0,20,20", upper_limit = 0.1}
"""


def _rng(name: str) -> np.random.Generator:
    return np.random.default_rng([SEED, *name.encode()])


def _file_reader(tmp: Path, name: str, read: Any) -> Any:
    path = tmp / name

    def call(data: bytes) -> object:
        write_input(path, data)
        return read(path)

    return call


@pytest.fixture(scope="module")
def rig() -> RigCalibration:
    return RigCalibration(scaled_rig_model(0.125), source="virtual rig", projector_rms_px=0.2)


def test_fuzz_image_reader(tmp_path: Path) -> None:
    rng = _rng("image")
    seeds = [
        encode_image(rng.integers(0, 256, (6, 5), dtype=np.uint8)),
        encode_image(rng.integers(0, 65536, (4, 7), dtype=np.uint16)),
        encode_image(rng.integers(0, 256, (5, 4, 3), dtype=np.uint8)),
        encode_image(rng.integers(0, 256, (3, 3), dtype=np.uint8), ".tif"),
    ]
    png = _file_reader(tmp_path, "frame.png", lambda p: read_image(p, colour=True))
    report = fuzz("image (PNG/TIFF bytes as .png)", png, byte_inputs(seeds, N_INPUTS, rng))
    assert_clean(report)


def test_fuzz_image_stack_reader(tmp_path: Path) -> None:
    """A folder of frames where one frame is mutated: sizes, kinds and counts must be checked."""
    rng = _rng("stack")
    folder = tmp_path / "captures"
    folder.mkdir()
    good = rng.integers(0, 256, (5, 6), dtype=np.uint8)
    for i in range(2):
        (folder / f"frame_{i:03d}.png").write_bytes(encode_image(good))
    seeds = [encode_image(good), encode_image(good.astype(np.uint16) * 200), encode_image(np.dstack([good] * 3))]
    third = folder / "frame_002.png"

    def call(data: bytes) -> object:
        write_input(third, data)
        return read_image_stack(folder, pattern="frame_*.png", expected_count=3)

    assert_clean(fuzz("image stack (one mutated frame of 3)", call, byte_inputs(seeds, N_INPUTS, rng)))


def test_fuzz_ply_reader(tmp_path: Path) -> None:
    rng = _rng("ply")
    pts = rng.normal(0, 50, (6, 3))
    seeds = []
    for i, kwargs in enumerate(
        [
            {"colors": rng.integers(0, 256, (6, 3), dtype=np.uint8), "frame": "cam0"},
            {"binary": False, "comments": ("units mm",)},
            {},
        ]
    ):
        p = tmp_path / f"seed{i}.ply"
        try:
            write_ply(p, pts, **kwargs)
        except TypeError:  # a writer without that keyword
            write_ply(p, pts)
        seeds.append(p.read_bytes())
    report = fuzz("PLY", _file_reader(tmp_path, "cloud.ply", read_ply), byte_inputs(seeds, N_INPUTS, rng))
    assert_clean(report)


@pytest.mark.parametrize("suffix", [".obj", ".stl", ".ply"])
def test_fuzz_mesh_readers(tmp_path: Path, suffix: str) -> None:
    from lightscan.cloud.io import MeshData, read_mesh, write_mesh

    rng = _rng(f"mesh{suffix}")
    vertices = rng.normal(0, 20, (6, 3))
    triangles = np.array([[0, 1, 2], [2, 3, 4], [4, 5, 0], [1, 3, 5]])
    colours = rng.integers(0, 256, (6, 3), dtype=np.uint8)
    seeds = []
    for i, (mesh, binary) in enumerate(
        [
            (MeshData(vertices, triangles), True),
            (MeshData(vertices, triangles, colors=colours), False),
        ]
    ):
        p = tmp_path / f"seed{i}{suffix}"
        write_mesh(p, mesh, binary=binary)
        seeds.append(p.read_bytes())
    report = fuzz(
        f"mesh ({suffix})", _file_reader(tmp_path, f"mesh{suffix}", read_mesh), byte_inputs(seeds, N_INPUTS, rng)
    )
    assert_clean(report)


def test_fuzz_xyz_reader(tmp_path: Path) -> None:
    rng = _rng("xyz")
    p = tmp_path / "seed.xyz"
    write_xyz(p, rng.normal(0, 50, (5, 3)))
    seeds = [p.read_bytes(), b"1 2 3\n4 5 6\n", b"# comment\n1.5,2.5,3.5\n"]
    report = fuzz("XYZ", _file_reader(tmp_path, "cloud.xyz", read_xyz), byte_inputs(seeds, N_INPUTS, rng))
    assert_clean(report)


def test_fuzz_rig_json_reader(tmp_path: Path, rig: RigCalibration) -> None:
    rng = _rng("rig.json")
    save_rig_calibration(tmp_path / "seed.json", rig)
    seed = json.loads((tmp_path / "seed.json").read_text())
    report = fuzz(
        "rig file (JSON)", _file_reader(tmp_path, "rig.json", load_rig_calibration), json_inputs([seed], N_INPUTS, rng)
    )
    assert_clean(report)


@pytest.mark.parametrize("suffix", [".xml", ".yml"])
def test_fuzz_opencv_calibration_reader(tmp_path: Path, rig: RigCalibration, suffix: str) -> None:
    rng = _rng(f"opencv{suffix}")
    save_opencv_calibration(tmp_path / f"seed{suffix}", rig)
    seeds = [(tmp_path / f"seed{suffix}").read_bytes()]
    read = _file_reader(tmp_path, f"calibration{suffix}", load_opencv_calibration)
    n = N_INPUTS // 2
    assert_clean(fuzz(f"OpenCV calibration ({suffix})", read, byte_inputs(seeds, n, rng)), min_inputs=n)


def test_fuzz_scan_manifest_reader(tmp_path: Path) -> None:
    rng = _rng("manifest")
    cam = camera_entry(0, n_frames=4, size=ImageSize(6, 5), dtype="uint8")
    manifest = ScanManifest(
        codec={"name": "gray", "projector_size": {"width": 64, "height": 32}},
        rig_source="virtual",
        cameras=(cam,),
        outputs={"cloud_ply": "cloud.ply", "captures": "cam0/captures"},
        stats={"valid_pixels": 30, "rms_mm": 0.01},
    )
    folder = tmp_path / "scan"
    folder.mkdir()
    path = folder / MANIFEST_NAME

    def call(data: bytes) -> object:
        write_input(path, data)
        return ScanFolder.open(folder).read_manifest()

    assert_clean(fuzz("scan manifest", call, json_inputs([manifest.to_dict()], N_INPUTS, rng)))


@pytest.mark.parametrize("fmt", ["toml", "yaml"])
def test_fuzz_batch_spec_reader(tmp_path: Path, fmt: str) -> None:
    rng = _rng(f"spec.{fmt}")
    spec = parse_spec(SPEC, base=tmp_path)
    if fmt == "toml":
        inputs = byte_inputs([SPEC.encode()], N_INPUTS // 2, rng)
    else:
        data = spec.to_dict()
        inputs = (
            yaml.safe_dump(json.loads(b)).encode() if i % 2 == 0 and _is_json(b) else b
            for i, b in enumerate(json_inputs([data], N_INPUTS // 2, rng))
        )
    read = _file_reader(tmp_path, f"batch.{fmt}", load_spec)
    assert_clean(fuzz(f"batch spec ({fmt})", read, inputs), min_inputs=N_INPUTS // 2)


def _is_json(data: bytes) -> bool:
    try:
        json.loads(data)
    except ValueError:
        return False
    return True


def test_fuzz_protocol_line_parser() -> None:
    rng = _rng("protocol")
    seeds = [encode_line(p).encode() for p in ("HELLO corrector 1", "OK 12", "ERR bad", "SHOW 3", "PING")]

    def call(data: bytes) -> object:
        out = []
        for parse in (decode_line, parse_request, parse_reply):
            try:
                out.append(parse(data))
            except Exception as exc:  # each parser on its own
                from lightscan._core.errors import LightscanError

                if not isinstance(exc, LightscanError):
                    raise
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError:
            return out
        return [*out, parse_request(text)] if _ok(text) else out

    assert_clean(fuzz("correction protocol lines", call, byte_inputs(seeds, N_INPUTS, rng)))


def _ok(text: str) -> bool:
    try:
        decode_line(text)
    except Exception:
        return False
    return True


def test_fuzz_led_calibration_reader(tmp_path: Path) -> None:
    """The two-colour LED calibration folder: a mutated ``calibration.json`` beside a valid ``normalization.npz``."""
    from lightscan._core.types import ImageSize
    from lightscan.photometric.calibrate import load_calibration, save_calibration
    from lightscan.photometric.virtual import balance_virtual_rig, virtual_calibration, virtual_slope_curve
    from lightscan.sim.led_rig import LedRig

    rng = _rng("led calibration")
    rig, _ = balance_virtual_rig(LedRig.preset("800x600").with_size(ImageSize(160, 120)), rng=0)
    calibration = virtual_calibration(rig, rng=2, curve=virtual_slope_curve(rig, rng=1, width_px=160))
    folder = save_calibration(tmp_path / "cal", calibration)
    target = folder / "calibration.json"
    # a coarser curve (2 column bands, 2 heights, every 3rd slope): a valid file a tenth the size, so that
    # 10 000 reads stay quick
    seed = json.loads(target.read_text())
    curve = seed["curve"]
    curve["slopes"] = curve["slopes"][::3]
    curve["heights_mm"] = curve["heights_mm"][:2]
    for key in ("q", "brightness"):
        curve[key] = np.asarray(curve[key])[:2, :2, ::3].tolist()
    target.write_text(json.dumps(seed))
    load_calibration(folder)  # the seed itself reads

    def call(data: bytes) -> object:
        write_input(target, data)
        return load_calibration(folder)

    assert_clean(fuzz("LED calibration (calibration.json)", call, json_inputs([seed], N_INPUTS, rng)))


def test_fuzz_e57_reader(tmp_path: Path) -> None:
    from lightscan.cloud.io import PointCloudData, read_e57, write_e57

    rng = _rng("e57")
    seeds = []
    for i, colours in enumerate([None, rng.integers(0, 256, (20, 3), dtype=np.uint8)]):
        p = tmp_path / f"seed{i}.e57"
        write_e57(p, PointCloudData(rng.normal(0, 50, (20, 3)), colors=colours))
        seeds.append(p.read_bytes())
    report = fuzz("E57", _file_reader(tmp_path, "cloud.e57", read_e57), byte_inputs(seeds, N_INPUTS, rng))
    assert_clean(report)
