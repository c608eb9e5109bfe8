"""A keyed sim_bridge vehicle obeys only correctly signed, fresh MAVLink 2 (real UDP, real
pymavlink signing on the peer's side: an implementation independent of ours).

Each attack streams a setpoint above hover thrust, asks for Offboard and arms; the verdict is
read from the vehicle's own HEARTBEAT and LOCAL_POSITION_NED, and from its rejection counters.
The same sequence, correctly signed, arms and climbs (so the attacks could have succeeded).
"""

from __future__ import annotations

import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from companion.transport.signing import SignatureVerifier, SigningKey, Verdict, ticks_from_unix

from _sb_client import running_bridge

pytestmark = pytest.mark.timeout(90)

KEY = SigningKey(bytes(range(1, 33)))
WRONG = SigningKey(bytes(range(64, 96)))
HOLD, OFFBOARD = 0x03040000, 0x00060000
ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
SET_MODE = mavlink.MAV_CMD_DO_SET_MODE
ARMED = 128


def _sign(client, key: SigningKey, link_id: int = 1) -> None:
    # accept whatever the vehicle signs (with any key): the client only has to send signed
    client.conn.setup_signing(key.secret, sign_outgoing=True, link_id=link_id,
                              allow_unsigned_callback=lambda mav, msg_id: True)


def _attempt_takeover(c) -> dict:
    """Stream thrust 0.7, request Offboard, arm; return ACKs, texts and the vehicle's state."""
    lpn0 = c.recv("LOCAL_POSITION_NED")
    c.start_stream(50.0, thrust=0.7)
    seen = c.collect(0.5)
    mode_acks = c.command(SET_MODE, 1, 6, timeout_s=1.5)
    seen += c.window
    arm_acks = c.command(ARM, 1, timeout_s=1.5)
    seen += c.window
    seen += c.collect(1.5)
    c.stop_stream()
    hb = c.wait_heartbeat()
    lpn = c.recv("LOCAL_POSITION_NED")
    return dict(acks=mode_acks + arm_acks, hb=hb, dz_m=lpn.z - lpn0.z,
                texts=[m.text for m in seen if m.get_type() == "STATUSTEXT"])


def _assert_untouched(result: dict) -> None:
    assert result["acks"] == []                            # dropped before the command handler
    assert not result["hb"].base_mode & ARMED
    assert result["hb"].custom_mode == HOLD
    assert abs(result["dz_m"]) < 0.05


def _signing_texts(texts) -> list[str]:
    return [t for t in texts if t.startswith("Signing: rejected")]


def test_that_a_correctly_signed_peer_arms_and_climbs_a_keyed_vehicle():
    with running_bridge(speed=4.0, signing_key=KEY) as (bridge, (c,)):
        _sign(c, KEY)
        c.wait_ready()
        c.start_stream(50.0, thrust=0.5)
        c.collect(0.3)
        assert c.set_mode(6) == 0
        assert c.command_result(ARM, 1) == 0
        assert c.wait_heartbeat(cond=lambda m: m.base_mode & ARMED).custom_mode == OFFBOARD
        c.update_stream(thrust=0.65)
        c.recv("LOCAL_POSITION_NED", 20, lambda m: m.z < -1.0)
        c.stop_stream()
        st = bridge.stats()["sysid1"]
        assert st["signing_accepted"] > 20 and st["setpoints_accepted"] > 20
        assert not any(k.startswith("signing_rejected") for k in st)


def test_that_an_unsigned_peer_can_neither_arm_nor_switch_nor_move_a_keyed_vehicle():
    with running_bridge(speed=4.0, signing_key=KEY) as (bridge, (c,)):
        c.wait_ready()
        result = _attempt_takeover(c)
        _assert_untouched(result)
        st = bridge.stats()["sysid1"]
        assert st["signing_rejected_unsigned"] >= 50       # setpoints, commands, heartbeats
        assert st.get("setpoints_accepted", 0) == 0 and st.get("signing_accepted", 0) == 0
        assert len(_signing_texts(result["texts"])) == 1, result["texts"]   # said once


def test_that_a_peer_with_the_wrong_key_can_neither_arm_nor_switch_nor_move_it():
    with running_bridge(speed=4.0, signing_key=KEY) as (bridge, (c,)):
        _sign(c, WRONG)
        c.wait_ready()
        result = _attempt_takeover(c)
        _assert_untouched(result)
        st = bridge.stats()["sysid1"]
        assert st["signing_rejected_bad_signature"] >= 50
        assert st.get("signing_rejected_unsigned", 0) == 0
        assert len(_signing_texts(result["texts"])) == 1


def test_that_replayed_signed_setpoints_and_commands_are_refused():
    # The owner's signed traffic is captured while the vehicle is not ready to arm (its
    # preflight lasts 6 s of vehicle time): setpoints, Offboard, an arm that is denied, Hold.
    with running_bridge(speed=4.0, signing_key=KEY, boot_ready_s=6.0) as (bridge, (c,)):
        _sign(c, KEY)
        mav = c.mav
        captured: list[bytes] = []

        def send(msg) -> None:
            with c._send_lock:
                buf = bytes(msg.pack(mav))
                mav.seq = (mav.seq + 1) & 0xFF
                c.conn.write(buf)
            captured.append(buf)

        for _ in range(25):
            send(mav.set_attitude_target_encode(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.7))
            c.collect(0.02)
        send(mav.command_long_encode(1, 1, SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0))
        c.wait_heartbeat(cond=lambda m: m.custom_mode == OFFBOARD)
        send(mav.command_long_encode(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0))
        send(mav.command_long_encode(1, 1, SET_MODE, 0, 1, 4, 3, 0, 0, 0, 0))   # Hold
        c.wait_heartbeat(cond=lambda m: m.custom_mode == HOLD)
        c.wait_ready()
        accepted_before = bridge.stats()["sysid1"]["signing_accepted"]
        # The attacker replays the whole capture (in order, three times) at 50 Hz.
        lpn0 = c.recv("LOCAL_POSITION_NED")
        seen = []
        for _ in range(3):
            for buf in captured:
                c.conn.write(buf)
                seen += c.collect(0.02)
        seen += c.collect(1.0)
        hb = c.wait_heartbeat()
        lpn = c.recv("LOCAL_POSITION_NED")
        assert not hb.base_mode & ARMED and hb.custom_mode == HOLD
        assert abs(lpn.z - lpn0.z) < 0.05
        assert not [m for m in seen if m.get_type() == "COMMAND_ACK"]
        st = bridge.stats()["sysid1"]
        assert st["signing_rejected_replay"] == 3 * len(captured)
        # ... while the owner, signing afresh, still can arm it.
        c.start_stream(50.0, thrust=0.5)
        c.collect(0.3)
        assert c.set_mode(6) == 0
        assert c.command_result(ARM, 1) == 0
        c.stop_stream()
        assert bridge.stats()["sysid1"]["signing_accepted"] > accepted_before


def test_that_a_keyed_vehicle_signs_its_telemetry_with_its_key():
    with running_bridge(speed=4.0, signing_key=KEY) as (bridge, (c,)):
        verifier = SignatureVerifier(KEY)
        msgs = c.collect(0.5)
        assert len(msgs) > 20
        assert {verifier.check(m.get_msgbuf()) for m in msgs} == {Verdict.OK}


# --- provisioning with SETUP_SIGNING ------------------------------------------------------------

def _setup_signing(c, key: SigningKey, ts: int | None = None) -> None:
    ts = ticks_from_unix(time.time()) if ts is None else ts
    with c._send_lock:
        c.mav.setup_signing_send(1, 1, list(key.secret), ts)


def test_that_an_unkeyed_vehicle_refuses_setup_signing_unless_told_to_accept_it():
    with running_bridge(speed=4.0) as (bridge, (c,)):
        _setup_signing(c, KEY)
        c.collect(0.5)
        v = bridge.vehicles[0]
        assert not v.signing.keyed
        assert bridge.stats()["sysid1"]["signing_setup_refused"] == 1
        c.wait_ready()
        assert c.set_mode(6) == 0                          # unsigned traffic still obeyed


def test_that_setup_signing_keys_a_vehicle_once_and_only_the_key_holder_changes_it():
    with running_bridge(speed=4.0, signing_accept_setup=True) as (bridge, (c,)):
        v = bridge.vehicles[0]
        _setup_signing(c, KEY)
        c.collect(0.3)
        assert v.signing.keyed and v.signing.key == KEY
        # an intruder's unsigned SETUP_SIGNING cannot re-key it ...
        _setup_signing(c, WRONG)
        c.collect(0.3)
        assert v.signing.key == KEY
        assert bridge.stats()["sysid1"]["signing_rejected_unsigned"] >= 1
        # ... the key holder can: all-zero key and timestamp 0 turn signing off
        _sign(c, KEY)
        _setup_signing(c, KEY)                             # rotation (to the same key)
        c.collect(0.3)
        with c._send_lock:
            c.mav.setup_signing_send(1, 1, [0] * 32, 0)
        c.collect(0.3)
        assert not v.signing.keyed
        st = bridge.stats()["sysid1"]
        assert st["signing_setup_accepted"] == 2 and st["signing_disabled"] == 1
