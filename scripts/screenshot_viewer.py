"""Screenshots of `gfvla view` recordings in rerun's web viewer, rendered by headless Chromium.

    .venv/bin/python scripts/screenshot_viewer.py RECORDING.rrd OUT.png [--size 1600x1000] [--wait 25]
        [--click X,Y ...]

Serves the recording with `rerun --serve-web` on 127.0.0.1 only, opens the web viewer in headless Chromium
(SwiftShader software GL, so no GPU or display is needed), waits until the page has loaded and the recording has
streamed, and saves a PNG of the page. `--click X,Y` clicks a page position first: a tab's title (the 3D world
behind the scene graph) or a point of the time slider (the page opens at the first frame). Needs Debian's
`chromium` (`apt-get install -y chromium`); both processes are stopped at the end.
"""

from __future__ import annotations

import argparse
import asyncio
import base64
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

RERUN = Path(sys.executable).with_name("rerun")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_http(url: str, timeout_s: float) -> str:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            with urllib.request.urlopen(url, timeout=2) as r:
                return r.read().decode()
        except OSError:
            time.sleep(0.3)
    raise SystemExit(f"{url}: no answer within {timeout_s:.0f} s; is the port free?")


def start(cmd: list[str], log: Path, env: dict | None = None) -> subprocess.Popen:
    # Own process group, so that stopping it also stops the renderer and GPU processes Chromium forks.
    return subprocess.Popen(
        cmd, stdout=log.open("wb"), stderr=subprocess.STDOUT, start_new_session=True, env=env
    )


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


async def capture(
    ws_url: str,
    page_url: str,
    out: Path,
    size: tuple[int, int],
    wait_s: float,
    clicks: list[tuple[float, float]],
) -> None:
    import websockets

    async with websockets.connect(ws_url, max_size=64 * 2**20) as ws:
        counter = 0

        async def call(method: str, **params):
            nonlocal counter
            counter += 1
            await ws.send(json.dumps({"id": counter, "method": method, "params": params}))
            while True:
                msg = json.loads(await ws.recv())
                if msg.get("id") == counter:
                    if "error" in msg:
                        raise SystemExit(f"chromium: {method}: {msg['error']}")
                    return msg.get("result", {})

        w, h = size
        await call("Emulation.setDeviceMetricsOverride", width=w, height=h, deviceScaleFactor=1, mobile=False)
        await call("Page.enable")
        await call("Page.navigate", url=page_url)
        await asyncio.sleep(wait_s)
        for (
            x,
            y,
        ) in clicks:  # egui draws on one canvas, without a DOM or accessibility tree: click by position
            await call("Input.dispatchMouseEvent", type="mouseMoved", x=x, y=y)
            await asyncio.sleep(0.5)
            await click(call, x, y)
            await asyncio.sleep(4.0)
        shot = await call("Page.captureScreenshot", format="png")
        tmp = out.with_name(f".{out.name}.partial")
        tmp.write_bytes(base64.b64decode(shot["data"]))
        tmp.replace(out)


async def click(call, x: float, y: float) -> None:
    for kind in ("mousePressed", "mouseReleased"):
        await call("Input.dispatchMouseEvent", type=kind, x=x, y=y, button="left", clickCount=1)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("recording", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--size", default="1600x1000")
    ap.add_argument(
        "--wait", type=float, default=25.0, help="seconds for the page to load and the data to stream"
    )
    ap.add_argument(
        "--click",
        action="append",
        default=[],
        metavar="X,Y",
        help="click this page position (pixels) before the screenshot, e.g. a tab's title; repeatable",
    )
    args = ap.parse_args()
    if not args.recording.is_file():
        raise SystemExit(
            f"{args.recording}: no such recording; write one with 'gfvla view DATASET --save FILE.rrd'"
        )
    if args.out.suffix != ".png":
        raise SystemExit(f"{args.out}: the screenshot is a PNG; pass a path ending in .png")
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        raise SystemExit("chromium not found; install it with 'apt-get install -y chromium'")
    w, h = (int(v) for v in args.size.lower().split("x"))
    clicks = [tuple(float(v) for v in c.split(",")) for c in args.click]
    grpc_port, web_port, cdp_port = free_port(), free_port(), free_port()
    with tempfile.TemporaryDirectory(prefix="gfvla-shot-") as tmp:
        tmp = Path(tmp)
        env = {**os.environ, "CI": "1"}  # rerun sends no usage analytics under CI
        viewer = start(
            [
                str(RERUN),
                "--serve-web",
                "--bind",
                "127.0.0.1",
                "--port",
                str(grpc_port),
                "--web-viewer-port",
                str(web_port),
                "--hide-welcome-screen",
                str(args.recording),
            ],
            tmp / "rerun.log",
            env,
        )
        browser = None
        try:
            wait_http(f"http://127.0.0.1:{web_port}/", 30)
            browser = start(
                [
                    chromium,
                    "--headless=new",
                    "--no-sandbox",
                    "--disable-gpu-sandbox",
                    "--use-angle=swiftshader",
                    "--enable-unsafe-swiftshader",
                    "--ignore-gpu-blocklist",
                    f"--window-size={w},{h}",
                    f"--remote-debugging-port={cdp_port}",
                    "--remote-debugging-address=127.0.0.1",
                    f"--user-data-dir={tmp / 'profile'}",
                    "--no-first-run",
                    "--disable-extensions",
                    "about:blank",
                ],
                tmp / "chromium.log",
            )
            targets = json.loads(wait_http(f"http://127.0.0.1:{cdp_port}/json/list", 30))
            ws = next(t["webSocketDebuggerUrl"] for t in targets if t.get("type") == "page")
            grpc = f"rerun+http://127.0.0.1:{grpc_port}/proxy"
            page = f"http://127.0.0.1:{web_port}/?url={urllib.request.quote(grpc, safe='')}&renderer=webgl"
            asyncio.run(capture(ws, page, args.out, (w, h), args.wait, clicks))
        finally:
            if browser is not None:
                stop(browser)
            stop(viewer)
    print(f"{args.recording} -> {args.out} ({w}x{h})", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
