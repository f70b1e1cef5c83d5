"""Wire format of the state packets both sides exchange (version 3).

Little-endian, 172 bytes::

    offset size  field
    0      2     magic  b"TW"
    2      1     version (3)
    3      1     kind (1 = master state, 2 = slave state)
    4      4     run tag: CRC-32 of the run id (u32)
    8      8     sequence number (u64, starts at 0, +1 per tick)
    16     8     send time [s] on the run's clock (f64)
    24     144   18 x f64: q(2) [rad], dq(2) [rad/s], x(2) [m], dx(2) [m/s],
                 ddx(2) [m/s^2], f_meas(2) [N], f_est(2) [N], wave(2) [sqrt(W)],
                 energy(2) [J]
    168    4     CRC-32 of bytes 0..167 (u32)

``wave`` is the wave variable of the ``wave`` architecture (u from the master,
v from the slave); ``energy`` is the energy that entered and left the channel
through the sender's port under ``tdpa`` (E_in, E_out); both are zero
otherwise. Earlier versions (1: 140 bytes, 2: 156 bytes) are refused.

``decode`` either returns a fully checked message or raises ``CodecError``
whose ``reason`` is one short word, so receivers can count rejections.
"""

from __future__ import annotations

import math
import struct
import sys
import zlib
from typing import NamedTuple

import numpy as np

from common.layout import Layout
from common.model.arm import Vec2

MAGIC = b"TW"
VERSION = 3
KIND_MASTER = 1
KIND_SLAVE = 2
KINDS = (KIND_MASTER, KIND_SLAVE)

# The packet's fields as the sides read and write them: float64 from FIELDS_AT on, in this order.
FIELDS = Layout(("t", 1), ("q", 2), ("dq", 2), ("x", 2), ("dx", 2), ("ddx", 2), ("f_meas", 2), ("f_est", 2),
                ("wave", 2), ("energy", 2))  # fmt: skip
N_FIELDS = FIELDS.width
F_T, F_Q, F_DQ, F_X, F_DX, F_DDX, F_F_MEAS, F_F_EST, F_WAVE, F_ENERGY = FIELDS.at(
    "t", "q", "dq", "x", "dx", "ddx", "f_meas", "f_est", "wave", "energy")  # fmt: skip
_BODY = struct.Struct(f"<2sBBIQ{N_FIELDS}d")
_CRC = struct.Struct("<I")
SIZE = _BODY.size + _CRC.size
_TOP = struct.Struct("<2sBBI")  # magic, version, kind, run tag
_SEQ = struct.Struct("<Q")
SEQ_AT = 8
FIELDS_AT = 16  # the fields, as float64 from here
_FIELDS = struct.Struct(f"<{N_FIELDS}d")
_PAIRS = tuple(name for name, _ in FIELDS.fields[1:])  # the fields after the send time: (2,) each
# The sides read and write the fields in place as native float64 (``fields``, ``Packet``).
_NATIVE_OK = sys.byteorder == "little"


class CodecError(ValueError):
    """A packet that must not be used. ``reason`` is a counter key."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(f"{reason}: {message}")
        self.reason = reason


class StateMsg(NamedTuple):
    """One side's state as sent at ``t`` (fields as in the module docstring)."""

    kind: int
    seq: int
    t: float
    q: Vec2
    dq: Vec2
    x: Vec2
    dx: Vec2
    ddx: Vec2
    f_meas: Vec2
    f_est: Vec2
    run_tag: int = 0
    wave: Vec2 = (0.0, 0.0)  # on the wire after f_est
    energy: Vec2 = (0.0, 0.0)  # and then this


def run_tag(run_id: str) -> int:
    """The u32 tag of a run id carried in every packet."""
    return zlib.crc32(run_id.encode("utf-8"))


def blank(kind: int, run_tag: int) -> bytearray:
    """A packet of ``kind`` and ``run_tag`` with its header written: fill the fields
    (``Packet.fields``), then ``seal`` it with the sequence number."""
    if kind not in KINDS:
        raise CodecError("bad_kind", f"kind {kind!r} is not one of {KINDS}")
    buf = bytearray(SIZE)
    _TOP.pack_into(buf, 0, MAGIC, VERSION, kind, run_tag)
    return buf


def seal(buf: bytearray, seq: int) -> None:
    """Write the sequence number and the checksum into a filled packet."""
    if not 0 <= seq < 2**64:
        raise CodecError("bad_seq", f"sequence number {seq!r} out of u64 range")
    _SEQ.pack_into(buf, SEQ_AT, seq)
    _CRC.pack_into(buf, _BODY.size, zlib.crc32(memoryview(buf)[: _BODY.size]))


class Packet:
    """A side's outgoing packet, written in place each tick: ``fields`` (N_FIELDS,) is a
    float64 view of the send time [s] and the 18 values (the ``StateMsg`` order, SI units)."""

    def __init__(self, kind: int, run_tag: int) -> None:
        if not _NATIVE_OK:  # pragma: no cover - every platform this runs on is little-endian
            raise RuntimeError("in-place packets need a little-endian host")
        self.buf = blank(kind, run_tag)
        self.fields = np.frombuffer(self.buf, dtype=np.float64, count=N_FIELDS, offset=FIELDS_AT)

    def seal(self, seq: int) -> bytes:
        """Seal with ``seq``; the packet's bytes."""
        seal(self.buf, seq)
        return bytes(self.buf)


def encode(m: StateMsg) -> bytes:
    """Serialize ``m``; raises CodecError on values that cannot be sent."""
    buf = blank(m.kind, m.run_tag)
    _FIELDS.pack_into(buf, FIELDS_AT, m.t, *(v for name in _PAIRS for v in getattr(m, name)))
    seal(buf, m.seq)
    return bytes(buf)


def fields(data: bytes) -> np.ndarray:
    """The send time and the 18 values of a checked packet, (N_FIELDS,) float64, read-only:
    a view of ``data`` (bytes), or a copy if ``data`` is mutable or not 8-byte aligned, so
    that the values cannot change later and compiled code always sees one array type."""
    f = np.frombuffer(data, dtype="<f8", count=N_FIELDS, offset=FIELDS_AT)
    if f.flags.writeable or not f.flags.aligned:
        f = f.copy()
        f.flags.writeable = False
    return f


_HEAD = struct.Struct("<BIQd")  # kind, run tag, seq, send time at offset 3


def check_header(data: bytes) -> tuple[int, int, int, float]:
    """Check length, magic, version, checksum and kind; return (kind, run_tag, seq, send time).

    Lets a receiver drop a stale or foreign packet without unpacking its
    payload, while still never trusting a byte that the checksum has not covered.
    """
    n = len(data)
    if n < SIZE:
        raise CodecError("truncated", f"{n} bytes, expected {SIZE}")
    if n > SIZE:
        raise CodecError("oversized", f"{n} bytes, expected {SIZE}")
    if data[:2] != MAGIC:
        raise CodecError("bad_magic", f"magic {bytes(data[:2])!r}, expected {MAGIC!r}")
    if data[2] != VERSION:
        raise CodecError("bad_version", f"version {data[2]}, this build speaks {VERSION}")
    (crc,) = _CRC.unpack_from(data, _BODY.size)
    if zlib.crc32(data[: _BODY.size]) != crc:
        raise CodecError("bad_checksum", "CRC-32 mismatch")
    kind, tag, seq, t = _HEAD.unpack_from(data, 3)
    if kind not in KINDS:
        raise CodecError("bad_kind", f"kind {kind}, expected one of {KINDS}")
    return kind, tag, seq, t


def checked_fields(data: bytes) -> np.ndarray:
    """``fields`` of a packet whose header passed ``check_header``, after checking that
    every one is finite; raise CodecError("non_finite") otherwise."""
    f = fields(data)
    v = f.tolist()
    # Fast path: a finite sum means every term is finite; otherwise look closer
    # (a sum of huge finite values may overflow without any term being bad).
    if not math.isfinite(sum(v)) and not all(math.isfinite(x) for x in v):
        raise CodecError("non_finite", "NaN or infinite value in the packet")
    return f


def decode(data: bytes) -> StateMsg:
    """Parse and check a packet; raise CodecError(reason) on anything wrong."""
    check_header(data)
    checked_fields(data)
    _, _, kind, tag, seq, *f = _BODY.unpack_from(data)
    pairs = {name: (f[FIELDS[name]], f[FIELDS[name] + 1]) for name in _PAIRS}
    return StateMsg(kind, seq, f[F_T], run_tag=tag, **pairs)
