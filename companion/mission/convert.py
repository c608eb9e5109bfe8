"""Converters of the strict mission loader, and the mapping reader :class:`Section`.

Each converter checks one YAML value (type, bounds, NaN / inf) and raises a
:class:`~companion.errors.MissionError` naming its key path; :class:`Section` reads one mapping
and rejects unknown keys.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import re
from collections.abc import Callable, Mapping
from typing import Any, TypeVar

from companion.errors import MissionError

REQUIRED = object()
Conv = Callable[[Any, str], Any]


# --------------------------------------------------------------------------- formatting
def _fmt(value: Any) -> str:
    """Format a value as it would look in YAML (for the ``(got X)`` part of messages)."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if not math.isfinite(value):
            return str(value)
        out = f"{value:g}"
        return out if any(c in out for c in ".e") else out + ".0"   # 1.0 stays a float
    if isinstance(value, str):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    if isinstance(value, Mapping):
        items = ", ".join(f"{k}: {_fmt(v)}" for k, v in value.items())
        return "{" + (items if len(items) < 80 else items[:77] + "...") + "}"
    return repr(value)


def _kind(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int):
        return "an integer"
    if isinstance(value, float):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, (list, tuple)):
        return "a list"
    if isinstance(value, Mapping):
        return "a mapping"
    return type(value).__name__


def fail(path: str, problem: str, got: Any = REQUIRED) -> MissionError:
    """Build the MissionError of key ``path``, with ``(got X)`` appended when ``got`` is given."""
    if got is not REQUIRED:
        problem = f"{problem} (got {_fmt(got)})"
    return MissionError(path, problem)


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


# --------------------------------------------------------------------------- converters
def _number(value: Any, path: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise fail(path, f"must be a number, not {_kind(value)}", value)
    v = float(value)
    if not math.isfinite(v):
        raise fail(path, "must be a finite number", value)
    return v


def num(*, gt: float | None = None, ge: float | None = None,
        lt: float | None = None, le: float | None = None) -> Conv:
    """Float converter with optional bounds (ints accepted, bools refused)."""

    def conv(value: Any, path: str) -> float:
        v = _number(value, path)
        if gt is not None and not v > gt:
            raise fail(path, f"must be > {gt:g}", value)
        if ge is not None and not v >= ge:
            raise fail(path, f"must be >= {ge:g}", value)
        if lt is not None and not v < lt:
            raise fail(path, f"must be < {lt:g}", value)
        if le is not None and not v <= le:
            raise fail(path, f"must be <= {le:g}", value)
        return v

    return conv


def integer(*, ge: int | None = None, le: int | None = None) -> Conv:
    """Return an integer converter with optional bounds (bools refused)."""
    def conv(value: Any, path: str) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise fail(path, f"must be an integer, not {_kind(value)}", value)
        if ge is not None and value < ge:
            raise fail(path, f"must be >= {ge}", value)
        if le is not None and value > le:
            raise fail(path, f"must be <= {le}", value)
        return int(value)

    return conv


def boolean(value: Any, path: str) -> bool:
    """Convert a YAML ``true`` / ``false`` (nothing else)."""
    if not isinstance(value, bool):
        raise fail(path, f"must be true or false, not {_kind(value)}", value)
    return value


_ID_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_\-]{0,31}$")


def text(*, ident: bool = False, allow_empty: bool = False) -> Conv:
    """Return a string converter: non-empty unless ``allow_empty``, an identifier if ``ident``."""
    def conv(value: Any, path: str) -> str:
        if not isinstance(value, str):
            raise fail(path, f"must be a string, not {_kind(value)}", value)
        if not allow_empty and not value.strip():
            raise fail(path, "must not be empty", value)
        if ident and not _ID_RE.match(value):
            raise fail(path, "must be an identifier: a letter, then letters, digits, '_' or '-'"
                              " (at most 32 characters)", value)
        return value

    return conv


def choice(options: tuple[str, ...]) -> Conv:
    """Return a converter that accepts only one of the strings ``options``."""
    def conv(value: Any, path: str) -> str:
        if not isinstance(value, str) or value not in options:
            raise fail(path, "must be one of " + ", ".join(options), value)
        return value

    return conv


def optional(inner: Conv) -> Conv:
    """Return a converter that passes None (YAML ``null``) through and converts the rest."""
    def conv(value: Any, path: str) -> Any:
        return None if value is None else inner(value, path)

    return conv


def vector(n: int, elem: Conv) -> Conv:
    """Return a converter of a list of exactly ``n`` elements to a tuple."""

    def conv(value: Any, path: str) -> tuple:
        if not isinstance(value, (list, tuple)):
            raise fail(path, f"must be a list of {n} numbers, not {_kind(value)}", value)
        if len(value) != n:
            raise fail(path, f"must have exactly {n} elements, not {len(value)}", value)
        return tuple(elem(v, f"{path}[{i}]") for i, v in enumerate(value))

    return conv


def per_axis(elem: Conv) -> Conv:
    """Return a converter of a scalar (same on all three axes) or a 3-list to a 3-tuple."""
    vec = vector(3, elem)

    def conv(value: Any, path: str) -> tuple:
        if isinstance(value, (list, tuple)):
            return vec(value, path)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise fail(path, f"must be a number or a list of 3 numbers, not {_kind(value)}", value)
        v = elem(value, path)
        return (v, v, v)

    return conv


# --------------------------------------------------------------------------- mapping reader
class Section:
    """Reads one YAML mapping, remembering which keys were consumed.

    ``close()`` rejects every key that no ``get`` asked for, with a did-you-mean hint.
    """

    def __init__(self, value: Any, path: str, *, what: str = "a mapping") -> None:
        if not isinstance(value, Mapping):
            raise fail(path or "(document)", f"must be {what}, not {_kind(value)}", value)
        for k in value:
            if not isinstance(k, str):
                raise fail(_join(path, str(k)), f"keys must be strings, not {_kind(k)}", k)
        self.data = value
        self.path = path
        self.known: list[str] = []

    def sub(self, key: str) -> str:
        """Return the key path of ``key`` in this mapping (for messages and nested sections)."""
        return _join(self.path, key)

    def has(self, key: str) -> bool:
        """Tell whether ``key`` is present, and mark it known (so :meth:`close` accepts it)."""
        if key not in self.known:
            self.known.append(key)
        return key in self.data

    def get(self, key: str, conv: Conv, default: Any = REQUIRED) -> Any:
        """Return ``key`` converted by ``conv``, or ``default``; a missing required key fails."""
        if key not in self.known:
            self.known.append(key)
        if key not in self.data:
            if default is REQUIRED:
                raise fail(self.sub(key), "required key is missing")
            return default
        return conv(self.data[key], self.sub(key))

    def raw(self, key: str, default: Any = REQUIRED) -> Any:
        """Return ``key``'s value unconverted (like :meth:`get`), for a nested reader."""
        return self.get(key, lambda v, _p: v, default)

    def close(self, allowed_note: str = "") -> None:
        """Reject the first key no reader asked for, naming it, the allowed keys and a hint."""
        for k in self.data:
            if k not in self.known:
                hint = difflib.get_close_matches(k, self.known, n=1)
                did = f"; did you mean '{hint[0]}'?" if hint else ""
                raise MissionError(
                    self.sub(k),
                    f"unknown key{allowed_note}{did} (allowed: {', '.join(self.known)})")


def as_list(value: Any, path: str, *, min_len: int = 0) -> list:
    """Check that ``value`` is a list of at least ``min_len`` elements; return it as a list."""
    if not isinstance(value, (list, tuple)):
        raise fail(path, f"must be a list, not {_kind(value)}", value)
    if len(value) < min_len:
        raise fail(path, f"must have at least {min_len} element{'s' if min_len > 1 else ''}",
                   value)
    return list(value)



POS = num(gt=0.0)
NONNEG = num(ge=0.0)
ANY = num()


def field_defaults(cls: type) -> dict[str, Any]:
    """Return the field defaults of a mission dataclass (``companion.mission.schema``).

    The dataclass is the one place where the default of each optional key is written.
    """
    return {f.name: f.default for f in dataclasses.fields(cls)
            if f.default is not dataclasses.MISSING}


def read_fields(s: Section, cls: type, convs: Mapping[str, Conv]) -> dict[str, Any]:
    """Read each key of ``convs`` from ``s`` with its converter; return ``cls``'s keyword args.

    The keys are read in that order; a missing key takes the field default of ``cls``.
    """
    defaults = field_defaults(cls)
    return {key: s.get(key, conv, defaults[key]) for key, conv in convs.items()}


_T = TypeVar("_T")


def read_flat_section(value: Any, path: str, cls: type[_T], convs: Mapping[str, Conv], *,
                      removed: Mapping[str, str] | None = None) -> _T:
    """Read a section whose keys are exactly the fields ``convs`` reads into ``cls``.

    Absent: all defaults (:func:`read_fields`); unknown keys are rejected.  ``removed``: keys
    of older files -> why they are gone (a clear error instead of the unknown-key one).
    """
    s = Section({} if value is None else value, path)
    for key, why in (removed or {}).items():
        if s.has(key):
            raise MissionError(s.sub(key), why)
    out = cls(**read_fields(s, cls, convs))
    s.close()
    return out
