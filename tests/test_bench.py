"""``teleop bench --json`` prints every figure it promises (values are machine-dependent: not asserted)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_bench_json_has_every_figure() -> None:
    r = subprocess.run([sys.executable, "-m", "teleop", "bench", "--json", "--steps", "200", "--duration", "1",
                        "--repeats", "1"], cwd=ROOT, capture_output=True, text=True, timeout=300)  # fmt: skip
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert set(doc["step_cost"]) == {"anfis-dob", "anfis", "dob", "rbf", "pid", "nominal"}
    assert doc["step_cost"]["pid"]["master"]["median_us"] > 0
    assert doc["offline"]["realtime_factor"] > 0
    assert doc["sweep"]["sim_s_per_s"] > 0 and doc["sweep"]["cores"] >= 1
    for role in ("master", "slave"):
        assert 0 < doc["startup_s"][role]["warm"] < 30  # the process started and ticked
