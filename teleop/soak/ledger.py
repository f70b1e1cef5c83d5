"""Where every sequence number went: a per-packet ledger of one direction of a run.

Pure. Inputs are the arrays the processes' trace files hold, joined on the
sequence number (a sender's tick index), over every instance of each
process (a soak kills and restarts them). Each published sequence number
falls into exactly one category, tried in this order:

- ``arrived``: a receiver instance logged it as valid (checksum, kind, run,
  timing); stale and duplicate ones are in here, superseded by newer ones;
- ``dropped``: the channel's model dropped it (by cause: loss, queue_full,
  before_origin);
- ``corrupted``: the channel corrupted its only copy, so the receiver's checksum
  rejected it;
- ``due_after_end``: the channel held it back because it was due after the run;
- ``lost_in_fault``: its event time (release time if the channel logged it,
  else its send time seq * dt) lies inside a fault window (a process was
  killed, and its last trace batch and what it had in flight went with it);
- ``unaccounted``: none of these; a correct run has none.

"Published" is the union of what the senders' traces hold and what any
channel instance logged (a killed sender's last batch is in neither only if
it never left the process).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from channel.fates import CAUSES


def _ints(a: np.ndarray | Sequence[float]) -> np.ndarray:
    return np.asarray(a, dtype=float).astype(np.int64)


def classify(
    sent: Sequence[np.ndarray],
    fates: Sequence[dict[str, np.ndarray]],
    arrived: Sequence[np.ndarray],
    windows: Sequence[tuple[float, float, str]],
    dt: float,
    end_s: float,
) -> dict[str, Any]:
    """The ledger of one direction.

    sent: per sender instance, the sequence numbers it logged, (N_i,).
    fates: per channel instance, its fate columns ``seq``, ``arrival_s`` [s],
    ``delay_s`` [s], ``cause`` (index into CAUSES), ``corrupted`` (0/1), (M_i,) each.
    arrived: per receiver instance, the sequence numbers it logged as valid.
    windows: (t0, t1, label) run-time intervals [s] of faults.
    dt: the sender's period [s]; end_s: the run's end [s].
    """
    n_max = round(end_s / dt) + 1
    f_seq = np.concatenate([_ints(f["seq"]) for f in fates]) if fates else np.empty(0, np.int64)
    cols = {c: np.concatenate([np.asarray(f[c], dtype=float) for f in fates]) if fates else np.empty(0)
            for c in ("arrival_s", "delay_s", "cause", "corrupted")}  # fmt: skip
    genuine = (f_seq >= 0) & (f_seq < n_max)
    pub = np.union1d(np.concatenate([_ints(s) for s in sent]) if sent else np.empty(0, np.int64), f_seq[genuine])
    got = np.isin(pub, np.concatenate([_ints(a) for a in arrived]) if arrived else np.empty(0, np.int64))
    # The channel's record of each published seq: the last instance's, the last record (duplicates
    # are not logged; a seq is in two instances only if a sender re-sent it, which senders never do).
    order = np.argsort(f_seq, kind="stable")
    fs = f_seq[order]
    last = np.searchsorted(fs, pub, side="right") - 1
    has = (last >= 0) & (fs[np.maximum(last, 0)] == pub) if len(fs) else np.zeros(len(pub), bool)
    idx = order[np.maximum(last, 0)] if len(fs) else np.zeros(len(pub), np.int64)

    def col(name: str, fill: float) -> np.ndarray:
        return np.where(has, cols[name][idx], fill) if len(fs) else np.full(len(pub), fill)

    cause, corrupted = col("cause", -1.0).astype(int), col("corrupted", 0.0)
    due = col("arrival_s", np.nan) + col("delay_s", np.nan)
    event_t = np.where(has & (cause == 0), due, pub * dt)
    left = ~got
    out: dict[str, Any] = {"published": len(pub), "arrived": int(got.sum())}
    dropped = {}
    for i, c in enumerate(CAUSES[1:], start=1):
        m = left & (cause == i)
        if m.any():
            dropped[c] = int(m.sum())
        left &= ~m
    out["dropped"] = dropped
    m = left & has & (cause == 0) & (corrupted > 0)
    out["corrupted"] = int(m.sum())
    left &= ~m
    m = left & has & (cause == 0) & (due > end_s)
    out["due_after_end"] = int(m.sum())
    left &= ~m
    faults: dict[str, int] = {}
    for t0, t1, label in windows:
        m = left & (event_t >= t0) & (event_t <= t1)
        if m.any():
            faults[label] = faults.get(label, 0) + int(m.sum())
        left &= ~m
    out["lost_in_fault"] = faults
    out["unaccounted"] = int(left.sum())
    out["unaccounted_examples"] = [
        {"seq": int(s), "channel_logged": bool(h), "event_t": float(t)}
        for s, h, t in zip(pub[left][:10], has[left][:10], event_t[left][:10])
    ]
    return out
