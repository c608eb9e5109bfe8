"""Tier 2: the fleet runner against scripted PX4s on an in-memory link (FakeClock)."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from companion.offboard.lifecycle import LifecycleConfig, Phase
from companion.offboard.runner import (
    ExitStatus,
    LinkLossAction,
    RunnerConfig,
    SafetyLimits,
    VehicleEndpoint,
    check_safety,
    fly,
)
from companion.offboard.state_estimate import (
    FrameMode,
    GeodeticOrigin,
    StateEstimator,
    VehicleStateEstimate,
)
from companion.transport.clock import FakeClock

from _px4_fake import FakePx4, PipeLink, Px4Script

MASS_KG, G = 1.6, 9.8
ORIGIN = GeodeticOrigin(47.397742, 8.545594, 489.4)
IDS = ("uav1", "uav2", "uav3")


def hover_controller(z_ref_m: float = 3.0, log: list | None = None):
    def step(t_s, states):
        if log is not None:
            log.append((t_s, dict(states)))
        out = {}
        for vid, s in states.items():
            acc = 2.0 * (z_ref_m - s.pos_enu_m[2]) - 2.5 * s.vel_enu_m_s[2]
            out[vid] = (MASS_KG * (G + acc), np.array([0.0, 0.0, math.pi / 2]))
        return out
    return step


def make_fleet(scripts=None, n=3, sysids=None, **cfg):
    clock = FakeClock()
    scripts = scripts or {}
    px4s = [FakePx4(i + 1, scripts.get(i + 1, Px4Script(east_offset_m=5.0 * i)))
            for i in range(n)]
    link = PipeLink(px4s, clock)
    sysids = sysids or [i + 1 for i in range(n)]
    eps = [VehicleEndpoint(IDS[i], sysids[i], link) for i in range(len(sysids))]
    ests = {e.vehicle_id: StateEstimator(e.vehicle_id, e.sysid, mode=FrameMode.GEODETIC,
                                         origin=ORIGIN) for e in eps}
    lc_cfg = LifecycleConfig(mass_kg=MASS_KG, gravity_m_s2=G,
                             connect_timeout_s=cfg.pop("connect_timeout_s", 5.0),
                             land_timeout_s=cfg.pop("land_timeout_s", 60.0))
    cfg.setdefault("mission_duration_s", 6.0)
    config = RunnerConfig(lifecycle=lc_cfg, **cfg)
    return clock, px4s, link, eps, ests, config


def test_that_three_vehicles_on_one_link_fly_and_land():
    clock, px4s, link, eps, ests, config = make_fleet()
    log: list = []
    res = fly(eps, hover_controller(log=log), ests, config, clock, handle_signals=False)
    assert res.status is ExitStatus.COMPLETED and res.exit_code == 0, res.message
    assert "mission completed" in res.message
    assert all(o.phase is Phase.LANDED for o in res.vehicles.values())
    assert all(not p.armed for p in px4s)
    assert log[0][0] == pytest.approx(0.0, abs=0.011)
    # the mission frame: vehicles 5 m apart East, from GLOBAL_POSITION_INT vs the origin
    first_states = log[0][1]
    xs = [first_states[v].pos_enu_m[0] for v in IDS]
    np.testing.assert_allclose(xs, [0.0, 5.0, 10.0], atol=0.05)
    assert max(p.z_up_m for p in px4s) == 0.0
    # every vehicle got an Offboard request only after all three streamed (fleet barrier)
    t_modes = [t for t, (n, f) in link.sent if n == "command_long" and f["command"] == 176]
    t_first_sp = {f["target_system"]: t for t, (n, f) in reversed(link.sent)
                  if n == "set_attitude_target"}
    assert min(t_modes) >= max(t_first_sp.values()) + 1.0 - 1e-9


def test_that_stop_request_lands_every_vehicle_at_once():
    clock, px4s, link, eps, ests, config = make_fleet(mission_duration_s=None)
    stop = threading.Event()

    def controller(t_s, states):
        if t_s > 4.0:
            stop.set()
        return hover_controller()(t_s, states)
    res = fly(eps, controller, ests, config, clock, stop_event=stop, handle_signals=False)
    assert res.status is ExitStatus.INTERRUPTED, res.message
    lands = [(t, f["target_system"]) for t, (n, f) in link.sent
             if n == "command_long" and f["command"] == 21]
    assert sorted(s for _, s in lands[:3]) == [1, 2, 3]
    assert max(t for t, _ in lands[:3]) - min(t for t, _ in lands[:3]) < 0.011
    assert all(o.phase is Phase.LANDED for o in res.vehicles.values())


def test_that_a_missing_vehicle_fails_before_anything_is_armed():
    clock, px4s, link, eps, ests, config = make_fleet(n=2, sysids=[1, 2, 7],
                                                      connect_timeout_s=3.0)
    res = fly(eps, hover_controller(), ests, config, clock, handle_signals=False)
    assert res.status is ExitStatus.PREFLIGHT_FAILED, res.message
    assert "uav3" in res.message and "system 7" in res.message
    assert "systems heard: [1, 2]" in res.message
    assert not res.armed_any
    assert not any(n == "command_long" and f["command"] == 400 for _, (n, f) in link.sent)


def test_that_a_refusal_on_one_vehicle_keeps_the_whole_fleet_disarmed():
    scripts = {2: Px4Script(arm_result=2, arm_text="Arming denied: throttle too high")}
    clock, px4s, link, eps, ests, config = make_fleet(scripts)
    res = fly(eps, hover_controller(), ests, config, clock, handle_signals=False)
    assert res.status is ExitStatus.REJECTED, res.message
    assert "throttle too high" in res.message and res.message.startswith("uav2")
    assert all(not p.armed for p in px4s)
    assert all(p.mode.custom_mode != 0x00060000 for p in px4s)
    assert all(o.phase is Phase.ABORTED for o in res.vehicles.values())


def test_that_a_silent_vehicle_is_reported_and_the_others_hold_then_land():
    scripts = {2: Px4Script(east_offset_m=5.0, silent_after_s=9.0)}
    clock, px4s, link, eps, ests, config = make_fleet(
        scripts, mission_duration_s=None, hold_before_land_s=3.0,
        link_loss_action=LinkLossAction.HOLD, land_timeout_s=20.0)
    res = fly(eps, hover_controller(), ests, config, clock, handle_signals=False)
    assert res.status is ExitStatus.LINK_LOST and res.exit_code == 13, res.message
    assert res.message.startswith("uav2: link silent")
    holds = [f["target_system"] for _, (n, f) in link.sent
             if n == "command_long" and f["command"] == 176 and f["param2"] == 4.0
             and f["param3"] == 3.0]
    assert sorted(set(holds)) == [1, 3]
    assert res.vehicles["uav1"].phase is Phase.LANDED
    assert res.vehicles["uav3"].phase is Phase.LANDED
    assert not px4s[0].armed and not px4s[2].armed
    assert not px4s[1].armed        # it still heard our Land (one-way loss)


def test_that_a_px4_failsafe_lands_that_vehicle_and_reports_it():
    scripts = {3: Px4Script(east_offset_m=10.0, failsafe_at_s=9.0)}
    clock, px4s, link, eps, ests, config = make_fleet(
        scripts, mission_duration_s=None, link_loss_action=LinkLossAction.LAND)
    res = fly(eps, hover_controller(), ests, config, clock, handle_signals=False)
    assert res.status is ExitStatus.PX4_FAILSAFE, res.message
    assert "uav3" in res.message and "AUTO.RTL" in res.message
    assert all(o.phase is Phase.LANDED for o in res.vehicles.values())


def test_that_a_geofence_violation_lands_the_vehicle():
    fence = ((-2.0, -2.0), (12.0, -2.0), (12.0, 2.0), (-2.0, 2.0))
    clock, px4s, link, eps, ests, config = make_fleet(
        mission_duration_s=None, link_loss_action=LinkLossAction.LAND,
        safety=SafetyLimits(geofence_enu_m=fence, geofence_margin_m=0.5, max_altitude_m=2.0))
    res = fly(eps, hover_controller(z_ref_m=3.0), ests, config, clock, handle_signals=False)
    assert res.status is ExitStatus.SAFETY_LANDED, res.message
    assert "above the maximum altitude" in res.message and "> 2 m" in res.message


def _state(vid, pos, euler=(0, 0, 0)):
    z = np.zeros(3)
    return VehicleStateEstimate(vid, 0.0, np.array(pos, float), z, z, np.array(euler, float), z)


def test_that_each_safety_message_matches_its_check():
    fence = ((0, 0), (10, 0), (10, 10), (0, 10))
    lim = SafetyLimits(geofence_enu_m=fence, geofence_margin_m=1.0, max_altitude_m=20,
                       max_tilt_rad=math.radians(35), min_separation_m=1.5)
    assert check_safety(lim, "a", _state("a", (5, 5, 3)), []) is None
    assert check_safety(lim, "a", _state("a", (10.5, 5, 3)), []) is None     # within margin
    assert "geofence" in check_safety(lim, "a", _state("a", (12, 5, 3)), [])
    assert "altitude" in check_safety(lim, "a", _state("a", (5, 5, 21)), [])
    msg = check_safety(lim, "a", _state("a", (5, 5, 3), (math.radians(40), 0, 0)), [])
    assert "tilt: 40.0 deg > 35 deg" in msg
    msg = check_safety(lim, "a", _state("a", (5, 5, 3)), [_state("b", (5, 6, 3))])
    assert "separation: 1.00 m from b < 1.5 m" in msg


def test_that_exit_codes_are_distinct_and_zero_only_for_completion():
    codes = [s.exit_code for s in ExitStatus]
    assert len(set(codes)) == len(codes)
    assert [s for s in ExitStatus if s.exit_code == 0] == [ExitStatus.COMPLETED]


@pytest.mark.parametrize("catch_up,lost", [(10, 0), (1, 4)])
def test_that_a_short_stall_is_caught_up_and_a_long_one_only_with_the_bound(catch_up, lost):
    def run(stall_s):
        clock, px4s, link, eps, ests, config = make_fleet(n=1, max_catch_up_periods=catch_up)
        inner = hover_controller()
        stalled = []

        def controller(t_s, states):
            if stall_s and t_s > 2.0 and not stalled:
                stalled.append(t_s)
                clock.advance(stall_s)          # this tick took 5 periods (OS preemption)
            return inner(t_s, states)
        res = fly(eps, controller, ests, config, clock, handle_signals=False)
        assert res.status is ExitStatus.COMPLETED, res.message
        return res.vehicles["uav1"].setpoints_sent
    normal, stalled = run(0.0), run(0.05)
    assert normal - stalled == pytest.approx(lost, abs=1)


@pytest.mark.parametrize("stall_s", [0.03, 2.0])
def test_that_mission_time_is_held_over_a_late_tick_never_flown_through(stall_s):
    """A tick that comes 2 s late (the companion was stalled) advances mission time by one
    period, and the hold is reported; a 3-period delay is flown through as it is."""
    clock, px4s, link, eps, ests, config = make_fleet(n=1)
    inner = hover_controller()
    times: list[float] = []

    def controller(t_s, states):
        if t_s > 2.0 and not any(t > 2.0 for t in times):
            clock.advance(stall_s)
        times.append(t_s)
        return inner(t_s, states)
    res = fly(eps, controller, ests, config, clock, handle_signals=False)
    assert res.status is ExitStatus.COMPLETED, res.message
    steps = np.diff(times)
    period = 1.0 / config.setpoint_rate_hz
    assert steps.max() <= config.max_mission_step_periods * period + 1e-9
    if stall_s > config.max_mission_step_periods * period:
        assert len(res.holds) == 1 and "late" in res.holds[0].reason
        assert res.holds[0].held_s == pytest.approx(stall_s, abs=2 * period)
        assert res.holds[0].mission_t_s == pytest.approx(2.0, abs=2 * period)
    else:
        assert res.holds == ()
        assert steps.max() == pytest.approx(stall_s, abs=period)     # flown through



class _StaleClock(FakeClock):
    """A link clock whose vehicle time stops advancing (``staleness_s`` large) for ``hold_s``
    from the moment ``start_hold`` is called, while the scripted vehicles keep flying and
    reporting."""

    def __init__(self, hold_s: float) -> None:
        super().__init__()
        self.hold_s = hold_s
        self.hold_from_s: float | None = None

    def start_hold(self) -> None:
        if self.hold_from_s is None:
            self.hold_from_s = self.now_s()

    def staleness_s(self) -> float:
        t0 = self.hold_from_s
        return 1.0 if t0 is not None and t0 <= self.now_s() < t0 + self.hold_s else 0.0


def test_that_the_safety_limits_hold_while_mission_time_is_held_on_a_stale_clock():
    """In a stale-clock hold the runner repeats the last setpoints (here a climb); the altitude
    limit must land the vehicle when it passes 2 m, not only once the hold ends (before: no
    limit was checked in the hold, and the vehicle climbed on for all of its 30 s)."""
    clock = _StaleClock(hold_s=30.0)
    px4 = FakePx4(1, Px4Script())
    link = PipeLink([px4], clock)
    eps = [VehicleEndpoint("uav1", 1, link)]
    ests = {"uav1": StateEstimator("uav1", 1, mode=FrameMode.GEODETIC, origin=ORIGIN)}
    config = RunnerConfig(lifecycle=LifecycleConfig(mass_kg=MASS_KG, gravity_m_s2=G),
                          mission_duration_s=None, safety=SafetyLimits(max_altitude_m=2.0))
    physics, peak = px4._physics, [0.0]

    def physics_and_peak(dt, t):
        physics(dt, t)
        peak[0] = max(peak[0], px4.z_up_m)
    px4._physics = physics_and_peak

    def climb(t_s, states):
        if states["uav1"].pos_enu_m[2] > 1.0:
            clock.start_hold()              # vehicle time stands still from here on
        return {"uav1": (MASS_KG * (G + 1.0), np.array([0.0, 0.0, math.pi / 2]))}
    res = fly(eps, climb, ests, config, clock, handle_signals=False)
    assert res.status is ExitStatus.SAFETY_LANDED, res.message
    assert "above the maximum altitude" in res.message, res.message
    assert res.holds and "no new vehicle time" in res.holds[0].reason, res.holds
    assert clock.hold_from_s is not None
    assert 2.0 < peak[0] < 2.5, peak[0]            # landed on passing 2 m, inside the hold


def _roll_of(q) -> float:
    w, x, y, z = q
    return math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))


def test_that_a_vehicle_whose_telemetry_stops_gets_level_hover_not_setpoints_from_a_stale_state():
    """uav2 goes silent (it still hears us): once its LOCAL_POSITION_NED is older than
    ``blind_after_s`` it must get the level hover setpoint, not the controller's command computed
    from its last (stale) state (before: the command went on; a controller winding up on the
    frozen error flew a silent vehicle 2.6 m off in the fault table), and the flight reports it."""
    scripts = {2: Px4Script(east_offset_m=5.0, silent_after_s=9.0)}
    clock, px4s, link, eps, ests, config = make_fleet(
        scripts, mission_duration_s=None, hold_before_land_s=3.0,
        link_loss_action=LinkLossAction.HOLD, land_timeout_s=20.0)
    hover = hover_controller()

    def tilted(t_s, states):                # a distinctive 0.1 rad roll on every command
        return {v: (c[0], np.array([0.1, 0.0, c[1][2]])) for v, c in hover(t_s, states).items()}
    res = fly(eps, tilted, ests, config, clock, handle_signals=False)
    assert res.status is ExitStatus.LINK_LOST, res.message
    to2 = [(t, f) for t, (n, f) in link.sent
           if n == "set_attitude_target" and f["target_system"] == 2]
    before = [abs(_roll_of(f["q"])) for t, f in to2 if 8.0 <= t < 9.0]
    blind = [f for t, f in to2 if 9.0 + config.blind_after_s + 0.02 <= t < 9.9]
    assert before and all(r == pytest.approx(0.1, abs=1e-6) for r in before)
    assert blind and all(abs(_roll_of(f["q"])) < 1e-9 for f in blind)
    warn = [w for w in res.vehicles["uav2"].warnings if "flew blind" in w]
    assert len(warn) == 1 and "level hover" in warn[0], res.vehicles["uav2"].warnings
    assert not any("flew blind" in w for w in res.vehicles["uav1"].warnings)
