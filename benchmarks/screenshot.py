"""The README's screenshot: the lab page with learning under way, taken in headless Chromium.

    ./dev python -m benchmarks.screenshot                 # writes docs/screenshot.png
    ./dev python -m benchmarks.screenshot --out /tmp/lab.png --targets 4 --iterations 20
    ./dev python -m benchmarks.screenshot --robot panda --out docs/screenshot_panda.png

It starts the whole lab (uvicorn, engine, viser) on free ports in fast pace, presses Start over
REST, waits until the page shows ``--iterations`` iterations and takes the landing page (the
viewer in its iframe) at 1280 x 720. The tests never write tracked files; this script is how the
picture is renewed when the page changes.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import httpx

from app.background import BackgroundServer, free_port
from app.main import create_app
from app.settings import Settings
from benchmarks.common import CHROMIUM, CHROMIUM_FLAGS, SCRIPT

OUT = Path(__file__).resolve().parent.parent / "docs" / "screenshot.png"
TIMEOUT_MS = 60_000
HIDE_NOTIFICATIONS = (
    "() => { const s = document.createElement('style');"
    " s.textContent = '.mantine-Notifications-root { display: none !important; }';"
    " document.head.appendChild(s); }"
)


def take(out: Path, targets: int, iterations: int, chromium: str, robot: str = "planar3") -> Path:
    from playwright.sync_api import sync_playwright

    port = free_port()
    folder = tempfile.TemporaryDirectory()  # a CMP database of its own, not the user's
    database = Path(folder.name) / "cmps.sqlite"
    settings = Settings(port=port, viewer_port=0, pace="fast", n_targets=targets, robot=robot, database=database)
    app = create_app(settings)
    with folder, BackgroundServer(app, port=port) as url, sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=CHROMIUM_FLAGS)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 720})
            page.goto(url + "/")
            frame = page.frame_locator("#viewer")
            frame.get_by_role("button", name="Start").wait_for(timeout=TIMEOUT_MS)
            frame.locator("body").evaluate(HIDE_NOTIFICATIONS)
            httpx.post(url + "/api/learning/start", timeout=30, headers=SCRIPT).raise_for_status()
            deadline = time.monotonic() + TIMEOUT_MS / 1e3
            while httpx.get(url + "/api/state", timeout=30).json()["iteration"] < iterations:
                if time.monotonic() > deadline:
                    raise RuntimeError(f"the lab did not reach iteration {iterations} in time")
                time.sleep(0.2)
            page.wait_for_timeout(1500)  # the software renderer draws a few frames of the moving arm
            out.parent.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(out))
        finally:
            browser.close()
    if out.stat().st_size < 20_000:
        raise RuntimeError(f"{out} looks blank ({out.stat().st_size} bytes)")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=OUT, help="PNG to write (default docs/screenshot.png)")
    parser.add_argument("--targets", type=int, default=8, help="targets of the lab (default 8, the paper's)")
    parser.add_argument("--iterations", type=int, default=12, help="iterations learned before the picture")
    parser.add_argument("--chromium", default=CHROMIUM, help="Chromium executable")
    parser.add_argument("--robot", default="planar3", help="the robot of the lab (default planar3)")
    args = parser.parse_args()
    print(take(args.out, args.targets, args.iterations, args.chromium, args.robot))


if __name__ == "__main__":
    main()
