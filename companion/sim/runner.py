"""`companion sim`: fly a mission in-process (plant = sim_bridge.dynamics.Fleet, no MAVLink)."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from companion.formation.agent import AgentState
from companion.mission.schema import Mission
from companion.pilot import ROW_EULER_D, ROW_REF_POS, ROW_THRUST, FormationPilot
from companion.plan import FlightPlan, build_flight_plan
from companion.plant import fleet_for
from companion.recording import TickRecorder
from companion.report.log import TickLog
from companion.sim import tick_loop
from companion.sim.setpoint_paths import Px4PositionSetpoints, SetpointDelay
from companion.sim.tick_loop import fill_internals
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
            record: bool = True, fleet=None, setpoint_delay_s: float = 0.0,
            compiled: bool = True) -> SimRun:
    """Fly ``mission`` in-process from take-off to disarm.

    ``progress``: an object with ``update(sim_t_s)`` (e.g. `SimProgress`), or None.
    ``fleet``: a plant built by the caller instead of ``fleet_for(mission)`` (a vehicle, wind
    or estimate that differs from the controller's model: `companion campaign`).
    ``setpoint_delay_s``: each setpoint reaches the plant this much later (rounded to whole
    control ticks).  ``compiled``: run the loop as compiled batches of ticks
    (`companion.sim.tick_loop`); False, or ``control.law: px4_position`` (PX4's position
    control is Python), runs the Python loop, tick by tick.  Both fly the same floats.
    """
    run = _Run(mission, control_rate_hz, record, fleet, setpoint_delay_s)
    if compiled and run.px4_pos is None:
        return _compiled_loop(run, progress)
    return _python_loop(run, progress)


class _Run:
    """What both loops start from: plan, pilot, plant, recorder, gate, blend, delay."""

    def __init__(self, mission: Mission, control_rate_hz, record: bool, fleet,
                 setpoint_delay_s: float) -> None:
        self.mission = mission
        self.plan = plan = build_flight_plan(mission)
        self.pilot = pilot = FormationPilot(mission, plan)
        self.fleet = fleet = fleet if fleet is not None else fleet_for(mission)
        self.physics_hz = physics_hz = fleet.physics_rate_hz
        self.rate = rate = float(control_rate_hz or mission.control.rate_hz)
        n_sub = int(round(physics_hz / rate))
        if n_sub < 1 or abs(n_sub * rate - physics_hz) > 1e-6 * physics_hz:
            raise ValueError(f"control rate {rate} Hz must divide the physics rate "
                             f"{physics_hz} Hz")
        self.n_sub = n_sub
        self.dt = n_sub / physics_hz
        self.ids = ids = pilot.vehicle_ids
        self.n = len(ids)
        vm = mission.vehicle_model
        self.record = record
        self.recorder = TickRecorder(ids, pilot.leader_id,
                                     [(o.center_enu_m[0], o.center_enu_m[1], o.radius_m,
                                       o.height_m) for o in mission.obstacles],
                                     4.0 * vm.max_thrust_per_motor_n,
                                     capacity_ticks=int((plan.end_s + _SETTLE_S) / self.dt) + 16)
        self.t_limit = min(plan.end_s + _SETTLE_S, mission.sim.duration_limit_s)
        pilot.reset(0.0, _states_of(fleet.estimates, 0.0, ids))
        self.gate = SprayGate(mission, plan)
        # as StateEstimator does on each LOCAL_POSITION_NED (here: every control tick)
        self.blend = VelocityBlend(self.n, mission.control.velocity_blend_omega_rad_s)
        self.px4_pos = (Px4PositionSetpoints(mission, self.n)
                        if mission.control.law == "px4_position" else None)
        self.delay = SetpointDelay(self.n, int(round(setpoint_delay_s / self.dt)))

    def result(self, t: float, k: int, disarmed, wall: float, walls) -> SimRun:
        self.pilot.sync()
        return SimRun(self.recorder.log, self.plan, self.rate, self.physics_hz, t, wall,
                      k * self.n_sub, all(disarmed), *walls)


# control ticks per compiled batch (progress and the log's buffer are seen to between batches)
_BATCH_TICKS = 100


def _compiled_loop(run: _Run, progress) -> SimRun:
    """Run the loop as compiled batches of `_BATCH_TICKS` ticks (`tick_loop.run_ticks`)."""
    from companion.report.log import PHASE_CODE

    fleet, pilot, n = run.fleet, run.pilot, run.n
    rec, gate, blend = run.recorder, run.gate, run.blend
    f = pilot.step_rows_prepare()
    pilot_out = f["out"]
    sched = pilot.schedule_arrays()
    blend_t = blend.kernel_state()
    d = run.delay.ticks
    delay = (d, np.zeros((n, d + 1, 4)), np.zeros(n, dtype=np.int64),
             np.zeros(n, dtype=np.int64))
    plan = run.plan
    plan_t = np.array([plan.takeoff_end_s, plan.landing_start_s, plan.end_s,
                       plan.coverage_start_s])
    phase_codes = np.array([float(PHASE_CODE[p]) for p in
                            ("takeoff", "coverage", "landing", "landed")])
    rec_t = rec.kernel_state()
    gate_t = gate.kernel_state()
    fleet_args = fleet.step_args()
    wind = (*fleet.wind_arrays(), np.zeros(6))
    torque, surface = fleet.attitude_internals()
    plant = (torque, surface, np.full((n, 16), np.nan))
    work = (np.zeros(fleet.estimates.shape), np.zeros((n, 4)), np.zeros((1, 9)))
    loop = np.zeros(5)
    loop[tick_loop.L_STATUS] = tick_loop.RUNNING
    cycles = np.zeros(4)
    k_fleet = np.array([fleet.step_count], dtype=np.int64)
    active = np.ones(n, dtype=np.bool_)
    disarmed = np.zeros(n, dtype=np.bool_)
    log = rec.log
    log_row = np.zeros(1, dtype=np.int64)
    def batch(n_ticks: int) -> int:
        buf, log_row[0] = log.reserve_ticks(n_ticks)
        z = fleet.draw_deviates(n_ticks, run.n_sub)
        return tick_loop.run_ticks(
            n_ticks, run.dt, run.n_sub, run.t_limit, loop, cycles, fleet_args,
            fleet.dt_s, k_fleet, z, f["args"], pilot_out, sched, plan.path.kernel_arrays(),
            blend_t, plan_t, phase_codes, delay, fleet.thrust_max_n, active, disarmed,
            run.record, buf, log_row, rec_t, gate_t, wind, plant, rec.spray_scratch, work)

    batch(0)       # compiles or loads the loop outside the wall time (runs no tick)
    clock = time.perf_counter
    cyc0 = tick_loop.cycles_now()
    wall0 = clock()
    while loop[tick_loop.L_STATUS] == tick_loop.RUNNING:
        k_before = k_fleet[0]
        ran = batch(_BATCH_TICKS)
        fleet.count_steps(int(k_fleet[0] - k_before))
        if run.record:
            log.commit_ticks(ran)
        if progress is not None:
            progress.update(float(loop[tick_loop.L_T]))
    wall = clock() - wall0
    cycles_per_s = (tick_loop.cycles_now() - cyc0) / wall if wall > 0.0 else 0.0
    status = int(loop[tick_loop.L_STATUS])
    t = float(loop[tick_loop.L_T])
    if status == tick_loop.PILOT_ERROR:
        pilot._raise_fast(int(loop[tick_loop.L_DETAIL]), t)
    if status == tick_loop.BAD_SETPOINT:
        bad = int(loop[tick_loop.L_DETAIL])
        raise ValueError(f"setpoint: thrust and euler_d_rad must be finite (vehicle {bad}: "
                         f"got {pilot_out[bad, ROW_THRUST]!r}, {pilot_out[bad, ROW_EULER_D]!r})")
    # the parts in seconds: cycles over the counter's rate across the whole loop (the rest of
    # the wall time is the loop between the parts and between batches)
    walls = ((0.0, 0.0, 0.0) if not cycles_per_s > 0.0 else
             tuple(float(cycles[c]) / cycles_per_s for c in (tick_loop.CYC_CONTROL,
                                                             tick_loop.CYC_PHYSICS,
                                                             tick_loop.CYC_LOGGING)))
    return run.result(t, int(loop[tick_loop.L_K]), disarmed, wall, walls)


def _python_loop(run: _Run, progress) -> SimRun:
    """Run the loop tick by tick in Python (PX4's position control; the compiled loop's check)."""
    fleet, pilot, n, plan = run.fleet, run.pilot, run.n, run.plan
    disarmed = [False] * n
    active = np.ones(n, dtype=np.bool_)      # not disarmed: gets this tick's setpoint
    plant = np.full((n, 16), np.nan)
    internals = _PlantInternals(fleet)
    ref_cols = slice(ROW_REF_POS.start, ROW_REF_POS.start + 2)
    thrust_col, euler_cols = ROW_THRUST, ROW_EULER_D
    blend, delay, px4_pos = run.blend, run.delay, run.px4_pos
    gate, recorder = run.gate, run.recorder
    dt = run.dt
    clock = time.perf_counter
    wall0 = clock()
    w_control = w_physics = w_logging = 0.0
    k = 0
    t = 0.0
    n_disarmed = 0
    blended = np.empty(fleet.estimates.shape)
    while t <= run.t_limit + 1e-9 and n_disarmed < n:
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
        if run.record:
            internals.fill(t, plant)
            spraying = gate.decide(t, rows[:, 0:2], rows[:, 3:5], out[:, ref_cols])
            recorder.record_rows(t, "landed" if n_disarmed == n else phase, spraying,
                                 rows[:, 0:9], out, plant)
        c3 = clock()
        w_logging += c3 - c2
        if progress is not None:
            progress.update(t)
        c4 = clock()
        fleet.step(run.n_sub)
        w_physics += (c2 - c1) + (clock() - c4)
        k += 1
    wall = clock() - wall0
    return run.result(t, k, disarmed, wall, (w_control, w_physics, w_logging))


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
        fill_internals(out, self._torque, self._motors, self._surface, f, tau)


def _plant_internals(fleet, t_s: float, out: np.ndarray) -> None:
    """One `_PlantInternals.fill` (tests record the plant internals the way `run_sim` does)."""
    _PlantInternals(fleet).fill(t_s, out)
