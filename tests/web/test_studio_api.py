"""The studio's HTTP API: every endpoint, its bad inputs and the security rules."""

from __future__ import annotations

import json
import os
from pathlib import Path

import cv2
import numpy as np
import pytest
from studio_testing import TEST_RIG_SCALE, make_client, run_job

from lightscan._core.errors import InputError
from lightscan.cloud.io import read_ply, read_xyz
from lightscan.web import StudioConfig
from lightscan.web.maps import scale_bar_height
from lightscan.web.security import confined_path

#: Camera of the test rig (1280 x 1024 scaled by TEST_RIG_SCALE).
CAM_W, CAM_H = int(1280 * TEST_RIG_SCALE), int(1024 * TEST_RIG_SCALE)
#: The sphere scene: r = 40 mm; its back plane is 60 mm behind the sphere's centre.
SPHERE_RADIUS_MM = 40.0
#: A Gray-coded point at this rig's scale is off by up to ~1 projector stripe along the ray (~1-2 mm at
#: 500 mm with 320 projector columns); a least-squares fit over hundreds of points averages that down,
#: a few tenths of a mm of bias remain from the stripe quantization.
SPHERE_RADIUS_TOL_MM = 1.0
#: Per-point RMS about a fitted plane or sphere: the quantization noise above (one stripe ~ 1.5 mm, RMS ~ 1/sqrt(12)
#: of it) plus the camera noise; 2.5 mm is well above what the scan gives and far below the scene's 60 mm relief.
FIT_RMS_MAX_MM = 2.5


def _png(data: bytes) -> np.ndarray:
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    assert image is not None, "not a PNG"
    return image


# ------------------------------------------------------------------------------------------------- config
def test_config_refuses_an_open_address_without_token(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="token"):
        StudioConfig(scans_dir=tmp_path, host="0.0.0.0")
    with pytest.raises(InputError, match="8 characters"):
        StudioConfig(scans_dir=tmp_path, host="0.0.0.0", token="short")
    with pytest.raises(InputError, match="port"):
        StudioConfig(scans_dir=tmp_path, port=0)
    with pytest.raises(InputError, match="max_upload_bytes"):
        StudioConfig(scans_dir=tmp_path, max_request_bytes=10, max_upload_bytes=20)
    config = StudioConfig(scans_dir=tmp_path, host="::1", rig_scale=0.25)
    again = StudioConfig.from_dict(json.loads(json.dumps(config.to_dict())))
    assert again == config
    assert "token" not in StudioConfig(scans_dir=tmp_path, host="0.0.0.0", token="secret-token").to_dict()
    with pytest.raises(InputError, match="version"):
        StudioConfig.from_dict({**config.to_dict(), "version": 99})


def test_confined_path_rejects_traversal(tmp_path: Path) -> None:
    (tmp_path / "a").mkdir()
    assert confined_path(tmp_path, "a/b.txt", "path") == (tmp_path / "a" / "b.txt").resolve()
    for bad in ("../x", "a/../../x", "/etc/passwd", "a/\x00"):
        with pytest.raises(InputError, match="path"):
            confined_path(tmp_path, bad, "path")
    os.symlink("/etc", tmp_path / "out")
    with pytest.raises(InputError, match="leaves it"):
        confined_path(tmp_path, "out/passwd", "path")


# ------------------------------------------------------------------------------------------------- status
def test_status_names_rig_calibration_and_codecs(scanned) -> None:
    client, _ = scanned
    s = client.get("/api/status").json()
    assert s["rig"]["kind"] == "virtual"
    assert s["rig"]["camera"] == {"width": CAM_W, "height": CAM_H}
    assert "true model" in s["calibration"]["in_use"]
    assert "gray" in s["codecs"] and "heterodyne" in s["codecs"]
    assert s["job"]["status"] == "done"


def test_index_page_and_vendored_three_js(scanned) -> None:
    client, _ = scanned
    page = client.get("/")
    assert page.status_code == 200 and "lightscan studio" in page.text
    assert "__TOKEN" not in page.text
    three = client.get("/static/three/three.module.min.js")
    assert three.status_code == 200 and b"Copyright 2010-2024 Three.js Authors" in three.content
    assert client.get("/static/three/OrbitControls.js").status_code == 200
    assert "MIT License" in client.get("/static/three/LICENSE").text
    assert "https://" not in page.text  # nothing is fetched from the internet


def test_live_camera_frame(scanned) -> None:
    client, _ = scanned
    white = _png(client.get("/api/camera.png", params={"scene": "sphere", "pattern": "white"}).content)
    black = _png(client.get("/api/camera.png", params={"scene": "sphere", "pattern": "black"}).content)
    assert white.shape == (CAM_H, CAM_W)
    assert white.mean() > black.mean() + 20  # the projector lights the scene
    bad = client.get("/api/camera.png", params={"pattern": "purple"})
    assert bad.status_code == 422 and "pattern" in bad.json()["detail"] and "purple" in bad.json()["detail"]


# ------------------------------------------------------------------------------------------------- scans and jobs
def test_scan_job_lists_and_describes_the_scan(scanned) -> None:
    client, _ = scanned
    state = client.get("/api/job").json()
    assert state["kind"] == "scan" and state["name"] == "sphere1"
    assert state["result"]["points"] > 0.5 * CAM_W * CAM_H
    assert [s["name"] for s in client.get("/api/scans").json()["scans"]] == ["sphere1"]
    info = client.get("/api/scans/sphere1").json()
    assert info["image"] == {"width": CAM_W, "height": CAM_H}
    assert info["codec"]["name"] == "gray"
    assert 50.0 < info["contrast_range"]["max"] <= 255.0
    assert info["map_kinds"] == ["projector_u", "contrast", "depth"]


def test_events_stream_pushes_the_state(scanned) -> None:
    client, _ = scanned
    response = client.get("/api/events", params={"max_events": 1})
    assert response.headers["content-type"].startswith("text/event-stream")
    line = response.text.strip()
    assert line.startswith("data: ")
    assert json.loads(line[6:]) == client.get("/api/job").json()


def test_events_push_progress_until_done(tmp_path: Path) -> None:
    with make_client(tmp_path) as client:
        assert client.post("/api/scans", json={"name": "p", "scene": "plane"}).status_code == 202
        states = []
        with client.stream("GET", "/api/events", params={"max_events": 500}) as response:
            for line in response.iter_lines():
                if line.startswith("data: "):
                    states.append(json.loads(line[6:]))
                    if states[-1]["status"] == "done":
                        break
        client.app.state.studio.board.join(60.0)
    assert states[-1]["status"] == "done" and states[-1]["name"] == "p"
    stages = [s["stage"] for s in states if s["status"] == "running"]
    # progress was pushed while the scan ran: several of its stages, not only the end (a short stage such
    # as the capture may fall between two pushes on a busy machine)
    assert len(set(stages)) >= 2, stages
    versions = [s["version"] for s in states]
    assert versions == sorted(versions)


def test_a_second_job_is_refused_while_one_runs(tmp_path: Path) -> None:
    with make_client(tmp_path) as client:
        first = client.post("/api/scans", json={"name": "a", "scene": "plane"})
        assert first.status_code == 202
        second = client.post("/api/scans", json={"name": "b", "scene": "plane"})
        client.app.state.studio.board.join(60.0)
        assert second.status_code == 409
        assert "still running" in second.json()["detail"]
        again = client.post("/api/scans", json={"name": "a", "scene": "plane"})
        assert again.status_code == 409 and "exists" in again.json()["detail"]


def test_scan_requests_with_bad_fields_are_refused(scanned) -> None:
    client, _ = scanned
    cases = [
        ({"scene": "moon"}, 422, "scene"),
        ({"codec": "morse"}, 422, "codec"),
        ({"seed": -1}, 422, "seed"),
        ({"colour": True}, 422, "colour"),
        ({"name": "../evil"}, 400, "name"),
        ({"name": ".hidden"}, 400, "name"),
        ({"scene": "mesh"}, 400, "mesh"),
        ({"scene": "mesh", "mesh": "none.stl"}, 404, "mesh"),
        ({"scene": "plane", "mesh": "x.stl"}, 400, "mesh"),
    ]
    for body, status, word in cases:
        r = client.post("/api/scans", json=body)
        assert r.status_code == status, (body, r.text)
        assert word in r.json()["detail"], (body, r.text)
    r = client.post("/api/scans", content=b"{not json", headers={"content-type": "application/json"})
    assert r.status_code == 422 and "expected" in r.json()["detail"]


def test_unknown_scan_path_and_method(scanned) -> None:
    client, _ = scanned
    r = client.get("/api/scans/nothere")
    assert r.status_code == 404 and "nothere" in r.json()["detail"]
    assert client.get("/api/nope").status_code == 404
    r = client.delete("/api/scans")
    assert r.status_code == 405 and "DELETE" in r.json()["detail"]
    r = client.get("/api/scans/_calibrations")
    assert r.status_code == 400 and "name" in r.json()["detail"]


# ------------------------------------------------------------------------------------------------- maps and masks
def test_maps_are_colour_mapped_pngs_with_scale_bars(scanned) -> None:
    client, _ = scanned
    for kind in ("depth", "projector_u", "contrast"):
        r = client.get(f"/api/scans/sphere1/maps/{kind}.png")
        assert r.status_code == 200 and r.headers["content-type"] == "image/png"
        image = _png(r.content)
        assert image.shape == (CAM_H + scale_bar_height(CAM_W), CAM_W, 3)
        lo, hi = float(r.headers["x-map-min"]), float(r.headers["x-map-max"])
        assert lo < hi
        ramp = image[CAM_H + 8, 10:-10].astype(int)
        assert np.abs(np.diff(ramp, axis=0)).sum() > 100  # the scale bar's ramp changes colour
    depth_lo = float(client.get("/api/scans/sphere1/maps/depth.png").headers["x-map-min"])
    assert 400.0 < depth_lo < 600.0  # the scene sits ~500 mm from the camera
    r = client.get("/api/scans/sphere1/maps/projector_v.png")
    assert r.status_code == 400 and "axis v" in r.json()["detail"]
    r = client.get("/api/scans/sphere1/maps/height.png")
    assert r.status_code == 400 and "height" in r.json()["detail"]


def test_threshold_remasks_and_counts(scanned) -> None:
    client, _ = scanned
    counts = [
        client.get("/api/scans/sphere1/mask", params={"threshold": t}).json()["count"] for t in (0, 60, 120, 150, 1000)
    ]
    assert counts == sorted(counts, reverse=True)
    assert counts[0] > counts[2] > counts[3] > 0  # the slider's range changes the mask
    assert counts[-1] == 0
    assert counts[0] == client.get("/api/job").json()["result"]["points"]
    mask = _png(client.get("/api/scans/sphere1/mask.png", params={"threshold": 120}).content)
    kept = np.all(mask == 255, axis=-1)
    assert int(kept.sum()) == counts[2]
    for bad in ("-1", "nan", "inf", "abc"):
        r = client.get("/api/scans/sphere1/mask", params={"threshold": bad})
        assert r.status_code in (400, 422) and "threshold" in r.json()["detail"], bad


def test_points_are_float32_triples_of_the_mask(scanned) -> None:
    client, scans = scanned
    r = client.get("/api/scans/sphere1/points", params={"threshold": 120})
    n = int(r.headers["x-point-count"])
    assert n == client.get("/api/scans/sphere1/mask", params={"threshold": 120}).json()["count"]
    pts = np.frombuffer(r.content, "<f4").reshape(-1, 3)
    assert len(pts) == n
    with (
        np.load(scans / "sphere1" / "cam0" / "pointmap.npz") as pm,
        np.load(scans / "sphere1" / "cam0" / "decoded.npz") as dec,
    ):
        expected = pm["points_mm"][pm["valid"] & dec["valid"] & (dec["contrast"] >= 120)]
    np.testing.assert_allclose(pts, expected.astype(np.float32))
    r = client.get("/api/scans/sphere1/points", params={"threshold": 120, "max_points": 1000})
    assert int(r.headers["x-point-count"]) <= 1000 < int(r.headers["x-point-total"])
    assert client.get("/api/scans/sphere1/points", params={"max_points": 0}).status_code == 422


# ------------------------------------------------------------------------------------------------- measurements
def test_plane_and_sphere_fits_on_picked_regions(scanned) -> None:
    client, _ = scanned
    corner = {"u_min": 2, "v_min": 2, "u_max": 40, "v_max": 40}
    plane = client.post("/api/scans/sphere1/measure", json={"kind": "plane", "region": corner}).json()
    assert plane["n_points"] > 500
    assert plane["rms_mm"] < FIT_RMS_MAX_MM
    assert abs(plane["parameters"]["normal_z"]) > 0.99  # the back plane faces the camera
    c = {"u_min": CAM_W // 2 - 25, "v_min": CAM_H // 2 - 25, "u_max": CAM_W // 2 + 25, "v_max": CAM_H // 2 + 25}
    sphere = client.post("/api/scans/sphere1/measure", json={"kind": "sphere", "region": c, "threshold": 10}).json()
    assert abs(sphere["radius_mm"] - SPHERE_RADIUS_MM) < SPHERE_RADIUS_TOL_MM
    assert sphere["rms_mm"] < FIT_RMS_MAX_MM
    assert len(client.get("/api/scans/sphere1").json()["measurements"]) >= 2


def test_step_height_between_the_back_plane_and_the_sphere_cap(scanned) -> None:
    client, _ = scanned
    base = {"u_min": 2, "v_min": 2, "u_max": 40, "v_max": 40}
    cap = {"u_min": CAM_W // 2 - 4, "v_min": CAM_H // 2 - 4, "u_max": CAM_W // 2 + 4, "v_max": CAM_H // 2 + 4}
    r = client.post("/api/scans/sphere1/measure", json={"kind": "step_height", "region": base, "top_region": cap})
    step = r.json()
    # the cap (near the sphere's front, z = d - 40) stands ~100 mm in front of the back plane (z = d + 60)
    assert 90.0 < step["value_mm"] < 101.0, step
    r = client.post("/api/scans/sphere1/measure", json={"kind": "step_height", "region": base})
    assert r.status_code == 400 and "top_region" in r.json()["detail"]


def test_bad_measure_requests(scanned) -> None:
    client, _ = scanned
    good = {"u_min": 2, "v_min": 2, "u_max": 40, "v_max": 40}
    cases = [
        ({"kind": "torus", "region": good}, 422, "kind"),
        ({"kind": "plane"}, 422, "region"),
        ({"kind": "plane", "region": {**good, "u_min": 50}}, 400, "u_min"),
        ({"kind": "plane", "region": {"u_min": 5000, "v_min": 0, "u_max": 5001, "v_max": 1}}, 400, "at least 3"),
        ({"kind": "plane", "region": good, "threshold": 1e9}, 400, "at least 3"),
        ({"kind": "plane", "region": good, "method": "magic"}, 422, "method"),
    ]
    for body, status, word in cases:
        r = client.post("/api/scans/sphere1/measure", json=body)
        assert r.status_code == status, (body, r.text)
        assert word in r.json()["detail"], (body, r.text)


# ------------------------------------------------------------------------------------------------- exports and files
def test_exports_ply_xyz_and_report(scanned, tmp_path: Path) -> None:
    client, _ = scanned
    count = client.get("/api/scans/sphere1/mask", params={"threshold": 100}).json()["count"]
    r = client.get("/api/scans/sphere1/export/ply", params={"threshold": 100})
    assert "attachment" in r.headers["content-disposition"]
    (tmp_path / "c.ply").write_bytes(r.content)
    assert read_ply(tmp_path / "c.ply").points_mm.shape == (count, 3)
    (tmp_path / "c.xyz").write_bytes(client.get("/api/scans/sphere1/export/xyz", params={"threshold": 100}).content)
    assert read_xyz(tmp_path / "c.xyz").shape == (count, 3)
    report = client.get("/api/scans/sphere1/export/report", params={"threshold": 100}).text
    assert report.startswith("# Scan sphere1") and f"{count:,}" in report
    r = client.get("/api/scans/sphere1/export/dxf")
    assert r.status_code == 422 and "dxf" in r.json()["detail"]


def test_mesh_job_and_obj_stl_exports(tmp_path: Path) -> None:
    from lightscan.cloud.io import read_mesh

    with make_client(tmp_path) as client:
        run_job(client, "/api/scans", {"name": "flat", "scene": "plane"})
        r = client.get("/api/scans/flat/export/obj")
        assert r.status_code == 404 and "mesh" in r.json()["detail"]
        state = run_job(client, "/api/scans/flat/mesh", {"voxel_mm": 8.0})
        assert state["kind"] == "mesh" and state["result"]["triangles"] > 100
        for fmt, suffix in (("obj", "obj"), ("stl", "stl"), ("mesh_ply", "ply")):
            r = client.get(f"/api/scans/flat/export/{fmt}")
            assert r.status_code == 200 and f"flat-mesh.{suffix}" in r.headers["content-disposition"]
            (tmp_path / f"m.{suffix}").write_bytes(r.content)
            assert read_mesh(tmp_path / f"m.{suffix}").n_triangles == state["result"]["triangles"]
        r = client.post("/api/scans/flat/mesh", json={"voxel_mm": -1})
        assert r.status_code == 422 and "voxel_mm" in r.json()["detail"]
        r = client.post("/api/scans/flat/mesh", json={"threshold": 1e6})
        assert r.status_code == 400 and "at least 10 points" in r.json()["detail"]


def test_files_stay_inside_the_scan_folder(scanned) -> None:
    client, scans = scanned
    r = client.get("/api/scans/sphere1/files/manifest.json")
    assert r.status_code == 200 and r.json()["codec"]["name"] == "gray"
    assert client.get("/api/scans/sphere1/files/cam0/captures/frame_000.png").status_code in (200, 404)
    (scans / "secret.txt").write_text("not for you")
    for bad in ("%2e%2e/secret.txt", "..%2Fsecret.txt", "cam0/%2e%2e/%2e%2e/secret.txt", "%2Fetc%2Fpasswd"):
        r = client.get(f"/api/scans/sphere1/files/{bad}")
        assert r.status_code in (400, 404), bad
        assert "not for you" not in r.text
        assert "detail" in r.json()
    r = client.get("/api/scans/sphere1/files/%2e%2e/secret.txt")
    assert r.status_code == 400 and "leaves it" in r.json()["detail"]
    r = client.get("/api/scans/sphere1/files/nothing.bin")
    assert r.status_code == 404 and "nothing.bin" in r.json()["detail"]


# ------------------------------------------------------------------------------------------------- uploads and limits
def test_uploads_are_checked_and_limited(tmp_path: Path) -> None:
    with make_client(tmp_path, max_request_bytes=4096, max_upload_bytes=2048) as client:
        ok = client.post("/api/uploads", files={"file": ("part one.stl", b"solid x\nendsolid x\n")})
        assert ok.status_code == 201 and ok.json()["name"] == "part_one.stl"
        assert (tmp_path / "_uploads" / "part_one.stl").read_bytes().startswith(b"solid")
        r = client.post("/api/uploads", files={"file": ("notes.txt", b"hello")})
        assert r.status_code == 400 and ".stl" in r.json()["detail"]
        r = client.post("/api/uploads", files={"file": ("../../escape.ply", b"ply")})
        assert r.status_code == 201 and r.json()["name"] == "escape.ply"
        assert (tmp_path / "_uploads" / "escape.ply").is_file()
        r = client.post("/api/uploads", files={"file": ("big.stl", b"x" * 3000)})
        assert r.status_code == 413 and "2048" in r.json()["detail"]
        r = client.post("/api/uploads", files={"file": ("huge.stl", b"x" * 10_000)})
        assert r.status_code == 413 and "4096" in r.json()["detail"]
        r = client.post("/api/uploads")
        assert r.status_code == 422 and "file" in r.json()["detail"]

        def chunks():
            for _ in range(10):
                yield b"y" * 1000

        r = client.post("/api/scans", content=chunks(), headers={"content-type": "application/json"})
        assert r.status_code == 413 and "streamed" in r.json()["detail"]


def test_scan_of_an_uploaded_mesh_and_a_failed_job(tmp_path: Path) -> None:
    import open3d as o3d

    box = o3d.geometry.TriangleMesh.create_box(60.0, 60.0, 20.0)
    box.compute_triangle_normals()
    o3d.io.write_triangle_mesh(str(tmp_path / "box.stl"), box)
    with make_client(tmp_path / "scans") as client:
        up = client.post("/api/uploads", files={"file": ("box.stl", (tmp_path / "box.stl").read_bytes())})
        assert up.status_code == 201
        state = run_job(client, "/api/scans", {"name": "box1", "scene": "mesh", "mesh": "box.stl"})
        assert state["result"]["points"] > 1000
        # a mesh file that holds no triangles: the job fails and says why
        client.post("/api/uploads", files={"file": ("broken.stl", b"solid nothing\nendsolid nothing\n")})
        assert client.post("/api/scans", json={"name": "bad", "scene": "mesh", "mesh": "broken.stl"}).status_code == 202
        client.app.state.studio.board.join(60.0)
        failed = client.get("/api/job").json()
        assert failed["status"] == "failed" and "broken.stl" in failed["message"]
        assert client.get("/api/status").json()["job"]["status"] == "failed"  # not running: the next job may start


# ------------------------------------------------------------------------------------------------- token
def test_token_is_required_off_loopback(tmp_path: Path) -> None:
    token = "s3cret-token-123"
    with make_client(tmp_path, host="0.0.0.0", token=token) as client:
        for path in ("/", "/api/status", "/static/app.js", "/api/events?max_events=1"):
            r = client.get(path)
            assert r.status_code == 401, path
            assert "token" in r.json()["detail"]
        assert client.get("/api/status", headers={"X-Lightscan-Token": "wrong-token-000"}).status_code == 401
        assert client.get("/api/status", headers={"X-Lightscan-Token": token}).status_code == 200
        assert client.get("/api/scans", params={"token": token}).status_code == 200
        page = client.get("/", params={"token": token}).text
        assert f"three.module.min.js?token={token}" in page  # the page's own assets carry it


def test_other_sites_and_rebound_names_are_refused(scanned) -> None:
    client, _ = scanned
    r = client.get("/api/status", headers={"Host": "evil.example:8765"})
    assert r.status_code == 400 and "evil.example" in r.json()["detail"]
    assert client.get("/api/status", headers={"Host": "localhost:8765"}).status_code == 200
    r = client.post("/api/scans", json={"scene": "moon"}, headers={"Origin": "http://evil.example"})
    assert r.status_code == 403 and "evil.example" in r.json()["detail"]
    r = client.post("/api/uploads", files={"file": ("a.stl", b"x")}, headers={"Origin": "null"})
    assert r.status_code == 403
    same_origin = client.post("/api/scans", json={"scene": "moon"}, headers={"Origin": "http://127.0.0.1:8765"})
    assert same_origin.status_code == 422  # reaches the app (and fails there for the scene)


# ------------------------------------------------------------------------------------------------- calibration
def test_calibration_run_with_its_report(tmp_path: Path) -> None:
    with make_client(tmp_path) as client:
        state = run_job(client, "/api/calibrations", {"name": "cal1", "n_views": 5})
        figures = state["result"]["figures"]
        assert figures["reprojection_rms_px"] < 1.0  # sub-pixel on the virtual rig
        assert abs(figures["baseline_rel_error"]) < 0.05
        cals = client.get("/api/calibrations").json()["calibrations"]
        assert [c["name"] for c in cals] == ["cal1"]
        report = client.get("/api/calibrations/cal1/report").text
        assert "reprojection" in report.lower() or "rms" in report.lower()
        assert client.get("/api/status").json()["calibration"]["last_run"]["name"] == "cal1"
        r = client.get("/api/calibrations/nothere/report")
        assert r.status_code == 404 and "nothere" in r.json()["detail"]
        r = client.post("/api/calibrations", json={"n_views": 2})
        assert r.status_code == 422 and "n_views" in r.json()["detail"]
        r = client.post("/api/calibrations", json={"name": "cal1"})
        assert r.status_code == 409 and "exists" in r.json()["detail"]
