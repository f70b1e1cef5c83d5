"""Wire codec: exact round trip; anything damaged is rejected with a reason, never decoded."""

from __future__ import annotations

import math
import struct
import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.net.codec import (
    KIND_MASTER,
    KIND_SLAVE,
    SIZE,
    CodecError,
    Packet,
    StateMsg,
    decode,
    encode,
    fields,
    run_tag,
)

MSG = StateMsg(KIND_SLAVE, 12345, 1.234, (0.1, 0.2), (0.3, -0.4), (1.0, 1.7), (0.01, -0.02), (0.5, 0.6),
               (10.0, 0.0), (-0.3, 0.2), run_tag("run-a"), (0.7, -0.8), (3.5, 0.25))  # fmt: skip


def _recrc(body: bytes) -> bytes:
    return body[:-4] + struct.pack("<I", zlib.crc32(body[:-4]))


def test_round_trip_is_exact() -> None:
    data = encode(MSG)
    assert len(data) == SIZE == 172
    assert decode(data) == MSG


def test_a_packet_written_in_place_is_the_encoded_message() -> None:
    """The sides fill ``Packet.fields`` from compiled code and seal it: the same bytes as ``encode``."""
    p = Packet(MSG.kind, MSG.run_tag)
    p.fields[:] = (MSG.t, *MSG.q, *MSG.dq, *MSG.x, *MSG.dx, *MSG.ddx, *MSG.f_meas, *MSG.f_est, *MSG.wave, *MSG.energy)
    data = p.seal(MSG.seq)
    assert data == encode(MSG) and decode(data) == MSG
    f = fields(data)
    assert not f.flags.writeable and f.flags.aligned and np.array_equal(f, p.fields)
    p.fields[0] = 9.0  # the buffer is reused: sealing again gives the new packet, the old bytes stay
    assert decode(p.seal(7)).t == 9.0 and decode(data).t == MSG.t
    with pytest.raises(CodecError, match="bad_kind"):
        Packet(3, 0)
    with pytest.raises(CodecError, match="bad_seq"):
        p.seal(-1)


def test_fields_of_an_unaligned_or_mutable_buffer_are_a_read_only_copy() -> None:
    data = encode(MSG)
    odd = memoryview(bytearray(b"x" + data))[1:]  # the same bytes at an odd address
    f = fields(odd)
    assert f.flags.aligned and not f.flags.writeable and np.array_equal(f, fields(data))
    mutable = bytearray(data)
    f = fields(mutable)
    mutable[16:24] = bytes(8)  # a later change of a mutable buffer does not reach the fields
    assert not f.flags.writeable and f[0] == MSG.t


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
vec = st.tuples(finite, finite)


@given(st.sampled_from([KIND_MASTER, KIND_SLAVE]), st.integers(0, 2**64 - 1), finite, vec, vec, vec, vec, vec, vec,
       vec, st.integers(0, 2**32 - 1), vec, vec)  # fmt: skip
def test_round_trip_any_finite_message(kind, seq, t, q, dq, x, dx, ddx, fm, fe, tag, wave, energy) -> None:
    m = StateMsg(kind, seq, t, q, dq, x, dx, ddx, fm, fe, tag, wave, energy)
    assert decode(encode(m)) == m


def test_every_single_bit_flip_is_caught() -> None:
    data = encode(MSG)
    for i in range(len(data)):
        for bit in range(8):
            bad = bytearray(data)
            bad[i] ^= 1 << bit
            with pytest.raises(CodecError):
                decode(bytes(bad))


@pytest.mark.parametrize(
    "mutate,reason",
    [
        (lambda d: d[:-1], "truncated"),
        (lambda d: d[:10], "truncated"),
        (lambda d: b"", "truncated"),
        (lambda d: d + b"\x00", "oversized"),
        (lambda d: b"XX" + d[2:], "bad_magic"),
        (lambda d: d[:2] + b"\x02" + d[3:], "bad_version"),  # version 2, the 156-byte format
        (lambda d: d[:-4] + b"\x00\x00\x00\x00", "bad_checksum"),
        (lambda d: _recrc(d[:3] + b"\x07" + d[4:]), "bad_kind"),
        (lambda d: _recrc(d[:24] + struct.pack("<d", math.nan) + d[32:]), "non_finite"),
        (lambda d: _recrc(d[:16] + struct.pack("<d", math.inf) + d[24:]), "non_finite"),
        (lambda d: _recrc(d[:40] + struct.pack("<d", -math.inf) + d[48:]), "non_finite"),
    ],
)
def test_damaged_packets_are_rejected_with_their_reason(mutate, reason: str) -> None:
    with pytest.raises(CodecError) as err:
        decode(mutate(encode(MSG)))
    assert err.value.reason == reason
    assert reason in str(err.value)


def test_huge_but_finite_values_are_not_mistaken_for_non_finite() -> None:
    m = MSG._replace(q=(1.7e308, 1.7e308), dq=(1.7e308, 1.0))
    assert decode(encode(m)) == m


@settings(max_examples=500)
@given(st.binary(min_size=0, max_size=300))
def test_random_bytes_never_decode_to_garbage(data: bytes) -> None:
    try:
        m = decode(data)
    except CodecError:
        return
    assert encode(m) == data  # only a genuinely valid packet may get through


def test_encode_refuses_what_it_cannot_send() -> None:
    with pytest.raises(CodecError):
        encode(MSG._replace(kind=9))
    with pytest.raises(CodecError):
        encode(MSG._replace(seq=-1))
