"""A progress line on stderr while numba compiles the core's kernels.

A cold cache (a fresh install, or the first run after an edit of ``common/``,
``common.jit``) means half a minute of compiling on two cores before a command's
real work. ``Compiling`` says so instead of staying silent: from ``after_s`` on,
which stage of the command's list it is in, how many functions numba has
compiled so far and for how long, rewritten in place on a terminal and one
line every ``every_s`` seconds in a log. It listens to numba's own compile
events (``numba.core.event``), which fire only for a real compile: loading
from the cache stays quiet. Without numba, or with ``quiet``, it prints nothing;
``names`` lists what was compiled either way (with numba).
"""

from __future__ import annotations

import sys
import threading
import time
from types import TracebackType
from typing import Any, TextIO

from common.jit import ENABLED, cache_dir

if ENABLED:
    from numba.core import event as numba_event

    Listener: Any = numba_event.Listener
else:  # pragma: no cover - numba is a dependency

    class Listener:  # type: ignore[no-redef]
        pass


class _Counter(Listener):  # type: ignore[misc]
    """Counts the functions numba compiles (nested compiles included), and names them."""

    def __init__(self) -> None:
        self.started = 0
        self.finished = 0
        self.names: list[str] = []

    def on_start(self, event: Any) -> None:
        self.started += 1
        self.names.append(event.data["dispatcher"].py_func.__name__)

    def on_end(self, event: Any) -> None:
        self.finished += 1


class Compiling:
    """``with Compiling("teleop run") as c: c.stage("a side's tick", 1, 2); ...``

    ``what``: who is compiling, the line's prefix; ``stream``: default stderr;
    ``after_s``: silent until then (a warm cache loads in well under a second)."""

    def __init__(
        self, what: str, *, quiet: bool = False, stream: TextIO | None = None, after_s: float = 2.0,
        every_s: float = 15.0,
    ) -> None:  # fmt: skip
        self.what = what
        self.quiet = quiet or not ENABLED
        self.stream = stream if stream is not None else sys.stderr
        self.after_s = after_s
        self.every_s = every_s
        self.label = ""
        self.at = (0, 0)
        self.counter = _Counter()
        self.shown = False
        self._t0 = 0.0
        self._done = threading.Event()
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())

    def stage(self, label: str, i: int, n: int) -> None:
        """Entering stage ``i`` of ``n``, named ``label``."""
        with self._lock:
            self.label, self.at = label, (i, n)

    @property
    def compiled(self) -> int:
        """Functions numba compiled so far inside this block."""
        return self.counter.finished

    @property
    def names(self) -> list[str]:
        """The Python names of the functions numba began to compile inside this block, in order."""
        return self.counter.names

    def line(self, now: float) -> str:
        i, n = self.at
        where = f" [{i}/{n} {self.label}]" if n else ""
        return (f"{self.what}: compiling kernels{where}: {self.counter.finished} functions, "
                f"{now - self._t0:.0f} s (once per install or edit of common/; cached after)")  # fmt: skip

    def __enter__(self) -> Compiling:
        self._t0 = time.monotonic()
        if ENABLED:
            numba_event.register("numba:compile", self.counter)
        if self.quiet:
            return self
        self._thread = threading.Thread(target=self._report, name="compile-progress", daemon=True)
        self._thread.start()
        return self

    def _report(self) -> None:
        if self._done.wait(self.after_s):
            return
        last = -self.every_s
        while True:
            now = time.monotonic()
            if self.counter.started and (self._tty or now - last >= self.every_s):
                with self._lock:
                    text = self.line(now)
                self._write(("\r" + text + "\x1b[K") if self._tty else text + "\n")
                self.shown, last = True, now
            if self._done.wait(1.0):
                return

    def _write(self, text: str) -> None:
        try:
            self.stream.write(text)
            self.stream.flush()
        except (OSError, ValueError):  # a closed stream: the command goes on without its progress line
            pass

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        if ENABLED:
            numba_event.unregister("numba:compile", self.counter)
        if self.quiet:
            return
        self._done.set()
        if self._thread is not None:
            self._thread.join()
        if self.shown:
            took = time.monotonic() - self._t0
            end = "\r\x1b[K" if self._tty else ""
            self._write(f"{end}{self.what}: {self.compiled} kernel functions compiled in {took:.0f} s "
                        f"(cache: {cache_dir()})\n")  # fmt: skip
