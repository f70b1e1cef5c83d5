"""The live operator's input for the master process: a gamepad, a mouse, or a script.

Each source has ``poll(t) -> (u_x, u_y) | None``: the reading in [-1, 1]^2
(+x right, +y up), or None while there is no live input (then the master's
hand model drives, ``coupling.human.model = "device"``). Sources:

- ``evdev:PATH``: a Linux input device (``/dev/input/eventN`` or a
  ``/dev/input/by-id/...-event-joystick`` link), read without any library:
  24-byte ``struct input_event`` records, applied at each ``SYN_REPORT``. A
  gamepad's left stick (``ABS_X``, ``ABS_Y``; its range from the
  ``EVIOCGABS`` ioctl, or +-32767 where the file is no device) or a mouse
  (``REL_X``, ``REL_Y``, integrated, ``MOUSE_COUNTS`` counts for full scale).
  A device that disappears (unplugged) reads None and is reopened once a
  second; after ``SYN_DROPPED`` (the kernel's buffer overran) the partial
  frame is skipped and the stick's position read back from the kernel.
- ``script:FILE``: a CSV of ``t,u_x,u_y`` rows (run time [s], sorted),
  interpolated linearly; None before the first row and after the last.
- ``auto``: the first joystick, else the first mouse, under
  ``/dev/input/by-id``; none found, or none readable: no live input (said once).
- ``none``: no live input.
"""

from __future__ import annotations

import bisect
import csv
import errno
import fcntl
import math
import os
import struct
import sys
from pathlib import Path

EVENT = struct.Struct("qqHHi")  # struct input_event on 64-bit Linux: timeval, type, code, value
ABSINFO = struct.Struct("6i")  # value, minimum, maximum, fuzz, flat, resolution
EV_SYN, EV_REL, EV_ABS = 0, 2, 3
SYN_REPORT, SYN_DROPPED = 0, 3
ABS_X, ABS_Y = 0, 1
REL_X, REL_Y = 0, 1
MOUSE_COUNTS = 400.0  # mouse counts for a full-scale deflection
DEADZONE = 0.05  # stick deflections below this read as 0
REOPEN_S = 1.0
Reading = tuple[float, float]


def _eviocgabs(axis: int) -> int:
    """_IOR('E', 0x40 + axis, struct input_absinfo)."""
    return (2 << 30) | (ABSINFO.size << 16) | (ord("E") << 8) | (0x40 + axis)


class EvdevInput:
    """A Linux evdev device, polled without blocking."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.fd: int | None = None
        self.buf = b""
        self.ranges = {ABS_X: (-32767, 32767), ABS_Y: (-32767, 32767)}
        self.pending = [0.0, 0.0]  # the state so far, applied at each SYN_REPORT
        self.u: Reading | None = None
        self.lost_at: float | None = None
        self.dropping = False  # after SYN_DROPPED: skip to the next SYN_REPORT, then resync
        self._open()

    def _open(self) -> None:
        self.fd = os.open(self.path, os.O_RDONLY | os.O_NONBLOCK)
        self.buf = b""
        self._sync_axes()

    def _sync_axes(self) -> None:
        """Ranges and current positions of the stick from the kernel (EVIOCGABS): a stick held
        still sends nothing, so its position is read, not waited for."""
        got = 0
        for axis in (ABS_X, ABS_Y):
            try:
                info = ABSINFO.unpack(fcntl.ioctl(self.fd, _eviocgabs(axis), bytes(ABSINFO.size)))
            except OSError:  # not an input device (a FIFO in tests, or a mouse without ABS): keep the default
                continue
            if info[2] > info[1]:
                self.ranges[axis] = (info[1], info[2])
                self.pending[axis] = self._axis(axis, info[0])
                got += 1
        if got == 2:
            self.u = (self.pending[0], self.pending[1])

    def _axis(self, axis: int, value: int) -> float:
        lo, hi = self.ranges[axis]
        v = 2.0 * (value - lo) / (hi - lo) - 1.0
        v = 0.0 if abs(v) < DEADZONE else v
        return max(-1.0, min(1.0, v)) * (-1.0 if axis == ABS_Y else 1.0)  # evdev's y grows downward

    def _event(self, kind: int, code: int, value: int) -> None:
        if kind == EV_SYN and code == SYN_DROPPED:  # the kernel's buffer overran: this frame is partial
            self.dropping = True
            if self.u is not None:
                self.pending = list(self.u)  # forget the partial frame's values
        elif self.dropping:
            if kind == EV_SYN and code == SYN_REPORT:
                self.dropping = False
                self._sync_axes()
        elif kind == EV_ABS and code in (ABS_X, ABS_Y):
            self.pending[code] = self._axis(code, value)
        elif kind == EV_REL and code in (REL_X, REL_Y):  # a mouse: integrate its motion, held at full scale
            step = value / MOUSE_COUNTS * (-1.0 if code == REL_Y else 1.0)
            self.pending[code] = max(-1.0, min(1.0, self.pending[code] + step))
        elif kind == EV_SYN and code == SYN_REPORT:
            self.u = (self.pending[0], self.pending[1])

    def poll(self, t: float) -> Reading | None:
        if self.fd is None:
            if self.lost_at is not None and t - self.lost_at >= REOPEN_S:
                try:
                    self._open()
                    self.lost_at = None
                except OSError:
                    self.lost_at = t
            return None
        try:
            while True:
                chunk = os.read(self.fd, 64 * EVENT.size)
                if not chunk:
                    break
                self.buf += chunk
        except BlockingIOError:
            pass
        except OSError as err:
            if err.errno not in (errno.ENODEV, errno.EIO, errno.EBADF):
                raise
            os.close(self.fd)
            self.fd, self.u, self.lost_at = None, None, t
            return None
        n = len(self.buf) // EVENT.size * EVENT.size
        for _, _, kind, code, value in EVENT.iter_unpack(self.buf[:n]):
            self._event(kind, code, value)
        self.buf = self.buf[n:]  # a partial record waits for its rest
        return self.u

    def describe(self) -> str:
        return f"evdev {self.path}"

    def close(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


class ScriptInput:
    """A scripted operator: ``t,u_x,u_y`` rows, linearly interpolated in run time."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.t: list[float] = []
        self.u: list[Reading] = []
        with path.open(newline="", encoding="utf-8") as f:
            for i, row in enumerate(csv.reader(f), 1):
                if not row or row[0].strip().startswith("#") or (i == 1 and row[0].strip() == "t"):
                    continue
                try:
                    t, ux, uy = (float(v) for v in row)
                except ValueError:
                    raise ValueError(f"{path}:{i}: expected t,u_x,u_y numbers, got {row!r}") from None
                if not all(math.isfinite(v) for v in (t, ux, uy)) or (self.t and t < self.t[-1]):
                    raise ValueError(f"{path}:{i}: times must be finite and sorted, values finite")
                self.t.append(t)
                self.u.append((max(-1.0, min(1.0, ux)), max(-1.0, min(1.0, uy))))
        if not self.t:
            raise ValueError(f"{path}: no rows")

    def poll(self, t: float) -> Reading | None:
        if t < self.t[0] or t > self.t[-1]:
            return None
        i = bisect.bisect_right(self.t, t) - 1
        if i + 1 >= len(self.t) or self.t[i + 1] == self.t[i]:
            return self.u[i]
        a = (t - self.t[i]) / (self.t[i + 1] - self.t[i])
        u0, u1 = self.u[i], self.u[i + 1]
        return (u0[0] + a * (u1[0] - u0[0]), u0[1] + a * (u1[1] - u0[1]))

    def describe(self) -> str:
        return f"script {self.path} ({len(self.t)} rows, {self.t[0]:g} to {self.t[-1]:g} s)"

    def close(self) -> None:
        pass


def find_device(root: Path = Path("/dev/input/by-id")) -> Path | None:
    """The first joystick, else the first mouse, that the system lists."""
    for suffix in ("-event-joystick", "-event-mouse"):
        found = sorted(root.glob(f"*{suffix}")) if root.is_dir() else []
        if found:
            return found[0]
    return None


def open_input(spec: str) -> EvdevInput | ScriptInput | None:
    """The source a ``--input`` value names (raises ValueError with the reason)."""
    kind, _, arg = spec.partition(":")
    if spec == "none":
        return None
    if spec == "auto":
        dev = find_device()
        if dev is None:
            return None
        try:
            return EvdevInput(dev)
        except OSError as err:  # typically no read permission: the user is not in the 'input' group
            print(f"operator input: cannot open {dev}: {err.strerror or err}; the hand model drives", file=sys.stderr)
            return None
    if kind in ("evdev", "script") and arg:
        path = Path(arg)
        try:
            return EvdevInput(path) if kind == "evdev" else ScriptInput(path)
        except OSError as err:
            raise ValueError(f"--input {spec}: {err.strerror or err}") from None
    raise ValueError(f"--input {spec!r}: expected auto, none, evdev:PATH or script:FILE")
