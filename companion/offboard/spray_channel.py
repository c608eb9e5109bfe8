"""One vehicle's spray boom over MAVLink.

The mission's spray command (DO_SET_ACTUATOR or DO_SET_SERVO) is sent on every change of the
wanted state, retried until its COMMAND_ACK, and every switch logged (time, state, result,
attempts) for the run summary.

Owned by :class:`~companion.offboard.lifecycle.VehicleLifecycle`, which calls :meth:`want`
while flying, :meth:`force_off` the moment the vehicle leaves the formation flight (landing,
hold, PX4 failsafe, safety landing: before the mode command goes out), :meth:`on_ack` for
each COMMAND_ACK and :meth:`service` every tick.  A refused command (PX4 answers
DO_SET_SERVO with UNSUPPORTED) is logged with its MAV_RESULT and not repeated.
"""

from __future__ import annotations

from dataclasses import dataclass

from companion.mission.schema import SprayConfig
from companion.spray import spray_command, spray_command_id, spray_value
from companion.transport.mavlink_codec import MavResult

__all__ = ["SprayEvent", "SprayChannel"]


@dataclass(slots=True)
class SprayEvent:
    """One switch of the boom."""

    t_s: float                 # when it was asked for (clock time)
    on: bool
    value: float               # actuator value or PWM sent
    reason: str                # "lane" (the gate) or why it was forced off
    attempts: int = 0
    result: str | None = None  # "ACCEPTED", a MAV_RESULT name, "NO_ACK", "SUPERSEDED"
    ack_t_s: float | None = None

    def as_dict(self) -> dict:
        """Return the switch as a plain dict for summary.json."""
        return {"t_s": self.t_s, "on": self.on, "value": self.value, "reason": self.reason,
                "attempts": self.attempts, "result": self.result, "ack_t_s": self.ack_t_s}


class SprayChannel:
    """The spray command of one vehicle (see the module doc)."""

    def __init__(self, sysid: int, compid: int, spray: SprayConfig, sender,
                 ack_timeout_s: float, retries: int) -> None:
        self.sysid, self.compid = int(sysid), int(compid)
        self.spray = spray
        self.command = spray_command_id(spray)
        self._sender = sender
        self.ack_timeout_s = float(ack_timeout_s)
        self.retries = int(retries)
        self.wanted = False
        self.events: list[SprayEvent] = []
        self._pending: SprayEvent | None = None
        self._sent_s = 0.0

    @property
    def is_on(self) -> bool:
        """The last state asked for (the boom is on, or a command switching it on is out)."""
        return self.wanted

    def want(self, on: bool, now_s: float, reason: str = "lane") -> None:
        """Switch to ``on`` (a command only on a change)."""
        on = bool(on)
        if on == self.wanted and self.events:
            return
        if not self.events and not on:
            self.wanted = False
            return                     # never switched on: nothing to switch off
        self.wanted = on
        if self._pending is not None:
            self._pending.result = "SUPERSEDED"
        ev = SprayEvent(now_s, on, spray_value(self.spray, on), reason)
        self.events.append(ev)
        self._pending = ev
        self._send(now_s)

    def force_off(self, now_s: float, reason: str) -> None:
        """Off now, whatever the gate says (the vehicle leaves the formation flight)."""
        if self.wanted:
            self.want(False, now_s, reason)

    def on_ack(self, msg, now_s: float) -> bool:
        """Take a COMMAND_ACK of the spray command; True if it was one."""
        if msg.command != self.command:
            return False
        ev = self._pending
        if ev is None:
            return True                # a late or duplicate ACK
        if msg.result == MavResult.IN_PROGRESS:
            self._sent_s = now_s + 2.0
            return True
        try:
            ev.result = MavResult(msg.result).name
        except ValueError:
            ev.result = f"MAV_RESULT_{msg.result}"
        ev.ack_t_s = now_s
        self._pending = None
        return True

    def service(self, now_s: float) -> None:
        """Resend an unacknowledged command; give up after ``retries`` resends."""
        ev = self._pending
        if ev is None or now_s - self._sent_s < self.ack_timeout_s:
            return
        if ev.attempts > self.retries:
            ev.result = "NO_ACK"
            self._pending = None
            return
        self._send(now_s)

    def _send(self, now_s: float) -> None:
        ev = self._pending
        assert ev is not None, "_send without a pending spray command"
        self._sender.send(spray_command(self.sysid, self.compid, self.spray, ev.on,
                                        min(ev.attempts, 255)))
        ev.attempts += 1
        self._sent_s = now_s

    def summary(self) -> dict:
        """Return the counts and events for summary.json."""
        results = [e.result for e in self.events]
        return {"switches": len(self.events),
                "accepted": sum(r == "ACCEPTED" for r in results),
                "refused": sum(r not in (None, "ACCEPTED", "SUPERSEDED", "NO_ACK")
                               for r in results),
                "no_ack": sum(r == "NO_ACK" for r in results),
                "events": [e.as_dict() for e in self.events[:400]]}
