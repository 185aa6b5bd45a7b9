"""A screenshot of the Rerun web viewer opened on a recording (how docs/rerun_viewer.png was made).

    tea-report rerun results/tea_agrivln-synthetic-heuristic-superpixel --episode farm_2
    python scripts/rerun_screenshot.py results/tea_agrivln-synthetic-heuristic-superpixel/rerun/farm_2.rrd \
        --out docs/rerun_viewer.png [--wait 60]

Serves the recording with ``rerun --serve-web`` (the viewer and a relay on this machine only), opens the viewer in
Debian's headless Chromium through Playwright (software WebGL: no GPU needed) at 1600x900, waits ``--wait`` seconds
for the recording to stream in (the viewer follows it to the last step), and saves the page. Needs the [viewer]
extra and playwright (``.[dev]``). Look at the PNG before committing it: a busy machine needs a longer wait
(docs/rerun_viewer.png: ``--wait 420`` on the 2-core box at a load average of about 40; with 60 s there it showed
the recording half streamed in).
"""

from __future__ import annotations

import argparse
import socket
import subprocess
import time
from pathlib import Path
from urllib.parse import quote


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("rrd", type=Path)
    ap.add_argument("--out", type=Path, default=Path("rerun_viewer.png"))
    ap.add_argument("--wait", type=float, default=60.0, help="seconds for the recording to stream into the viewer")
    ap.add_argument("--chromium", default="/usr/bin/chromium")
    ap.add_argument("--size", default="1600x900")
    a = ap.parse_args(argv)
    import rerun_cli  # rerun-sdk's CLI: its binary itself, so that terminating it stops the server

    rerun = Path(rerun_cli.__file__).with_name("rerun")
    web, grpc = _free_port(), _free_port()
    server = subprocess.Popen([str(rerun), "--serve-web", "--web-viewer-port", str(web), "--port", str(grpc), str(a.rrd)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        from playwright.sync_api import sync_playwright

        time.sleep(3)
        w, h = (int(v) for v in a.size.split("x"))
        url = f"http://127.0.0.1:{web}/?url={quote(f'rerun+http://127.0.0.1:{grpc}/relay', safe='')}&renderer=webgl"
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=a.chromium, args=[
                "--use-angle=swiftshader", "--use-gl=angle", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist"])
            page = browser.new_page(viewport={"width": w, "height": h})
            page.goto(url)
            time.sleep(a.wait)
            a.out.parent.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(a.out), timeout=300_000)
            browser.close()
    finally:
        server.terminate()
        server.wait(timeout=30)
    print(a.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
