"""Tier 1: MAVLink 2 signing -- key files, our signer against pymavlink's checker, our verifier
against pymavlink's signer (two independent implementations of the same spec)."""

from __future__ import annotations

import os
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from companion.transport import mavlink_codec as codec
from companion.transport.signing import (
    SIGNING_EPOCH_UNIX_S,
    STALE_LIMIT_TICKS,
    TICKS_PER_S,
    OutgoingSigner,
    SignatureVerifier,
    SigningClock,
    SigningKey,
    SigningKeyError,
    Verdict,
    load_signing_key,
    ticks_from_unix,
    write_signing_key,
)

KEY = SigningKey(bytes(range(1, 33)))
OTHER = SigningKey(bytes(range(101, 133)))


def _key_file(tmp_path, content: bytes, mode: int = 0o600, name: str = "k"):
    p = tmp_path / name
    p.write_bytes(content)
    os.chmod(p, mode)
    return p


# --- key files ----------------------------------------------------------------------------------

def test_that_a_raw_or_hex_key_file_loads_the_same_key(tmp_path):
    raw = _key_file(tmp_path, KEY.secret, name="raw")
    hexed = _key_file(tmp_path, KEY.secret.hex().encode() + b"\n", name="hex")
    assert load_signing_key(raw) == KEY == load_signing_key(hexed)


@pytest.mark.parametrize("content, mode, words", [
    (KEY.secret, 0o640, "permissions 0640"),
    (KEY.secret, 0o604, "permissions 0604"),
    (KEY.secret[:31], 0o600, "holds 31 bytes"),
    (KEY.secret + b"\n", 0o600, "holds 33 bytes"),
    (b"zz" * 32, 0o600, "not hex digits"),
    (bytes(32), 0o600, "all zeros"),
])
def test_that_a_bad_key_file_is_refused_with_its_name_and_the_problem(tmp_path, content, mode,
                                                                      words):
    p = _key_file(tmp_path, content, mode)
    with pytest.raises(SigningKeyError) as err:
        load_signing_key(p)
    msg = str(err.value)
    assert str(p) in msg and words in msg
    assert KEY.secret.hex() not in msg and KEY.secret.hex()[:16] not in msg


def test_that_a_missing_key_file_or_a_directory_is_refused(tmp_path):
    with pytest.raises(SigningKeyError, match="no such file"):
        load_signing_key(tmp_path / "nope")
    with pytest.raises(SigningKeyError, match="not a regular file"):
        load_signing_key(tmp_path)


def test_that_a_written_key_file_is_owner_only_and_loads(tmp_path):
    key = write_signing_key(tmp_path / "new.key")
    assert (tmp_path / "new.key").stat().st_mode & 0o777 == 0o600
    assert load_signing_key(tmp_path / "new.key") == key
    with pytest.raises(FileExistsError):               # never overwrites a key
        write_signing_key(tmp_path / "new.key")


def test_that_the_key_never_shows_in_repr_str_or_a_pickle():
    import pickle

    for text in (repr(KEY), str(KEY), f"{KEY}", repr(OutgoingSigner(KEY, 3, SigningClock()))):
        assert KEY.secret.hex() not in text and str(list(KEY.secret)) not in text
        assert KEY.fingerprint in text
    with pytest.raises(TypeError):
        pickle.dumps(KEY)
    assert KEY.fingerprint != OTHER.fingerprint


# --- timestamps ---------------------------------------------------------------------------------

def test_that_timestamps_count_10us_since_2015_and_strictly_increase():
    assert ticks_from_unix(SIGNING_EPOCH_UNIX_S + 1.5) == 150_000
    clock = SigningClock(wall=lambda: SIGNING_EPOCH_UNIX_S + 10.0)   # frozen wall clock
    a, b, c = clock.next(), clock.next(), clock.next()
    assert (a, b, c) == (10 * TICKS_PER_S, 10 * TICKS_PER_S + 1, 10 * TICKS_PER_S + 2)
    clock.advance_to(20 * TICKS_PER_S)
    assert clock.next() == 20 * TICKS_PER_S


# --- our signer, pymavlink's checker ------------------------------------------------------------

def _signed_by_us(key: SigningKey, link_id: int = 7, n: int = 3, sysid: int = 250):
    c = codec.Codec(sysid, 191, signer=OutgoingSigner(key, link_id, SigningClock()))
    return [c.encode(codec.encode_arm(1, 1, True)) for _ in range(n)]


def _pymavlink_receiver(key: SigningKey):
    rx = mavlink.MAVLink(None)
    rx.signing.secret_key = key.secret
    rx.signing.timestamp = ticks_from_unix(time.time())
    return rx


def test_that_pymavlink_accepts_what_the_companion_signs():
    frames = _signed_by_us(KEY)
    rx = _pymavlink_receiver(KEY)
    msgs = [rx.parse_char(f) for f in frames]
    assert all(m is not None and m.get_type() == "COMMAND_LONG" for m in msgs)
    assert all(m._signed and m._link_id == 7 for m in msgs)
    assert rx.signing.goodsig_count == 3 and rx.signing.badsig_count == 0


def test_that_pymavlink_refuses_what_the_companion_signs_with_another_key():
    rx = _pymavlink_receiver(OTHER)
    for f in _signed_by_us(KEY, n=2):
        with pytest.raises(mavlink.MAVError, match="signature"):
            rx.parse_char(f)
    assert rx.signing.badsig_count == 2


# --- pymavlink's signer, our verifier -----------------------------------------------------------

def _signed_by_pymavlink(key: SigningKey, *, timestamp: int | None = None, link_id: int = 2,
                         n: int = 1, sysid: int = 255):
    tx = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=190)
    tx.signing.secret_key = key.secret
    tx.signing.sign_outgoing = True
    tx.signing.link_id = link_id
    tx.signing.timestamp = ticks_from_unix(time.time()) if timestamp is None else timestamp
    out = []
    for _ in range(n):
        out.append(bytes(tx.set_attitude_target_encode(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5)
                         .pack(tx)))
        tx.seq = (tx.seq + 1) & 0xFF
    return out


def test_that_correctly_signed_frames_pass_and_each_fault_is_named():
    v = SignatureVerifier(KEY)
    good = _signed_by_pymavlink(KEY, n=3)
    assert [v.check(f) for f in good] == [Verdict.OK] * 3
    assert v.check(good[1]) is Verdict.REPLAY                      # captured and re-sent
    assert v.check(good[2]) is Verdict.REPLAY                      # the newest one too
    assert v.check(_signed_by_pymavlink(OTHER)[0]) is Verdict.BAD_SIGNATURE
    tampered = bytearray(_signed_by_pymavlink(KEY)[0])
    tampered[12] ^= 0x01                                           # one payload bit
    assert v.check(tampered) is Verdict.BAD_SIGNATURE
    unsigned = bytes(mavlink.MAVLink(None, srcSystem=255).heartbeat_encode(6, 8, 0, 0, 4)
                     .pack(mavlink.MAVLink(None, srcSystem=255)))
    assert v.check(unsigned) is Verdict.UNSIGNED


def test_that_streams_are_kept_apart_by_link_and_system():
    v = SignatureVerifier(KEY)
    t = ticks_from_unix(time.time())
    assert v.check(_signed_by_pymavlink(KEY, timestamp=t, link_id=1)[0]) is Verdict.OK
    # same timestamp on another link / from another system: another stream, not a replay
    assert v.check(_signed_by_pymavlink(KEY, timestamp=t, link_id=2)[0]) is Verdict.OK
    assert v.check(_signed_by_pymavlink(KEY, timestamp=t, sysid=254)[0]) is Verdict.OK
    assert v.check(_signed_by_pymavlink(KEY, timestamp=t, link_id=1)[0]) is Verdict.REPLAY


def test_that_frames_more_than_a_minute_old_are_stale_and_a_forgery_moves_nothing():
    now = [SIGNING_EPOCH_UNIX_S + 1000.0]
    v = SignatureVerifier(KEY, wall=lambda: now[0])
    t_now = ticks_from_unix(now[0])
    assert v.check(_signed_by_pymavlink(KEY, timestamp=t_now - STALE_LIMIT_TICKS - 1)[0]) \
        is Verdict.STALE
    assert v.check(_signed_by_pymavlink(KEY, timestamp=t_now - STALE_LIMIT_TICKS + 100)[0]) \
        is Verdict.OK
    # a frame with the wrong key but a far-future timestamp must not raise the stream's mark
    assert v.check(_signed_by_pymavlink(OTHER, timestamp=t_now + 10**9)[0]) \
        is Verdict.BAD_SIGNATURE
    assert v.check(_signed_by_pymavlink(KEY, timestamp=t_now)[0]) is Verdict.OK
    # a held-back frame of a known stream, delivered after it went stale, is refused too
    old = _signed_by_pymavlink(KEY, timestamp=t_now + 10, link_id=5)[0]
    now[0] += 61.0
    assert v.check(old) is Verdict.STALE


# --- the mission key ----------------------------------------------------------------------------

def _mission_with_key(tmp_path, key_value: str):
    import yaml

    from companion.mission import load_mission

    root = __import__("pathlib").Path(__file__).resolve().parents[2]
    doc = yaml.safe_load((root / "missions" / "field160.yaml").read_text())
    doc["transport"]["signing_key_file"] = key_value
    path = tmp_path / "m" / "mission.yaml"
    path.parent.mkdir(exist_ok=True)
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return lambda: load_mission(path)


def test_that_the_mission_key_file_is_relative_to_the_mission_and_checked_at_load(tmp_path):
    from companion.errors import MissionError

    load = _mission_with_key(tmp_path, "keys/fleet.key")
    with pytest.raises(MissionError) as err:
        load()
    assert err.value.path == "transport.signing_key_file" and "no such file" in str(err.value)
    (tmp_path / "m" / "keys").mkdir()
    key = write_signing_key(tmp_path / "m" / "keys" / "fleet.key")
    m = load()
    assert m.transport.signing_key_file == str(tmp_path / "m" / "keys" / "fleet.key")
    assert load_signing_key(m.transport.signing_key_file) == key
    os.chmod(tmp_path / "m" / "keys" / "fleet.key", 0o660)
    with pytest.raises(MissionError, match=r"transport.signing_key_file: permissions 0660"):
        load()
