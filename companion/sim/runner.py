"""`companion sim`: fly a mission in-process (plant = sim_bridge.dynamics.Fleet, no MAVLink)."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numba import njit

from companion.formation.agent import AgentState
from companion.mission.schema import Mission
from companion.pilot import ROW_EULER_D, ROW_REF_POS, ROW_THRUST, FormationPilot
from companion.plan import FlightPlan, build_flight_plan
from companion.plant import fleet_for
from companion.recording import TickRecorder
from companion.report.log import TickLog
from companion.sim.setpoint_paths import Px4PositionSetpoints, SetpointDelay
from companion.spray import SprayGate
from companion.velocity_blend import VelocityBlend

# After the plan ends, keep simulating this long for touchdown and disarm.
_SETTLE_S = 5.0


@dataclass(frozen=True, slots=True)
class SimRun:
    """Result of an in-process run: the log and what the run itself knows."""

    log: TickLog
    plan: FlightPlan
    control_rate_hz: float
    physics_rate_hz: float
    sim_time_s: float
    wall_time_s: float
    physics_steps: int          # per vehicle
    all_landed: bool
    # wall time of the loop's three parts [s]: control (estimate blend, pilot tick, PX4
    # position stand-in), physics (setpoints + Fleet.step), logging (plant internals,
    # spray gate, log row); the rest of wall_time_s is the loop itself and progress
    control_wall_s: float = 0.0
    physics_wall_s: float = 0.0
    logging_wall_s: float = 0.0


def _states_of(rows: np.ndarray, t_s: float, ids) -> dict[str, AgentState]:
    return {vid: AgentState(t_s, rows[i, 0:3].tolist(), rows[i, 3:6].tolist(),
                            rows[i, 6:9].tolist()) for i, vid in enumerate(ids)}


def run_sim(mission: Mission, *, control_rate_hz: float | None = None, progress=None,
            record: bool = True, fleet=None, setpoint_delay_s: float = 0.0) -> SimRun:
    """Fly ``mission`` in-process from take-off to disarm.

    ``progress``: an object with ``update(sim_t_s)`` (e.g. `SimProgress`), or None.
    ``fleet``: a plant built by the caller instead of ``fleet_for(mission)`` (a vehicle, wind
    or estimate that differs from the controller's model: `companion campaign`).
    ``setpoint_delay_s``: each setpoint reaches the plant this much later (rounded to whole
    control ticks).
    """
    plan = build_flight_plan(mission)
    pilot = FormationPilot(mission, plan)
    if fleet is None:
        fleet = fleet_for(mission)
    physics_hz = fleet.physics_rate_hz
    rate = float(control_rate_hz or mission.control.rate_hz)
    n_sub = int(round(physics_hz / rate))
    if n_sub < 1 or abs(n_sub * rate - physics_hz) > 1e-6 * physics_hz:
        raise ValueError(f"control rate {rate} Hz must divide the physics rate {physics_hz} Hz")
    dt = n_sub / physics_hz
    ids = pilot.vehicle_ids
    n = len(ids)
    vm = mission.vehicle_model
    recorder = TickRecorder(ids, pilot.leader_id,
                            [(o.center_enu_m[0], o.center_enu_m[1], o.radius_m, o.height_m)
                             for o in mission.obstacles],
                            4.0 * vm.max_thrust_per_motor_n,
                            capacity_ticks=int((plan.end_s + _SETTLE_S) / dt) + 16)
    t_limit = min(plan.end_s + _SETTLE_S, mission.sim.duration_limit_s)
    disarmed = [False] * n
    active = np.ones(n, dtype=np.bool_)      # not disarmed: gets this tick's setpoint
    plant = np.full((n, 16), np.nan)
    internals = _PlantInternals(fleet)
    rows = fleet.estimates
    pilot.reset(0.0, _states_of(rows, 0.0, ids))
    gate = SprayGate(mission, plan)
    ref_cols = slice(ROW_REF_POS.start, ROW_REF_POS.start + 2)
    # as StateEstimator does on each LOCAL_POSITION_NED (here: every control tick)
    blend = VelocityBlend(n, mission.control.velocity_blend_omega_rad_s)
    # the compiled path of the pilot (same laws, same floats as pilot.step, see its tests)
    thrust_col, euler_cols = ROW_THRUST, ROW_EULER_D
    px4_pos = Px4PositionSetpoints(mission, n) if mission.control.law == "px4_position" else None
    delay = SetpointDelay(n, int(round(setpoint_delay_s / dt)))
    clock = time.perf_counter
    wall0 = clock()
    w_control = w_physics = w_logging = 0.0
    k = 0
    t = 0.0
    n_disarmed = 0
    blended = np.empty(rows.shape)
    while t <= t_limit + 1e-9 and n_disarmed < n:
        t = k * dt
        c0 = clock()
        rows = fleet.estimates          # what the autopilot's estimator reports
        if blend.omega > 0.0:
            blend.update_rows(t, rows, blended)
            rows = blended
        out = pilot.step_rows(t, rows)
        if px4_pos is not None:         # PX4's position control flies the references
            px4_pos.apply(dt, rows, out)
        c1 = clock()
        w_control += c1 - c0
        phase = plan.phase(t)
        if phase == "landed":
            for i in range(n):
                if not disarmed[i] and fleet.landed(i):
                    fleet.disarm(i)
                    disarmed[i] = True
                    active[i] = False
                    n_disarmed += 1
        if delay.ticks:
            for i in range(n):
                if not disarmed[i]:
                    thrust_i, euler_i = delay.push(i, out[i, thrust_col], out[i, euler_cols])
                    fleet.set_setpoint(i, thrust_i, euler_i)
        else:
            fleet.set_attitude_setpoints(out[:, thrust_col], out[:, euler_cols], active)
        c2 = clock()
        if record:
            internals.fill(t, plant)
            spraying = gate.decide(t, rows[:, 0:2], rows[:, 3:5], out[:, ref_cols])
            recorder.record_rows(t, "landed" if n_disarmed == n else phase, spraying,
                                 rows[:, 0:9], out, plant)
        c3 = clock()
        w_logging += c3 - c2
        if progress is not None:
            progress.update(t)
        c4 = clock()
        fleet.step(n_sub)
        w_physics += (c2 - c1) + (clock() - c4)
        k += 1
    pilot.sync()
    wall = clock() - wall0
    return SimRun(recorder.log, plan, rate, physics_hz, t, wall, k * n_sub, all(disarmed),
                  w_control, w_physics, w_logging)


@njit(cache=True)
def _fill_internals(out, torque, motors, surface, force, moment):
    for i in range(out.shape[0]):
        for k in range(3):
            out[i, k] = torque[i, k]
            out[i, 7 + k] = surface[i, k]
        for k in range(4):
            out[i, 3 + k] = motors[i, k]
        for k in range(3):
            out[i, 10 + k] = force[k]
            out[i, 13 + k] = moment[k]


class _PlantInternals:
    """Copy the plant internals the log keeps: torque demand, motor thrusts, surfaces, wind.

    Per vehicle, from live views of the plant's arrays taken once, copied by one compiled
    call a tick.
    """

    def __init__(self, fleet) -> None:
        self._fleet = fleet
        self._torque, self._surface = fleet.attitude_internals()
        self._motors = fleet.states[:, 12:16]

    def fill(self, t_s: float, out: np.ndarray) -> None:
        f, tau = self._fleet.wind_force_torque(t_s)
        _fill_internals(out, self._torque, self._motors, self._surface, f, tau)


def _plant_internals(fleet, t_s: float, out: np.ndarray) -> None:
    """One `_PlantInternals.fill` (tests record the plant internals the way `run_sim` does)."""
    _PlantInternals(fleet).fill(t_s, out)
