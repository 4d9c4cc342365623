"""Screenshots of a recording in the real rerun web viewer (not part of CI).

    .venv/bin/python scripts/viewer_screenshots.py REC.rrd OUT.png [--click X,Y ...] [--size 1600x1000]
    .venv/bin/python scripts/viewer_screenshots.py --examples [--only NAME,...] [--recordings recordings] [--out docs]

Needs Debian's chromium (`apt-get install -y chromium`) and PyPI's playwright driving it
(`.venv/bin/pip install playwright`, or `-e '.[viewer]'`; no `playwright install`: the browser is
/usr/bin/chromium). For each recording it starts `rerun --serve-web` on free loopback ports, opens
the viewer in a fresh headless browser context, waits until the viewer shows data (it has started
streaming the file and two frames in a row are the same), then does each `--click X,Y` (viewport
pixels: a tab's title, the timeline menu and an entry of it, ...) waiting for the viewer to settle
after each, saves the full-colour PNG and stops the server, also on Ctrl-C or SIGTERM.
`--examples` shoots every recording the README's tour and the docs make into docs/viewer_<name>.png
(SHOTS): the files of scripts/example_recordings.py (run it first), the tour's and the docs' own
commands' files (written here first, with the venv's twin, in seconds), and a live optimisation
streamed into a viewer started empty. Prints the seconds each shot took from opening the page.
Exit status: 0 done, 1 a viewer showed no data in time, 2 browser tools or recordings missing.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = "/usr/bin/chromium"
RERUN = Path(sys.executable).parent / "rerun"
TWIN = [sys.executable, "-m", "twin"]
# name: (the recording in --recordings, the clicks once it shows, the commands that write it: None for
# the files of scripts/example_recordings.py). Clicks are viewport pixels at 1600x1000.
SHOTS = {
    "simulation": ("simulation.rrd", (), None),
    "diverged": ("diverged.rrd", (), None),
    "optimization": ("optimization.rrd", (), None),
    "best_design": ("optimization.rrd", ((236, 50),), None),  # the tab Best design
    "nsga2": ("nsga2.rrd", (), None),
    "sweep": ("sweep.rrd", (), None),
    "measurement": ("measurement.rrd", (), None),
    "estimate": ("est.rrd", (), [["synth", "{r}/rec.csv", "--noise", "0.05", "--bits", "12"],
                                 ["estimate", "{r}/rec.csv", "--truth", "{r}/rec.truth.csv", "--record", "{r}/est.rrd"]]),
    "validate": ("val.rrd", (), [["synth", "{r}/rec.csv", "--noise", "0.05", "--bits", "12"],
                                 ["validate", "{r}/rec.csv", "--record", "{r}/val.rrd"]]),
    "envelope": ("env.rrd", (), [["envelope", "--design", "paper", "--quiet", "--record", "{r}/env.rrd"]]),
    "semiactive": ("semi.rrd", (), [["simulate", "--model", "washer2d_semiactive", "--design", "paper-f3",
                                     "--record", "{r}/semi.rrd"]]),
    "floor3d": ("floor3d.rrd", (), [["simulate", "--model", "washer3d_floor", "--set", "ey=-0.15",
                                     "--record", "{r}/floor3d.rrd"]]),
    "live": (None, (), [["optimize", "--population", "20", "--generations", "30", "--patience", "0", "--quiet",
                         "--live", "{url}"]]),
}
NAMES = tuple(SHOTS)
# Software WebGL (no GPU here); the rest keeps a headless chromium quiet and offline.
CHROMIUM_ARGS = ["--no-sandbox", "--enable-unsafe-swiftshader", "--use-angle=swiftshader", "--headless",
                 "--disable-gpu", "--no-first-run", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync"]
STREAMING = "Streaming messages from gRPC endpoint"  # the viewer's console line once it reads the file
POLL_S = 1.5  # between screenshots while waiting for the viewer to settle


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for_port(port: int, server: subprocess.Popen, timeout_s: float) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if server.poll() is not None:
            raise RuntimeError(f"rerun --serve-web exited with status {server.returncode}")
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.2)
    raise TimeoutError(f"rerun --serve-web did not open port {port} in {timeout_s:g} s")


def stop(server: subprocess.Popen) -> None:
    """End the server this script started, with its process group: .venv/bin/rerun is a Python
    wrapper that runs the real binary as a child, and a server left running burns half a core."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(server.pid, sig)
        except ProcessLookupError:
            return
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            server.poll()  # reap the wrapper once it has exited
            try:
                os.killpg(server.pid, 0)
            except ProcessLookupError:
                return
            time.sleep(0.1)


def save_png(png: bytes, path: Path) -> None:
    """Store a screenshot as the viewer drew it (full colour, atomically)."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(png)
    os.replace(tmp, path)


def _settle(page, t0: float, timeout_s: float, streaming: list) -> bytes:
    """Wait until the viewer streams and two screenshots in a row are the same; return the last."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    prev = None
    while (left := timeout_s - (time.monotonic() - t0)) > 0:
        page.wait_for_timeout(POLL_S * 1000)
        if not streaming:
            continue
        try:
            shot = page.screenshot(timeout=max(left, 1.0) * 1000)  # a busy machine renders slowly
        except PlaywrightTimeout:
            break
        if shot == prev:
            return shot
        prev = shot
    raise TimeoutError(f"the viewer showed no settled data within {timeout_s:g} s")


def screenshot(browser, rrd: Path | None, out: Path, size: tuple[int, int], timeout_s: float,
               clicks: tuple[tuple[int, int], ...] = (), live: list[str] | None = None) -> float:
    """Serve one recording, wait until the viewer shows it, click, save the PNG; seconds from page
    open to shot. `rrd` None and `live` a twin command with "{url}" in it: the viewer starts empty
    and the command streams into it (--live); the shot is taken once the command has ended and the
    viewer has settled."""
    from playwright.sync_api import Error as PlaywrightError

    web, grpc = free_port(), free_port()
    server = subprocess.Popen([str(RERUN), "--serve-web", "--bind", "127.0.0.1", "--web-viewer-port", str(web),
                               "--port", str(grpc), *([str(rrd)] if rrd else [])], env={**os.environ, "CI": "true"},
                              stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              start_new_session=True)
    context = run = None
    what = rrd.name if rrd else "live view"
    try:
        wait_for_port(web, server, 30.0)
        context = browser.new_context(viewport={"width": size[0], "height": size[1]})  # fresh: no stored layout
        page = context.new_page()
        streaming = []
        page.on("console", lambda m: streaming.append(True) if STREAMING in m.text else None)
        t0 = time.monotonic()
        page.goto(f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}%2Fproxy",
                  wait_until="commit")
        try:
            shot = _settle(page, t0, timeout_s, streaming)
            if live:
                url = f"rerun+http://127.0.0.1:{grpc}/proxy"
                run = subprocess.Popen([*TWIN, *(a.format(url=url) for a in live)], cwd=ROOT, stdin=subprocess.DEVNULL,
                                       stdout=subprocess.DEVNULL, start_new_session=True)
                run.wait(timeout_s)
                shot = _settle(page, time.monotonic(), timeout_s, streaming)
            for x, y in clicks:
                page.mouse.click(x, y)
                shot = _settle(page, time.monotonic(), timeout_s, streaming)
        except (TimeoutError, subprocess.TimeoutExpired) as e:
            raise TimeoutError(f"{what}: {e}") from None
        save_png(shot, out)
        return time.monotonic() - t0
    finally:
        if run is not None:
            stop(run)
        stop(server)  # first: a browser that fails to close must not keep the server running
        if context is not None:
            with contextlib.suppress(PlaywrightError):  # after Ctrl-C the page may be gone already
                context.close()


def make(names, recordings: Path) -> str | None:
    """Write the recordings the tour's and the docs' commands make (SHOTS); None, or what failed."""
    done = set()
    for name in names:
        rrd, _, commands = SHOTS[name]
        if rrd is None:
            continue
        if commands is None:
            if not (recordings / rrd).is_file():
                return f"no {recordings / rrd}; run scripts/example_recordings.py first"
            continue
        for cmd in commands:
            argv = [a.format(r=recordings) for a in cmd]
            if tuple(argv) in done:
                continue
            got = subprocess.run([*TWIN, *argv], cwd=ROOT, stdin=subprocess.DEVNULL, capture_output=True, text=True)
            if got.returncode != 0:
                return f"twin {' '.join(argv)}: exit {got.returncode}: {got.stderr.strip().splitlines()[-1:]}"
            done.add(tuple(argv))
    return None


def _pair(text: str, sep: str, what: str) -> tuple[int, int]:
    m = re.fullmatch(rf"(\d+){sep}(\d+)", text.strip().lower())
    if not m:
        raise argparse.ArgumentTypeError(f"{what} must be two whole numbers A{sep}B, got {text!r}")
    return int(m.group(1)), int(m.group(2))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("recording", nargs="?", help="the .rrd to show")
    ap.add_argument("png", nargs="?", help="where to write the screenshot (.png)")
    ap.add_argument("--click", action="append", default=[], type=lambda s: _pair(s, ",", "--click"),
                    metavar="X,Y", help="click there once the viewer shows data (repeatable, in order)")
    ap.add_argument("--examples", action="store_true",
                    help=f"shoot every recording of the tour and the docs ({', '.join(NAMES)}) into "
                         "--out/viewer_<name>.png")
    ap.add_argument("--recordings", default=str(ROOT / "recordings"), help="--examples: folder of the .rrd files")
    ap.add_argument("--out", default=str(ROOT / "docs"), help="--examples: folder for viewer_<name>.png")
    ap.add_argument("--only", default=",".join(NAMES), help=f"--examples: comma-separated subset of {','.join(NAMES)}")
    ap.add_argument("--size", default="1600x1000", type=lambda s: _pair(s, "x", "--size"),
                    help="browser viewport WIDTHxHEIGHT (default 1600x1000)")
    ap.add_argument("--timeout", type=float, default=120.0, help="seconds to wait for each viewer (default 120)")
    ap.add_argument("--chromium", default=CHROMIUM, help=f"the browser playwright drives (default {CHROMIUM})")
    args = ap.parse_args()
    if args.examples == bool(args.recording or args.png):
        ap.error("give either REC.rrd OUT.png or --examples")
    if not args.examples and not args.png:
        ap.error("give the output path OUT.png after REC.rrd")
    if args.examples:
        only = args.only.split(",")
        unknown = sorted(set(only) - set(NAMES))
        if unknown:
            ap.error(f"unknown recordings {', '.join(unknown)}; expected some of {', '.join(NAMES)}")
        recordings = Path(args.recordings)
        jobs = [(recordings / SHOTS[n][0] if SHOTS[n][0] else None, Path(args.out) / f"viewer_{n}.png", SHOTS[n][1],
                 SHOTS[n][2] if SHOTS[n][0] is None else None) for n in NAMES if n in only]
    else:
        jobs = [(Path(args.recording), Path(args.png), tuple(args.click), None)]
    try:
        from playwright.sync_api import Error as PlaywrightError
        from playwright.sync_api import sync_playwright
    except ImportError:
        print("viewer_screenshots: playwright is missing (.venv/bin/pip install playwright)", file=sys.stderr)
        return 2
    if not shutil.which(args.chromium):
        print(f"viewer_screenshots: {args.chromium} is missing (apt-get install -y chromium)", file=sys.stderr)
        return 2
    if args.examples:
        failed = make(only, recordings)
        if failed:
            print(f"viewer_screenshots: {failed}", file=sys.stderr)
            return 2
    missing = [str(rrd) for rrd, _, _, _ in jobs if rrd is not None and not rrd.is_file()]
    if missing:
        print(f"viewer_screenshots: no {', '.join(missing)}", file=sys.stderr)
        return 2
    for _, png, _, _ in jobs:
        png.parent.mkdir(parents=True, exist_ok=True)
    # Ctrl-C and SIGTERM unwind through the finally blocks that stop the servers (SIGINT too when
    # started in the background, where the shell leaves it ignored).
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=args.chromium, args=CHROMIUM_ARGS)
        try:
            for rrd, png, clicks, live in jobs:
                try:
                    s = screenshot(browser, rrd, png, args.size, args.timeout, clicks, live and live[0])
                except TimeoutError as e:
                    print(f"viewer_screenshots: {e}", file=sys.stderr)
                    return 1
                shown = png.resolve().relative_to(ROOT) if png.resolve().is_relative_to(ROOT) else png
                print(f"{shown}  {s:5.1f} s  {png.stat().st_size / 1e3:.0f} kB", flush=True)
        finally:
            with contextlib.suppress(PlaywrightError):  # after Ctrl-C the browser may be gone already
                browser.close()
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt:
        print("viewer_screenshots: interrupted (servers stopped)", file=sys.stderr)
        sys.exit(130)
