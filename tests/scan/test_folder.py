"""The scan folder: create/open rules, round trips of captures, maps and manifest."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from lightscan import __version__
from lightscan._core.errors import FileFormatError, InputError, MissingFileError, OutputExistsError
from lightscan._core.types import ImageSize
from lightscan.cloud.io import read_ply, write_ply
from lightscan.scan.folder import (
    FORMAT_NAME,
    FORMAT_VERSION,
    MANIFEST_NAME,
    ScanFolder,
    ScanManifest,
    camera_entry,
)

H, W = 24, 32


def _manifest(**changes: object) -> ScanManifest:
    base = ScanManifest(
        codec={"name": "gray", "axes": "u", "inverse": True, "projector_size": {"width": 64, "height": 48}},
        rig_source="virtual",
        cameras=[camera_entry(0, n_frames=4, size=ImageSize(W, H), dtype="uint8")],
        outputs={"cloud_ply": "cloud.ply", "decoded": "cam0/decoded.npz"},
        stats={"valid_pixels": np.int64(700), "valid_fraction": np.float64(0.91), "rms_mm": None},
        notes="unit test",
    )
    return replace(base, **changes)


def _stack(n: int = 4, dtype: type = np.uint8) -> np.ndarray:
    return np.random.default_rng(2).integers(0, np.iinfo(dtype).max, size=(n, H, W), endpoint=True).astype(dtype)


def _no_temp_files(root: Path) -> bool:
    return not any(".tmp-" in p.name for p in root.rglob("*"))


# --------------------------------------------------------------------------- manifest


def test_manifest_round_trip_and_json_normalisation() -> None:
    m = _manifest()
    assert m.stats == {"valid_pixels": 700, "valid_fraction": 0.91, "rms_mm": None}
    assert type(m.stats["valid_pixels"]) is int
    assert m.lightscan_version == __version__
    d = m.to_dict()
    assert d["format"] == FORMAT_NAME == "lightscan-scan" and d["version"] == FORMAT_VERSION == 1
    assert list(d)[:2] == ["format", "version"]
    assert ScanManifest.from_dict(json.loads(json.dumps(d))) == m
    assert m.cameras[0] == {
        "captures": "cam0/captures",
        "n_frames": 4,
        "size": {"width": W, "height": H},
        "channels": 1,
        "dtype": "uint8",
    }


def test_manifest_created_is_utc_iso8601() -> None:
    m = _manifest()
    assert m.created.endswith("+00:00")
    ScanManifest(codec={}, rig_source="virtual", created="2025-01-31T12:00:00Z")
    with pytest.raises(InputError, match="UTC"):
        ScanManifest(codec={}, rig_source="virtual", created="2025-01-31T12:00:00+02:00")
    with pytest.raises(InputError, match="created"):
        ScanManifest(codec={}, rig_source="virtual", created="yesterday")


def test_manifest_validation() -> None:
    with pytest.raises(InputError, match="rig_source"):
        _manifest(rig_source="")
    with pytest.raises(InputError, match="NaN"):
        _manifest(stats={"rms_mm": float("nan")})
    with pytest.raises(InputError, match="codec"):
        _manifest(codec={"f": object()})
    with pytest.raises(InputError, match=r"outputs\['cloud'\].*absolute"):
        _manifest(outputs={"cloud": "/tmp/cloud.ply"})
    with pytest.raises(InputError, match="inside the scan folder"):
        _manifest(outputs={"cloud": "../cloud.ply"})
    with pytest.raises(InputError, match=r"cameras\[0\].*n_frames"):
        _manifest(cameras=[{"captures": "cam0/captures", "size": {"width": 1, "height": 1}}])
    with pytest.raises(InputError, match="captures"):
        _manifest(cameras=[{"captures": "", "n_frames": 1, "size": {"width": 1, "height": 1}}])
    outside = _manifest(cameras=[{"captures": "/data/run1", "n_frames": 1, "size": {"width": 1, "height": 1}}])
    assert outside.cameras[0]["captures"] == "/data/run1"  # decode-only runs point at captures outside
    with pytest.raises(InputError, match="ImageSize"):
        _manifest(cameras=[{"captures": "cam0/captures", "n_frames": 1, "size": {"width": 0, "height": 1}}])


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"format": "something-else"}, "format"),
        ({"version": 2}, "version 1, got 2 .written by a newer lightscan"),
        ({"version": "1"}, "version"),
        ({"rig_source": 5}, "rig_source"),
    ],
)
def test_manifest_from_dict_checks_format_and_version(change: dict, match: str) -> None:
    d = {**_manifest().to_dict(), **change}
    with pytest.raises(FileFormatError, match=match):
        ScanManifest.from_dict(d)


def test_manifest_from_dict_missing_key() -> None:
    d = _manifest().to_dict()
    del d["codec"]
    with pytest.raises(FileFormatError, match="codec"):
        ScanManifest.from_dict(d)


# --------------------------------------------------------------------------- create / open


def test_create_new_and_refuse_non_empty(tmp_path: Path) -> None:
    scan = ScanFolder.create(tmp_path / "a" / "scan")
    assert scan.path.is_dir() and not scan.overwrite
    (scan.path / "unrelated.txt").write_text("mine")
    with pytest.raises(OutputExistsError, match="not empty"):
        ScanFolder.create(scan.path)
    again = ScanFolder.create(scan.path, overwrite=True)
    assert again.overwrite and (scan.path / "unrelated.txt").read_text() == "mine"
    with pytest.raises(OutputExistsError):
        ScanFolder.create(scan.path / "unrelated.txt", overwrite=True)


def test_open_errors(tmp_path: Path) -> None:
    with pytest.raises(MissingFileError, match="does not exist"):
        ScanFolder.open(tmp_path / "nope")
    (tmp_path / "file").write_text("x")
    with pytest.raises(FileFormatError, match="not a scan folder"):
        ScanFolder.open(tmp_path / "file")
    scan = ScanFolder.create(tmp_path / "scan")
    with pytest.raises(FileFormatError, match=MANIFEST_NAME):
        ScanFolder.open(scan.path)
    with pytest.raises(MissingFileError):
        scan.read_manifest()
    (scan.path / MANIFEST_NAME).write_text("{not json")
    with pytest.raises(FileFormatError, match="not valid JSON"):
        ScanFolder.open(scan.path)
    (scan.path / MANIFEST_NAME).write_text(json.dumps({**_manifest().to_dict(), "version": 99}))
    with pytest.raises(FileFormatError, match="version"):
        ScanFolder.open(scan.path)


def test_manifest_write_read_and_replace(tmp_path: Path) -> None:
    scan = ScanFolder.create(tmp_path / "scan")
    m = _manifest()
    path = scan.write_manifest(m)
    assert path == scan.path / MANIFEST_NAME
    assert ScanFolder.open(scan.path).read_manifest() == m
    m2 = replace(m, stats={**m.stats, "extra": [1, 2]})
    scan.write_manifest(m2)  # the index is always replaced, even without overwrite
    assert scan.read_manifest() == m2
    assert json.loads(path.read_text())["stats"]["extra"] == [1, 2]
    assert _no_temp_files(scan.path)


# --------------------------------------------------------------------------- contents


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_captures_round_trip(tmp_path: Path, dtype: type) -> None:
    scan = ScanFolder.create(tmp_path / "scan")
    stack = _stack(dtype=dtype)
    paths = scan.write_captures(0, stack)
    assert paths[0] == scan.path / "cam0" / "captures" / "frame_000.png"
    scan.write_captures(1, stack[:2])
    back = scan.read_captures(0, expected_count=4)
    assert back.dtype == dtype
    np.testing.assert_array_equal(back, stack)
    np.testing.assert_array_equal(scan.read_captures(1), stack[:2])
    assert scan.camera_indices() == [0, 1]
    with pytest.raises(OutputExistsError):
        scan.write_captures(0, stack)
    with pytest.raises(MissingFileError):
        scan.read_captures(2)
    with pytest.raises(InputError, match="camera_index"):
        scan.write_captures(-1, stack)


def test_maps_round_trip_exact(tmp_path: Path) -> None:
    scan = ScanFolder.create(tmp_path / "scan")
    rng = np.random.default_rng(4)
    u = rng.uniform(0, 64, (H, W))
    valid = u > 10
    u[~valid] = np.nan
    maps = {
        "u_proj": u,
        "valid": valid,
        "contrast": rng.uniform(0, 200, (H, W)).astype(np.float32),
        "name": np.arange(3),  # an array may be called "name"
    }
    path = scan.write_maps("cam0/decoded", **maps)
    assert path == scan.path / "cam0" / "decoded.npz"
    back = scan.read_maps("cam0/decoded")
    assert set(back) == set(maps)
    for key, value in maps.items():
        assert back[key].dtype == value.dtype
        np.testing.assert_array_equal(back[key], value)
    assert scan.read_maps("cam0/decoded.npz").keys() == back.keys()
    with pytest.raises(OutputExistsError):
        scan.write_maps("cam0/decoded", valid=valid)
    ScanFolder.create(scan.path, overwrite=True).write_maps("cam0/decoded", valid=~valid)
    np.testing.assert_array_equal(scan.read_maps("cam0/decoded")["valid"], ~valid)
    assert _no_temp_files(scan.path)


def test_maps_errors(tmp_path: Path) -> None:
    scan = ScanFolder.create(tmp_path / "scan")
    with pytest.raises(InputError, match="at least one"):
        scan.write_maps("cam0/decoded")
    with pytest.raises(InputError, match="name"):
        scan.write_maps("../outside", a=np.zeros(2))
    with pytest.raises(InputError, match="name"):
        scan.write_maps("/abs/path", a=np.zeros(2))
    with pytest.raises(InputError, match="object"):
        scan.write_maps("m", a=np.array([{}, 1], dtype=object))
    with pytest.raises(InputError, match="reserved"):
        scan.write_maps("m", file=np.zeros(2))
    with pytest.raises(MissingFileError, match="does not exist"):
        scan.read_maps("cam0/pointmap")
    (scan.path / "broken.npz").write_bytes(b"not a zip")
    with pytest.raises(FileFormatError, match=r"broken\.npz"):
        scan.read_maps("broken")
    assert not (tmp_path / "outside.npz").exists()


def test_path_of(tmp_path: Path) -> None:
    scan = ScanFolder.create(tmp_path / "scan")
    assert scan.path_of("cloud.ply") == scan.path / "cloud.ply"
    assert scan.path_of("cam0/captures") == scan.path / "cam0" / "captures"
    for bad in ("../x", "/etc/passwd", "", ".", "a\\b", "C:/x"):
        with pytest.raises(InputError):
            scan.path_of(bad)


def test_full_layout_written_and_reopened(tmp_path: Path) -> None:
    """The pieces the scan workflow uses, in its order, give the documented layout."""
    scan = ScanFolder.create(tmp_path / "scan")
    stack = _stack()
    scan.write_captures(0, stack)
    valid = np.ones((H, W), bool)
    points = np.dstack([*np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float)), np.full((H, W), 500.0)])
    scan.write_maps("cam0/decoded", u_proj=np.zeros((H, W)), valid=valid)
    scan.write_maps("cam0/pointmap", points_mm=points, valid=valid)
    write_ply(scan.path_of("cloud.ply"), points[valid], frame="cam0")
    manifest = _manifest(
        cameras=[camera_entry(0, n_frames=len(stack), size=ImageSize(W, H))],
        outputs={"captures": "cam0/captures", "decoded": "cam0/decoded.npz", "cloud_ply": "cloud.ply"},
    )
    scan.write_manifest(manifest)

    reopened = ScanFolder.open(scan.path)
    m = reopened.read_manifest()
    assert m == manifest
    for rel in m.outputs.values():
        assert reopened.path_of(rel).exists()
    np.testing.assert_array_equal(reopened.read_captures(0, expected_count=m.cameras[0]["n_frames"]), stack)
    np.testing.assert_array_equal(reopened.read_maps("cam0/pointmap")["points_mm"], points)
    assert read_ply(reopened.path_of("cloud.ply")).count == H * W
    names = sorted(p.relative_to(scan.path).as_posix() for p in scan.path.rglob("*") if p.is_file())
    assert names == [
        *(f"cam0/captures/frame_{i:03d}.png" for i in range(4)),
        "cam0/decoded.npz",
        "cam0/pointmap.npz",
        "cloud.ply",
        "manifest.json",
    ]


# --------------------------------------------------------------------------- colour captures


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_colour_captures_round_trip_exactly_and_the_manifest_records_channels(tmp_path: Path, dtype: type) -> None:
    rgb = np.random.default_rng(4).integers(0, np.iinfo(dtype).max, size=(3, H, W, 3), endpoint=True).astype(dtype)
    folder = ScanFolder.create(tmp_path / "scan")
    files = folder.write_captures(0, rgb)
    back = folder.read_captures(0, expected_count=3)
    assert back.dtype == rgb.dtype
    np.testing.assert_array_equal(back, rgb)
    assert files[0].suffix == ".png"
    entry = camera_entry(0, n_frames=3, size=ImageSize(W, H), channels=3)
    assert entry["channels"] == 3
    m = ScanManifest(codec={"name": "gray"}, rig_source="virtual", cameras=(entry,))
    assert ScanManifest.from_dict(json.loads(json.dumps(m.to_dict()))).cameras[0]["channels"] == 3
    with pytest.raises(InputError, match="channels"):
        camera_entry(0, n_frames=3, size=ImageSize(W, H), channels=2)
