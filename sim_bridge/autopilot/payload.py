"""The emulated vehicle's payload outputs: what a sprayer's pump / valve would see.

PX4 (v1.14 and later) answers MAV_CMD_DO_SET_ACTUATOR with ACCEPTED whatever its values and
hands param1..6 to the outputs whose function is "Peripheral via Actuator Set 1..6" (param7
selects the set; a NaN leaves that output as it is); MAV_CMD_DO_SET_SERVO is no command PX4's
Commander knows (UNSUPPORTED).  Every command is recorded with the plant time, the vehicle's
arm state and the answer, so a test can check what the boom did against where the vehicle was.
"""

from __future__ import annotations

import math

from sim_bridge.autopilot.types import MavResult

__all__ = ["PayloadOutputs"]

_DO_SET_ACTUATOR = 187
_DO_SET_SERVO = 183


class PayloadOutputs:
    """Six "Peripheral via Actuator Set" outputs per set index, and the command record."""

    def __init__(self) -> None:
        self.actuator_sets: dict[int, list[float]] = {}
        self.records: list[dict] = []

    def command(self, command: int, p: list[float], t_s: float, armed: bool) -> MavResult:
        """Apply a DO_SET_ACTUATOR / DO_SET_SERVO (params ``p``), record it, return the result."""
        if command == _DO_SET_ACTUATOR:
            index = int(p[6]) if math.isfinite(p[6]) else 0
            outputs = self.actuator_sets.setdefault(index, [math.nan] * 6)
            for k in range(6):
                if math.isfinite(p[k]):
                    outputs[k] = max(-1.0, min(1.0, p[k]))
            result = MavResult.ACCEPTED
        else:
            result = MavResult.UNSUPPORTED
        self.records.append({"t_s": t_s, "command": int(command),
                             "params": [None if not math.isfinite(v) else v for v in p],
                             "armed": bool(armed), "result": int(result)})
        return result

    def value(self, actuator: int, actuator_set: int = 0) -> float:
        """Return the value of "Peripheral via Actuator Set ``actuator``" (NaN: never set)."""
        return self.actuator_sets.get(actuator_set, [math.nan] * 6)[actuator - 1]
