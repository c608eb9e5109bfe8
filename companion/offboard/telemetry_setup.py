"""Telemetry set-up in CHECKING and its undoing at the end of the flight.

The set-up is SET_MESSAGE_INTERVAL per stream, one command at a time.
"""

from __future__ import annotations

from companion.offboard.lifecycle_core import LifecycleCore
from companion.transport import mavlink_codec as codec
from companion.transport.mavlink_codec import MavCmd, MavResult, MessageSpec


def service_streams(lc: LifecycleCore, now: float) -> None:
    """Telemetry set-up: one SET_MESSAGE_INTERVAL at a time, each until its COMMAND_ACK.

    Never aborts: the vehicle then just keeps its own rates.  UNSUPPORTED (no
    SET_MESSAGE_INTERVAL at all) or no ACK after the retries ends the set-up with one
    warning; FAILED for a stream being stopped means the vehicle has no such stream (PX4's
    answer for unknown ids) and is only recorded; any other refusal warns.
    """
    if lc._streams_done:
        return
    cfg = lc.config
    if lc._streams_todo is None:
        lc._streams_todo = list(cfg.stream_rates_hz) if cfg.configure_streams else []
    cmd = lc._cmd
    if lc._stream_cmd is not None:
        if cmd is not None and not cmd.done:
            lc._service_cmd(now)          # an ACK that arrived this tick completes it now
        if cmd is None or not cmd.done:
            return
        mid, hz = lc._stream_cmd
        lc._stream_cmd = None
        lc._cmd = None
        what = (f"{codec.message_name(mid)} ({mid}) "
                + ("off" if hz == 0.0 else f"at {hz:g} Hz"))
        if cmd.acked_s is not None:
            lc.stream_results[mid] = "accepted"
        elif cmd.rejected is not None:
            result = int(cmd.rejected[0])
            try:
                name = MavResult(result).name
            except ValueError:
                name = str(result)
            lc.stream_results[mid] = name
            if result == MavResult.UNSUPPORTED:
                lc.warnings.append(
                    f"SET_MESSAGE_INTERVAL is UNSUPPORTED by system {lc.sysid}: telemetry "
                    "stays at the vehicle's rates (more parsing load on the companion)")
                lc._streams_todo.clear()
            elif result == MavResult.FAILED and hz == 0.0:
                lc.stream_results[mid] = "no such stream"
            else:
                lc.warnings.append(f"SET_MESSAGE_INTERVAL {what} refused by system "
                                   f"{lc.sysid} (MAV_RESULT_{name}); it stays at the "
                                   "vehicle's rate")
        else:
            lc.stream_results[mid] = "NO_ACK"
            lc.warnings.append(
                f"SET_MESSAGE_INTERVAL {what}: no COMMAND_ACK from system {lc.sysid} after "
                f"{cmd.attempts} attempts; telemetry set-up skipped, vehicle rates kept")
            lc._streams_todo.clear()
    if not lc._streams_todo:
        lc._streams_done = True
        return
    mid, hz = lc._streams_todo.pop(0)
    lc._stream_cmd = (mid, hz)

    def interval_command(confirmation: int) -> MessageSpec:
        return codec.encode_set_message_interval(lc.sysid, lc.compid, mid, hz, confirmation)

    lc._start_cmd(f"set_message_interval {codec.message_name(mid)}",
                  MavCmd.SET_MESSAGE_INTERVAL, interval_command, lambda: True, now,
                  wait_reason=False)


def restore_streams(lc: LifecycleCore) -> int:
    """Put every stream changed in CHECKING back to the vehicle's default rate (interval 0).

    Fire and forget (the flight is over; nobody waits for the ACKs); at most once.  Returns
    the number of commands sent.
    """
    if lc._streams_restored or not lc.config.restore_streams_on_exit:
        return 0
    lc._streams_restored = True
    n = 0
    for mid, result in lc.stream_results.items():
        if result == "accepted":
            lc._sender.send(codec.encode_set_message_interval(
                lc.sysid, lc.compid, mid, codec.STREAM_DEFAULT))
            n += 1
    return n
