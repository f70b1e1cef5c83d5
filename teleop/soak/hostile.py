"""Malformed and hostile packets, each with the receiver reason it must be rejected for.

Pure: randomness is an argument. ``teleop soak`` throws these at the live
sides; the tests use them too. A well-formed packet forged with the right run
id and a fresh sequence number is *not* here: no receiver can tell it from a
genuine one, which is what Zenoh's authentication and ACL (``teleop secure``)
are for.
"""

from __future__ import annotations

import math
import struct
import zlib

import numpy as np

from common.net.codec import KIND_MASTER, KIND_SLAVE, SIZE, VERSION, StateMsg, encode

STALE_S = 20.0  # a hostile "stale" packet is at least this old [s] (beyond the receivers' max_age)
NON_FINITE_AHEAD_S = 0.5  # a hostile "non_finite" packet's send time ahead of now [s] (< max_ahead, 1 s)
# Reasons a receiver reports for these packets (``stale``: a sequence number far in the past,
# which a receiver that has heard its peer rejects; only crafted once t > STALE_S).
REASONS = ("truncated", "oversized", "bad_magic", "bad_version", "bad_checksum", "bad_kind", "non_finite",
           "foreign_run", "wrong_kind", "bad_seq", "from_future", "stale")  # fmt: skip


def _recrc(b: bytes) -> bytes:
    return b[:-4] + struct.pack("<I", zlib.crc32(b[:-4]))


def craft(reason: str, rng: np.random.Generator, kind: int, tag: int, t: float, dt: float) -> bytes:
    """One packet for a receiver of ``kind`` in run ``tag`` at run time ``t`` [s] that must be
    rejected for ``reason`` (one of REASONS); its payload values are random."""
    seq = round(t / dt)

    def msg(k: int = kind, tg: int = tag, s: int = seq, ts: float = seq * dt) -> bytes:
        v = rng.normal(0.0, 10.0, 14)
        return encode(StateMsg(k, s, ts, *(tuple(v[i : i + 2]) for i in range(0, 14, 2)), tg))

    good = msg()
    if reason == "truncated":
        return good[: int(rng.integers(0, SIZE))]
    if reason == "oversized":
        return good + rng.bytes(int(rng.integers(1, 2000)))
    if reason == "bad_magic":
        return _recrc(b"XX" + good[2:])
    if reason == "bad_version":
        v = int(rng.integers(0, 255))  # any byte but the version this build speaks
        return _recrc(good[:2] + bytes([v + (v >= VERSION)]) + good[3:])
    if reason == "bad_checksum":
        i = int(rng.integers(3, SIZE))  # past magic and version, which are checked first
        return good[:i] + bytes([good[i] ^ (1 << int(rng.integers(0, 8)))]) + good[i + 1 :]
    if reason == "bad_kind":
        return _recrc(good[:3] + bytes([int(rng.integers(3, 256))]) + good[4:])
    if reason == "non_finite":
        # Its NaN is in the payload, which a receiver decodes only for a packet newer than its
        # newest: stamped NON_FINITE_AHEAD_S ahead (within max_ahead), it is not superseded by a
        # genuine packet even when a starved sender puts it late (seen: 3 of ~3,000 in a soak).
        ahead = round(NON_FINITE_AHEAD_S / dt)
        fresh = msg(s=seq + ahead, ts=(seq + ahead) * dt)
        i = 24 + 8 * int(rng.integers(0, (SIZE - 28) // 8))  # any f64 of the payload
        bad = struct.pack("<d", [np.nan, np.inf, -np.inf][int(rng.integers(0, 3))])
        return _recrc(fresh[:i] + bad + fresh[i + 8 :])
    if reason == "foreign_run":
        return msg(tg=tag ^ int(rng.integers(1, 1 << 32)))  # any other run's tag
    if reason == "wrong_kind":
        return msg(k=KIND_SLAVE if kind == KIND_MASTER else KIND_MASTER)
    if reason == "bad_seq":
        return msg(s=seq + int(rng.integers(10, 1 << 40)))  # the send time does not match the seq
    if reason == "from_future":
        s = seq + int(rng.integers(math.ceil(2.0 / dt), math.ceil(10_000.0 / dt)))  # 2 s to ~3 h ahead
        return msg(s=s, ts=s * dt)
    if reason == "stale":
        back = math.ceil(STALE_S / dt)
        if seq <= back:
            raise ValueError(f"stale: needs t > {STALE_S:g} s (a packet {STALE_S:g} s old), got t = {t:g} s")
        s = int(rng.integers(0, seq - back))  # at least STALE_S in the past
        return msg(s=s, ts=s * dt)
    raise ValueError(f"unknown reason {reason!r}; expected one of {', '.join(REASONS)}")
