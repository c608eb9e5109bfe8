"""Exception hierarchy of the companion: specific exceptions at the boundary.

Everything the companion raises on purpose derives from :class:`CompanionError` (itself a
:class:`flightcore.errors.FlightError`, the root shared with the plant), so a caller can catch
the whole family with one clause, while each subclass also derives from the
built-in exception a generic caller would expect (``ValueError`` for bad input,
``TimeoutError`` for a silent link).  Library code raises; it never prints and carries on.
"""

from __future__ import annotations

from flightcore.errors import ConfigError, FlightError

__all__ = [
    "CompanionError",
    "MissionError",
    "LinkTimeoutError",
    "OffboardRejectedError",
    "VehicleCheckError",
]


class CompanionError(FlightError):
    """Base class of every error the companion raises deliberately."""


class MissionError(CompanionError, ConfigError):
    """A mission file (or mission dict) is invalid.

    The message always starts with the YAML key path of the offending value, then says
    what is wrong, then what was found: ``"vehicle_model.mass_kg: must be > 0 (got -1.6)"``.
    ``path`` and ``problem`` as in :class:`flightcore.errors.ConfigError`.
    """


class LinkTimeoutError(CompanionError, TimeoutError):
    """Nothing (or not the expected message) arrived on a link within the timeout.

    A timed-out receive raises this; it never returns ``None``.
    """

    def __init__(self, what: str, timeout_s: float, *, system_id: int | None = None) -> None:
        self.what = what
        self.timeout_s = float(timeout_s)
        self.system_id = system_id
        who = f"system {system_id}: " if system_id is not None else ""
        super().__init__(f"{who}no {what} within {self.timeout_s:g} s")

    def __reduce__(self):
        return (_rebuild_link_timeout, (self.what, self.timeout_s, self.system_id))


def _rebuild_link_timeout(what: str, timeout_s: float, system_id: int | None) -> LinkTimeoutError:
    return LinkTimeoutError(what, timeout_s, system_id=system_id)


class OffboardRejectedError(CompanionError):
    """The autopilot refused a command or a mode change.

    Attributes
    ----------
    result : str
        Why, in machine-readable form: the ``MAV_RESULT`` name from the COMMAND_ACK
        (``"MAV_RESULT_DENIED"``), or ``"NO_ACK"`` / ``"STATE_NOT_REACHED"`` when the ack
        or the confirming state never came.
    origin : str
        What was being attempted (``"arm"``, ``"set_mode OFFBOARD"``, ``"land"``).
    statustext : str | None
        PX4's human-readable reason from STATUSTEXT, when it sent one.
    """

    def __init__(self, result: str, origin: str, statustext: str | None = None) -> None:
        self.result = result
        self.origin = origin
        self.statustext = statustext
        reason = f": {statustext}" if statustext else ""
        super().__init__(f"{origin} rejected ({result}){reason}")

    def __reduce__(self):
        return (type(self), (self.result, self.origin, self.statustext))


class VehicleCheckError(CompanionError):
    """A vehicle failed a pre-flight check (not PX4, not a quadrotor, no position, bad parameter).

    Attributes
    ----------
    vehicle_id : str
        Mission id of the vehicle (``"uav2"``).
    check : str
        Short name of the failed check (``"autopilot"``, ``"MPC_THR_HOVER"``).
    """

    def __init__(self, vehicle_id: str, check: str, detail: str) -> None:
        self.vehicle_id = vehicle_id
        self.check = check
        self.detail = detail
        super().__init__(f"{vehicle_id}: pre-flight check '{check}' failed: {detail}")

    def __reduce__(self):
        return (type(self), (self.vehicle_id, self.check, self.detail))
