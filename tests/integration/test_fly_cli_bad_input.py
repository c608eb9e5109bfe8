"""Tier 3 (MAVLink): the real `companion fly` CLI refuses bad input before arming anything.

Each test starts sim_bridge in this process on free UDP ports (no GCS link, home = the
mission's geodetic origin, starts = the mission's), runs ``python -m companion.cli fly MISSION
--connect udpin:127.0.0.1:<port> ...`` as a subprocess, and checks: a clear error naming the
problem, the exit status of the right ExitStatus, and -- polled on the bridge's side during
the whole run -- that no vehicle was ever armed.  No wall-clock asserts: that a refusal came
at once is checked by what the CLI says (the reason, not a connect timeout); each subprocess
has a generous timeout that fails the test (never skips).
"""

from __future__ import annotations

import pytest

from companion.offboard.runner import ExitStatus

from _fly_cli import (
    BridgeWatcher,
    NotPx4Peer,
    arm_or_mode_commands,
    bridge_config,
    fly_args,
    free_block,
    mission_variant,
    run_cli,
    tlog_sent,
)

PREFLIGHT_FAILED = ExitStatus.PREFLIGHT_FAILED.exit_code        # 11
CLI_INPUT_ERROR = 3           # companion.cli.EXIT_MISSION_ERROR: bad input caught before I/O
CONNECT_TIMEOUT_S = 10.0      # LifecycleConfig.connect_timeout_s (not a mission key)


def _bridge(mission, n, *, speed=2.0, sysid_base=1, params=None):
    from sim_bridge.bridge import SimBridge

    local = free_block(n)
    remote = free_block(3, avoid=(local,))
    cfg = bridge_config(mission, n, local, remote, speed=speed, sysid_base=sysid_base,
                        params=params)
    return SimBridge(cfg), remote


def _assert_nothing_armed(bridge, watcher):
    watcher.sample()
    assert bridge.error is None, bridge.error
    assert not any(watcher.ever_armed), f"armed during the run: {watcher.ever_armed}"
    assert not any(watcher.armed())
    assert max(t.max_up_m for t in watcher.traces) < 0.05


def _assert_no_outputs(out):
    """No flight log (nothing was flown) and no arm / mode request in the CLI's .tlogs."""
    assert not (out / "log.csv").exists()
    assert not (out / "summary.json").exists()
    assert arm_or_mode_commands(out) == []


# --- 1. connection strings -------------------------------------------------------------------

@pytest.mark.timeout(40)
def test_that_an_unresolvable_connection_host_fails_at_once_naming_the_url(tmp_path):
    mission = mission_variant(tmp_path)
    bridge, remote = _bridge(mission, 2)
    out = tmp_path / "out"
    with bridge, BridgeWatcher(bridge) as watcher:
        run = run_cli(fly_args(mission, [f"udpin:127.0.0.1:{remote}",
                                         f"udpin:127.0.0.1:{remote + 1}",
                                         "udpin:999.1.1.1:1"], out), 30)
        _assert_nothing_armed(bridge, watcher)
    assert run.returncode == PREFLIGHT_FAILED, run
    assert "PREFLIGHT_FAILED" in run.stdout, run
    assert "udpin:999.1.1.1:1" in run.text and "cannot open" in run.text, run
    # refused on opening the link, not after waiting for a HEARTBEAT it could never get
    assert "no HEARTBEAT" not in run.text and "within" not in run.stdout.splitlines()[0], run
    _assert_no_outputs(out)


@pytest.mark.timeout(30)
@pytest.mark.parametrize("url, problem", [("udpin:localhost", "needs HOST:PORT"),
                                          ("udpin:127.0.0.1:99999", "outside 0..65535"),
                                          ("bluetooth:aa:bb", "expected udpin:HOST:PORT")])
def test_that_a_malformed_connection_string_is_refused_before_any_link_opens(tmp_path, url,
                                                                             problem):
    mission = mission_variant(tmp_path)
    out = tmp_path / "out"
    run = run_cli(fly_args(mission, [url], out), 20)
    assert run.returncode == CLI_INPUT_ERROR, run
    assert url in run.stderr and problem in run.stderr, run
    assert "error" in run.stderr
    assert "no HEARTBEAT" not in run.text, run
    assert not list(out.glob("mavlink-*.tlog")), "a link was opened"    # refused before any
    _assert_no_outputs(out)


@pytest.mark.timeout(40)
def test_that_a_port_nobody_sends_to_times_out_naming_the_url_and_what_was_heard(tmp_path):
    from _px4_udp_peer import free_udp_port

    mission = mission_variant(tmp_path)
    port = free_udp_port()
    out = tmp_path / "out"
    run = run_cli(fly_args(mission, [f"udpin:127.0.0.1:{port}"], out), 30)
    assert run.returncode == PREFLIGHT_FAILED, run
    assert f"udpin:127.0.0.1:{port}" in run.stdout, run
    assert "no HEARTBEAT" in run.stdout and "systems heard: none" in run.stdout, run
    # it waited the whole connect timeout, and says so (not a wall-clock measurement)
    assert f"no HEARTBEAT from component 1 within {CONNECT_TIMEOUT_S:g} s" in run.stdout, run
    _assert_no_outputs(out)


# --- 2. a missing vehicle --------------------------------------------------------------------

@pytest.mark.timeout(45)
def test_that_a_missing_vehicle_stops_the_fleet_before_arming(tmp_path):
    mission = mission_variant(tmp_path)           # three vehicles; the bridge runs two
    bridge, remote = _bridge(mission, 2)
    out = tmp_path / "out"
    with bridge, BridgeWatcher(bridge) as watcher:
        run = run_cli(fly_args(mission, [f"udpin:127.0.0.1:{remote + i}" for i in range(3)],
                               out), 35)
        _assert_nothing_armed(bridge, watcher)
    assert run.returncode == PREFLIGHT_FAILED, run
    first = run.stdout.splitlines()[0]
    assert first.startswith("flight: PREFLIGHT_FAILED: uav3:"), run
    assert "no HEARTBEAT" in first and f"udpin:127.0.0.1:{remote + 2}" in first, run
    # the two present vehicles were never asked to go on: they stayed on the ground, disarmed
    assert "uav1: aborted" in run.stdout or "uav1: landed" in run.stdout, run
    _assert_no_outputs(out)


# --- 3. wrong system ids ---------------------------------------------------------------------

@pytest.mark.timeout(45)
def test_that_wrong_system_ids_are_refused_naming_the_ids_heard(tmp_path):
    mission = mission_variant(tmp_path)           # mission: sysids 1, 2, 3
    bridge, remote = _bridge(mission, 3, sysid_base=7)       # vehicles: 7, 8, 9
    out = tmp_path / "out"
    with bridge, BridgeWatcher(bridge) as watcher:
        run = run_cli(fly_args(mission, [f"udpin:127.0.0.1:{remote + i}" for i in range(3)],
                               out), 35)
        _assert_nothing_armed(bridge, watcher)
    assert run.returncode == PREFLIGHT_FAILED, run
    first = run.stdout.splitlines()[0]
    assert "PREFLIGHT_FAILED" in first and "system 1" in first, run
    assert "systems heard: [7, 8, 9]" in first, run
    _assert_no_outputs(out)


# --- 4. hover thrust outside (0, 1) ----------------------------------------------------------

@pytest.mark.timeout(45)
@pytest.mark.parametrize("hover", [1.2, 0.0])
def test_that_a_hover_thrust_outside_0_1_is_refused_before_arming(tmp_path, hover):
    mission = mission_variant(tmp_path)
    bridge, remote = _bridge(mission, 3, params={"MPC_THR_HOVER": hover})
    assert bridge.vehicles[0].params.f("MPC_THR_HOVER") == pytest.approx(hover)
    out = tmp_path / "out"
    with bridge, BridgeWatcher(bridge) as watcher:
        run = run_cli(fly_args(mission, [f"udpin:127.0.0.1:{remote + i}" for i in range(3)],
                               out), 35)
        _assert_nothing_armed(bridge, watcher)
    assert run.returncode == PREFLIGHT_FAILED, run
    first = run.stdout.splitlines()[0]
    assert "PREFLIGHT_FAILED" in first and "MPC_THR_HOVER" in first, run
    assert "outside (0, 1)" in first and f"{hover}" in first, run
    assert "no HEARTBEAT" not in run.text, run    # refused on the parameter, not a timeout
    _assert_no_outputs(out)


@pytest.mark.timeout(45)
def test_that_a_mission_hover_thrust_override_outside_0_1_is_refused(tmp_path):
    """`autopilot.hover_thrust` in the mission overrides MPC_THR_HOVER; a bad one is refused
    by the mission loader (before any link opens) or by the pre-flight check."""
    def bad_hover(doc):
        doc["autopilot"]["hover_thrust"] = 1.2
    mission = mission_variant(tmp_path, bad_hover)
    bridge, remote = _bridge(mission_variant(tmp_path, name="plain.yaml"), 3)
    out = tmp_path / "out"
    with bridge, BridgeWatcher(bridge) as watcher:
        run = run_cli(fly_args(mission, [f"udpin:127.0.0.1:{remote + i}" for i in range(3)],
                               out), 35)
        _assert_nothing_armed(bridge, watcher)
    assert run.returncode in (CLI_INPUT_ERROR, PREFLIGHT_FAILED), run
    assert "hover_thrust" in run.text and "1.2" in run.text, run
    _assert_no_outputs(out)


# --- 5. not PX4 ------------------------------------------------------------------------------

@pytest.mark.timeout(45)
def test_that_a_vehicle_that_is_not_px4_is_refused_and_never_commanded(tmp_path):
    mission = mission_variant(tmp_path)
    bridge, remote = _bridge(mission, 2)           # uav1, uav2: PX4 (sim_bridge)
    out = tmp_path / "out"
    with bridge, BridgeWatcher(bridge) as watcher, \
            NotPx4Peer(sysid=3, cli_port=remote + 2) as ardupilot:   # uav3: ArduPilot
        run = run_cli(fly_args(mission, [f"udpin:127.0.0.1:{remote + i}" for i in range(3)],
                               out), 35)
        _assert_nothing_armed(bridge, watcher)
        got = ardupilot.received_types()
    sent_to_3 = {m.get_type() for m in tlog_sent(out)
                 if getattr(m, "target_system", 3) == 3}
    assert run.returncode == PREFLIGHT_FAILED, run
    first = run.stdout.splitlines()[0]
    assert first.startswith("flight: PREFLIGHT_FAILED: uav3:"), run
    assert "autopilot" in first and "ARDUPILOTMEGA" in first and "PX4" in first, run
    # nothing but the companion's own HEARTBEAT went to the ArduPilot vehicle (no parameter
    # request, no setpoint, no command), neither by the peer's count nor by the CLI's .tlog
    assert not got & {"COMMAND_LONG", "COMMAND_INT", "SET_MODE", "SET_ATTITUDE_TARGET"}, got
    assert sent_to_3 <= {"HEARTBEAT"}, sent_to_3
    assert "no HEARTBEAT" not in run.text, run    # refused on its HEARTBEAT, not a timeout
    _assert_no_outputs(out)
