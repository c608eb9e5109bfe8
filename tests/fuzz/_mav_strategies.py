"""Hypothesis strategies for MAVLink 2 frames built with pymavlink's own encoder."""

from __future__ import annotations

import math
import struct

from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

#: float32 values that stress decoders: NaN, +-inf, extremes, subnormals, signed zero.
F32_EXTREMES = [math.nan, math.inf, -math.inf, 3.4028234663852886e38, -3.4028234663852886e38,
                1.401298464324817e-45, -1.401298464324817e-45, 1.1754943508222875e-38, 0.0, -0.0,
                1.0, -1.0, 0.5, 1e-7, 1e30, -1e30]

_INT_RANGES = {
    "uint8_t": (0, 2**8 - 1), "int8_t": (-2**7, 2**7 - 1),
    "uint16_t": (0, 2**16 - 1), "int16_t": (-2**15, 2**15 - 1),
    "uint32_t": (0, 2**32 - 1), "int32_t": (-2**31, 2**31 - 1),
    "uint64_t": (0, 2**64 - 1), "int64_t": (-2**63, 2**63 - 1),
    "uint8_t_mavlink_version": (0, 255),
}


def _f32() -> st.SearchStrategy[float]:
    return st.one_of(st.sampled_from(F32_EXTREMES), st.floats(width=32),
                     st.floats(-10.0, 10.0, width=32))


def _int(lo: int, hi: int) -> st.SearchStrategy[int]:
    edges = sorted({lo, hi, 0 if lo <= 0 <= hi else lo, min(hi, 1), min(hi, 255)})
    return st.one_of(st.sampled_from(edges), st.integers(lo, hi), st.integers(0, min(hi, 600)))


def _scalar(ftype: str) -> st.SearchStrategy:
    if ftype == "float":
        return _f32()
    if ftype == "double":
        return st.one_of(st.sampled_from(F32_EXTREMES), st.floats())
    lo, hi = _INT_RANGES[ftype]
    return _int(lo, hi)


def field_values(cls, ids: dict | None = None) -> st.SearchStrategy[dict]:
    """Every field of message class ``cls`` with extreme but encodable values.

    ``ids``: optional strategies for named fields (e.g. ``target_system``)."""
    ids = ids or {}
    out = {}
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    types = dict(zip(cls.fieldnames, cls.fieldtypes))
    for name in cls.fieldnames:
        ftype, n = types[name], lengths.get(name, 0)
        if name in ids:
            out[name] = ids[name]
        elif ftype == "char":
            out[name] = st.one_of(st.binary(max_size=n), st.text(max_size=n).map(
                lambda s, n=n: s.encode("utf-8")[:n]))
        elif n:
            out[name] = st.lists(_scalar(ftype), min_size=n, max_size=n)
        else:
            out[name] = _scalar(ftype)
    return st.fixed_dictionaries(out)


def encode(cls, fields: dict, src_system: int, src_component: int, seq: int = 0) -> bytes:
    """One MAVLink 2 frame of ``cls(**fields)`` from the given source, pymavlink-encoded."""
    enc = mavlink.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
    enc.seq = seq
    return bytes(cls(**fields).pack(enc))


def raw_frame(msgid: int, payload: bytes, src_system: int, src_component: int,
              seq: int = 0, crc_extra: int | None = None) -> bytes:
    """A MAVLink 2 frame with an arbitrary payload and a correct CRC for ``msgid``."""
    payload = payload[:255]
    header = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, seq & 0xFF, src_system,
                         src_component, msgid & 0xFFFF, (msgid >> 16) & 0xFF)
    if crc_extra is None:
        cls = mavlink.mavlink_map.get(msgid)
        crc_extra = cls.crc_extra if cls is not None else 0
    crc = mavlink.x25crc(header[1:] + payload)
    crc.accumulate(struct.pack("B", crc_extra))
    return header + payload + struct.pack("<H", crc.crc)


ALL_MSG_IDS = sorted(mavlink.mavlink_map)


@st.composite
def valid_frame_random_payload(draw, src_system: int = 1, src_component: int = 1) -> bytes:
    """A correctly framed, correctly CRC'd frame of a known message with random payload bytes."""
    msgid = draw(st.sampled_from(ALL_MSG_IDS))
    cls = mavlink.mavlink_map[msgid]
    size = cls.unpacker.size + sum(0 for _ in ())
    payload = draw(st.binary(min_size=0, max_size=max(size + 8, 1)))
    return raw_frame(msgid, payload, src_system, src_component, draw(st.integers(0, 255)))


@st.composite
def mangled(draw, frame: bytes) -> bytes:
    """``frame`` truncated, extended, bit-flipped or with a broken CRC."""
    how = draw(st.sampled_from(["truncate", "extend", "flip", "crc", "len"]))
    b = bytearray(frame)
    if how == "truncate":
        return bytes(b[:draw(st.integers(0, max(0, len(b) - 1)))])
    if how == "extend":
        return bytes(b) + draw(st.binary(min_size=1, max_size=300))
    if how == "flip":
        i = draw(st.integers(0, len(b) - 1))
        b[i] ^= 1 << draw(st.integers(0, 7))
        return bytes(b)
    if how == "crc":
        b[-1] ^= 0xFF
        return bytes(b)
    b[1] = draw(st.integers(0, 255))           # length byte lies
    return bytes(b)
