"""PX4 parameter store and the MAVLink parameter protocol.

The table (names, types, defaults, indices) is the one PX4 SITL (sihsim_quadx) returned to
PARAM_REQUEST_LIST, stored in ``px4_sitl_params.tsv``.  PX4 encodes parameters byte-wise
(``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE``): the float ``param_value`` of an INT32
parameter carries the integer's bits, so 10040 reads as ~1.4e-41 when taken as a float.
"""

from __future__ import annotations

import enum
import struct
import zlib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

_TABLE_PATH = Path(__file__).with_name("px4_sitl_params.tsv")
HASH_CHECK_NAME = "_HASH_CHECK"
HASH_CHECK_INDEX = 65535


class ParamType(enum.IntEnum):
    """``MAV_PARAM_TYPE`` values PX4 uses."""

    UINT32 = 5
    INT32 = 6
    REAL32 = 9


def encode_bytewise(value: float | int, param_type: ParamType) -> float:
    """Python float whose float32 bits are the parameter's wire bytes."""
    if param_type is ParamType.REAL32:
        return float(struct.unpack("<f", struct.pack("<f", float(value)))[0])
    fmt = "<i" if param_type is ParamType.INT32 else "<I"
    return float(struct.unpack("<f", struct.pack(fmt, int(value)))[0])


def decode_bytewise(wire_value: float, param_type: ParamType) -> float | int:
    """Inverse of ``encode_bytewise``."""
    raw = struct.pack("<f", wire_value)
    if param_type is ParamType.REAL32:
        return float(struct.unpack("<f", raw)[0])
    return int(struct.unpack("<i" if param_type is ParamType.INT32 else "<I", raw)[0])


@dataclass(slots=True)
class Param:
    """One PX4 parameter: name, MAVLink type, current value and index in the table."""

    name: str
    param_type: ParamType
    value: float | int
    index: int


def _load_table() -> list[Param]:
    params = []
    for line in _TABLE_PATH.read_text().splitlines():
        if not line or line.startswith("#"):
            continue
        idx, name, ptype, val = line.split("\t")
        t = ParamType(int(ptype))
        params.append(Param(name, t, float(val) if t is ParamType.REAL32 else int(val), int(idx)))
    return params


_TABLE = _load_table()


class ParamStore:
    """Live parameter values of one vehicle, PX4 names and SITL defaults.

    ``overrides`` replaces defaults (e.g. ``MAV_SYS_ID`` = i+1, as PX4's rcS sets per instance).
    """

    def __init__(self, overrides: Mapping[str, float | int] | None = None) -> None:
        self._by_name = {p.name: Param(p.name, p.param_type, p.value, p.index) for p in _TABLE}
        self._by_index = sorted(self._by_name.values(), key=lambda p: p.index)
        self.version = 0              # bumped by every set(): consumers re-read on change
        for name, value in (overrides or {}).items():
            self.set(name, value)

    def __len__(self) -> int:
        return len(self._by_index)

    def __contains__(self, name: str) -> bool:
        return name in self._by_name

    def get(self, name: str) -> float | int:
        """Return the value of parameter ``name`` (KeyError if PX4 has no such parameter)."""
        return self._by_name[name].value

    def f(self, name: str) -> float:
        """Value as float (shorthand for the commander)."""
        return float(self._by_name[name].value)

    def set(self, name: str, value: float | int) -> Param:
        """Set parameter ``name``, rounded to its type (REAL32: float32), and return it."""
        p = self._by_name[name]
        self.version += 1
        p.value = float(value) if p.param_type is ParamType.REAL32 else int(value)
        if p.param_type is ParamType.REAL32:
            p.value = float(struct.unpack("<f", struct.pack("<f", p.value))[0])
        return p

    def lookup(self, name: str | None = None, index: int | None = None) -> Param | None:
        """Parameter by name, else by index; None if neither resolves (PX4 then stays silent)."""
        if name:
            return self._by_name.get(name)
        if index is not None and 0 <= index < len(self._by_index):
            return self._by_index[index]
        return None

    def all(self) -> list[Param]:
        """Return every parameter in index order."""
        return list(self._by_index)

    def hash_check(self) -> int:
        """Value of the ``_HASH_CHECK`` pseudo parameter.

        PX4 hashes names and values with its own crc32 variant; this is zlib's crc32 over the
        same content, so it changes whenever a value changes but is not bit-equal to PX4's.
        """
        crc = 0
        for p in self._by_index:
            raw = struct.pack("<f", encode_bytewise(p.value, p.param_type))
            crc = zlib.crc32(p.name.encode() + raw, crc)
        return crc


def param_value_fields(p: Param, count: int) -> dict:
    """PARAM_VALUE fields of a parameter (byte-wise encoded)."""
    return dict(param_id=p.name.encode(), param_value=encode_bytewise(p.value, p.param_type),
                param_type=int(p.param_type), param_count=count, param_index=p.index)


def hash_check_fields(store: ParamStore) -> dict:
    """Return the PARAM_VALUE fields of the ``_HASH_CHECK`` pseudo parameter of ``store``."""
    return dict(param_id=HASH_CHECK_NAME.encode(),
                param_value=encode_bytewise(store.hash_check(), ParamType.UINT32),
                param_type=int(ParamType.UINT32), param_count=len(store),
                param_index=HASH_CHECK_INDEX)
