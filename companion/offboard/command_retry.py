"""One MAVLink command in flight: sent, retried until its COMMAND_ACK, then confirmed.

The confirmation is the state the vehicle reports (HEARTBEAT mode / armed flag); a refusal
becomes :class:`OffboardRejectedError` with PX4's STATUSTEXT reason when one follows in time.
An accepted command whose state does not show is given up only on evidence: after
``confirm_timeout_s``, once ``CONFIRM_HEARTBEATS`` HEARTBEATs since the ACK said otherwise, or
after ``CONFIRM_LIMIT_FACTOR`` times that window whatever was heard -- PX4 sends HEARTBEAT at
1 Hz, so a lossy downlink (30 % lost: 3 in a row 2.7 % of the time) must not fail an arm the
vehicle did.
"""

from __future__ import annotations

import math
from typing import Any, Callable

from companion.errors import OffboardRejectedError
from companion.offboard.lifecycle_config import LifecycleConfig
from companion.transport.link import Sender
from companion.transport.mavlink_codec import MavCmd, MavResult, MessageSpec

#: HEARTBEATs after the ACK that must deny the state before an accepted command is given up
#: (the first may have been sent before the state changed: PX4 echoed a mode after 0.6 s).
CONFIRM_HEARTBEATS = 2
#: Give up after this many confirm windows even with fewer HEARTBEATs heard.
CONFIRM_LIMIT_FACTOR = 3.0


class PendingCommand:
    """One command in flight: retried until ACK, then confirmed by reported state."""

    def __init__(self, origin: str, command: MavCmd, make_spec: Callable[[int], MessageSpec],
                 confirm: Callable[[], bool], now_s: float) -> None:
        self.origin = origin
        self.command = int(command)
        self.make_spec = make_spec
        self.confirm = confirm
        self.started_s = now_s
        self.sent_s = -math.inf
        self.attempts = 0
        self.acked_s: float | None = None
        self.heartbeats_at_ack: int | None = None
        self.rejected: tuple[int, float] | None = None    # (result, t)
        self.wait_reason = True                 # wait reason_grace_s for a STATUSTEXT on refusal
        self.done = False
        self.error: OffboardRejectedError | None = None

    def on_ack(self, msg: Any, now: float, own_system: int | None) -> None:
        """Take a COMMAND_ACK.

        ``own_system`` is the companion's system id, to skip ACKs meant for another client.
        """
        if self.done or msg.command != self.command or self.acked_s is not None:
            return                              # PX4 may ACK twice; late ACKs are ignored
        tgt = (getattr(msg, "target_system", 0), getattr(msg, "target_component", 0))
        if own_system is not None and tgt[0] not in (0, own_system):
            return                              # an ACK for another client
        if msg.result == MavResult.ACCEPTED:
            self.acked_s = now
        elif msg.result == MavResult.IN_PROGRESS:
            self.sent_s = now + 2.0             # give the autopilot more time
        else:
            self.rejected = (int(msg.result), now)

    def service(self, now: float, cfg: LifecycleConfig, sysid: int, sender: Sender,
                last_reason: Callable[[float], str | None],
                vehicle_state: Callable[[], str], heartbeats: int) -> None:
        """Send, retry, time out or confirm.

        ``last_reason(since)``: PX4's last warning text since then; ``vehicle_state()``: its mode
        and armed flag, for the error message; ``heartbeats``: HEARTBEATs received so far.
        """
        if self.rejected is not None:
            result, t_rej = self.rejected
            reason = last_reason(self.sent_s - 0.5)
            if reason is None and self.wait_reason and now - t_rej < cfg.reason_grace_s:
                return                          # PX4's STATUSTEXT may follow the ACK
            try:
                result_name = f"MAV_RESULT_{MavResult(result).name}"
            except ValueError:
                result_name = f"MAV_RESULT_{result}"
            self.error = OffboardRejectedError(result_name, f"{self.origin} (system {sysid})",
                                               reason)
            self.done = True
            return
        if self.acked_s is None:
            if now - self.sent_s >= cfg.ack_timeout_s:
                if self.attempts >= cfg.command_retries:
                    self.error = OffboardRejectedError(
                        "NO_ACK", f"{self.origin} (system {sysid})",
                        f"no COMMAND_ACK after {self.attempts} attempts "
                        f"{cfg.ack_timeout_s:g} s apart")
                    self.done = True
                    return
                sender.send(self.make_spec(min(self.attempts, 255)))
                self.sent_s = now
                self.attempts += 1
            return
        if self.heartbeats_at_ack is None:
            self.heartbeats_at_ack = heartbeats
        if self.confirm():
            self.done = True
            return
        waited = now - self.acked_s
        heard = heartbeats - self.heartbeats_at_ack
        if (waited > cfg.confirm_timeout_s and heard >= CONFIRM_HEARTBEATS) or \
                waited > CONFIRM_LIMIT_FACTOR * cfg.confirm_timeout_s:
            reason = last_reason(self.sent_s - 0.5)
            self.error = OffboardRejectedError(
                "STATE_NOT_REACHED", f"{self.origin} (system {sysid})",
                f"accepted, but {heard} HEARTBEAT(s) in the {waited:.1f} s after the ACK did "
                f"not confirm it ({vehicle_state()})" + (f"; {reason}" if reason else ""))
            self.done = True
