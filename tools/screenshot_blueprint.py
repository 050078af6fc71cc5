"""Screenshot of the default Rerun blueprint for the README, from a run's recording.rrd.

Serves the recording with the ``rerun`` binary on loopback (web viewer), opens it in
headless Chromium through Playwright and saves a PNG. Needs Debian's ``chromium`` and
``pip install playwright`` (neither is a project dependency):

    python tools/screenshot_blueprint.py runs/first/recording.rrd docs/blueprint.png
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import time
from pathlib import Path

from bench.live_sinks import free_port


def main(rrd: str, out_png: str, settle_s: float = 30.0) -> None:
    from playwright.sync_api import sync_playwright

    exe = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    grpc_port, web_port = free_port(), free_port()
    server = subprocess.Popen([exe, "--serve-web", "--bind", "127.0.0.1", "--port",
                               str(grpc_port), "--web-viewer-port", str(web_port), rrd],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              start_new_session=True)
    try:
        time.sleep(3.0)
        url = (f"http://127.0.0.1:{web_port}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A"
               f"{grpc_port}%2Fproxy")
        with sync_playwright() as p:
            browser = p.chromium.launch(
                executable_path="/usr/bin/chromium", headless=True,
                args=["--no-sandbox", "--disable-quic", "--no-first-run",
                      "--disable-background-networking", "--disable-component-update",
                      "--disable-sync", "--enable-unsafe-swiftshader",
                      "--use-angle=swiftshader", "--ignore-gpu-blocklist"])
            page = browser.new_page(viewport={"width": 1600, "height": 1000})
            page.goto(url)
            time.sleep(settle_s)
            page.screenshot(path=out_png)
            browser.close()
    finally:
        import os
        import signal

        os.killpg(server.pid, signal.SIGTERM)  # the wrapper and the viewer it spawned
        server.wait(5)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], float(sys.argv[3]) if len(sys.argv) > 3 else 30.0)
