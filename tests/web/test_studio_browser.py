"""The studio in a real headless Chromium: scan, re-mask, rotate, fit, download.

Skipped without Chromium unless ``LIGHTSCAN_REQUIRE_BROWSER=1``; screenshots go to
``tests/web/artifacts/``.
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import pytest
from studio_browser import artifact_dir, browser_page, free_port, live_server, require_browser

from lightscan.cloud.io import read_ply
from lightscan.web import StudioConfig, create_app

pytest.importorskip("uvicorn")

#: The virtual rig's resolution in this test (320 x 256 camera).
BROWSER_RIG_SCALE = 0.25
#: Longest wait for a scan or a page update (ms); a scan at this scale takes a few seconds.
WAIT_MS = 60_000


def test_scan_remask_rotate_fit_and_download(tmp_path: Path) -> None:
    chromium = require_browser()
    shots = artifact_dir()
    app = create_app(StudioConfig(scans_dir=tmp_path / "scans", rig_scale=BROWSER_RIG_SCALE))
    with warnings.catch_warnings(), live_server(app, free_port()) as base, browser_page(chromium) as page:
        warnings.simplefilter("ignore", ResourceWarning)
        page.goto(base + "/")
        page.wait_for_selector("#rig-status:has-text('virtual rig')")
        page.wait_for_function("document.querySelector('#live').naturalWidth > 0", timeout=WAIT_MS)
        other_tab = page.context.new_page()  # a second tab sees the same job and the same result
        other_tab.goto(base + "/")
        other_tab.wait_for_selector("#rig-status:has-text('virtual rig')")
        page.select_option("#scene", "sphere")
        page.select_option("#codec", "gray")
        page.fill("#scan-name", "browser1")
        page.click("#scan-button")
        page.wait_for_function("document.querySelector('#job-status').dataset.status === 'done'", timeout=WAIT_MS)
        page.wait_for_function("Number(document.querySelector('#points-info').dataset.points) > 0", timeout=WAIT_MS)
        page.wait_for_function("document.querySelector('#map-depth').naturalWidth > 0", timeout=WAIT_MS)
        assert "browser1" in page.inner_text("#scan-list")
        other_tab.wait_for_function("document.querySelector('#job-status').dataset.status === 'done'", timeout=WAIT_MS)
        other_tab.wait_for_function("document.querySelector('#scan-title').textContent.includes('browser1')")
        assert "points" in other_tab.inner_text("#job-status")
        other_tab.close()
        page.screenshot(path=str(shots / "studio_after_scan.png"))

        # the threshold slider re-masks: a higher contrast threshold keeps fewer pixels
        before = int(page.get_attribute("#mask-count", "data-count"))
        page.eval_on_selector("#threshold", "el => { el.value = 140; el.dispatchEvent(new Event('input')); }")
        page.wait_for_function(
            f"Number(document.querySelector('#mask-count').dataset.count) < {before}", timeout=WAIT_MS
        )
        after = int(page.get_attribute("#mask-count", "data-count"))
        assert 0 < after < before
        page.wait_for_function(
            f"Number(document.querySelector('#points-info').dataset.points) === {after}", timeout=WAIT_MS
        )
        page.screenshot(path=str(shots / "studio_threshold_140.png"))

        # rotate the 3-D view with the mouse: the camera moves around the cloud
        cam0 = page.evaluate("window.studio.view.cameraPosition()")
        box = page.locator("#view3d canvas").bounding_box()
        assert box is not None
        cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
        page.mouse.move(cx, cy)
        page.mouse.down()
        for i in range(1, 11):
            page.mouse.move(cx + 15 * i, cy + 5 * i)
        page.mouse.up()
        cam1 = page.evaluate("window.studio.view.cameraPosition()")
        moved = sum((a - b) ** 2 for a, b in zip(cam0, cam1, strict=True)) ** 0.5
        assert moved > 10.0, (cam0, cam1)  # mm: the orbit swings the camera around the target
        page.screenshot(path=str(shots / "studio_rotated.png"))

        # pick the back plane's corner on the depth map and fit a plane
        img = page.locator("#map-depth").bounding_box()
        assert img is not None
        page.mouse.move(img["x"] + 3, img["y"] + 3)
        page.mouse.down()
        page.mouse.move(img["x"] + img["width"] * 0.12, img["y"] + img["height"] * 0.12)
        page.mouse.up()
        u0, u1, v0, v1 = (int(x) for x in re.findall(r"\d+", page.inner_text("#region-text")))
        assert 0 <= u0 < u1 < 60 and 0 <= v0 < v1 < 60  # camera px of the picked corner (320 x 256 image)
        page.eval_on_selector("#threshold", "el => { el.value = 10; el.dispatchEvent(new Event('input')); }")
        page.wait_for_function(f"Number(document.querySelector('#mask-count').dataset.count) > {after}")
        page.click("#fit-plane")
        page.wait_for_function("document.querySelector('#measure-result').dataset.kind === 'plane'", timeout=WAIT_MS)
        result = page.inner_text("#measure-result")
        assert "plane fit" in result and "RMS" in result
        page.screenshot(path=str(shots / "studio_plane_fit.png"))

        # download the PLY of the current mask and read it back
        count = int(page.get_attribute("#mask-count", "data-count"))
        with page.expect_download() as info:
            page.click("#export-ply")
        target = tmp_path / "download.ply"
        info.value.save_as(target)
        cloud = read_ply(target)
        assert cloud.points_mm.shape == (count, 3)
        assert not page.studio_errors, page.studio_errors
        print(f"screenshots in {shots}")
