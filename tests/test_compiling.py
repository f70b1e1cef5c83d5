"""The progress line while numba compiles: shown for a real compile, silent for a cached one or with quiet."""

from __future__ import annotations

import io
import os
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numba
import pytest

from common.config import Config
from common.jit import python_mode
from common.runtime.compiling import Compiling

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(python_mode(), reason="no numba: nothing compiles")


def _compile_one(n: int) -> None:
    """A function numba has not seen: each call of this helper compiles a new one."""
    f = numba.njit(lambda x: x + n)
    assert f(1) == 1 + n


def test_a_compile_shows_its_stage_count_and_end() -> None:
    out = io.StringIO()
    with Compiling("teleop test", stream=out, after_s=0.0, every_s=0.0) as c:
        c.stage("the tiny kernel", 1, 2)
        _compile_one(1)
        time.sleep(1.3)  # the line is written once a second
        c.stage("another", 2, 2)
        _compile_one(2)
    text = out.getvalue()
    assert c.compiled >= 2
    assert "teleop test: compiling kernels [1/2 the tiny kernel]:" in text
    assert "(once per install or edit of common/; cached after)" in text
    last = text.strip().splitlines()[-1]
    assert last.startswith(f"teleop test: {c.compiled} kernel functions compiled in ")
    assert "cache: " in last


def test_quiet_and_short_blocks_print_nothing() -> None:
    out = io.StringIO()
    with Compiling("teleop test", stream=out, quiet=True, after_s=0.0, every_s=0.0):
        _compile_one(3)
        time.sleep(1.2)
    assert out.getvalue() == ""
    with Compiling("teleop test", stream=out, after_s=30.0) as c:  # done before after_s: not worth a line
        _compile_one(4)
    assert c.compiled >= 1
    assert out.getvalue() == ""


def test_no_compile_no_line() -> None:
    """A block that only calls compiled code (a warm cache) stays silent however long it takes."""
    f = numba.njit(lambda x: 2 * x)
    f(1)
    out = io.StringIO()
    with Compiling("teleop test", stream=out, after_s=0.0, every_s=0.0) as c:
        f(2)
        time.sleep(1.2)
    assert c.compiled == 0
    assert out.getvalue() == ""


def test_warm_runs_only_what_the_command_needs(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """A live run's warm-up never builds the offline loop, an offline one never a side's tick;
    once done, it is not done again on the same cache."""
    import teleop.warm as w

    monkeypatch.setenv("TELEOP_NUMBA_CACHE", str(tmp_path))  # where the done markers go (numba's cache stays)
    (tmp_path / w.cache_dir().name).mkdir()
    calls: list[str] = []
    monkeypatch.setattr(w, "simulate", lambda *a, **k: calls.append("offline loop") or w.simulate_stepwise(*a, **k))
    monkeypatch.setattr(w, "prime", lambda side: calls.append(f"prime {side.role}"))
    w.warm(need="live", quiet=True)
    assert calls == ["prime master", "prime slave"]
    calls.clear()
    w.warm(need="sim", quiet=True)
    assert calls == ["offline loop"] * len(w.CONTROLLERS)
    with pytest.raises(ValueError, match="need: one of live, sim, all"):
        w.warm(need="everything")
    calls.clear()
    sensorless = replace(Config(), coupling=replace(Config().coupling, architecture="tdpa", force_source="estimated"))
    w.done_marker("sim").unlink()
    w.warm(sensorless, need="sim", quiet=True)  # only the controllers with a DOB can run it
    assert calls == ["offline loop"] * 2
    calls.clear()
    w.warm(need="live", quiet=True)
    w.warm(need="sim", quiet=True)
    assert calls == []  # both done on this cache
    w.done_marker("live").unlink()
    w.done_marker("all").touch()  # what `teleop warm` leaves: every need is done
    w.warm(need="live", quiet=True)
    assert calls == []
    assert w.done_marker("live").name.startswith("warm-live-numba" + numba.__version__)


HANDOVER = """
import sys
from common.config import Config
from common.runtime.compiling import Compiling
from teleop.warm import warm

with Compiling("test", quiet=True) as compiling:
    warm(Config(), need=sys.argv[1], quiet=True)
print(" ".join(compiling.names))
"""


@pytest.mark.slow
def test_side_control_compiles_in_another_process_and_is_handed_over(
    compiled_kernels: list[str], tmp_path: Path
) -> None:
    """A cold warm-up: ``side_control`` is compiled by the forked process only, and this one
    loads it from the cache for the live tick and the offline loop (a signature that differed
    would compile it here again). The session's own warm-up shows it when it was cold (a fresh
    clone, CI); on a warm cache, a live warm-up on an empty one does."""
    here = compiled_kernels
    if not here:
        env = {**os.environ, "TELEOP_NUMBA_CACHE": str(tmp_path / "kernels")}
        r = subprocess.run([sys.executable, "-c", HANDOVER, "live"], cwd=ROOT, env=env, capture_output=True,
                           text=True, timeout=900)  # fmt: skip
        assert r.returncode == 0, r.stderr
        here = r.stdout.split()
    assert "side_advance" in here and "side_step" in here  # compiled cold, here
    assert "side_control" not in here
