"""Phase handlers before take-off.

CONNECTING (and signing provisioning), CHECKING (identity, parameters, then the telemetry
set-up), WAIT_POSITION and STREAMING (until the Offboard request).  Each is
``handler(lc, now)``, dispatched from the table in :mod:`companion.offboard.lifecycle`.
"""

from __future__ import annotations

import math
import time

from companion.errors import LinkTimeoutError, VehicleCheckError
from companion.offboard.lifecycle_config import PARAMS_READ, Phase
from companion.offboard.lifecycle_core import LifecycleCore
from companion.offboard.telemetry_setup import service_streams
from companion.offboard.vehicle_status import MAV_SYS_STATUS_PREARM_CHECK, enum_name
from companion.transport import mavlink_codec as codec
from companion.transport.mavlink_codec import MODE_OFFBOARD, MavAutopilot, MavCmd, MavState, MavType
from companion.transport.signing import ticks_from_unix


def step_connecting(lc: LifecycleCore, now: float) -> None:
    """Wait for the first HEARTBEAT (then provision signing if asked); time out otherwise."""
    if lc.status.heartbeat_count > 0:
        if lc.config.provision_signing and not provisioned(lc, now):
            return
        lc._set_phase(Phase.CHECKING, now)
        step_checking(lc, now)
    elif now - lc._t_phase > lc.config.connect_timeout_s:
        lc._fail(LinkTimeoutError(f"HEARTBEAT from component {lc.compid}",
                                  lc.config.connect_timeout_s, system_id=lc.sysid), now)


def provisioned(lc: LifecycleCore, now: float) -> bool:
    """SETUP_SIGNING before anything else; True once the vehicle signs with our key."""
    if lc.status.heartbeat_signed:
        return True
    sent = lc._setup_signing_sent
    cfg = lc.config
    if sent and now - sent[-1] < cfg.provision_period_s:
        return False
    if len(sent) >= cfg.provision_tries:
        lc._fail(VehicleCheckError(
            lc.vehicle_id, "signing",
            f"system {lc.sysid} sent no HEARTBEAT signed with our key after {len(sent)} "
            "SETUP_SIGNING: it does not sign (PX4 without MAVLink signing) or refused the key "
            "(PX4 accepts SETUP_SIGNING only over USB; docs/deployment.md)"), now)
        return False
    # The spec's initial timestamp: our wall time (the vehicle then rejects anything older
    # than a minute before it).
    lc._sender.send(codec.encode_setup_signing(
        lc.sysid, lc.compid, cfg.signing_key.secret, ticks_from_unix(time.time())))
    sent.append(now)
    return False


def step_checking(lc: LifecycleCore, now: float) -> None:
    """Check identity and the PX4 parameters the flight needs, then set up the telemetry."""
    st = lc.status
    if not lc._param_sent:     # first tick in CHECKING: identity checks
        if lc.config.signing_key is not None and not st.heartbeat_signed \
                and not lc._signing_warned:
            lc._signing_warned = True
            lc.warnings.append(
                f"system {lc.sysid} does not sign its messages with our key, so it "
                "probably does not check ours either: signing protects nothing on this "
                "vehicle (provision it: --provision-signing, docs/deployment.md)")
        if st.autopilot != MavAutopilot.PX4:
            return lc._fail(VehicleCheckError(
                lc.vehicle_id, "autopilot",
                f"system {lc.sysid} reports autopilot "
                f"{enum_name(MavAutopilot, st.autopilot)}"
                f", expected PX4 ({int(MavAutopilot.PX4)})"), now)
        if st.mav_type != MavType.QUADROTOR:
            return lc._fail(VehicleCheckError(
                lc.vehicle_id, "vehicle type",
                f"system {lc.sysid} reports MAV_TYPE {enum_name(MavType, st.mav_type)}, "
                f"expected QUADROTOR ({int(MavType.QUADROTOR)})"), now)
        if st.armed:
            return lc._fail(VehicleCheckError(
                lc.vehicle_id, "armed", f"system {lc.sysid} is already armed "
                f"(mode {st.mode}); the companion only takes over disarmed vehicles"), now)
    if lc._params_ok:
        service_streams(lc, now)
        if lc._streams_done:
            lc._set_phase(Phase.WAIT_POSITION, now)
        return
    for name in PARAMS_READ:
        if name in lc.params:
            continue
        sent_s, n = lc._param_sent.get(name, (-math.inf, 0))
        if now - sent_s >= lc.config.param_timeout_s:
            if n >= lc.config.param_retries:
                default = PARAMS_READ[name]
                if default is None:
                    return lc._fail(VehicleCheckError(
                        lc.vehicle_id, name, f"no PARAM_VALUE for {name} from system "
                        f"{lc.sysid} after {n} requests"), now)
                lc.params[name] = default
                lc.warnings.append(f"{name} not answered; assuming PX4 default {default}")
                continue
            lc._sender.send(codec.encode_param_request_read(lc.sysid, lc.compid, name))
            lc._param_sent[name] = (now, n + 1)
    if any(name not in lc.params for name in PARAMS_READ):
        return
    hover = lc.config.hover_thrust_override
    source = "hover_thrust (mission)"
    if hover is None:
        hover, source = lc.params["MPC_THR_HOVER"], "MPC_THR_HOVER"
    try:
        lc.hover_thrust = codec.check_hover_thrust(float(hover), source)
    except ValueError as exc:
        return lc._fail(VehicleCheckError(lc.vehicle_id, "MPC_THR_HOVER", str(exc)), now)
    loss_t = float(lc.params["COM_OF_LOSS_T"])
    if not loss_t > 2.0 / lc.config.setpoint_rate_hz:
        return lc._fail(VehicleCheckError(
            lc.vehicle_id, "COM_OF_LOSS_T",
            f"COM_OF_LOSS_T = {loss_t:g} s is not longer than two setpoint periods "
            f"({2.0 / lc.config.setpoint_rate_hz:g} s)"), now)
    obl, rcl = int(lc.params["COM_OBL_RC_ACT"]), int(lc.params["NAV_RCL_ACT"])
    # PX4 without RC: Position/Altitude/Manual (0-2) fall back to NAV_RCL_ACT (observed:
    # Return with the defaults); only Land in place keeps a lost vehicle out of the others.
    if not (obl == 4 or (obl in (0, 1, 2) and rcl == 3)):
        lc.warnings.append(
            f"offboard-loss action is not Land (COM_OBL_RC_ACT={obl}, NAV_RCL_ACT={rcl}): "
            "if the stream stops, PX4 may Return or hold instead of landing in place; "
            "set COM_OBL_RC_ACT=4 (docs/deployment.md)")
    if float(lc.params["COM_DISARM_LAND"]) <= 0.0:
        lc.warnings.append("COM_DISARM_LAND <= 0: PX4 will not auto-disarm after landing; "
                           "the companion disarms once landed")
    # The vehicle is accepted: now configure its telemetry (nothing is changed on a vehicle
    # the companion refuses), then wait for a position.
    lc._params_ok = True
    service_streams(lc, now)
    if lc._streams_done:
        lc._set_phase(Phase.WAIT_POSITION, now)


def step_wait_position(lc: LifecycleCore, now: float) -> None:
    """Wait for fresh local and global position, home and the pre-arm checks; then STREAMING."""
    st = lc.status
    fresh = lc.config.link_timeout_s
    local_ok = now - st.last_local_s <= fresh
    global_ok = now - st.last_global_s <= fresh
    if not st.home_seen and now - lc._t_phase >= lc.config.home_request_after_s \
            and now - lc._home_requested_s >= lc.config.home_request_after_s:
        lc._sender.send(codec.encode_request_message(lc.sysid, lc.compid, 242))
        lc._home_requested_s = now
    ready = (not lc.config.require_ready or st.system_status == MavState.STANDBY
             or (st.sensors_health is not None
                 and bool(st.sensors_health & MAV_SYS_STATUS_PREARM_CHECK)))
    if local_ok and global_ok and st.home_seen and ready:
        lc._set_phase(Phase.STREAMING, now)
        return
    if now - lc._t_phase > lc.config.position_timeout_s:
        missing = [n for n, ok in (("LOCAL_POSITION_NED", local_ok),
                                   ("GLOBAL_POSITION_INT", global_ok),
                                   ("HOME_POSITION", st.home_seen),
                                   ("pre-arm checks passed (STANDBY)", ready)) if not ok]
        last = lc._last_reason(-math.inf)
        hint = f" (last PX4 message: {last})" if last else ""
        lc._fail(VehicleCheckError(
            lc.vehicle_id, "position",
            f"after {lc.config.position_timeout_s:g} s still missing "
            f"{', '.join(missing)}{hint}"), now)


def step_streaming(lc: LifecycleCore, now: float) -> None:
    """Stream setpoints; once told to proceed and the stream is healthy, request Offboard."""
    if lc._proceed and lc._stream_ok(now):
        lc._set_phase(Phase.OFFBOARD_REQUESTED, now)
        lc._offboard_requested = True
        lc._start_cmd("set_mode OFFBOARD", MavCmd.DO_SET_MODE,
                      lambda c: codec.encode_set_mode(lc.sysid, lc.compid,
                                                        MODE_OFFBOARD, c),
                      lambda: lc._hb_after_ack() and lc.in_offboard, now)
