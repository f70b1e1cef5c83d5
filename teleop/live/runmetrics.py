"""Turn the files a live run leaves behind into the same metrics as ``teleop sim``.

Master and slave each write ``<role>.ticks.trace`` (one row per executed
tick, with its tick index k) and ``<role>.rx.trace``, and the channel writes
``channel.<dir>.trace`` (seq, arrival and applied delay of every packet). The two sides' rows are joined
on k, so every metric compares the two arms at the same instant, exactly as
offline. Transport latency is joined on the sequence number: what a receiver
measured minus what the channel applied is what Zenoh and the scheduler added.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from channel.fates import load_channel_trace
from common.config import Config
from common.runtime.sideloop import load_side_trace
from common.runtime.stats import summary
from common.sim.metrics import compute
from common.sim.result import SimResult, split_columns


def transport_extra_us(rx_seq: np.ndarray, rx_delay: np.ndarray, ch_seq: np.ndarray, ch_delay: np.ndarray) -> dict:
    """Measured one-way delay minus the applied delay, per packet seen by both [us]."""
    applied = dict(zip(ch_seq.tolist(), ch_delay.tolist()))
    extra = [1e6 * (d - applied[s]) for s, d in zip(rx_seq.tolist(), rx_delay.tolist()) if s in applied]
    return summary(extra)


def live_metrics(cfg: Config, out: Path, controller: str, seed: int, processes: dict[str, Any]) -> dict[str, Any]:
    """Tracking metrics of a finished live run, plus transport latency."""
    m, s, ch = load_side_trace(out, "master"), load_side_trace(out, "slave"), load_channel_trace(out)
    common_k, im, is_ = np.intersect1d(m["k"], s["k"], return_indices=True)
    dt = cfg.sim.dt
    master_rows, slave_rows = m["rows"][im], s["rows"][is_]
    refs = m["refs"][im]
    diverged = any(processes.get(r, {}).get("exit_code") == 3 for r in ("master", "slave"))
    result = SimResult(
        controller=controller,
        seed=seed,
        t=common_k * dt,
        xd=refs[:, :2],
        dxd=refs[:, 2:],
        master=split_columns(master_rows, refs),
        slave=split_columns(slave_rows, s["refs"][is_]),
        delays_m2s=np.column_stack([ch["m2s_arrival"], ch["m2s_delay"]]).reshape(-1, 2),
        delays_s2m=np.column_stack([ch["s2m_arrival"], ch["s2m_delay"]]).reshape(-1, 2),
        channel={d: processes.get("channel", {}).get("directions", {}).get(d, {}) for d in ("m2s", "s2m")},
        receivers={r: processes.get(r, {}).get("packets", {}) for r in ("master", "slave")},
        safety={r: processes.get(r, {}).get("safety", {}) for r in ("master", "slave")},
        diverged=diverged,
        diverged_reason="a side reported a non-finite state" if diverged else None,
        steps=len(common_k),
    )
    metrics = compute(cfg, result)
    metrics.pop("channel")
    metrics.pop("receivers")
    metrics.pop("safety")
    metrics["ticks_in_both"] = len(common_k)
    metrics["transport_extra_latency_us"] = {
        "m2s": transport_extra_us(s["rx_seq"], s["rx_delay"], ch["m2s_seq"], ch["m2s_delay"]),
        "s2m": transport_extra_us(m["rx_seq"], m["rx_delay"], ch["s2m_seq"], ch["s2m_delay"]),
    }
    return metrics
