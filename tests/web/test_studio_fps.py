"""Frame rate of the studio's 3-D view with a 2-megapixel cloud in headless Chromium (printed; slow).

The cloud is a 1600 x 1280 point map (2,048,000 points: a sphere in front of a plane, what a
2-megapixel camera sees of the sphere scene) written as a scan folder; the page loads all of it
as one float32 BufferGeometry, and the test drags the mouse over the view for a few seconds,
counting the frames ``requestAnimationFrame`` rendered (the view draws an even sample of the
cloud while it moves and all of it when it stops), then times frames of the whole cloud.
"""

from __future__ import annotations

import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from studio_browser import artifact_dir, browser_page, free_port, live_server, require_browser

from lightscan._core.types import ImageSize
from lightscan.scan.folder import ScanFolder, ScanManifest, camera_entry
from lightscan.web import StudioConfig, create_app

#: A 2-megapixel camera: 1600 x 1280 = 2,048,000 pixels, every one a point.
WIDTH, HEIGHT = 1600, 1280
#: Seconds of rotation the frames are counted over.
ROTATE_S = 3.0
#: Frames of the whole cloud timed (each is waited for with a pixel read-back).
FULL_FRAMES = 2


def _write_cloud_scan(root: Path, name: str) -> int:
    """A scan folder whose point map is a sphere (r 40 mm at 500 mm) before a plane at 560 mm; returns its points."""
    f_px = 1.45 * WIDTH
    v, u = np.mgrid[0:HEIGHT, 0:WIDTH].astype(np.float64)
    ray = np.stack([(u - WIDTH / 2) / f_px, (v - HEIGHT / 2) / f_px, np.ones_like(u)], axis=-1)
    ray /= np.linalg.norm(ray, axis=-1, keepdims=True)
    centre, radius = np.array([0.0, 0.0, 500.0]), 40.0
    b = ray @ centre
    disc = b**2 - (centre @ centre - radius**2)
    t_sphere = np.where(disc > 0, b - np.sqrt(np.maximum(disc, 0)), np.inf)
    t_plane = 560.0 / ray[..., 2]
    t = np.minimum(t_sphere, t_plane)
    points = ray * t[..., None]
    valid = np.ones((HEIGHT, WIDTH), bool)
    # contrast above the page's default threshold everywhere: the page shows every point from the start
    contrast = np.where(np.isfinite(t_sphere), 150.0, 90.0).astype(np.float32)
    folder = ScanFolder.create(root / name)
    (folder.path / "cam0").mkdir()
    # the maps a scan writes, uncompressed here (compressing 2 M points takes longer than the measurement)
    np.savez(folder.path / "cam0" / "decoded.npz", valid=valid, contrast=contrast, u_proj=u.astype(np.float32))
    np.savez(folder.path / "cam0" / "pointmap.npz", points_mm=points, valid=valid)
    folder.write_manifest(
        ScanManifest(
            codec={"name": "gray"},
            rig_source="synthetic",
            cameras=(camera_entry(0, n_frames=0, size=ImageSize(WIDTH, HEIGHT)),),
            outputs={"decoded": "cam0/decoded.npz", "pointmap": "cam0/pointmap.npz"},
            stats={"valid_pixels": int(valid.sum())},
            notes="2-megapixel point map for the 3-D view's frame rate",
        )
    )
    return int(valid.sum())


@pytest.mark.slow
def test_3d_view_frame_rate_with_2_mpoints(tmp_path: Path) -> None:
    chromium = require_browser()
    scans = tmp_path / "scans"
    scans.mkdir()
    n = _write_cloud_scan(scans, "cloud2m")
    assert n >= 2_000_000
    app = create_app(StudioConfig(scans_dir=scans, rig_scale=0.25))
    with warnings.catch_warnings(), live_server(app, free_port()) as base, browser_page(chromium) as page:
        warnings.simplefilter("ignore", ResourceWarning)
        page.goto(base + "/")
        page.wait_for_function(
            f"Number(document.querySelector('#points-info').dataset.points) === {n}", timeout=120_000
        )
        box = page.locator("#view3d canvas").bounding_box()
        assert box is not None
        cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2

        page.mouse.move(cx, cy)
        page.mouse.down()
        step = 0

        def drag(seconds: float) -> list[int]:
            """Move the mouse in circles for ``seconds``; the points drawn per frame, sampled."""
            nonlocal step
            t0, drawn = time.perf_counter(), []
            while time.perf_counter() - t0 < seconds:
                step += 1
                page.mouse.move(cx + 120 * np.sin(step / 10), cy + 40 * np.cos(step / 10))
                page.wait_for_timeout(20)
                drawn.append(page.evaluate("window.studio.view.drawn()"))
            return drawn

        drag(1.5)  # warm up: the level of detail settles
        frames0 = page.evaluate("window.studio.view.frames()")
        t0 = time.perf_counter()
        drawn = drag(ROTATE_S)
        frames1 = page.evaluate("window.studio.view.frames()")
        elapsed = time.perf_counter() - t0
        page.mouse.up()
        assert frames1 > frames0  # the view kept rendering while rotating
        fps_adaptive, drawn_adaptive = (frames1 - frames0) / elapsed, float(np.mean(drawn))
        page.screenshot(path=str(artifact_dir() / "studio_2mpoints.png"))
        ms_full = page.evaluate(f"window.studio.view.timeFullFrames({FULL_FRAMES})")
        fps_full = 1000.0 / ms_full
        renderer = page.evaluate(
            "(() => { const g = document.createElement('canvas').getContext('webgl2');"
            " const e = g.getExtension('WEBGL_debug_renderer_info');"
            " return e ? g.getParameter(e.UNMASKED_RENDERER_WEBGL) : g.getParameter(g.RENDERER); })()"
        )
        print(f"\n3-D view of {n:,} points in headless Chromium ({renderer}), rotating for {ROTATE_S:.0f} s:")
        print(f"  adaptive level of detail: {fps_adaptive:.1f} frames/s, {drawn_adaptive:,.0f} points drawn per frame")
        print(f"  every point every frame: {fps_full:.2f} frames/s ({ms_full:.0f} ms per frame of {n:,} points)")
        assert drawn_adaptive <= n and ms_full > 0
