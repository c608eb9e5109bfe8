"""`run_sim`'s control loop as one compiled call per batch of control ticks.

Per tick, in this order (the order of the Python loop it replaced, `runner._python_loop`): the
autopilot's estimates, the velocity blend, the pilot's schedule, the leader's nominal point and
the pilot tick (`companion.pilot`'s kernels); at touchdown in the landed phase the vehicle is
disarmed; the setpoints go to the plant (through the optional delay line); the log row (plant
internals, spray gate, `companion.recording`'s row kernel); then the plant's physics steps
(`sim_bridge.dynamics.quadrotor.fleet_step`).  Every step is a kernel the Python objects call
too, so the two loops fly the same floats (tests/companion/test_tick_loop.py); only the phase
comparisons (`FlightPlan.phase`, `.spraying`) and the delay line (`SetpointDelay`) are
written again here, and those tests cover them.

Where the tick's time goes is counted in CPU cycles (``llvm.readcyclecounter``, x86-64 only;
elsewhere the shares read 0): the bench reports the shares, not absolute times.
"""

from __future__ import annotations

import platform
from typing import Any

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from companion.guidance.reference import path_on_lane, path_sample
from companion.pilot import (
    ROW_EULER_D,
    ROW_REF_POS,
    ROW_THRUST,
    _pilot_tick_kernel,
    schedule_kernel,
)
from companion.recording import _record_kernel
from companion.spray import _gate_kernel
from companion.velocity_blend import _blend_rows_kernel
from flightcore.jit import kernel
from sim_bridge.dynamics.quadrotor import _set_setpoints_kernel, fleet_step
from sim_bridge.dynamics.wind import wind_eval

_HAVE_CYCLES = platform.machine().lower() in ("x86_64", "amd64")

# status of a batch
DONE, RUNNING, PILOT_ERROR, BAD_SETPOINT = 0, 1, 2, 3
# cycle counters
CYC_CONTROL, CYC_PHYSICS, CYC_LOGGING, CYC_TOTAL = range(4)
# loop state vector
L_K, L_T, L_N_DISARMED, L_STATUS, L_DETAIL = range(5)
_THRUST, _EULER0 = ROW_THRUST, ROW_EULER_D.start
_REF_X = ROW_REF_POS.start


@intrinsic
def _cycle_counter(typingctx):
    """Read the CPU's cycle counter (x86 TSC); 0 where reading it could trap."""
    sig = types.uint64()

    def codegen(context, builder, signature, args):
        if not _HAVE_CYCLES:
            return ir.Constant(ir.IntType(64), 0)
        fnty = ir.FunctionType(ir.IntType(64), [])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "llvm.readcyclecounter")
        return builder.call(fn, [])
    return sig, codegen


_read_cycles: Any = _cycle_counter      # an intrinsic: callable from compiled code only


@kernel
def cycles_now() -> float:
    """Return the cycle counter `run_ticks` counts in (0.0 where it is not read)."""
    return float(_read_cycles())


@kernel
def run_ticks(n_ticks, dt, n_sub, t_limit, loop, cycles, fleet_args, fleet_dt, k_fleet, z,
              pilot_args, pilot_out, sched, path, blend, plan_t, phase_codes, delay,
              thrust_max, active, disarmed, record, log_buf, log_row, rec, gate, wind, plant,
              spray, work):
    """Run up to ``n_ticks`` control ticks; ``loop`` carries the loop state between batches.

    ``loop``: [k, t of the last tick, vehicles disarmed, status, detail]; status RUNNING while
    the run goes on, DONE at its end, PILOT_ERROR (detail: the pilot kernel's code) or
    BAD_SETPOINT (detail: the vehicle).  Returns the number of ticks run.  ``z``: the
    estimator's deviates, one (N, 18) slice per tick.  ``plan_t``: take-off end, landing start,
    plan end, coverage start [s]; ``phase_codes``: the log codes of take-off, coverage, landing
    and landed.
    """
    px4, args_px4, args_paper, est = fleet_args
    states, setpoints, landed = args_px4[0], args_px4[2], args_px4[3]
    n = setpoints.shape[0]
    est_on = est[0]
    est_rows = est[-1]
    rows = work[0]
    thr = work[1][:, 0]
    eul = work[1][:, 1:4]
    nominal = work[2][0]
    s_prm, boot_yaw, join_from, yaw_d, join, s_state = sched
    b_omega, b_t_now, b_p, b_b, b_out, b_t_last, b_gain_e, b_omega2 = blend
    d_ticks, d_buf, d_head, d_len = delay
    rec_state_cols, row_src, row_dst, form_src, form_dst, leader, thrust_full, obs, \
        plant_cols, no_lag, t_col = rec
    gated, ring_xy, ring_start, offsets_xy, min_speed2, detour2, gate_out = gate
    w_kind, w_par, w_table, w6 = wind
    torque_src, surface_src, plant_out = plant
    ran = 0
    while ran < n_ticks:
        t_prev = loop[L_T]
        if not (t_prev <= t_limit + 1e-9 and loop[L_N_DISARMED] < n):
            loop[L_STATUS] = DONE
            return ran
        k = int(loop[L_K])
        t = k * dt
        loop[L_T] = t
        c0 = _read_cycles()
        # -- control: estimates -> blend -> pilot
        src = est_rows if est_on else states
        if b_omega > 0.0:
            _blend_rows_kernel(t, src, rows, b_t_now, b_p, b_b, b_out, b_t_last, b_gain_e,
                               b_omega2)
        else:
            for i in range(n):
                for c in range(rows.shape[1]):
                    rows[i, c] = src[i, c]
        schedule_kernel(t, rows[:, 8], True, s_prm, boot_yaw, join_from, yaw_d, join, s_state)
        path_sample(t, *path, nominal)
        code = _pilot_tick_kernel(t, rows, nominal, *pilot_args)
        if code != 0:
            loop[L_STATUS] = PILOT_ERROR
            loop[L_DETAIL] = code
            return ran
        out = pilot_out
        c1 = _read_cycles()
        # -- physics: disarm at touchdown, setpoints
        if t < plan_t[0]:
            phase = 0
        elif t < plan_t[1]:
            phase = 1
        elif t < plan_t[2]:
            phase = 2
        else:
            phase = 3
        if phase == 3:
            for i in range(n):
                if not disarmed[i] and landed[i] > 0.5:
                    sp = setpoints[i]
                    sp[0] = 0.0           # MODE_DISARMED, thrust 0, angles 0 (Fleet.disarm)
                    for c in range(1, 5):
                        sp[c] = 0.0
                    disarmed[i] = True
                    active[i] = False
                    loop[L_N_DISARMED] += 1
        if d_ticks > 0:
            _delay_push(out, active, d_buf, d_head, d_len, thr, eul)
            bad = _set_setpoints_kernel(setpoints, thr, eul, active, thrust_max)
        else:
            bad = _set_setpoints_kernel(setpoints, out[:, _THRUST], out[:, _EULER0:_EULER0 + 3],
                                        active, thrust_max)
        if bad >= 0:
            loop[L_STATUS] = BAD_SETPOINT
            loop[L_DETAIL] = bad
            return ran
        c2 = _read_cycles()
        # -- logging
        if record:
            wind_eval(w_kind, w_par, w_table, t, w6)
            fill_internals(plant_out, torque_src, states[:, 12:16], surface_src, w6[0:3],
                           w6[3:6])
            _spray(t, phase, plan_t, gated, rows, out, nominal, ring_xy, ring_start,
                   offsets_xy, min_speed2, detour2, gate_out, path, spray)
            r0 = log_row[0]
            blk = log_buf[r0:r0 + n]
            for i in range(n):
                blk[i, t_col] = t
            code_out = phase_codes[3] if loop[L_N_DISARMED] == n else phase_codes[phase]
            _record_kernel(blk, code_out, spray, rows[:, 0:9], rec_state_cols, out, row_src,
                           row_dst, form_src, form_dst, leader, thrust_full, obs, plant_out,
                           plant_cols, True, no_lag)
            log_row[0] = r0 + n
        c3 = _read_cycles()
        fleet_step(px4, args_px4, args_paper, est, k_fleet[0], fleet_dt, n_sub, z[ran])
        k_fleet[0] += n_sub
        c4 = _read_cycles()
        cycles[CYC_CONTROL] += float(c1) - float(c0)
        cycles[CYC_PHYSICS] += (float(c2) - float(c1)) + (float(c4) - float(c3))
        cycles[CYC_LOGGING] += float(c3) - float(c2)
        cycles[CYC_TOTAL] += float(c4) - float(c0)
        loop[L_K] = k + 1
        ran += 1
    return ran


@kernel
def fill_internals(out, torque, motors, surface, force, moment):
    """Copy the plant internals the log keeps into ``out`` (N, 16).

    Torque demand, motor thrusts, attitude surfaces, wind force and torque.
    """
    for i in range(out.shape[0]):
        for k in range(3):
            out[i, k] = torque[i, k]
            out[i, 7 + k] = surface[i, k]
        for k in range(4):
            out[i, 3 + k] = motors[i, k]
        for k in range(3):
            out[i, 10 + k] = force[k]
            out[i, 13 + k] = moment[k]


@kernel
def _delay_push(out, active, buf, head, length, thr, eul):
    """Queue every active vehicle's setpoint; ``thr``, ``eul`` get the one ``L - 1`` ticks older.

    ``buf`` (N, L, 4) is a ring per vehicle; before it fills, its first setpoint is held
    (`companion.sim.setpoint_paths.SetpointDelay`).
    """
    cap = buf.shape[1]
    for i in range(out.shape[0]):
        if not active[i]:
            continue
        if length[i] < cap:
            slot = (head[i] + length[i]) % cap
            length[i] += 1
        else:
            slot = head[i]
            head[i] = (head[i] + 1) % cap
        buf[i, slot, 0] = out[i, _THRUST]
        for c in range(3):
            buf[i, slot, 1 + c] = out[i, _EULER0 + c]
        h = head[i]
        thr[i] = buf[i, h, 0]
        for c in range(3):
            eul[i, c] = buf[i, h, 1 + c]


@kernel
def _spray(t, phase, plan_t, gated, rows, out, nominal, ring_xy, ring_start, offsets_xy,
           min_speed2, detour2, gate_out, path, spray):
    """`companion.spray.SprayGate.decide` into ``spray`` (1.0 on)."""
    n = spray.shape[0]
    if not gated:
        on = plan_t[3] <= t < plan_t[1]
        for i in range(n):
            spray[i] = 1.0 if on else 0.0
        return
    t0, seg, ends, lane = path
    if not path_on_lane(t, t0, seg, ends, lane):
        for i in range(n):
            spray[i] = 0.0
        return
    _gate_kernel(rows[:, 0:2], rows[:, 3:5], out[:, _REF_X:_REF_X + 2], nominal[0], nominal[1],
                 offsets_xy, ring_xy, ring_start, min_speed2, detour2, gate_out)
    for i in range(n):
        spray[i] = 1.0 if gate_out[i] else 0.0

