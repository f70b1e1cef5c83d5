"""Receiver policy: newest by sequence number, hold the last good value, count every rejection."""

from __future__ import annotations

from common.net.codec import KIND_MASTER, KIND_SLAVE, StateMsg, encode, run_tag
from common.net.receiver import Receiver

TAG = run_tag("r1")


def _pkt(seq: int, kind: int = KIND_MASTER, tag: int = TAG, t: float | None = None) -> bytes:
    z = (0.0, 0.0)
    return encode(StateMsg(kind, seq, seq * 1e-3 if t is None else t, (float(seq), 0.0), z, z, z, z, z, z, tag))


def test_newest_wins_and_the_last_good_value_is_held() -> None:
    rx = Receiver(KIND_MASTER, TAG)
    assert rx.latest is None
    assert rx.offer(_pkt(5), 0.1)
    assert not rx.offer(_pkt(3), 0.11)  # overtaken: stale
    assert not rx.offer(_pkt(5), 0.12)  # duplicate
    assert not rx.offer(b"garbage", 0.13)
    assert rx.latest.seq == 5 and rx.latest.q[0] == 5.0
    assert rx.offer(_pkt(9), 0.2)
    assert rx.latest.seq == 9
    assert rx.stats() == {"received": 5, "accepted": 2, "rejected": {"duplicate": 1, "stale": 1, "truncated": 1}}


def test_wrong_kind_and_foreign_run_are_rejected() -> None:
    rx = Receiver(KIND_MASTER, TAG)
    assert not rx.offer(_pkt(1, kind=KIND_SLAVE), 0.0)
    assert not rx.offer(_pkt(2, tag=run_tag("other-run")), 0.0)
    assert rx.latest is None
    assert rx.rejected == {"wrong_kind": 1, "foreign_run": 1}


def test_one_way_delay_is_measured_from_the_send_time_for_every_valid_packet() -> None:
    rx = Receiver(KIND_MASTER, TAG)
    rx.offer(_pkt(2, t=2.0), 2.125)
    rx.offer(_pkt(1, t=1.9), 2.126)  # stale, but its delay is still a sample of the channel's law
    rx.offer(_pkt(3, tag=run_tag("x"), t=0.0), 2.2)  # foreign: not ours to measure
    assert [s for s, _ in rx.delay_log] == [2, 1]
    assert rx.delays[0] == 0.125 and abs(rx.delays[1] - 0.226) < 1e-12


def test_sequence_and_time_must_agree_and_nothing_comes_from_the_future() -> None:
    rx = Receiver(KIND_MASTER, TAG, dt=1e-3)
    assert rx.offer(_pkt(100), 0.2)  # seq 100 sent at 0.1 s
    assert not rx.offer(_pkt(2**40, t=0.15), 0.2)  # huge seq with a plausible time: inconsistent
    assert not rx.offer(_pkt(10_000), 0.2)  # sent at 10 s, received at 0.2 s
    assert rx.rejected == {"bad_seq": 1, "from_future": 1}
    assert rx.offer(_pkt(101), 0.21)  # genuine traffic is not locked out
    assert rx.latest.seq == 101


def test_non_finite_send_time_is_rejected_before_anything_else() -> None:
    import struct
    import zlib

    data = bytearray(_pkt(5))
    data[16:24] = struct.pack("<d", float("nan"))
    data[-4:] = struct.pack("<I", zlib.crc32(bytes(data[:-4])))
    rx = Receiver(KIND_MASTER, TAG, dt=1e-3)
    assert not rx.offer(bytes(data), 1.0)
    assert rx.rejected == {"non_finite": 1} and rx.delay_log == []
