"""Error base classes that the companion and the sim_bridge plant both raise.

``FlightError`` is the root of every error either side raises on purpose, so one clause
catches them all (``companion.cli`` turns them into a message and an exit status).
``ConfigError`` is bad configuration, named by its key path; the companion's ``MissionError``
derives from it, and the plant raises it for its own configuration (``wind``, ``BridgeConfig``
files).  Each also derives from the built-in exception a generic caller would expect.
"""

from __future__ import annotations

__all__ = ["FlightError", "ConfigError"]


class FlightError(Exception):
    """Base class of every error the companion or the plant raises deliberately."""


class ConfigError(FlightError, ValueError):
    """A configuration value (mission file, plant configuration) is invalid.

    The message always starts with the key path of the offending value, then says what is
    wrong, then what was found: ``"wind.speed_m_s: must be a number > 0 (got -1)"``.

    Attributes
    ----------
    path : str
        Dotted key path with list indices (``"vehicles[1].mavlink.system_id"``); ``""``
        for the document itself (e.g. a syntax error).
    problem : str
        The message without the path prefix.
    """

    def __init__(self, path: str, problem: str) -> None:
        self.path = path
        self.problem = problem
        super().__init__(f"{path}: {problem}" if path else problem)

    def __reduce__(self):  # keep pickling (multiprocessing) working with the 2-arg init
        return (type(self), (self.path, self.problem))
