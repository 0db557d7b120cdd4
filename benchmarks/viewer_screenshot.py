"""Screenshot the viewer of a ``quacamfm predict`` export with headless chromium (for the docs).

    python benchmarks/viewer_screenshot.py OUT_DIR PNG [--size 1400x900] [--hash "t=1&trail=0"]
                                           [--overwrite]

Reads ``OUT_DIR/viewer.html`` (never writes there), checks in a first headless load that the
page reports ``data-status="ok"`` (and prints its provenance counts when the cameras carry
them), then writes the screenshot of the window to ``PNG`` atomically. An existing ``PNG`` is
kept unless ``--overwrite``. Needs chromium (Debian: ``apt-get install -y chromium``).
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from PIL import Image

from quacamfm.utils import atomic_path

BROWSERS = ("chromium", "chromium-browser", "google-chrome")


def chromium(args: list[str], url: str, timeout: float = 120) -> str:
    exe = next((shutil.which(b) for b in BROWSERS if shutil.which(b)), None)
    if exe is None:
        raise SystemExit("viewer_screenshot: chromium not found (apt-get install -y chromium)")
    with tempfile.TemporaryDirectory(prefix="viewer_shot_") as profile:
        cmd = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
               "--disable-background-networking", "--disable-component-update",
               "--disable-sync", "--hide-scrollbars", f"--user-data-dir={profile}",
               "--virtual-time-budget=5000", *args, url]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    if r.returncode != 0:
        raise SystemExit(f"viewer_screenshot: chromium failed ({r.returncode}): "
                         f"{r.stderr[-1500:]}")
    return r.stdout


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out_dir", type=Path, help="a `quacamfm predict` export folder")
    ap.add_argument("png", type=Path, help="screenshot to write")
    ap.add_argument("--size", default="1400x900", help="window WIDTHxHEIGHT (default 1400x900)")
    ap.add_argument("--hash", default="t=1&trail=0",
                    help="viewer URL hash: t, yaw, pitch, zoom, gt, trail, photos (default "
                         "t=1&trail=0: the exported cameras without the flow's paths)")
    ap.add_argument("--overwrite", action="store_true", help="replace an existing PNG")
    a = ap.parse_args(argv)
    page = a.out_dir / "viewer.html"
    if not page.is_file():
        raise SystemExit(f"viewer_screenshot: {page} not found (is {a.out_dir} a predict export?)")
    if not re.fullmatch(r"\d+x\d+", a.size):
        raise SystemExit(f"viewer_screenshot: --size must be WIDTHxHEIGHT, got {a.size!r}")
    if a.png.exists() and not a.overwrite:
        raise SystemExit(f"viewer_screenshot: {a.png} exists (pass --overwrite to replace it)")
    url = page.resolve().as_uri() + "#" + a.hash.lstrip("#")
    size = f"--window-size={a.size.replace('x', ',')}"
    body = re.search(r"<body[^>]*>", chromium([size, "--dump-dom"], url))
    body = body.group(0) if body else ""
    status = re.search(r'data-status="([^"]*)"', body)
    if not status or status.group(1) != "ok":
        raise SystemExit(f"viewer_screenshot: the page did not draw: {body or 'no <body>'}")
    prov = re.search(r'data-provenance="([^"]*)"', body)
    print(f"{page}: ok, provenance {prov.group(1) if prov else 'not given'}")
    with tempfile.TemporaryDirectory(prefix="viewer_shot_") as d:
        shot = Path(d) / "shot.png"
        chromium([size, f"--screenshot={shot}"], url)
        if not shot.is_file():
            raise SystemExit("viewer_screenshot: chromium wrote no screenshot")
        with Image.open(shot) as im:
            w, h = im.size
        with atomic_path(a.png) as tmp:
            shutil.copyfile(shot, tmp)
    print(f"wrote {a.png} ({w} x {h})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
