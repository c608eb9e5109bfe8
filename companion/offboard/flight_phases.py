"""Phase handlers from the Offboard request on, and the transitions into landing and safing.

The phases are OFFBOARD_REQUESTED, ARMING, FLYING, HOLDING, LANDING, FAILSAFE, SAFING (undo on
the ground what was started), and the terminal LANDED / ABORTED.  Each handler is
``handler(lc, now)``, dispatched from the table in :mod:`companion.offboard.lifecycle`.
"""

from __future__ import annotations

from companion.errors import CompanionError, LinkTimeoutError, OffboardRejectedError
from companion.offboard.lifecycle_config import Phase
from companion.offboard.lifecycle_core import LifecycleCore
from companion.transport import mavlink_codec as codec
from companion.transport.mavlink_codec import (
    MODE_HOLD,
    MODE_LAND,
    MODE_OFFBOARD,
    MavCmd,
    MavLandedState,
)


def step_offboard_requested(lc: LifecycleCore, now: float) -> None:
    """Wait for the Offboard mode command; then ARMING (its failure: safing)."""
    cmd = lc._cmd
    if cmd is None:
        return
    if cmd.error is not None:
        fail_and_safe(lc, cmd.error, now)
    elif cmd.done:
        lc._set_phase(Phase.ARMING, now)
        if lc.status.local_ned_m is not None:
            lc._arm_local_z = float(lc.status.local_ned_m[2])
        lc._arm_sent = True
        lc._start_cmd("arm", MavCmd.COMPONENT_ARM_DISARM,
                      lambda c: codec.encode_arm(lc.sysid, lc.compid, True, c),
                      lambda: lc._hb_after_ack() and lc.status.armed, now)


def step_arming(lc: LifecycleCore, now: float) -> None:
    """Wait for the arm command; then FLYING (its failure: safing)."""
    cmd = lc._cmd
    if cmd is None:
        return
    if cmd.error is not None:
        fail_and_safe(lc, cmd.error, now)
    elif cmd.done:
        lc._cmd = None
        lc._set_phase(Phase.FLYING, now)


def step_flying(lc: LifecycleCore, now: float) -> None:
    """Watch a flying vehicle: disarmed in flight is recorded, PX4 leaving Offboard is FAILSAFE."""
    st = lc.status
    if not lc._hb_after(lc._t_phase):
        return
    if not st.armed:
        lc._record(OffboardRejectedError(
            "STATE_NOT_REACHED", "flight",
            f"system {lc.sysid} disarmed in flight (mode {st.mode})"
            + lc._reason_suffix(lc._t_phase)), now)
        lc._out_of_offboard = st.mode != MODE_OFFBOARD
        lc._set_phase(Phase.FAILSAFE, now)
        return
    if st.mode != MODE_OFFBOARD:
        lc._out_of_offboard = True
        reason = lc._last_reason(now - 3.0)
        lc._record(OffboardRejectedError(
            "PX4_FAILSAFE", "offboard flight",
            f"PX4 switched system {lc.sysid} out of Offboard to {st.mode}"
            + (f" ({reason})" if reason else "")), now)
        lc._set_phase(Phase.FAILSAFE, now)
        if lc.config.land_on_px4_failsafe and st.mode != MODE_LAND:
            start_land_cmd(lc, now)


def step_holding(lc: LifecycleCore, now: float) -> None:
    """Hold: a failed Hold command lands instead; a disarm ends the flight."""
    cmd = lc._cmd
    if cmd is not None and cmd.error is not None:
        lc._record(cmd.error, now)
        enter_landing(lc, now)
    watch_disarm(lc, now)


def step_landing(lc: LifecycleCore, now: float) -> None:
    """Land: resend a failed NAV_LAND, watch for the disarm."""
    cmd = lc._cmd
    if cmd is not None and cmd.error is not None:
        # NAV_LAND is always allowed by PX4; keep trying rather than give up.
        lc._record(cmd.error, now)
        start_land_cmd(lc, now)
    watch_disarm(lc, now)


def step_failsafe(lc: LifecycleCore, now: float) -> None:
    """PX4 failsafe: if our land command failed, send it again; watch for the disarm."""
    cmd = lc._cmd
    if cmd is not None and cmd.error is not None:
        start_land_cmd(lc, now)
    watch_disarm(lc, now)


def step_safing(lc: LifecycleCore, now: float) -> None:
    """Undo what was started on the ground: disarm (if an arm was sent), leave Offboard."""
    st = lc.status
    cmd = lc._cmd
    if cmd is not None and not cmd.done:
        return
    if cmd is not None and cmd.error is not None:
        lc.warnings.append(str(cmd.error))
    lc._cmd = None
    if lc.airborne:
        enter_landing(lc, now)
        return
    if now - lc._t_phase > lc.config.land_timeout_s:
        lc._record(LinkTimeoutError("confirmation of disarmed and out of Offboard",
                                    lc.config.land_timeout_s, system_id=lc.sysid), now)
        lc._set_phase(Phase.ABORTED, now)
        return
    settled = lc._hb_after(max(lc._safing_action_s, lc._t_phase))
    if settled and not st.armed and (lc._out_of_offboard or not lc._offboard_requested
                                     or st.mode != MODE_OFFBOARD):
        lc._out_of_offboard = True
        lc._set_phase(Phase.ABORTED, now)
        return
    if (lc._arm_sent and (st.armed or not lc._disarm_done)) and \
            now - lc._disarm_sent_s > lc.config.confirm_timeout_s:
        lc._disarm_sent_s = now
        lc._safing_action_s = now
        lc._disarm_done = True
        lc._start_cmd("disarm", MavCmd.COMPONENT_ARM_DISARM,
                      lambda c: codec.encode_arm(lc.sysid, lc.compid, False, c),
                      lambda: lc._hb_after_ack() and not lc.status.armed, now)
        return
    if lc._offboard_requested and not lc._out_of_offboard and not st.armed and \
            now - lc._hold_sent_s > lc.config.confirm_timeout_s:
        lc._hold_sent_s = now
        lc._safing_action_s = now
        lc._left_offboard_after_s = now
        lc._start_cmd("set_mode HOLD", MavCmd.DO_SET_MODE,
                      lambda c: codec.encode_set_mode(lc.sysid, lc.compid, MODE_HOLD, c),
                      lambda: lc._hb_after_ack() and lc.status.mode != MODE_OFFBOARD,
                      now)
        return


def step_landed(lc: LifecycleCore, now: float) -> None:
    """Do nothing: LANDED is terminal."""
    pass


def step_aborted(lc: LifecycleCore, now: float) -> None:
    """Do nothing: ABORTED is terminal."""
    pass


def fail_and_safe(lc: LifecycleCore, err: CompanionError, now: float) -> None:
    """Record ``err`` and go to SAFING."""
    lc._record(err, now)
    enter_safing(lc, now)


def enter_safing(lc: LifecycleCore, now: float) -> None:
    """Enter SAFING (drop the command in flight) and run its first step now."""
    lc._cmd = None
    lc._set_phase(Phase.SAFING, now)
    lc._left_offboard_after_s = now
    step_safing(lc, now)


def enter_landing(lc: LifecycleCore, now: float) -> None:
    """Enter LANDING and send NAV_LAND."""
    lc._set_phase(Phase.LANDING, now)
    lc._land_started_s = now
    start_land_cmd(lc, now)


def start_land_cmd(lc: LifecycleCore, now: float) -> None:
    """Send NAV_LAND, confirmed by PX4's Land mode or a disarm."""
    lc._left_offboard_after_s = now
    if lc._land_started_s is None:
        lc._land_started_s = now
    lc._start_cmd("land", MavCmd.NAV_LAND,
                  lambda c: codec.encode_land(lc.sysid, lc.compid, c),
                  lambda: lc._hb_after_ack() and (lc.status.mode == MODE_LAND
                                                    or not lc.status.armed), now)


def watch_disarm(lc: LifecycleCore, now: float) -> None:
    """End the flight (LANDED) on a disarm; disarm a vehicle left armed on the ground.

    A vehicle on the ground but still armed is disarmed after ``COM_DISARM_LAND`` + 3 s; no
    disarm within ``land_timeout_s`` of the landing start is ABORTED.
    """
    st = lc.status
    if lc._hb_after(lc._t_phase) and not st.armed:
        # Disarmed: done.  PX4 may show Offboard again (it returns to the user-intended mode
        # after an auto-disarm); that is harmless while disarmed, so the stream stops.
        lc._out_of_offboard = True
        lc._set_phase(Phase.LANDED, now)
        return
    if st.landed_state == MavLandedState.ON_GROUND and st.armed:
        if lc._on_ground_since_s is None:
            lc._on_ground_since_s = now
        disarm_after = max(0.0, float(lc.params.get("COM_DISARM_LAND", 2.0))) + 3.0
        if now - lc._on_ground_since_s > disarm_after and \
                now - lc._disarm_sent_s > lc.config.confirm_timeout_s * 2 and \
                lc.phase in (Phase.LANDING, Phase.FAILSAFE):
            lc._disarm_sent_s = now
            lc._sender.send(codec.encode_arm(lc.sysid, lc.compid, False))
    else:
        lc._on_ground_since_s = None
    t0 = lc._land_started_s if lc._land_started_s is not None else lc._t_phase
    if now - t0 > lc.config.land_timeout_s:
        lc._record(LinkTimeoutError("disarm after landing", lc.config.land_timeout_s,
                                    system_id=lc.sysid), now)
        lc._set_phase(Phase.ABORTED, now)
