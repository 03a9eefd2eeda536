"""The command line: help for newcomers, a full scan, and one-line errors for bad input."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from lightscan.cli.main import app

runner = CliRunner()


def _run(*args: str):
    return runner.invoke(app, list(args), catch_exceptions=False)


def _assert_one_line_error(result, *needles: str) -> None:
    assert result.exit_code == 1, result.output
    text = result.output.strip()
    assert "Traceback" not in text
    # progress lines of the stages that ran may come first; the error is one line, last
    last = text.splitlines()[-1]
    assert last.startswith("error:"), text
    assert text.count("error:") == 1, text
    for needle in needles:
        assert needle in last, text


@pytest.mark.parametrize("command", ["scan", "decode", "reconstruct"])
def test_help_explains_each_command(command: str) -> None:
    result = _run(command, "--help")
    assert result.exit_code == 0
    assert "Usage" in result.output
    assert "--out" in result.output


@pytest.fixture(scope="module")
def demo_scan(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("cli") / "demo"
    result = _run("scan", "--scene", "sphere", "--out", str(out))
    assert result.exit_code == 0, result.output
    return out


def test_scan_writes_a_complete_folder(demo_scan: Path) -> None:
    manifest = json.loads((demo_scan / "manifest.json").read_text())
    assert manifest["format"] == "lightscan-scan"
    for rel in manifest["outputs"].values():
        assert (demo_scan / rel).exists(), rel
    import open3d as o3d

    cloud = o3d.io.read_point_cloud(str(demo_scan / "cloud.ply"))
    assert len(cloud.points) == manifest["stats"]["valid_pixels"] > 10000
    assert manifest["stats"]["truth_median_error_mm"] < 0.5
    frames = sorted((demo_scan / "cam0" / "captures").glob("*.png"))
    assert len(frames) == manifest["cameras"][0]["n_frames"]


def test_scan_refuses_to_overwrite(demo_scan: Path) -> None:
    before = (demo_scan / "manifest.json").read_bytes()
    result = _run("scan", "--scene", "plane", "--out", str(demo_scan))
    _assert_one_line_error(result, str(demo_scan), "overwrite")
    assert (demo_scan / "manifest.json").read_bytes() == before


def test_reconstruct_round_trip_from_a_scan_folder(demo_scan: Path, tmp_path: Path) -> None:
    out = tmp_path / "again"
    result = _run(
        "reconstruct",
        str(demo_scan / "cam0" / "captures"),
        "--calibration",
        str(demo_scan / "rig.json"),
        "--out",
        str(out),
    )
    assert result.exit_code == 0, result.output
    a = json.loads((demo_scan / "manifest.json").read_text())["stats"]["valid_pixels"]
    b = json.loads((out / "manifest.json").read_text())["stats"]["valid_pixels"]
    assert a == b


def test_decode_writes_maps(demo_scan: Path, tmp_path: Path) -> None:
    out = tmp_path / "dec"
    result = _run("decode", str(demo_scan / "cam0" / "captures"), "--projector-size", "1280x800", "--out", str(out))
    assert result.exit_code == 0, result.output
    with np.load(out / "cam0" / "decoded.npz") as maps:
        assert maps["u_proj"].shape == maps["valid"].shape
    assert (out / "decoded_u.png").exists()


def test_missing_capture_folder(tmp_path: Path, demo_scan: Path) -> None:
    result = _run(
        "reconstruct",
        str(tmp_path / "nope"),
        "--calibration",
        str(demo_scan / "rig.json"),
        "--out",
        str(tmp_path / "o"),
    )
    _assert_one_line_error(result, "nope")
    assert not (tmp_path / "o").exists()


def test_wrong_number_of_frames(tmp_path: Path, demo_scan: Path) -> None:
    caps = tmp_path / "caps"
    caps.mkdir()
    for p in sorted((demo_scan / "cam0" / "captures").glob("*.png"))[:5]:
        (caps / p.name).write_bytes(p.read_bytes())
    result = _run("reconstruct", str(caps), "--calibration", str(demo_scan / "rig.json"), "--out", str(tmp_path / "o"))
    _assert_one_line_error(result, "expected", "5")


def test_frames_of_different_sizes(tmp_path: Path, demo_scan: Path) -> None:
    caps = tmp_path / "caps"
    caps.mkdir()
    files = sorted((demo_scan / "cam0" / "captures").glob("*.png"))
    for p in files:
        (caps / p.name).write_bytes(p.read_bytes())
    small = cv2.imread(str(files[3]), cv2.IMREAD_UNCHANGED)[:100, :100]
    cv2.imwrite(str(caps / files[3].name), small)
    result = _run("reconstruct", str(caps), "--calibration", str(demo_scan / "rig.json"), "--out", str(tmp_path / "o"))
    _assert_one_line_error(result, files[3].name)


def test_unreadable_image(tmp_path: Path, demo_scan: Path) -> None:
    caps = tmp_path / "caps"
    caps.mkdir()
    files = sorted((demo_scan / "cam0" / "captures").glob("*.png"))
    for p in files:
        (caps / p.name).write_bytes(p.read_bytes())
    (caps / files[0].name).write_bytes(b"this is not a png")
    result = _run("reconstruct", str(caps), "--calibration", str(demo_scan / "rig.json"), "--out", str(tmp_path / "o"))
    _assert_one_line_error(result, files[0].name)


def test_calibration_of_the_wrong_size(tmp_path: Path, demo_scan: Path) -> None:
    rig = json.loads((demo_scan / "rig.json").read_text())
    rig["rig"]["cameras"][0]["model"]["size"] = {"width": 640, "height": 480}
    bad = tmp_path / "bad_rig.json"
    bad.write_text(json.dumps(rig))
    result = _run(
        "reconstruct", str(demo_scan / "cam0" / "captures"), "--calibration", str(bad), "--out", str(tmp_path / "o")
    )
    _assert_one_line_error(result, "640x480")
    assert not (tmp_path / "o").exists()


def test_bad_projector_size_option(demo_scan: Path, tmp_path: Path) -> None:
    result = _run(
        "decode", str(demo_scan / "cam0" / "captures"), "--projector-size", "big", "--out", str(tmp_path / "o")
    )
    assert result.exit_code == 2
    assert "WIDTHxHEIGHT" in result.output


@pytest.mark.parametrize(
    ("codec", "extra"), [("heterodyne", ["--steps", "4", "--frequencies", "3"]), ("gray_phase", [])]
)
def test_scan_with_phase_codecs(tmp_path: Path, codec: str, extra: list[str]) -> None:
    out = tmp_path / codec
    result = _run("scan", "--scene", "plane", "--codec", codec, *extra, "--out", str(out))
    assert result.exit_code == 0, result.output
    stats = json.loads((out / "manifest.json").read_text())["stats"]
    # sub-pixel fringes: far below the ~0.3 mm of Gray-code quantization on this rig
    assert stats["truth_rms_error_mm"] < 0.15
    assert stats["valid_fraction"] > 0.9


def test_missing_capture_folder_without_calibration(tmp_path: Path) -> None:
    """Without --calibration the error is still about the missing folder, not about the calibration."""
    result = _run("reconstruct", str(tmp_path / "nope"), "--out", str(tmp_path / "o"))
    _assert_one_line_error(result, "nope", "does not exist")
    assert not (tmp_path / "o").exists()
