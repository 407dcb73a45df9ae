#!/usr/bin/env python3
"""Screenshot of Lichtblick (Foxglove's open-source app) on a running graph's live view, with the layout.

Serves a Lichtblick web build (its ``web/.webpack`` folder, ``yarn web:build:prod`` in its source) and
the layout over HTTP on loopback, opens it in headless Chromium connected to the live view's WebSocket
(``?ds=foxglove-websocket&ds.url=...&layoutUrl=...``), keeps the page open for ``--watch-s`` seconds of
real time while the graph streams, then reads the app's alerts (the "Alerts" tab of its sidebar, from the
DOM) and captures the window. Chromium is driven over its DevTools protocol (a websocket, ``websockets``).
Start the graph first, long enough to outlast the watch::

    python run_pipeline.py --foxglove --foxglove-port 8777 --speed 1 --set source.repeat=0 --duration 180 &
    python scripts/screenshot_live_view.py --app ~/lichtblick/web/.webpack --ws ws://127.0.0.1:8777 \\
        --out config/foxglove/lichtblick_live_view.png

The plots can stay blank on a page load (seen with a Lichtblick development build on a loaded machine:
the legends show the latest values, the charts stay at an empty 0..1 axis); the page is then opened
again, up to ``--tries`` times, judged by the coloured pixels of the layout's plot column. Prints the
app's alerts, the page's errors and ``screenshot: OUT (N bytes; P coloured pixels ...)``. Exit 0 with
the screenshot written and the plots drawn, 4 written with the plots still blank, 2 for a bad argument,
3 when Chromium or the page did not come up.
"""
from __future__ import annotations

import argparse
import base64
import io
import functools
import itertools
import json
import shutil
import subprocess
import sys
import tempfile
import threading
import time
import urllib.parse
import urllib.request
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
LAYOUT = ROOT / "config" / "foxglove" / "bci_copilot_layout.json"
LAYOUT_URL_PATH = "/bci_copilot_layout.json"

# JavaScript run in the page: the text of the sidebar's "Alerts" tab (clicked open first), and the tab's
# badge count; the tab is left open only while it is read
_READ_ALERTS_JS = r"""
(async () => {
  const findTabs = () => [...document.querySelectorAll('[role="tab"]')];
  if (!findTabs().some(t => t.textContent.trim().startsWith('Alerts'))) {
    const toggle = [...document.querySelectorAll('button')].find(b =>
        (b.getAttribute('aria-label') || b.title || '').toLowerCase().includes('left sidebar'));
    if (toggle) toggle.click();
    await new Promise(r => setTimeout(r, 800));
  }
  const tabs = findTabs();
  const alertsTab = tabs.find(t => t.textContent.trim().startsWith('Alerts'));
  const panelTab = tabs.find(t => t.textContent.trim() === 'Panel');
  if (!alertsTab) return JSON.stringify({found: false, badge: '', alerts: []});
  const badge = alertsTab.textContent.replace('Alerts', '').trim();
  alertsTab.click();
  await new Promise(r => setTimeout(r, 1000));
  const alerts = [...document.querySelectorAll('.MuiAccordion-root')].map(a => a.innerText.trim());
  if (panelTab) panelTab.click();
  await new Promise(r => setTimeout(r, 300));
  return JSON.stringify({found: true, badge, alerts});
})()
"""
# close the left sidebar (its toggle in the app bar) when it is open, so the panels get the window
_CLOSE_LEFT_SIDEBAR_JS = r"""
(() => {
  const open = [...document.querySelectorAll('[role="tab"]')].some(t => t.textContent.trim() === 'Panel');
  const btn = [...document.querySelectorAll('button')].find(b =>
      (b.getAttribute('aria-label') || b.title || '').toLowerCase().includes('left sidebar'));
  if (open && btn) btn.click();
  return open ? (btn ? 'closed' : 'no toggle found') : 'already closed';
})()
"""


class _AppHandler(SimpleHTTPRequestHandler):
    """Serves the app folder, and the layout at LAYOUT_URL_PATH; quiet."""

    layout_path: Path = LAYOUT

    def do_GET(self):
        if urllib.parse.urlparse(self.path).path == LAYOUT_URL_PATH:
            body = self.layout_path.read_bytes()
            self.send_response(200)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)
            return
        super().do_GET()

    def log_message(self, *args) -> None:
        pass


class _QuietServer(ThreadingHTTPServer):
    """Drops the tracebacks of requests the browser abandons (a connection reset as it closes)."""

    def handle_error(self, request, client_address) -> None:
        if not isinstance(sys.exc_info()[1], ConnectionError):
            super().handle_error(request, client_address)


def serve_app(app_dir: Path, layout: Path) -> ThreadingHTTPServer:
    """An HTTP server on a free loopback port serving ``app_dir`` and ``layout``, in a daemon thread."""
    handler = type("Handler", (_AppHandler,), {"layout_path": layout})
    server = _QuietServer(("127.0.0.1", 0), functools.partial(handler, directory=str(app_dir)))
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server


def app_url(http_port: int, ws_url: str) -> str:
    """The app's URL that connects to ``ws_url`` with the served layout."""
    query = urllib.parse.urlencode({"ds": "foxglove-websocket", "ds.url": ws_url,
                                    "layoutUrl": f"http://127.0.0.1:{http_port}{LAYOUT_URL_PATH}"})
    return f"http://127.0.0.1:{http_port}/?{query}"


def start_chromium(chromium: str, profile: Path, width: int, height: int) -> tuple[subprocess.Popen, int]:
    """Headless Chromium with its DevTools on a free port; returns (process, DevTools port)."""
    cmd = [chromium, "--headless=new", "--no-sandbox", "--disable-gpu", "--use-gl=swiftshader",
           "--enable-unsafe-swiftshader", "--hide-scrollbars", "--no-first-run", "--mute-audio",
           f"--window-size={width},{height}", f"--user-data-dir={profile}", "--remote-debugging-port=0",
           "--remote-allow-origins=*", "about:blank"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    port_file = profile / "DevToolsActivePort"
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"chromium exited with {proc.returncode} before its DevTools came up")
        if port_file.is_file() and port_file.read_text().strip():
            return proc, int(port_file.read_text().split()[0])
        time.sleep(0.2)
    proc.kill()
    raise RuntimeError("chromium's DevTools did not come up within 60 s")


class DevTools:
    """A minimal client of Chromium's DevTools protocol on one page (JSON commands over a websocket)."""

    def __init__(self, devtools_port: int):
        from websockets.sync.client import connect

        with urllib.request.urlopen(f"http://127.0.0.1:{devtools_port}/json/list", timeout=10) as r:
            pages = [t for t in json.load(r) if t.get("type") == "page"]
        if not pages:
            raise RuntimeError("chromium has no page to drive")
        self._conn = connect(pages[0]["webSocketDebuggerUrl"], max_size=64 * 2**20, open_timeout=10)
        self._ws = self._conn.__enter__()
        self._ids = itertools.count(1)
        self.console: list[str] = []

    def call(self, method: str, timeout_s: float = 60.0, **params) -> dict:
        """Sends one command and returns its result (events that come meanwhile are kept or dropped)."""
        msg_id = next(self._ids)
        self._ws.send(json.dumps({"id": msg_id, "method": method, "params": params}))
        deadline = time.monotonic() + timeout_s
        while True:
            msg = json.loads(self._ws.recv(timeout=max(0.1, deadline - time.monotonic())))
            if msg.get("id") == msg_id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})
            self._keep_event(msg)

    def _keep_event(self, msg: dict) -> None:
        if msg.get("method") == "Runtime.exceptionThrown":
            self.console.append("exception: " + msg["params"]["exceptionDetails"].get("text", ""))
        elif msg.get("method") == "Runtime.consoleAPICalled" and msg["params"].get("type") == "error":
            args = msg["params"].get("args", [])
            self.console.append("console.error: " + " ".join(str(a.get("value", a.get("description", "")))
                                                             for a in args)[:300])

    def evaluate(self, expression: str, timeout_s: float = 30.0):
        """The value of a JavaScript expression in the page (awaited when it is a promise)."""
        res = self.call("Runtime.evaluate", timeout_s=timeout_s, expression=expression, awaitPromise=True,
                        returnByValue=True)
        if "exceptionDetails" in res:
            raise RuntimeError(f"page script failed: {res['exceptionDetails'].get('text')}")
        return res.get("result", {}).get("value")

    def pump(self, seconds: float) -> None:
        """Lets the page run for ``seconds`` of real time, collecting its errors."""
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            try:
                self._keep_event(json.loads(self._ws.recv(timeout=min(left, 1.0))))
            except TimeoutError:
                pass

    def close(self) -> None:
        self._conn.__exit__(None, None, None)


def capture(dt: DevTools, url: str, watch_s: float, width: int, height: int) -> tuple[bytes, dict]:
    """Opens ``url``, watches it ``watch_s`` seconds, reads its alerts; returns (PNG, alerts)."""
    dt.call("Emulation.setDeviceMetricsOverride", width=width, height=height, deviceScaleFactor=1, mobile=False)
    dt.call("Page.navigate", url=url)
    dt.pump(watch_s)
    alerts = json.loads(dt.evaluate(_READ_ALERTS_JS) or "{}")
    dt.evaluate(_CLOSE_LEFT_SIDEBAR_JS)
    dt.pump(3.0)  # the panels re-lay out into the freed width
    shot = dt.call("Page.captureScreenshot", timeout_s=120.0, format="png")
    return base64.b64decode(shot["data"]), alerts


def plot_pixels(png: bytes, left_fraction: float = 0.47, top_px: int = 60) -> int:
    """Strongly coloured pixels (max - min channel > 80) right of ``left_fraction`` of the width, below the
    app bar: a few hundred for the legends' swatches alone, thousands once the plots draw their lines."""
    from PIL import Image

    rgb = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(np.int16)
    region = rgb[top_px:, int(rgb.shape[1] * left_fraction):]
    return int(((region.max(axis=-1) - region.min(axis=-1)) > 80).sum())


def capture_with_data(dt: DevTools, url: str, a: argparse.Namespace) -> tuple[bytes, dict, int]:
    """capture() until the plot column shows data (``--min-plot-pixels``), at most ``--tries`` times."""
    dt.call("Page.enable")
    dt.call("Runtime.enable")
    for attempt in range(1, a.tries + 1):
        png, alerts = capture(dt, url, a.watch_s, a.width, a.height)
        pixels = plot_pixels(png)
        if pixels >= a.min_plot_pixels:
            break
        print(f"[screenshot] attempt {attempt}: the plots are still empty after {a.watch_s:.0f} s "
              f"({pixels} coloured pixels < {a.min_plot_pixels})" + ("; opening the page again"
                                                                      if attempt < a.tries else ""))
    return png, alerts, pixels


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--app", type=Path, required=True, help="Lichtblick web build folder (with index.html)")
    ap.add_argument("--ws", default="ws://127.0.0.1:8765", help="the live view's WebSocket URL")
    ap.add_argument("--layout", type=Path, default=LAYOUT, help="Foxglove layout JSON")
    ap.add_argument("--watch-s", type=float, default=45.0, help="s of real time the page runs before capture")
    ap.add_argument("--size", default="1600x1000", help="window WIDTHxHEIGHT in pixels")
    ap.add_argument("--chromium", default=shutil.which("chromium") or shutil.which("chromium-browser") or "chromium")
    ap.add_argument("--out", type=Path, required=True, help="PNG to write")
    ap.add_argument("--tries", type=int, default=3, help="page loads at most, until the plots show data")
    ap.add_argument("--min-plot-pixels", type=int, default=5000,
                    help="coloured pixels in the plot column (right of 47%% of the width) that count as data")
    a = ap.parse_args(argv)
    if not (a.app / "index.html").is_file():
        ap.error(f"--app {a.app}: no index.html there; expected a Lichtblick web build (web/.webpack)")
    if not a.layout.is_file():
        ap.error(f"--layout {a.layout}: no such file")
    try:
        a.width, a.height = (int(v) for v in a.size.lower().split("x"))
    except ValueError:
        ap.error(f"--size {a.size!r}: expected WIDTHxHEIGHT, e.g. 1600x1000")
    if a.tries < 1:
        ap.error(f"--tries {a.tries}: expected at least 1")
    if not a.watch_s > 0:
        ap.error(f"--watch-s {a.watch_s}: expected a positive number of seconds")
    return a


def main(argv=None) -> int:
    a = parse_args(argv)
    server = serve_app(a.app, a.layout)
    with tempfile.TemporaryDirectory(prefix="lv-chromium-") as profile:
        try:
            proc, port = start_chromium(a.chromium, Path(profile), a.width, a.height)
        except (RuntimeError, OSError) as e:
            print(f"[screenshot] {e}", file=sys.stderr)
            return 3
        try:
            dt = DevTools(port)
            png, alerts, pixels = capture_with_data(dt, app_url(server.server_address[1], a.ws), a)
            dt.close()
        except (RuntimeError, OSError, TimeoutError) as e:
            print(f"[screenshot] {e}", file=sys.stderr)
            return 3
        finally:
            proc.terminate()
            proc.wait(timeout=20)
            server.shutdown()
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_bytes(png)
    if not alerts.get("found"):
        print("alerts: (no Alerts tab found in the page)")
    else:
        print(f"alerts: {len(alerts['alerts'])}")
        for text in alerts["alerts"]:
            print("  - " + text.replace("\n", "\n    "))
    for line in list(dict.fromkeys(dt.console))[:20]:  # each distinct error once
        print(f"page: {line}")
    print(f"screenshot: {a.out} ({len(png)} bytes; {pixels} coloured pixels in the plot column)")
    return 0 if pixels >= a.min_plot_pixels else 4


if __name__ == "__main__":
    raise SystemExit(main())
