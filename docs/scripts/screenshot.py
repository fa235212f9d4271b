"""A screenshot of a recording as the rerun web viewer shows it, without a display.

    uv run python docs/scripts/screenshot.py RECORDING.rrd OUT.png [--size 1600x1000] [--wait 35] [--click X,Y ...]

Serves the recording with the pinned `rerun --serve-web` on free loopback ports, opens it in headless
Chromium (software WebGL: `--use-angle=swiftshader`) through playwright, optionally clicks at pixels (a tab
of the layout), waits for the viewer to draw, and writes a PNG. Needs Chromium (`apt-get install chromium`,
found as `chromium` on the PATH or `--chromium PATH`) and the `playwright` package (`pip install playwright`);
neither is a dependency of boomsim, and no browser is downloaded.
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from urllib.parse import quote


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _rerun() -> list[str]:
    """The pinned rerun CLI: beside this Python, else the project's .venv, else `uv run rerun`."""
    for candidate in (Path(sys.executable).with_name("rerun"), Path.cwd() / ".venv" / "bin" / "rerun"):
        if candidate.exists():
            return [str(candidate)]
    return ["uv", "run", "-q", "rerun"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("recording", type=Path, help="a .rrd file")
    ap.add_argument("out", type=Path, help="the PNG to write")
    ap.add_argument("--size", default="1600x1000", help="viewport WxH in pixels (default %(default)s)")
    ap.add_argument("--wait", type=float, default=35.0, help="seconds for the viewer to load and draw")
    ap.add_argument("--click", action="append", default=[], metavar="X,Y", help="click at a pixel first")
    ap.add_argument("--chromium", default=shutil.which("chromium") or "/usr/bin/chromium", help="Chromium binary")
    args = ap.parse_args()
    if not args.recording.is_file():
        print(f"screenshot: no such recording: {args.recording}", file=sys.stderr)
        return 2
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        print("screenshot: needs the playwright package (pip install playwright)", file=sys.stderr)
        return 2
    width, height = (int(v) for v in args.size.lower().split("x"))
    web, grpc = _free_port(), _free_port()
    home = tempfile.mkdtemp()
    env = dict(os.environ, XDG_CONFIG_HOME=home, XDG_DATA_HOME=home)   # rerun's analytics files go there
    server = subprocess.Popen([*_rerun(), "--serve-web", str(args.recording.resolve()), "--web-viewer-port",
                               str(web), "--port", str(grpc)], env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            try:
                socket.create_connection(("127.0.0.1", web), timeout=0.2).close()
                break
            except OSError:
                time.sleep(0.2)
        source = quote(f"rerun+http://127.0.0.1:{grpc}/proxy", safe="")
        url = f"http://127.0.0.1:{web}/?url={source}&renderer=webgl"
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=args.chromium, args=[
                "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist"])
            page = browser.new_page(viewport={"width": width, "height": height})
            page.goto(url)
            time.sleep(args.wait)
            for xy in args.click:
                x, y = (float(v) for v in xy.split(","))
                page.mouse.click(x, y)
                time.sleep(5.0)
            page.screenshot(path=str(args.out))
            browser.close()
    finally:
        os.killpg(server.pid, signal.SIGTERM)
        server.wait(timeout=10)
        shutil.rmtree(home, ignore_errors=True)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
