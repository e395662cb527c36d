"""Screenshot of a recording in rerun's web viewer, as a user sees it when it opens.

    pip install playwright pillow           # not dependencies of rosdrill
    apt install chromium                    # Debian's Chromium (SwiftShader WebGL)
    python scripts/snapshot_viewer.py runs/run.rrd --out docs/viewer.png

Serves the recording on 127.0.0.1 with the web viewer bundled in rerun-sdk
(``rerun --serve-web``), opens it in headless Chromium through Playwright with WebGL on
SwiftShader, and waits for the data, not for the page: it takes a screenshot every
second and stops once two in a row are the same and the expected series colours are
drawn (``--expect R,G,B``, repeatable; default the run's true-angle blue and reading
red; a calibration recording's measured torque is ``--expect 0,0,0``). Exit status 1
when the data never show within ``--timeout-s``. A script, not a test: CI needs no
browser.

    python scripts/snapshot_viewer.py calibration/calibration.rrd --expect 0,0,0 --out cal.png
"""

from __future__ import annotations

import argparse
import io
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

TRUE_BLUE = (31, 119, 180)
READING_RED = (214, 39, 40)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def colour_share(png: bytes, rgb: tuple[int, int, int], tol: int = 12) -> float:
    """Fraction of pixels within ``tol`` of a colour."""
    from PIL import Image

    img = Image.open(io.BytesIO(png)).convert("RGB")
    pixels = list(img.get_flattened_data() if hasattr(img, "get_flattened_data") else img.getdata())
    hit = sum(all(abs(p[i] - rgb[i]) <= tol for i in range(3)) for p in pixels)
    return hit / len(pixels)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("recording", type=Path)
    ap.add_argument("--out", type=Path, default=Path("viewer.png"))
    ap.add_argument("--width", type=int, default=1600)
    ap.add_argument("--height", type=int, default=900)
    ap.add_argument("--timeout-s", type=float, default=90.0)
    ap.add_argument("--chromium", default=shutil.which("chromium") or "/usr/bin/chromium")
    ap.add_argument("--expect", action="append", default=None, metavar="R,G,B")
    args = ap.parse_args(argv)
    expected = (
        [tuple(int(x) for x in e.split(",")) for e in args.expect]
        if args.expect
        else [TRUE_BLUE, READING_RED]
    )
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        print("snapshot_viewer: needs playwright and pillow (pip install playwright pillow)")
        return 1
    if not args.recording.is_file():
        print(f"snapshot_viewer: no recording {args.recording}")
        return 2
    rerun = Path(sys.executable).with_name("rerun")
    rerun_exe = str(rerun) if rerun.exists() else (shutil.which("rerun") or "rerun")
    web, grpc = free_port(), free_port()
    server = subprocess.Popen(  # a session of its own: the viewer binary is a child of `rerun`
        [rerun_exe, "--serve-web", "--web-viewer-port", str(web), "--port", str(grpc), str(args.recording)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    url = f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}%2Fproxy"
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(
                executable_path=args.chromium,
                headless=True,
                args=["--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist"],
            )
            page = browser.new_page(viewport={"width": args.width, "height": args.height})
            deadline = time.monotonic() + args.timeout_s
            while True:  # the server may take a moment to listen
                try:
                    page.goto(url, wait_until="load", timeout=10_000)
                    break
                except Exception:
                    if time.monotonic() > deadline:
                        raise
                    time.sleep(0.5)
            previous, shot = b"", b""
            while time.monotonic() < deadline:
                time.sleep(1.0)
                shot = page.screenshot()
                drawn = all(colour_share(shot, rgb) > 1e-4 for rgb in expected)
                if drawn and shot == previous:
                    break
                previous = shot
            else:
                args.out.write_bytes(shot)
                print(f"snapshot_viewer: the data did not show within {args.timeout_s:g} s; wrote {args.out}")
                return 1
            browser.close()
    finally:
        os.killpg(server.pid, signal.SIGTERM)  # the whole group: no server left behind
        server.wait(timeout=10)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_bytes(shot)
    print(f"wrote {args.out} ({args.width}x{args.height}) from {args.recording}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
