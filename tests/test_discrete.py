"""common.control.discrete is scipy.signal.cont2discrete bit for bit; the processes start without scipy.signal/stats."""

from __future__ import annotations

import itertools
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import cont2discrete

from common.control.discrete import METHODS, ss_discretize, tf_discretize

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("method", METHODS)
def test_the_q_filters_are_scipys_bit_for_bit(method: str) -> None:
    for ta, tb, dt in itertools.product((0.005, 0.003, 0.2), (0.001, 0.002, 0.005), (0.0005, 0.001, 0.01)):
        num, den, _ = cont2discrete(([1.0], [ta * tb, ta + tb, 1.0]), dt, method=method)
        ours = tf_discretize([1.0], [ta * tb, ta + tb, 1.0], dt, method)
        for theirs, mine in zip((num, den), ours):
            assert theirs.shape == mine.shape and np.array_equal(theirs, mine), (ta, tb, dt, theirs, mine)
    # a numerator with a zero, of lower order, and an unnormalized denominator
    num, den, _ = cont2discrete(([0.3, 2.0], [4.0, 0.7, 9.0]), 0.002, method=method)
    mine = tf_discretize([0.3, 2.0], [4.0, 0.7, 9.0], 0.002, method)
    assert all(np.array_equal(a, b) for a, b in zip((num, den), mine))


@pytest.mark.parametrize("method", METHODS)
def test_the_impedance_discretization_is_scipys_bit_for_bit(method: str) -> None:
    for k, b, h in ((100.0, 10.0, 1.0), (50.0, 5.0, 2.0), (400.0, 1.0, 0.5)):
        a = np.array([[0.0, 1.0], [-k / h, -b / h]])
        bm = np.array([[0.0], [1.0 / h]])
        theirs = cont2discrete((a, bm, np.eye(2), np.zeros((2, 1))), 0.001, method=method)[:4]
        mine = ss_discretize(a, bm, np.eye(2), np.zeros((2, 1)), 0.001, method)
        assert all(np.array_equal(x, y) for x, y in zip(theirs, mine)), method


def test_bad_input_is_refused_with_a_clear_error() -> None:
    with pytest.raises(ValueError, match="method"):
        tf_discretize([1.0], [1.0, 1.0], 0.001, "tustin2")
    with pytest.raises(ValueError, match="proper"):
        tf_discretize([1.0, 0.0, 0.0], [1.0, 1.0], 0.001, "zoh")
    with pytest.raises(ValueError, match="proper"):
        tf_discretize([1.0], [0.0, 1.0], 0.001, "zoh")


@pytest.mark.parametrize("module", ["master.process", "slave.process", "channel.process"])
def test_the_processes_start_without_scipy_signal_or_stats_or_rerun(module: str) -> None:
    """Importing scipy.signal or scipy.stats costs a real-time process ~2 s of start-up here, and
    Rerun 0.6-1.0 s, which a ``--no-rerun`` process (a log without sinks) must not pay."""
    code = (f"import sys, {module}; from common.runtime.live_log import LiveLog; LiveLog('slave', 'r', None, None); "
            "print(sorted(m for m in ('scipy.signal', 'scipy.stats', 'rerun') if m in sys.modules))")  # fmt: skip
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]", r.stdout


def test_a_side_process_does_not_load_scipy_special_which_only_the_channel_uses() -> None:
    code = "import sys, slave.process; print('scipy.special' in sys.modules)"
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "False", (r.stdout, r.stderr)
