"""Typed options of the `sim`, `fly`, `sitl-config` and `bench` sub-commands.

:mod:`companion.cli` parses the command line and builds these; everything after it
(:mod:`companion.commands`, :mod:`companion.fly`, :mod:`companion.bench`, tools and tests)
takes them, so a misspelt option is an error where it is made, not a silent default read with
``getattr`` far away.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from companion.mission.schema import Mission

BENCH_PARTS = ("sim", "plant", "scaling", "control", "bridge", "fly")


@dataclass(frozen=True, slots=True)
class MissionOverrides:
    """Command-line overrides of the mission (the file stays unchanged)."""

    inner_loop: str | None = None       # --inner-loop: autopilot.inner_loop
    estimator: str | None = None        # --estimator: autopilot.estimator
    law: str | None = None              # --law: control.law

    def apply(self, mission: Mission) -> Mission:
        """Return the mission with these overrides applied."""
        if self.inner_loop and self.inner_loop != mission.autopilot.inner_loop:
            mission = dataclasses.replace(mission, autopilot=dataclasses.replace(
                mission.autopilot, inner_loop=self.inner_loop))
        if self.estimator and self.estimator != mission.autopilot.estimator:
            mission = dataclasses.replace(mission, autopilot=dataclasses.replace(
                mission.autopilot, estimator=self.estimator))
        if self.law and self.law != mission.control.law:
            mission = dataclasses.replace(mission, control=dataclasses.replace(
                mission.control, law=self.law))
        return mission


@dataclass(frozen=True, slots=True)
class SimOptions:
    """`companion sim`."""

    mission: Path
    out: Path | None = None             # default runs/<mission name>-sim
    control_rate_hz: float | None = None
    overrides: MissionOverrides = MissionOverrides()
    no_plots: bool = False
    quiet: bool = False


@dataclass(frozen=True, slots=True)
class FlyOptions:
    """`companion fly` (all but the mission file and the output directory)."""

    sitl: bool = False                  # start the built-in sim_bridge plant
    connect: tuple[str, ...] | None = None   # connection string per vehicle, mission order
    speed: float | None = None          # --sitl: simulated-time factor (None: 1, or unpaced
                                        # with lockstep; <= 0: unpaced)
    lockstep: bool = False
    sitl_thread: bool = False           # the plant in a thread of this process
    setpoint_rate_hz: float | None = None
    boot_heading: str = "north"         # north | mission | compass degrees
    signing_key_file: Path | None = None
    provision_signing: bool = False
    link_faults: str | None = None      # sim_bridge.faultproxy spec
    gcs_port: int | None = None
    quiet: bool = False
    no_plots: bool = False


@dataclass(frozen=True, slots=True)
class SitlConfigOptions:
    """`companion sitl-config`."""

    mission: Path
    output: Path | None = None          # default: standard output
    overrides: MissionOverrides = MissionOverrides()
    boot_heading: str = "north"


@dataclass(frozen=True, slots=True)
class BenchOptions:
    """`companion bench`."""

    mission: Path = Path("missions/field160.yaml")
    repeats: int = 5
    only: tuple[str, ...] = BENCH_PARTS     # the parts to run

    def __post_init__(self) -> None:
        unknown = [p for p in self.only if p not in BENCH_PARTS]
        if unknown:
            raise ValueError(f"bench parts {unknown}: not among {list(BENCH_PARTS)}")
