"""From a validated Mission to the objects that fly it: the flight plan and the module parameters.

Everything that turns mission keys into constructor arguments of guidance and formation
control lives here, so `companion sim` and `companion fly` are built from the same numbers; the
simulated plant and its inner loop are configured in :mod:`companion.plant`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.formation.position import PositionSmcParams
from companion.guidance.apf import ApfParams
from companion.guidance.coverage import CoveragePlan
from companion.guidance.field_coverage import plan_field_coverage
from companion.guidance.reference import PathReference, mission_path
from companion.mission.schema import Mission
from companion.obstacle import Obstacle


@dataclass(frozen=True, slots=True)
class FlightPlan:
    """The leader's nominal path and the mission's phase times.

    ``nominal(t)`` is the leader's nominal point (pos, vel, acc) [m, m/s, m/s^2; ENU];
    phases: take-off until ``takeoff_end_s``, coverage until ``landing_start_s``, landing
    until ``end_s``.
    """

    coverage: CoveragePlan
    path: PathReference
    apf_obstacles: tuple[Obstacle, ...]
    takeoff_end_s: float
    coverage_start_s: float
    landing_start_s: float
    end_s: float

    def nominal(self, t_s: float):
        """Leader nominal (pos, vel, acc) tuples at ``t_s`` (held at the ends)."""
        v = self.path.sample_tuple(t_s)
        return v[0:3], v[3:6], v[6:9]

    def phase(self, t_s: float) -> str:
        """Return the phase at plan time ``t_s``: takeoff | coverage | landing | landed."""
        if t_s < self.takeoff_end_s:
            return "takeoff"
        if t_s < self.landing_start_s:
            return "coverage"
        if t_s < self.end_s:
            return "landing"
        return "landed"

    def spraying(self, t_s: float) -> bool:
        """Tell whether the spray is on: during the coverage phase (lanes and turns between).

        This is the whole-phase flag of missions without a ``spray`` section.
        """
        return self.coverage_start_s <= t_s < self.landing_start_s

    def on_lane(self, t_s: float) -> bool:
        """Tell whether the leader's nominal point is on a lane (not turn, transit, take-off...)."""
        return self.path.on_lane(t_s)


def apf_obstacles_for(mission: Mission) -> tuple[Obstacle, ...]:
    """Return the mission's obstacles (the APF takes the one obstacle type as it is)."""
    return tuple(mission.obstacles)


def coverage_plan_for(mission: Mission) -> CoveragePlan:
    """Plan the lanes of the mission's field (any simple polygon with holes).

    See `companion.guidance.field_coverage`; the heading is guidance.lane_heading_deg or the one
    with the fewest turns.
    """
    f, g = mission.field, mission.guidance
    offsets_xy = [(o.offset_enu_m[0], o.offset_enu_m[1]) for o in mission.formation.offsets]
    heading = None if g.lane_heading_deg is None else math.radians(g.lane_heading_deg)
    return plan_field_coverage(
        f.boundary_enu_m, f.holes_enu_m, offsets_xy_enu_m=offsets_xy,
        swath_width_m=f.swath_width_m, lane_overlap_m=f.lane_overlap_m, lane_direction=heading,
        edge_overlap_m=g.edge_overlap_m, end_overshoot_m=g.end_overshoot_m,
        hole_clearance_m=f.hole_clearance_m, start_xy_enu_m=mission.leader.start_enu_m[:2],
        key_path="field.boundary" if f.source is not None else "field.boundary_enu_m")


def build_flight_plan(mission: Mission) -> FlightPlan:
    """Coverage plan for the leader's slot and the time-parameterised leader path."""
    coverage = coverage_plan_for(mission)
    g = mission.guidance
    path = mission_path(coverage, mission.leader.start_enu_m,
                        working_height_m=mission.field.working_height_m,
                        cruise_speed_m_s=g.cruise_speed_m_s,
                        vertical_speed_m_s=g.vertical_speed_m_s,
                        max_accel_m_s2=g.max_accel_m_s2, max_jerk_m_s3=g.max_jerk_m_s3,
                        hover_after_takeoff_s=mission.timing.hover_after_takeoff_s)
    return FlightPlan(coverage, path, apf_obstacles_for(mission),
                      path.phase("takeoff").t_end_s, path.phase("coverage").t_start_s,
                      path.phase("landing").t_start_s,
                      path.duration_s)


def apf_params_for(mission: Mission) -> ApfParams:
    """Return the APF shaper parameters of the mission."""
    return ApfParams(**mission.guidance.apf_kwargs())


def position_params_for(mission: Mission) -> PositionSmcParams:
    """Position AIFTSMC gains and vehicle limits of the mission."""
    from companion.formation.baselines import law_params_kwargs

    return PositionSmcParams(**law_params_kwargs(mission.control.law,
                                                 mission.position_smc_kwargs()))
