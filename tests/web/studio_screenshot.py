"""Make the README's picture of the studio after a scan: ``.venv/bin/python tests/web/studio_screenshot.py OUT.png``.

Serves a studio over a temporary scans folder (virtual rig at half resolution, 640 x 512 camera),
scans the sphere scene with the Gray code in headless Chromium, picks the back plane, fits it, turns
the 3-D view a little and saves the page as PNG (palette-quantized to stay small).
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np
from studio_browser import browser_page, find_chromium, free_port, live_server

from lightscan.web import StudioConfig, create_app


def main(out: Path) -> None:
    chromium = find_chromium()
    if chromium is None:
        raise SystemExit("no Chromium found (apt-get install chromium)")
    with tempfile.TemporaryDirectory() as tmp:
        app = create_app(StudioConfig(scans_dir=Path(tmp), rig_scale=0.5))
        with live_server(app, free_port()) as base, browser_page(chromium, 1440, 860) as page:
            page.goto(base + "/")
            page.wait_for_selector("#rig-status:has-text('virtual rig')")
            page.select_option("#scene", "sphere")
            page.fill("#scan-name", "sphere-gray")
            page.click("#scan-button")
            page.wait_for_function("document.querySelector('#job-status').dataset.status === 'done'", timeout=120_000)
            page.wait_for_function("Number(document.querySelector('#points-info').dataset.points) > 0", timeout=60_000)
            page.wait_for_function("document.querySelector('#live').naturalWidth > 0")
            img = page.locator("#map-depth").bounding_box()
            assert img is not None
            page.mouse.move(img["x"] + 4, img["y"] + 4)
            page.mouse.down()
            page.mouse.move(img["x"] + img["width"] * 0.2, img["y"] + img["height"] * 0.2)
            page.mouse.up()
            page.click("#fit-plane")
            page.wait_for_function("document.querySelector('#measure-result').dataset.kind === 'plane'")
            box = page.locator("#view3d canvas").bounding_box()
            assert box is not None
            cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
            page.mouse.move(cx, cy)
            page.mouse.down()
            for i in range(1, 5):
                page.mouse.move(cx + 6 * i, cy - 3 * i)
                page.wait_for_timeout(50)
            page.mouse.up()
            page.wait_for_timeout(3000)  # the full cloud is drawn once the view stops
            png = page.screenshot(full_page=False)
    image = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    ok, buf = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    assert ok
    out.write_bytes(buf.tobytes())
    print(f"{out}: {image.shape[1]}x{image.shape[0]}, {len(buf) / 1024:.0f} KB")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("docs/images/studio.png"))
