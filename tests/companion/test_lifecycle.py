"""Tier 1/2: the per-vehicle offboard lifecycle against a scripted PX4 (FakeClock, no sockets)."""

from __future__ import annotations

import math
from typing import Callable

import pytest

from companion.errors import LinkTimeoutError, OffboardRejectedError, VehicleCheckError
from companion.offboard.lifecycle import LifecycleConfig, Phase, VehicleLifecycle
from companion.transport.clock import FakeClock
from companion.transport.mavlink_codec import MODE_LAND, MODE_OFFBOARD, MavResult

from _px4_fake import FakePx4, PipeLink, Px4Script

MASS_KG, G = 1.6, 9.8
DT_S = 0.01


class Rig:
    """One lifecycle + one fake PX4 on an in-memory link, stepped at 100 Hz of fake time."""

    def __init__(self, script: Px4Script | None = None, **cfg) -> None:
        self.clock = FakeClock()
        self.px4 = FakePx4(1, script)
        self.link = PipeLink([self.px4], self.clock).connect()
        cfg.setdefault("mass_kg", MASS_KG)
        cfg.setdefault("gravity_m_s2", G)
        self.lc = VehicleLifecycle("uav1", 1, 1, self.link, self.clock, LifecycleConfig(**cfg))
        self.thrust_n = MASS_KG * G * 1.3       # climb when flying
        self.px4_modes: list[tuple[float, int, bool]] = []   # (t, custom_mode, armed)

    def tick(self, proceed: bool = True) -> None:
        for m in self.link.poll():
            self.lc.on_message(m)
        self.lc.step()
        if proceed and self.lc.phase is Phase.STREAMING:
            self.lc.proceed()
        self.lc.stream(self.thrust_n, (0.0, 0.0, math.pi / 2))
        self.link.service(self.clock.now_s())
        self.px4_modes.append((self.clock.now_s(), self.px4.mode.custom_mode, self.px4.armed))
        self.clock.advance(DT_S)

    def run_until(self, cond: Callable[[VehicleLifecycle], bool], max_s: float = 40.0,
                  proceed: bool = True) -> None:
        while not cond(self.lc):
            if self.clock.now_s() > max_s:
                raise AssertionError(f"timed out in {self.lc.phase} (failure {self.lc.failure})")
            self.tick(proceed)

    def sent(self, name: str, command: int | None = None) -> list[tuple[float, dict]]:
        return [(t, f) for t, (n, f) in self.link.sent
                if n == name and (command is None or f.get("command") == command)]


def _terminal(lc: VehicleLifecycle) -> bool:
    return lc.terminal


def test_that_offboard_is_not_requested_before_setpoints_stream():
    # Fixture
    rig = Rig()
    # Test
    rig.run_until(lambda lc: lc.phase is Phase.FLYING)
    # Assert
    sp = rig.sent("set_attitude_target")
    (t_mode, _), *_ = rig.sent("command_long", 176)
    before = [t for t, _ in sp if t < t_mode]
    assert len(before) >= 100
    assert t_mode - sp[0][0] >= 1.0
    (t_arm, f_arm), *_ = rig.sent("command_long", 400)
    assert f_arm["param1"] == 1.0 and t_arm > t_mode
    # arm only after the HEARTBEAT showed Offboard
    assert any(t < t_arm and cm == MODE_OFFBOARD.custom_mode for t, cm, _ in rig.px4_modes)
    assert rig.lc.hover_thrust == 0.5
    assert rig.px4.armed


def test_that_parameters_are_read_and_int32_decoded_bytewise():
    rig = Rig()
    rig.run_until(lambda lc: lc.phase is Phase.STREAMING)
    assert rig.lc.params["COM_OBL_RC_ACT"] == 0
    assert rig.lc.params["NAV_RCL_ACT"] == 2
    assert isinstance(rig.lc.params["NAV_RCL_ACT"], int)
    assert rig.lc.params["COM_OF_LOSS_T"] == pytest.approx(1.0)


def test_that_no_setpoint_is_streamed_before_checks_pass():
    rig = Rig()
    rig.run_until(lambda lc: lc.phase is Phase.STREAMING)
    t_stream = rig.lc.history[-1][0]
    assert all(t >= t_stream for t, _ in rig.sent("set_attitude_target"))


def test_that_the_lifecycle_waits_for_proceed():
    rig = Rig()
    rig.run_until(lambda lc: lc.ready, proceed=False)
    for _ in range(300):
        rig.tick(proceed=False)
    assert rig.lc.phase is Phase.STREAMING
    assert rig.sent("command_long", 176) == []


def test_that_denied_arming_raises_with_px4_reason_and_leaves_nothing_armed():
    rig = Rig(Px4Script(arm_result=MavResult.TEMPORARILY_REJECTED))
    rig.run_until(_terminal)
    lc = rig.lc
    assert lc.phase is Phase.ABORTED
    err = lc.failure
    assert isinstance(err, OffboardRejectedError)
    assert err.result == "MAV_RESULT_TEMPORARILY_REJECTED"
    assert err.origin.startswith("arm")
    assert err.statustext == "Arming denied: Resolve system health failures first"
    assert not any(armed for _, _, armed in rig.px4_modes)
    # the vehicle was taken out of Offboard, and setpoints kept coming until then
    assert rig.px4.mode != MODE_OFFBOARD
    t_left = next(t for t, cm, _ in reversed(rig.px4_modes) if cm == MODE_OFFBOARD.custom_mode)
    assert rig.sent("set_attitude_target")[-1][0] >= t_left
    assert not lc.wants_setpoints


def _arm_ack_s(rig: Rig) -> float:
    """When the fake got (and at once ACKed) the first arm request."""
    return next(t for t, m in rig.px4.received
                if m.get_type() == "COMMAND_LONG" and m.command == 400 and m.param1 == 1.0)


def test_that_an_accepted_arm_the_heartbeats_deny_fails_after_the_confirm_window():
    """PX4 ACKs the arm but stays disarmed: given up once two HEARTBEATs after the ACK said so
    and the 3 s window has passed, with nothing left armed."""
    rig = Rig(Px4Script(arm_acked_unarmed=True))
    rig.run_until(_terminal)
    err = rig.lc.failure
    assert isinstance(err, OffboardRejectedError) and err.result == "STATE_NOT_REACHED"
    assert "3 HEARTBEAT(s)" in str(err) or "2 HEARTBEAT(s)" in str(err)
    t_fail = next(t for t, p in rig.lc.history if p is Phase.ABORTED or p is Phase.SAFING)
    assert 3.0 < t_fail - _arm_ack_s(rig) < 4.1
    assert not rig.px4.armed


def test_that_heartbeats_lost_after_an_accepted_arm_do_not_fail_it():
    """The downlink loses every HEARTBEAT for 5 s around the arm (a lossy radio): the old rule
    gave up 3 s after the ACK though the vehicle had armed; now the first HEARTBEAT heard
    confirms it and the flight goes on."""
    healthy = Rig()
    healthy.run_until(lambda lc: lc.phase is Phase.FLYING)
    t_arm = _arm_ack_s(healthy)
    rig = Rig(Px4Script(heartbeats_lost_s=(t_arm - 0.5, t_arm + 5.0)))
    rig.run_until(lambda lc: lc.phase is Phase.FLYING or lc.terminal)
    assert rig.lc.phase is Phase.FLYING, rig.lc.failure
    assert rig.clock.now_s() > t_arm + 5.0


def test_that_a_denied_mode_change_aborts_before_arming():
    rig = Rig(Px4Script(mode_result=MavResult.TEMPORARILY_REJECTED))
    rig.run_until(_terminal)
    err = rig.lc.failure
    assert isinstance(err, OffboardRejectedError)
    assert err.origin.startswith("set_mode OFFBOARD")
    assert err.statustext == "Switching to Offboard is currently not available"
    assert rig.sent("command_long", 400) == []
    assert rig.px4.arm_requests == 0 and not rig.px4.armed


def test_that_a_missing_ack_is_retried_then_reported():
    rig = Rig(Px4Script(answer_commands=False), command_retries=3, ack_timeout_s=0.5)
    rig.run_until(_terminal)
    err = rig.lc.failure
    assert isinstance(err, OffboardRejectedError) and err.result == "NO_ACK"
    offboard_requests = [f for _, f in rig.sent("command_long", 176) if f["param2"] == 6.0]
    assert len(offboard_requests) == 3
    assert [f["confirmation"] for f in offboard_requests] == [0, 1, 2]
    assert rig.sent("command_long", 400) == [] or not rig.px4.armed
    assert not rig.px4.armed


def test_that_a_vehicle_that_is_not_px4_is_refused_before_anything_is_sent():
    rig = Rig(Px4Script(autopilot=3))
    rig.run_until(_terminal)
    err = rig.lc.failure
    assert isinstance(err, VehicleCheckError) and err.check == "autopilot"
    assert "ARDUPILOTMEGA" in str(err) and "PX4 (12)" in str(err)
    assert rig.sent("set_attitude_target") == [] and rig.sent("command_long") == []


def test_that_a_vehicle_that_is_not_a_quadrotor_is_refused():
    rig = Rig(Px4Script(mav_type=1))
    rig.run_until(_terminal)
    assert isinstance(rig.lc.failure, VehicleCheckError)
    assert rig.lc.failure.check == "vehicle type"


@pytest.mark.parametrize("hover", [0.0, 1.0, 1.3])
def test_that_hover_thrust_outside_open_unit_interval_stops_before_arming(hover):
    rig = Rig(Px4Script(hover_thrust=hover))
    rig.run_until(_terminal)
    err = rig.lc.failure
    assert isinstance(err, VehicleCheckError) and err.check == "MPC_THR_HOVER"
    assert "outside (0, 1)" in str(err)
    assert rig.sent("set_attitude_target") == [] and rig.sent("command_long") == []


def test_that_a_silent_vehicle_gives_a_heartbeat_timeout():
    rig = Rig(Px4Script(silent_after_s=0.0), connect_timeout_s=2.0)
    rig.run_until(_terminal)
    err = rig.lc.failure
    assert isinstance(err, LinkTimeoutError) and err.system_id == 1
    assert "HEARTBEAT" in str(err)


def test_that_landing_streams_until_out_of_offboard_and_confirms_disarm():
    rig = Rig()
    rig.run_until(lambda lc: lc.phase is Phase.FLYING)
    rig.run_until(lambda lc: rig.px4.z_up_m > 3.0)
    rig.lc.request_land("test")
    t_land = rig.clock.now_s()
    rig.run_until(_terminal, max_s=80)
    assert rig.lc.phase is Phase.LANDED and rig.lc.failure is None
    assert not rig.px4.armed
    (t_cmd, _), *_ = rig.sent("command_long", 21)
    assert t_cmd == pytest.approx(t_land, abs=0.02)
    # first heartbeat-visible AUTO.LAND: setpoints must run at least until then
    t_land_mode = next(t for t, cm, _ in rig.px4_modes if cm == MODE_LAND.custom_mode)
    last_sp = rig.sent("set_attitude_target")[-1][0]
    assert last_sp >= t_land_mode
    assert last_sp <= t_land_mode + 1.1        # ...and stopped once a HEARTBEAT showed it


def test_that_a_px4_failsafe_out_of_offboard_is_reported_and_landed():
    rig = Rig(Px4Script(failsafe_at_s=8.0))
    rig.run_until(_terminal, max_s=80)
    err = rig.lc.failure
    assert isinstance(err, OffboardRejectedError) and err.result == "PX4_FAILSAFE"
    assert "AUTO.RTL" in str(err) and "Failsafe activated" in str(err)
    assert Phase.FAILSAFE in [p for _, p in rig.lc.history]
    assert rig.sent("command_long", 21), "Land was not commanded after the failsafe"
    assert rig.lc.phase is Phase.LANDED and not rig.px4.armed


def test_that_ground_abort_after_arming_disarms_and_leaves_offboard():
    rig = Rig()
    rig.thrust_n = 0.0                       # stays on the ground
    rig.run_until(lambda lc: lc.phase is Phase.FLYING)
    rig.run_until(lambda lc: rig.px4.armed)
    rig.lc.request_land("abort on ground")
    rig.run_until(_terminal)
    assert rig.lc.phase is Phase.ABORTED
    assert [f["param1"] for _, f in rig.sent("command_long", 400)][-1] == 0.0
    assert not rig.px4.armed and rig.px4.mode != MODE_OFFBOARD


# --- telemetry set-up (SET_MESSAGE_INTERVAL in CHECKING) -------------------------------------

def _intervals(rig: Rig) -> list[tuple[float, dict]]:
    return rig.sent("command_long", 511)


def test_that_the_telemetry_is_configured_before_streaming():
    from companion.offboard.lifecycle import DEFAULT_STREAM_RATES_HZ
    rig = Rig()
    rig.run_until(lambda lc: lc.phase is Phase.FLYING)
    cmds = _intervals(rig)
    # one command per configured stream, in the configured order, all before the first setpoint
    assert [int(f["param1"]) for _, f in cmds] == [m for m, _ in DEFAULT_STREAM_RATES_HZ]
    t_first_sp = rig.sent("set_attitude_target")[0][0]
    assert all(t < t_first_sp for t, _ in cmds)
    by_id = {int(f["param1"]): f for _, f in cmds}
    assert by_id[31]["param2"] == 20000.0 and by_id[32]["param2"] == 20000.0     # 50 Hz
    assert by_id[33]["param2"] == 100000.0                                        # 10 Hz
    assert by_id[30]["param2"] == -1.0 and by_id[105]["param2"] == -1.0          # stopped
    assert 0 not in by_id                                                        # HEARTBEAT
    for f in by_id.values():             # PX4 refuses non-zero p3/p4/p7 (NaN is not zero)
        assert [f[f"param{k}"] for k in range(3, 8)] == [0.0] * 5
        assert (f["target_system"], f["target_component"]) == (1, 1)
    # the fake applied them; ids it has no stream for answered FAILED: no warning for a stop,
    # a warning for a rate it cannot set (it has no SYS_STATUS)
    assert rig.px4.periods["att"] == pytest.approx(0.02)
    assert rig.px4.periods["local"] == pytest.approx(0.02)
    assert rig.lc.stream_results[31] == "accepted" and rig.lc.stream_results[32] == "accepted"
    assert rig.lc.stream_results[30] == "no such stream"
    warned = [w for w in rig.lc.warnings if "SET_MESSAGE_INTERVAL" in w]
    assert len(warned) == 1 and "SYS_STATUS (1) at 2 Hz" in warned[0] and "FAILED" in warned[0]
    # one command at a time, each after the previous one's ACK: one per 10 ms tick here
    assert cmds[-1][0] - cmds[0][0] <= 0.01 * len(cmds) + 1e-9


def test_that_an_unsupported_message_interval_only_warns():
    rig = Rig(Px4Script(message_interval_result=MavResult.UNSUPPORTED))
    rig.run_until(lambda lc: lc.phase is Phase.FLYING)
    assert rig.lc.failure is None and rig.px4.armed
    assert len(_intervals(rig)) == 1                # unsupported: no point asking again
    [warning] = [w for w in rig.lc.warnings if "SET_MESSAGE_INTERVAL" in w]
    assert "UNSUPPORTED" in warning
    assert rig.px4.periods["att"] == pytest.approx(0.02)          # rates left alone


@pytest.mark.parametrize("result", [MavResult.FAILED, MavResult.DENIED])
def test_that_a_refused_stream_rate_warns_and_the_flight_goes_on(result):
    rig = Rig(Px4Script(message_interval_result=result))
    rig.run_until(lambda lc: lc.phase is Phase.FLYING)
    assert rig.lc.failure is None and rig.px4.armed
    from companion.offboard.lifecycle import DEFAULT_STREAM_RATES_HZ
    assert len(_intervals(rig)) == len(DEFAULT_STREAM_RATES_HZ)      # every one was tried
    warned = [w for w in rig.lc.warnings if "SET_MESSAGE_INTERVAL" in w]
    n_set = sum(hz > 0 for _, hz in DEFAULT_STREAM_RATES_HZ)
    # a refused rate always warns; a FAILED stop only means "no such stream"
    assert len(warned) == (n_set if result == MavResult.FAILED else len(DEFAULT_STREAM_RATES_HZ))
    assert any("ATTITUDE_QUATERNION (31) at 50 Hz" in w and result.name in w for w in warned)
    # no STATUSTEXT grace per refusal: the set-up does not stall the check phase
    t_checking = next(t for t, p in rig.lc.history if p is Phase.CHECKING)
    t_wait = next(t for t, p in rig.lc.history if p is Phase.WAIT_POSITION)
    assert t_wait - t_checking < 0.5


def test_that_no_ack_for_message_interval_skips_the_setup_with_a_warning():
    rig = Rig(Px4Script(answer_message_interval=False), ack_timeout_s=0.2, command_retries=2)
    rig.run_until(lambda lc: lc.phase is Phase.FLYING)
    assert rig.lc.failure is None
    cmds = _intervals(rig)
    assert len(cmds) == 2 and len({int(f["param1"]) for _, f in cmds}) == 1     # retried, then
    assert any("no COMMAND_ACK" in w for w in rig.lc.warnings)                 # given up


def test_that_configure_streams_off_sends_no_interval_command():
    rig = Rig(configure_streams=False)
    rig.run_until(lambda lc: lc.phase is Phase.FLYING)
    assert _intervals(rig) == []
    assert rig.px4.periods["local"] == pytest.approx(1 / 30)


def test_that_a_refused_vehicle_gets_no_telemetry_change():
    rig = Rig(Px4Script(hover_thrust=1.2))
    rig.run_until(_terminal)
    assert _intervals(rig) == []


def test_that_restore_streams_puts_the_changed_streams_back_to_default_once():
    rig = Rig()
    rig.run_until(lambda lc: lc.phase is Phase.FLYING)
    n_before = len(_intervals(rig))
    accepted = sorted(m for m, r in rig.lc.stream_results.items() if r == "accepted")
    assert rig.lc.restore_streams() == len(accepted)
    assert rig.lc.restore_streams() == 0
    restored = _intervals(rig)[n_before:]
    assert sorted(int(f["param1"]) for _, f in restored) == accepted
    assert all(f["param2"] == 0.0 for _, f in restored)
    assert rig.px4.periods["local"] == pytest.approx(1 / 30)


def test_that_the_lockstep_stream_table_keeps_attitude():
    from companion.offboard.lifecycle import DEFAULT_STREAM_RATES_HZ, lockstep_stream_rates
    table = lockstep_stream_rates(DEFAULT_STREAM_RATES_HZ)
    assert 30 not in [m for m, _ in table]
    assert len(table) == len(DEFAULT_STREAM_RATES_HZ) - 1


def test_that_heartbeat_or_a_negative_rate_is_refused_in_the_config():
    with pytest.raises(ValueError, match="HEARTBEAT"):
        LifecycleConfig(mass_kg=MASS_KG, stream_rates_hz=((0, 1.0),))
    with pytest.raises(ValueError, match=">= 0"):
        LifecycleConfig(mass_kg=MASS_KG, stream_rates_hz=((31, -5.0),))


# --- MAVLink 2 signing: provisioning ------------------------------------------------------------

def _signing_rig(vehicle_signs_after_setup: bool, **cfg) -> Rig:
    """A Rig whose vehicle's messages count as signed with our key once it got SETUP_SIGNING
    (the link's verifier is what sets ``signature_verdict``; this fakes its verdict)."""
    from companion.transport.signing import SigningKey, Verdict

    rig = Rig(signing_key=SigningKey(bytes(range(32))), **cfg)
    poll = rig.link.poll

    def tagged_poll():
        msgs = poll()
        if vehicle_signs_after_setup and rig.sent("setup_signing"):
            for m in msgs:
                m.signature_verdict = Verdict.OK
        return msgs

    rig.link.poll = tagged_poll
    return rig


def test_that_provisioning_sends_setup_signing_first_and_goes_on_once_the_vehicle_signs():
    rig = _signing_rig(True, provision_signing=True)
    rig.run_until(lambda lc: lc.phase is Phase.WAIT_POSITION)
    names = [n for _, (n, _f) in rig.link.sent if n != "heartbeat"]
    assert names[0] == "setup_signing" and names.count("setup_signing") == 1
    (t, f), = rig.sent("setup_signing")
    assert f["target_system"] == 1 and bytes(f["secret_key"]) == bytes(range(32))
    assert f["initial_timestamp"] > 10 * 365 * 86400 * 100_000      # 10 us since 2015: now
    assert not any("does not sign" in w for w in rig.lc.warnings)


def test_that_a_vehicle_that_never_signs_is_refused_after_the_setup_tries():
    rig = _signing_rig(False, provision_signing=True)
    rig.run_until(_terminal)
    err = rig.lc.failure
    assert isinstance(err, VehicleCheckError) and err.check == "signing"
    assert "USB" in str(err) and "5 SETUP_SIGNING" in str(err)
    times = [t for t, _ in rig.sent("setup_signing")]
    assert len(times) == 5 and all(b - a >= 1.0 - 1e-9 for a, b in zip(times, times[1:]))
    assert rig.sent("param_request_read") == [] and rig.sent("command_long") == []
    assert not rig.px4.armed


def test_that_a_key_without_provisioning_warns_about_a_vehicle_that_does_not_sign():
    rig = _signing_rig(False)
    rig.run_until(lambda lc: lc.phase is Phase.WAIT_POSITION)
    assert rig.sent("setup_signing") == []
    assert sum("does not sign its messages" in w for w in rig.lc.warnings) == 1


def test_that_provisioning_needs_a_key():
    with pytest.raises(ValueError, match="signing_key"):
        LifecycleConfig(mass_kg=1.0, provision_signing=True)
