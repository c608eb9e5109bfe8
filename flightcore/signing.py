"""MAVLink 2 message signing: the key file, the outgoing signer, the incoming verifier.

Shared by the companion (its links) and the plant (each emulated vehicle's signing gate).

What the MAVLink signing spec (devguide ``guide/message_signing.md``) asks, and where it is:

* a signed frame has incompat flag 0x01 and 13 more bytes: link id (1), timestamp (6, LE),
  signature (6) = the first 6 bytes of SHA-256(key + header + payload + CRC + link id +
  timestamp); the 32-byte key is shared by every system of the network;
* the timestamp counts 10 us since 2015-01-01 00:00 GMT and grows by at least one per message of
  a (system id, component id, link id) stream -- :class:`SigningClock`;
* a receiver rejects a bad signature, a timestamp not newer than the last accepted one of its
  stream (a replay), and a new stream more than one minute (6,000,000 units) behind its own
  time -- :class:`SignatureVerifier`.

The sender side uses pymavlink's own packing (``MAVLink.signing``: flag, CRC over the flagged
header, signature block): :class:`OutgoingSigner` sets the key, link id and timestamp before each
``pack``.  The receiving side is ours, because it has to say *why* a packet was refused (counted
per reason) and check the signature before it trusts the timestamp.

The key is never printed: :class:`SigningKey` shows only a fingerprint (4 bytes of SHA-256 of
the key), which is enough to tell two keys apart in a log.
"""

from __future__ import annotations

import enum
import hashlib
import hmac
import os
import stat
import time
from pathlib import Path
from typing import Any, Callable

from flightcore.errors import FlightError

__all__ = ["SIGNING_EPOCH_UNIX_S", "TICKS_PER_S", "STALE_LIMIT_TICKS", "SIGNATURE_BLOCK_LEN",
           "IFLAG_SIGNED", "KEY_LEN", "UNSIGNED_ALLOWED_MSG_IDS", "SigningKeyError",
           "SigningKey", "load_signing_key", "write_signing_key", "ticks_from_unix",
           "SigningClock", "OutgoingSigner", "Verdict", "signature_fields",
           "compute_signature", "SignatureVerifier", "setup_signing_fields"]

#: Unix time [s] of the signing epoch, 2015-01-01 00:00:00 GMT.
SIGNING_EPOCH_UNIX_S = 1420070400
#: Timestamp units per second (10 us).
TICKS_PER_S = 100_000
#: A new stream may be this far behind the receiver's time (1 minute, the spec's value).
STALE_LIMIT_TICKS = 60 * TICKS_PER_S
SIGNATURE_BLOCK_LEN = 13
IFLAG_SIGNED = 0x01
KEY_LEN = 32

#: Messages that PX4 (PR #25284) accepts unsigned from anyone even once keyed; the signing
#: spec names RADIO_STATUS (a telemetry radio cannot sign what it injects).  ADSB_VEHICLE and
#: COLLISION come from traffic receivers that do not know the key either.
UNSIGNED_ALLOWED_MSG_IDS = frozenset({109, 246, 247})   # RADIO_STATUS, ADSB_VEHICLE, COLLISION


class SigningKeyError(FlightError, ValueError):
    """The signing key file is missing, too open, or does not hold a 32-byte key."""

    def __init__(self, path: str, problem: str) -> None:
        self.path = path
        self.problem = problem
        super().__init__(f"signing key file {path}: {problem}")

    def __reduce__(self):
        return (type(self), (self.path, self.problem))


class SigningKey:
    """A 32-byte MAVLink signing key that never shows itself in a repr, str or log."""

    __slots__ = ("_secret",)

    def __init__(self, secret: bytes) -> None:
        if not isinstance(secret, (bytes, bytearray)) or len(secret) != KEY_LEN:
            raise ValueError(f"a MAVLink signing key is {KEY_LEN} bytes")
        self._secret = bytes(secret)

    @property
    def secret(self) -> bytes:
        """The raw key (for SETUP_SIGNING and the signature only)."""
        return self._secret

    @property
    def fingerprint(self) -> str:
        """8 hex digits of SHA-256(key): tells keys apart without revealing them."""
        return hashlib.sha256(b"fingerprint:" + self._secret).hexdigest()[:8]

    @property
    def is_zero(self) -> bool:
        """An all-zero key means "signing off" in SETUP_SIGNING."""
        return not any(self._secret)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, SigningKey) and hmac.compare_digest(self._secret, other._secret)

    def __hash__(self) -> int:
        return hash(self.fingerprint)

    def __repr__(self) -> str:
        return f"SigningKey(fingerprint {self.fingerprint})"

    __str__ = __repr__

    def __reduce__(self):       # never pickled into a subprocess argument or a log by accident
        raise TypeError("a SigningKey is not picklable; pass the key file path instead")


def load_signing_key(path: str | os.PathLike[str]) -> SigningKey:
    """Read a key file: exactly 32 raw bytes, or 64 hex digits (whitespace around them allowed).

    Refused like ``ssh`` refuses a private key: missing, not a regular file, or any permission
    for group or others (``chmod 600``).  Errors name the file and the problem, never the bytes.
    """
    p = Path(path)
    shown = str(p)
    try:
        st = p.stat()
    except FileNotFoundError:
        raise SigningKeyError(shown, "no such file") from None
    except OSError as exc:
        raise SigningKeyError(shown, f"cannot stat: {exc.strerror or exc}") from None
    except ValueError:                  # a NUL byte in the path
        raise SigningKeyError(shown, "not a valid path") from None
    if not stat.S_ISREG(st.st_mode):
        raise SigningKeyError(shown, "not a regular file")
    mode = stat.S_IMODE(st.st_mode)
    if mode & 0o077:
        raise SigningKeyError(shown, f"permissions {mode:04o} let group/others access the key; "
                                     f"it must be readable by its owner only (chmod 600 {shown})")
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise SigningKeyError(shown, f"cannot read: {exc.strerror or exc}") from None
    return SigningKey(_parse_key_bytes(raw, shown))


def _parse_key_bytes(raw: bytes, shown: str) -> bytes:
    if len(raw) == KEY_LEN:
        key = raw
    else:
        text = raw.strip()
        if len(text) != 2 * KEY_LEN:
            raise SigningKeyError(shown, f"holds {len(raw)} bytes; expected {KEY_LEN} raw bytes "
                                         f"or {2 * KEY_LEN} hex digits")
        try:
            key = bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            raise SigningKeyError(shown, f"{2 * KEY_LEN} characters but not hex digits") from None
    if not any(key):
        raise SigningKeyError(shown, "the key is all zeros (SETUP_SIGNING's 'signing off' key)")
    return key


def write_signing_key(path: str | os.PathLike[str], secret: bytes | None = None) -> SigningKey:
    """Create a key file (mode 0600, 64 hex digits); a random key unless ``secret`` is given."""
    key = SigningKey(os.urandom(KEY_LEN) if secret is None else secret)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(key.secret.hex() + "\n")
    return key


# --- timestamps ---------------------------------------------------------------------------------

def ticks_from_unix(t_unix_s: float) -> int:
    """Signing timestamp [10 us since 2015-01-01] of a Unix time [s]."""
    return max(0, int((t_unix_s - SIGNING_EPOCH_UNIX_S) * TICKS_PER_S))


class SigningClock:
    """Strictly increasing signing timestamps: wall time, or one more than the last one.

    One clock can serve every link of a process (then every stream of it is increasing too).
    ``wall`` is injectable for tests.
    """

    def __init__(self, wall: Callable[[], float] = time.time) -> None:
        self._wall = wall
        self._last = 0

    def next(self) -> int:
        """Return the timestamp for the next signed packet (strictly increasing)."""
        t = max(self._last + 1, ticks_from_unix(self._wall()))
        self._last = t
        return t

    def advance_to(self, ticks: int) -> None:
        """Never sign below ``ticks`` (a peer's newer, correctly signed timestamp; the spec)."""
        self._last = max(self._last, int(ticks) - 1)


class OutgoingSigner:
    """Signs what one link sends: the key, this link's id, and the (shared) timestamp clock."""

    __slots__ = ("key", "link_id", "clock")

    def __init__(self, key: SigningKey, link_id: int, clock: SigningClock) -> None:
        if not 0 <= int(link_id) <= 255:
            raise ValueError(f"signing link id {link_id} outside 0..255")
        self.key = key
        self.link_id = int(link_id)
        self.clock = clock

    def prepare(self, mav: Any) -> None:
        """Make pymavlink's next ``msg.pack(mav)`` a signed frame with a fresh timestamp.

        The frame carries this signer's link id.  Call it before every pack: pymavlink itself
        only adds one timestamp per packet.
        """
        s = mav.signing
        s.secret_key = self.key.secret
        s.sign_outgoing = True
        s.link_id = self.link_id
        s.timestamp = self.clock.next()

    def __repr__(self) -> str:
        return f"OutgoingSigner(link {self.link_id}, {self.key!r})"


# --- verifying ----------------------------------------------------------------------------------

class Verdict(enum.Enum):
    """What :meth:`SignatureVerifier.check` made of a frame."""

    OK = "ok"
    UNSIGNED = "unsigned"              # MAVLink 1, or MAVLink 2 without the signed flag
    BAD_SIGNATURE = "bad_signature"    # wrong key, or altered in transit
    REPLAY = "replay"                  # timestamp not newer than the stream's last accepted one
    STALE = "stale"                    # more than a minute behind the receiver's time


def signature_fields(frame: bytes | bytearray) -> tuple[int, int, int, int, bytes] | None:
    """(sysid, compid, link id, timestamp, signature) of a signed MAVLink 2 frame, else None."""
    if len(frame) < 12 + SIGNATURE_BLOCK_LEN or frame[0] != 0xFD or not frame[2] & IFLAG_SIGNED:
        return None
    link_id = frame[-13]
    ts = int.from_bytes(frame[-12:-6], "little")
    return frame[5], frame[6], link_id, ts, bytes(frame[-6:])


def compute_signature(key: SigningKey, frame_without_signature: bytes | bytearray) -> bytes:
    """Compute the 6-byte signature of a frame whose last 6 bytes (the signature) are cut off."""
    return hashlib.sha256(key.secret + bytes(frame_without_signature)).digest()[:6]


class SignatureVerifier:
    """Checks incoming frames against one key, per (sysid, compid, link id) stream.

    The receiver's time is the newer of its wall clock and the newest timestamp it accepted
    (the spec's local timestamp).  Unlike the spec's minimum, *every* frame more than a minute
    behind that time is stale, not only the first of a new stream: a captured frame held back
    and delivered later is refused even if its stream never saw a newer one.  The signature is
    checked before the timestamp is believed, so a forged frame cannot move a stream forward.
    """

    def __init__(self, key: SigningKey, wall: Callable[[], float] = time.time) -> None:
        self.key = key
        self._wall = wall
        self._last: dict[tuple[int, int, int], int] = {}
        self.newest_ticks = 0

    def now_ticks(self) -> int:
        """Return the receiver's time [signing ticks]."""
        return max(ticks_from_unix(self._wall()), self.newest_ticks)

    def check(self, frame: bytes | bytearray) -> Verdict:
        """Judge one complete frame (header to signature); a frame judged OK is remembered."""
        f = signature_fields(frame)
        if f is None:
            return Verdict.UNSIGNED
        sysid, compid, link_id, ts, sig = f
        if not hmac.compare_digest(sig, compute_signature(self.key, frame[:-6])):
            return Verdict.BAD_SIGNATURE
        stream = (sysid, compid, link_id)
        last = self._last.get(stream)
        if last is not None and ts <= last:
            return Verdict.REPLAY
        if ts + STALE_LIMIT_TICKS < self.now_ticks():
            return Verdict.STALE
        self._last[stream] = ts
        if ts > self.newest_ticks:
            self.newest_ticks = ts
        return Verdict.OK


def setup_signing_fields(target_system: int, target_component: int, key: SigningKey,
                         initial_timestamp: int) -> dict[str, Any]:
    """SETUP_SIGNING (#256) fields (pymavlink ``setup_signing_encode`` keywords)."""
    return dict(target_system=int(target_system), target_component=int(target_component),
                secret_key=list(key.secret), initial_timestamp=int(initial_timestamp))


