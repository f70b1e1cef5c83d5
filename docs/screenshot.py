"""Make the README's picture of a live run: a screenshot of Rerun's web viewer, ``docs/img/live-run.png``.

It runs ``teleop run`` (channel, slave and master as three real-time processes on Zenoh) for ``--duration``
seconds and saves the run's merged Rerun recording, serves that recording with ``rerun --serve-web`` on free
localhost ports, opens the viewer in headless Chromium (WebGL2 through the SwiftShader software renderer),
waits until the whole recording is in and the picture has stopped changing, and saves a screenshot. The views
are the run's own (the arms; task position, joint angle, force, DOB, one-way delay, channel energy and loop
timing over time); the viewer's side, time and top panels are folded away so that the views fill the picture.

Run it from a checkout, in the project's environment, after ``teleop warm``:

    .venv/bin/python docs/screenshot.py                         # writes docs/img/live-run.png
    .venv/bin/python docs/screenshot.py --duration 10 --out /tmp/live.png --size 1600x1000

It needs Chromium (Debian: ``apt-get install chromium``; another binary with ``--browser``) and the ``rerun``
command of the project's rerun-sdk. It takes about two minutes on 2 cores: half a minute for the run, the rest
for the software-rendered viewer to take in the recording.
"""

from __future__ import annotations

import argparse
import base64
import contextlib
import fcntl
import json
import os
import select
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.parse
import urllib.request
from pathlib import Path

from teleop.live.supervisor import free_port, kill_group

REPO = Path(__file__).resolve().parents[1]
DEFAULT_OUT = REPO / "docs" / "img" / "live-run.png"

# The viewer takes in the recording between frames, and a software-rendered frame costs in proportion to its
# pixels: in a small window the recording loads about five times faster; the picture is taken after a resize.
LOAD_SIZE = (400, 250)
SHOT_EVERY = 2.0  # [s] between the screenshots compared to tell that the viewer has settled
SETTLED_SHOTS = 3  # this many identical screenshots in a row: the recording is in and drawn

# Shows whether the viewer's app has started, failed or crashed (its page sets window._handle once started,
# and writes a failure into #center_text).
VIEWER_STATE_JS = """(() => {
  const h = window._handle, c = document.getElementById("center_text");
  if (h) return h.has_panicked() ? "crashed: " + h.panic_message() : "started";
  if (c && c.classList.contains("visible") && !c.innerText.trim().startsWith("Loading"))
    return "failed: " + c.innerText.trim();
  return "loading";
})()"""

# Folds the viewer's panels away, whatever the recording's blueprint says, so that its views fill the picture;
# the top bar goes too: under a software renderer it carries a warning badge that a user's viewer does not show.
FOLD_PANELS_JS = """(() => {
  const h = window._handle;
  for (const p of ["blueprint", "selection", "time"]) h.override_panel_state(p, "collapsed");
  h.override_panel_state("top", "hidden");
})()"""


class StepError(Exception):
    """A step failed; the message says which and why."""


def find_tools(browser: str | None) -> tuple[str, str]:
    """Chromium's and Rerun's command lines, or a StepError saying what to install."""
    chromium = browser or shutil.which("chromium") or shutil.which("chromium-browser")
    if not chromium or not shutil.which(chromium):
        raise StepError(f"Chromium not found{f' at {browser}' if browser else ''}: install it "
                        "(Debian: apt-get install chromium) or name one with --browser")  # fmt: skip
    # The project's rerun-sdk puts its CLI beside the interpreter; a PATH one may be another version.
    rerun = Path(sys.executable).parent / "rerun"
    found = str(rerun) if rerun.exists() else shutil.which("rerun")
    if not found:
        raise StepError("the rerun command is not found: run this with the project's Python (pip install -e .)")
    return chromium, found


def tail(path: Path, chars: int = 2000) -> str:
    return path.read_text(errors="replace")[-chars:] if path.exists() else ""


def record(duration: float, work: Path) -> Path:
    """A live run of ``duration`` s; the path of its merged recording."""
    rrd, out, log = work / "live.rrd", work / "run", work / "run.log"
    print(f"screenshot: recording a {duration:g} s live run ...", flush=True)
    cmd = [sys.executable, "-m", "teleop", "run", "--duration", str(duration), "--rerun", "save", str(rrd),
           "--out", str(out)]  # fmt: skip
    with log.open("wb") as f:
        p = subprocess.Popen(cmd, cwd=REPO, stdin=subprocess.DEVNULL, stdout=f, stderr=subprocess.STDOUT)
    try:
        code = p.wait()
    except KeyboardInterrupt:
        # teleop run stops its three processes itself on SIGINT; killing it instead would orphan them.
        p.send_signal(signal.SIGINT)
        p.wait()
        raise
    if code != 0 or not rrd.exists():
        raise StepError(f"teleop run failed (exit {code}); its output ends:\n{tail(log)}")
    return rrd


def answers(web: int, grpc: int) -> bool:
    """Whether the viewer's page is served on port ``web`` and its gRPC proxy listens on ``grpc``."""
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=1) as page:
            page.read(1)
        with socket.create_connection(("127.0.0.1", grpc), timeout=1):
            return True
    except OSError:
        return False


def serve(rerun: str, rrd: Path, work: Path) -> tuple[subprocess.Popen, str]:
    """Rerun's web viewer serving ``rrd``, once it answers: (its process, the viewer's URL)."""
    grpc, web, log = free_port(), free_port(), work / "rerun.log"
    cmd = [rerun, str(rrd), "--serve-web", "--bind", "127.0.0.1", "--port", str(grpc), "--web-viewer-port", str(web)]
    with log.open("wb") as f:
        p = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=f, stderr=subprocess.STDOUT, start_new_session=True)
    deadline = time.monotonic() + 30
    while not answers(web, grpc):
        if p.poll() is not None or time.monotonic() > deadline:
            kill_group(p)
            why = f"exited ({p.returncode})" if p.returncode is not None else "did not answer within 30 s"
            raise StepError(f"rerun --serve-web {why}; its output ends:\n{tail(log)}")
        time.sleep(0.2)
    source = urllib.parse.quote(f"rerun+http://127.0.0.1:{grpc}/proxy", safe="")
    return p, f"http://127.0.0.1:{web}/?url={source}"


class Chromium:
    """Headless Chromium driven through its DevTools protocol on a pipe (``--remote-debugging-pipe``: commands
    in on fd 3, replies out on fd 4, each a JSON text ended by a NUL), which needs no websocket client."""

    def __init__(self, binary: str, work: Path, size: tuple[int, int]) -> None:
        profile = work / "chromium-profile"
        profile.mkdir()
        flags = ["--headless", "--disable-gpu", "--use-gl=angle", "--use-angle=swiftshader",
                 "--enable-unsafe-swiftshader", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run", "--no-default-browser-check", "--hide-scrollbars",
                 "--mute-audio", f"--user-data-dir={profile}", f"--window-size={size[0]},{size[1]}",
                 "--remote-debugging-pipe"]  # fmt: skip
        if os.geteuid() == 0:
            flags.append("--no-sandbox")  # Chromium refuses to start its sandbox as root
        cmd_r, self._cmd_w = os.pipe()
        self._out_r, out_w = os.pipe()

        def child_fds() -> None:
            # Copies above fd 4 first, so that putting one pipe end on 3 cannot close the other.
            a = fcntl.fcntl(cmd_r, fcntl.F_DUPFD_CLOEXEC, 10)
            b = fcntl.fcntl(out_w, fcntl.F_DUPFD_CLOEXEC, 10)
            os.dup2(a, 3)
            os.dup2(b, 4)

        self.log = work / "chromium.log"
        with self.log.open("wb") as f:
            # close_fds=False keeps fds 3 and 4; every other fd of ours is close-on-exec anyway (PEP 446).
            self.proc = subprocess.Popen([binary, *flags, "about:blank"], stdin=subprocess.DEVNULL, stdout=f,
                                         stderr=subprocess.STDOUT, preexec_fn=child_fds, close_fds=False,
                                         start_new_session=True)  # fmt: skip
        os.close(cmd_r)
        os.close(out_w)
        self._buf, self._id, self.session = b"", 0, None

    def _message(self, timeout: float) -> dict:
        deadline = time.monotonic() + timeout
        while b"\0" not in self._buf:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([self._out_r], [], [], left)[0]:
                raise StepError(f"Chromium did not answer within {timeout:.0f} s")
            chunk = os.read(self._out_r, 1 << 20)
            if not chunk:
                raise StepError(f"Chromium exited ({self.proc.poll()}); its output ends:\n{tail(self.log)}")
            self._buf += chunk
        text, self._buf = self._buf.split(b"\0", 1)
        return json.loads(text)

    def call(self, method: str, timeout: float = 180, **params: object) -> dict:
        """One DevTools command on the page (or on the browser before ``open``); its result."""
        self._id += 1
        msg = {"id": self._id, "method": method, "params": params}
        if self.session:
            msg["sessionId"] = self.session
        os.write(self._cmd_w, json.dumps(msg).encode() + b"\0")
        while True:
            reply = self._message(timeout)  # events (no id) are not asked for, and skipped
            if reply.get("id") == self._id:
                if "error" in reply:
                    raise StepError(f"Chromium: {method}: {reply['error'].get('message')}")
                return reply["result"]

    def open(self, size: tuple[int, int]) -> None:
        """A new tab of ``size`` CSS pixels, which later calls go to."""
        target = self.call("Target.createTarget", url="about:blank")["targetId"]
        self.session = self.call("Target.attachToTarget", targetId=target, flatten=True)["sessionId"]
        self.resize(size)

    def resize(self, size: tuple[int, int]) -> None:
        self.call("Emulation.setDeviceMetricsOverride", width=size[0], height=size[1], deviceScaleFactor=1,
                  mobile=False)  # fmt: skip

    def evaluate(self, expression: str) -> object:
        r = self.call("Runtime.evaluate", expression=expression, returnByValue=True)
        if "exceptionDetails" in r:
            raise StepError(f"Chromium: script failed: {r['exceptionDetails'].get('text')}")
        return r["result"].get("value")

    def png(self) -> bytes:
        return base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])

    def close(self) -> None:
        self.session = None  # Browser.close is a command to the browser, not to the page
        with contextlib.suppress(StepError, OSError):
            self.call("Browser.close", timeout=10)
        kill_group(self.proc)
        os.close(self._cmd_w)
        os.close(self._out_r)


def wait_started(tab: Chromium, deadline: float) -> None:
    """Until the viewer's app runs in the page (its wasm is loaded and compiled)."""
    while time.monotonic() < deadline:
        state = tab.evaluate(VIEWER_STATE_JS)
        if state == "started":
            return
        if state != "loading":
            raise StepError(f"the Rerun web viewer {state}")
        time.sleep(1)
    raise StepError("the Rerun web viewer did not start in time (see --timeout)")


def wait_settled(tab: Chromium, deadline: float) -> bytes:
    """Screenshots until SETTLED_SHOTS in a row are identical; the last one."""
    shots: list[bytes] = []
    while time.monotonic() < deadline:
        time.sleep(SHOT_EVERY)
        shots = [*shots[-(SETTLED_SHOTS - 1) :], tab.png()]
        if len(shots) == SETTLED_SHOTS and len(set(shots)) == 1:
            return shots[-1]
    raise StepError("the Rerun web viewer was still changing at the deadline (see --timeout)")


def screenshot(chromium: str, url: str, work: Path, size: tuple[int, int], timeout: float) -> bytes:
    """The viewer at ``url`` once it shows the whole recording, as a PNG of ``size`` pixels."""
    print("screenshot: loading the recording into the web viewer (software-rendered, slow) ...", flush=True)
    deadline = time.monotonic() + timeout
    tab = Chromium(chromium, work, LOAD_SIZE)
    try:
        tab.open(LOAD_SIZE)
        tab.call("Page.navigate", url=url)
        wait_started(tab, deadline)
        tab.evaluate(FOLD_PANELS_JS)
        wait_settled(tab, deadline)
        tab.resize(size)
        return wait_settled(tab, deadline)
    finally:
        tab.close()


def size_arg(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT, e.g. 1280x800, got {text!r}") from None
    if w < 200 or h < 150:
        raise argparse.ArgumentTypeError(f"{text}: too small for the viewer")
    return w, h


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help="the PNG to write (default: docs/img/live-run.png)")
    ap.add_argument("--duration", type=float, default=15.0, help="length of the live run [s] (default: 15)")
    ap.add_argument("--size", type=size_arg, default=(1280, 800),
                    help="viewer size in pixels, WIDTHxHEIGHT; the PNG's size (default: 1280x800)")  # fmt: skip
    ap.add_argument("--timeout", type=float, default=600.0,
                    help="give up if the viewer has not settled after this many s (default: 600)")  # fmt: skip
    ap.add_argument("--browser", help="the Chromium binary (default: chromium on PATH)")
    args = ap.parse_args(argv)
    if args.duration <= 0:
        ap.error("--duration must be positive")
    started = time.monotonic()
    try:
        chromium, rerun = find_tools(args.browser)
        with tempfile.TemporaryDirectory(prefix="teleop-screenshot-") as tmp:
            work = Path(tmp)
            rrd = record(args.duration, work)
            viewer, url = serve(rerun, rrd, work)
            try:
                png = screenshot(chromium, url, work, args.size, args.timeout)
            finally:
                kill_group(viewer)
    except StepError as e:
        print(f"screenshot: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("screenshot: interrupted; nothing written", file=sys.stderr)
        return 130
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_bytes(png)
    print(f"screenshot: wrote {args.out} ({len(png) // 1024} KiB) in {time.monotonic() - started:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
