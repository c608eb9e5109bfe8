"""MAVLink 2 signing of one emulated vehicle: what it lets in, and how it gets its key.

Once keyed, every message from any link must be correctly signed with the vehicle's key
(:class:`flightcore.signing.SignatureVerifier`: signature, replay per stream, more than
a minute old), except RADIO_STATUS, ADSB_VEHICLE and COLLISION, which PX4's signing
(PR #25284) accepts unsigned.  Each refusal is counted by reason in the vehicle's ``stats``
(``signing_rejected_unsigned`` / ``_bad_signature`` / ``_replay`` / ``_stale``) and the first
one is announced in a single STATUSTEXT (never one per packet: a flood would drown the link).

Keys come from the bridge's configuration (``--signing-key-file``) or from SETUP_SIGNING:

* not keyed: SETUP_SIGNING is accepted only when the bridge was started with
  ``signing_accept_setup`` -- the stand-in for PX4's rule that SETUP_SIGNING counts only on a
  USB link (a cable on the bench).  Over a radio, accepting the first SETUP_SIGNING would let
  whoever speaks first lock the owner out, so by default it is refused and counted;
* keyed: SETUP_SIGNING passes the same gate as everything else (signed with the current key),
  then replaces the key (rotation) or, with the all-zero key and timestamp 0, turns signing off.

While keyed, everything the vehicle sends is signed too (as PX4 does once it has a key):
:meth:`SigningGate.outgoing` gives each link's signer.
"""

from __future__ import annotations

import time
from collections import Counter
from typing import Callable

from pymavlink.dialects.v20 import common as mavlink

from flightcore.signing import (
    UNSIGNED_ALLOWED_MSG_IDS,
    OutgoingSigner,
    SignatureVerifier,
    SigningClock,
    SigningKey,
    Verdict,
)

SEVERITY_WARNING = 4
SEVERITY_NOTICE = 5


class SigningGate:
    """The signing state of one vehicle (sysid ``sysid``).

    ``notify(severity, text)`` sends a STATUSTEXT; ``stats`` is the vehicle's counter.
    """

    def __init__(self, sysid: int, stats: Counter, notify: Callable[[int, str], None], *,
                 key: SigningKey | None = None, accept_setup: bool = False,
                 wall: Callable[[], float] = time.time) -> None:
        self.sysid = int(sysid)
        self.stats = stats
        self._notify = notify
        self.accept_setup = bool(accept_setup)
        self._wall = wall
        self.clock = SigningClock(wall)
        self.verifier: SignatureVerifier | None = None
        self._signers: dict[int, OutgoingSigner] = {}
        self._announced = False
        if key is not None:
            self._set_key(key)

    @property
    def keyed(self) -> bool:
        """Whether a signing key is set."""
        return self.verifier is not None

    @property
    def key(self) -> SigningKey | None:
        """The current signing key, or None."""
        return self.verifier.key if self.verifier is not None else None

    def _set_key(self, key: SigningKey | None) -> None:
        self._signers.clear()
        self.verifier = None if key is None else SignatureVerifier(key, self._wall)

    def outgoing(self, link_id: int) -> OutgoingSigner | None:
        """Signer for what link ``link_id`` sends, or None while not keyed."""
        v = self.verifier
        if v is None:
            return None
        s = self._signers.get(link_id)
        if s is None:
            s = self._signers[link_id] = OutgoingSigner(v.key, link_id, self.clock)
        return s

    # --- incoming -------------------------------------------------------------------------------

    def admit(self, msg) -> bool:
        """Tell whether ``msg`` may be handled; SETUP_SIGNING is consumed here (always False)."""
        mid = msg.get_msgId()
        v = self.verifier
        if v is None:
            if mid == mavlink.MAVLINK_MSG_ID_SETUP_SIGNING:
                self._setup_unkeyed(msg)
                return False
            return True
        verdict = v.check(msg.get_msgbuf())
        if verdict is Verdict.OK:
            self.stats["signing_accepted"] += 1
            self.clock.advance_to(v.newest_ticks)
            if mid == mavlink.MAVLINK_MSG_ID_SETUP_SIGNING:
                self._setup_keyed(msg)
                return False
            return True
        if verdict is Verdict.UNSIGNED and mid in UNSIGNED_ALLOWED_MSG_IDS:
            self.stats["signing_unsigned_allowed"] += 1
            return True
        self.stats[f"signing_rejected_{verdict.value}"] += 1
        if not self._announced:
            self._announced = True
            self._notify(SEVERITY_WARNING,
                         f"Signing: rejected {verdict.value.replace('_', ' ')} "
                         f"{msg.get_type()} from {msg.get_srcSystem()}/"
                         f"{msg.get_srcComponent()}; further rejects only counted")
        return False

    def _for_us(self, msg) -> bool:
        if msg.target_system == self.sysid and msg.target_component in (0, 1):
            return True
        self.stats["signing_setup_wrong_target"] += 1
        return False

    def _setup_unkeyed(self, msg) -> None:
        if not self._for_us(msg):
            return
        if not self.accept_setup:
            self.stats["signing_setup_refused"] += 1
            self._notify(SEVERITY_WARNING, "Signing: SETUP_SIGNING refused on this link")
            return
        key = _key_of(msg)
        if key is None or key.is_zero:
            self.stats["signing_setup_refused"] += 1
            return
        self._set_key(key)
        assert self.verifier is not None              # keyed now
        self.verifier.newest_ticks = int(msg.initial_timestamp)
        self.clock.advance_to(int(msg.initial_timestamp))
        self.stats["signing_setup_accepted"] += 1
        self._notify(SEVERITY_NOTICE, f"Signing: key {key.fingerprint} set")

    def _setup_keyed(self, msg) -> None:
        if not self._for_us(msg):
            return
        key = _key_of(msg)
        if key is None or (key.is_zero and int(msg.initial_timestamp) != 0):
            self.stats["signing_setup_refused"] += 1
            return
        if key.is_zero:
            self._set_key(None)
            self._announced = False
            self.stats["signing_disabled"] += 1
            self._notify(SEVERITY_NOTICE, "Signing: disabled")
            return
        assert self.verifier is not None              # keyed (_setup_keyed)
        newest = self.verifier.newest_ticks
        self._set_key(key)
        assert self.verifier is not None
        self.verifier.newest_ticks = max(newest, int(msg.initial_timestamp))
        self.stats["signing_setup_accepted"] += 1
        self._notify(SEVERITY_NOTICE, f"Signing: key {key.fingerprint} set")


def _key_of(msg) -> SigningKey | None:
    try:
        return SigningKey(bytes(msg.secret_key).ljust(32, b"\0"))
    except (TypeError, ValueError):
        return None
