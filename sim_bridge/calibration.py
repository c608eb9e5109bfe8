"""Calibration of the ``px4`` inner loop against PX4 SIH recordings.

    python -m sim_bridge.calibration [--inner-loop px4] [--param MC_ROLL_P=8] [--markdown]

replays every recorded segment's setpoint sequence (``tests/fixtures/px4_sih``, extracted by
``tests/fixtures/px4_sih/extract.py`` from PX4 SIH recordings that are not in the repository)
through
the ``Fleet`` plant + inner loop configured as the same SIH airframe, computes the same shape
metrics from PX4's ATTITUDE / truth traces and from the emulation, and prints the comparison
with the tolerances of ``TOLERANCES`` (used by ``tests/sim_bridge/test_px4_calibration.py``).

Metric definitions follow the recording's ``analyze.py`` (re-implemented here): time origin =
PX4 receive time of the first changed setpoint; rise 10-90 %; overshoot over the hold;
settling = last exit from the band within the hold; sinusoid gain/phase from a least-squares
sine fit over periods 2-4; thrust-to-acceleration gain K from a fit of
``a_up = K (lag(u)(t - d) - u_h) - (KDV/m) v_up``; tilt-direction (azimuth) error of the
thrust axis during segment k.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

import numpy as np

from flightcore import frames

FIXTURE_DIR = Path(__file__).resolve().parent.parent / "tests" / "fixtures" / "px4_sih"
AIRFRAMES = ("f450", "default_airframe")
G_SIH = 9.80665
R2D = 180.0 / math.pi


def sih_airframe(sih: dict):
    """``QuadrotorParams`` of a PX4 SIH quadrotor X from its SIH_* parameters."""
    from flightcore.vehicle import QuadrotorParams

    t_max = float(sih["SIH_T_MAX"])
    return QuadrotorParams(
        mass_kg=float(sih["SIH_MASS"]),
        inertia_kg_m2=(float(sih["SIH_IXX"]), float(sih["SIH_IYY"]), float(sih["SIH_IZZ"])),
        arm_length_m=float(sih["SIH_L_ROLL"]), gravity_m_s2=G_SIH,
        drag_trans_n_s_m=(float(sih["SIH_KDV"]),) * 3, drag_rot_n_m_s2=(0.0, 0.0, 0.0),
        drag_rot_lin_n_m_s=(float(sih["SIH_KDW"]),) * 3, rotor_inertia_kg_m2=0.0,
        yaw_moment_coeff_m=float(sih["SIH_Q_MAX"]) / t_max, max_thrust_per_motor_n=t_max,
        motor_time_constant_s=float(sih["SIH_T_TAU"]))


@dataclass
class Fixture:
    """The PX4 SIH recordings of ``tests/fixtures/px4_sih``: metadata and traces per airframe."""

    meta: dict                  # per airframe: sih, segments, figures
    arrays: dict                # per airframe: {"seg/stream": array}


def load_fixture(path: Path = FIXTURE_DIR) -> Fixture:
    """Read ``meta.json`` and each airframe's ``<airframe>.npz`` (as float arrays) from ``path``."""
    meta = json.loads((path / "meta.json").read_text())
    arrays = {}
    for a in AIRFRAMES:
        with np.load(path / f"{a}.npz") as z:
            arrays[a] = {k: z[k].astype(float) for k in z.files}
    return Fixture(meta, arrays)


# --- replay --------------------------------------------------------------------------------------

_T = TypeVar("_T")


def _need(value: _T | None) -> _T:
    """Return a recorded column a metric needs (the segment's recording has it)."""
    if value is None:
        raise ValueError("the recording lacks a column this metric needs")
    return value


@dataclass
class Trace:
    """A response trace on PX4's clock, in PX4's frames (NED world, FRD body).

    t [s]; euler (N, 3) NED/FRD [rad]; rates (N, 3) body FRD [rad/s]; q (N, 4) FRD->NED;
    v_ned (N, 3) [m/s] (None where not recorded).
    """

    t: np.ndarray
    euler: np.ndarray
    rates: np.ndarray | None = None
    q: np.ndarray | None = None
    v_ned: np.ndarray | None = None


def _q_ned_from_euler(e: np.ndarray) -> np.ndarray:
    r, p, y = e[:, 0] / 2, e[:, 1] / 2, e[:, 2] / 2
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.stack([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy], 1)


def replay(seg: dict, arr: dict, params, inner_loop: str = "px4",
           px4_params: dict | None = None) -> Trace:
    """Fly the recorded setpoint sequence ``arr['sp']`` through the plant; 1 kHz trace."""
    from sim_bridge.autopilot.inner_loop import InnerLoopConfig
    from sim_bridge.autopilot.params import ParamStore
    from sim_bridge.dynamics.quadrotor import ATTITUDE, RATES, Fleet
    from sim_bridge.dynamics.state import VehicleState

    sp = arr["sp"]
    att = arr["att"]
    t0 = float(att[0, 0])
    e_enu = frames.euler_ned_to_enu(*att[0, 1:4])
    ss = seg["start_state"]
    v_enu = frames.ned_to_enu(np.array([ss["vx"], ss["vy"], ss["vz"]]))
    fleet = Fleet(params, None, np.array([[0.0, 0.0, 5.0]]), np.array([e_enu[2]]),
                  InnerLoopConfig(kind=inner_loop))
    store = ParamStore(px4_params or {})
    fleet.set_px4_params(0, store.f)
    fleet.set_state(0, VehicleState(0.0, np.array([0.0, 0.0, 5.0]), v_enu, np.array(e_enu),
                                    np.zeros(3), np.full(4, params.hover_thrust_per_motor_n)))
    t_full = 4.0 * params.max_thrust_per_motor_n
    dt = fleet.dt_s
    t_end = float(att[-1, 0])
    n = int(round((t_end - t0) / dt))
    k_sp = 0
    # the setpoint in force at t0
    while k_sp + 1 < len(sp) and sp[k_sp + 1, 0] <= t0:
        k_sp += 1
    out_t = np.empty(n)
    out_e = np.empty((n, 3))
    out_w = np.empty((n, 3))
    out_v = np.empty((n, 3))
    applied = -1
    for k in range(n):
        t = t0 + k * dt
        while k_sp + 1 < len(sp) and sp[k_sp + 1, 0] <= t + 1e-9:
            k_sp += 1
        if k_sp != applied:
            row = sp[k_sp]
            mask = int(row[1])
            thrust = float(row[8]) * t_full
            if mask & 0x80:
                fleet.set_setpoint(0, thrust, frames.frd_to_flu(row[5:8]), RATES)
            else:
                fleet.set_setpoint(0, thrust, np.array(frames.euler_ned_to_enu(*row[2:5])),
                                   ATTITUDE)
            applied = k_sp
        fleet.step(1)
        x = fleet.states[0]
        out_t[k] = t + dt
        out_e[k] = frames.euler_enu_to_ned(*x[6:9])
        out_w[k] = frames.flu_to_frd(frames.euler_rates_to_body_rates(x[6:9], x[9:12]))
        out_v[k] = frames.enu_to_ned(x[3:6])
    return Trace(out_t, out_e, out_w, _q_ned_from_euler(out_e), out_v)


def recorded(arr: dict, truth: bool = False) -> Trace:
    """Return PX4's recorded response: ATTITUDE (EKF) or, with ``truth``, the SIH truth.

    ATTITUDE is the estimate PX4 controls on; the truth is the attitude from SIH's quaternion
    and its NED velocity.
    """
    if truth:
        g = arr["gt"]
        q = g[:, 1:5] * np.sign(g[:, 1:2] + 1e-12)
        w, x, y, z = q.T
        e = np.stack([np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)),
                      np.arcsin(np.clip(2 * (w * y - z * x), -1, 1)),
                      np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))], 1)
        return Trace(g[:, 0], e, None, q, g[:, 5:8])
    a = arr["att"]
    q = arr["aq"][:, 1:5] if "aq" in arr else None
    tq = arr["aq"][:, 0] if "aq" in arr else None
    tr = Trace(a[:, 0], a[:, 1:4], a[:, 4:7])
    if q is not None and tq is not None:
        tr.q = np.stack([np.interp(tr.t, tq, q[:, i]) for i in range(4)], 1)
    return tr


# --- metrics (definitions of the recording's analyze.py) -----------------------------------------

def step_metrics(t, y, t_edge, amp, t_end, band_abs=0.5, pre=0.3, ss_win=0.5) -> dict:
    """Step response of ``y`` [deg] to a setpoint change ``amp`` [deg] at ``t_edge``."""
    base = float(y[(t >= t_edge - pre) & (t < t_edge)].mean())
    m = (t >= t_edge) & (t <= t_end)
    tt, yy = t[m] - t_edge, (y[m] - base) / amp

    def cross(level):
        k = np.nonzero(yy >= level)[0]
        if len(k) == 0:
            return None
        k = k[0]
        if k == 0:
            return float(tt[0])
        return float(tt[k - 1] + (level - yy[k - 1]) * (tt[k] - tt[k - 1]) / (yy[k] - yy[k - 1]))
    t10, t90 = cross(0.1), cross(0.9)
    out = {"t10_s": t10, "t90_s": t90,
           "rise_s": (t90 - t10) if (t10 is not None and t90 is not None) else None,
           "overshoot_pct": float(max(0.0, (yy.max() - 1.0) * 100)),
           "t_peak_s": float(tt[np.argmax(yy)])}
    err = np.abs(yy - 1.0) * abs(amp)
    for lab, band in (("settle_band_s", band_abs), ("settle_2pct_s", 0.02 * abs(amp))):
        bad = np.nonzero(err > band)[0]
        out[lab] = 0.0 if len(bad) == 0 else (None if bad[-1] == len(err) - 1
                                              else float(tt[bad[-1] + 1]))
    ss = tt >= tt[-1] - ss_win
    out["ss_error_deg"] = float(amp - yy[ss].mean() * amp)
    return out


def fit_sine(t, y, f):
    """Least-squares fit of a sine of frequency ``f`` [Hz] to ``y(t)``: (amplitude, phase [rad]).

    An offset and a linear drift are fitted alongside and dropped.
    """
    X = np.stack([np.sin(2 * np.pi * f * t), np.cos(2 * np.pi * f * t), np.ones_like(t),
                  t - t.mean()], 1)
    c, *_ = np.linalg.lstsq(X, y, rcond=None)
    return math.hypot(c[0], c[1]), math.atan2(c[1], c[0])


def _deriv(t, v, half):
    i0 = np.searchsorted(t, t - half)
    i1 = np.searchsorted(t, t + half, side="right") - 1
    ok = (i1 > i0) & (t[np.maximum(i1, 0)] - t[i0] > half)
    a = np.full(len(t), np.nan)
    a[ok] = (v[i1[ok]] - v[i0[ok]]) / (t[i1[ok]] - t[i0[ok]])
    return a


def _events(seg: dict) -> dict:
    return {e["phase"]: e["px4_s"] for e in seg["events"]}


def _thrust_dir_az(q: np.ndarray) -> np.ndarray:
    """Azimuth [deg] of the thrust axis (-body z) in NED for q FRD->NED (N, 4)."""
    w, x, y, z = q.T
    bz0, bz1 = 2 * (x * z + w * y), 2 * (y * z - w * x)
    return np.degrees(np.arctan2(-bz1, -bz0))


def _tilt_deg(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q.T
    return np.degrees(np.arccos(np.clip(1 - 2 * (x * x + y * y), -1, 1)))


def segment_metrics(name: str, seg: dict, sp: np.ndarray, tr: Trace, sih: dict,
                    truth: Trace | None = None) -> dict:
    """Shape metrics of one segment from a response trace (recorded or emulated)."""
    ev = _events(seg)
    t_end = seg["px4_s_end"]
    if name.startswith(("roll_step", "pitch_step")):
        axis = 0 if name.startswith("roll") else 1
        amp = seg["roll_deg"] if axis == 0 else seg["pitch_deg"]
        te, tr_ = ev["step"], ev["release"]
        m = step_metrics(tr.t, tr.euler[:, axis] * R2D, te, amp, tr_,
                         ss_win=min(0.5, (tr_ - te) / 3))
        return {k: m[k] for k in ("rise_s", "t10_s", "overshoot_pct", "settle_band_s",
                                  "settle_2pct_s", "ss_error_deg")}
    if name.startswith("yaw_step"):
        te = ev["yaw_step"]
        y = np.unwrap(tr.euler[:, 2]) * R2D
        m = step_metrics(tr.t, y, te, seg["dyaw_deg"], t_end, band_abs=5.0)
        w = (tr.t >= te) & (tr.t <= t_end)
        return {"rise_s": m["rise_s"], "t90_s": m["t90_s"], "overshoot_pct": m["overshoot_pct"],
                "t_peak_s": m["t_peak_s"], "settle_5deg_s": m["settle_band_s"],
                "peak_yaw_rate_deg_s": float(np.max(np.abs(_need(tr.rates)[w, 2])) * R2D)}
    if name.startswith("roll_sine"):
        t0, t1 = ev["sine"], ev["level"]
        f = seg["freq_hz"]
        mc = (sp[:, 0] >= t0) & (sp[:, 0] <= t1)
        fs = np.linspace(0.97 * f, 1.03 * f, 121)
        fb = fs[np.argmax([fit_sine(sp[mc, 0], sp[mc, 2], ff)[0] for ff in fs])]
        a = t0 + 1.0 / fb
        mc = (sp[:, 0] >= a) & (sp[:, 0] <= t1)
        mr = (tr.t >= a) & (tr.t <= t1)
        au, pu = fit_sine(sp[mc, 0], sp[mc, 2], fb)
        ay, py = fit_sine(tr.t[mr], tr.euler[mr, 0], fb)
        return {"gain_db": 20 * math.log10(ay / au),
                "phase_lag_deg": float(((pu - py) * R2D + 180) % 360 - 180)}
    if name == "thrust_steps":
        src = truth if truth is not None else tr
        tup, tb2 = ev["up"], ev["base2"]
        c = float(sih["SIH_KDV"]) / float(sih["SIH_MASS"])
        vz = -_need(src.v_ned)[:, 2]
        a = _deriv(src.t, vz, 0.03)
        w = (src.t >= tup - 0.3) & (src.t <= tb2 + 0.5) & np.isfinite(a)
        tg = np.arange(tup - 1.0, tb2 + 0.6, 0.001)
        ug = sp[np.clip(np.searchsorted(sp[:, 0], tg, side="right") - 1, 0, len(sp) - 1), 8]
        best: tuple[float, float, float, np.ndarray] | None = None
        for tau in np.arange(0.0, 0.1001, 0.01):
            uf = ug.copy()
            if tau > 0:
                al = 0.001 / tau
                for i in range(1, len(uf)):
                    uf[i] = uf[i - 1] + al * (ug[i] - uf[i - 1])
            for dly in np.arange(0.0, 0.1201, 0.004):
                X = np.stack([np.interp(src.t[w] - dly, tg, uf), np.ones(w.sum())], 1)
                y = a[w] + c * vz[w]
                coef, *_ = np.linalg.lstsq(X, y, rcond=None)
                e = float(np.sqrt(np.mean((y - X @ coef) ** 2)))
                if best is None or e < best[0]:
                    best = (e, dly, tau, coef)
        _, dly, tau, coef = _need(best)
        return {"K_per_0.1_m_s2": float(coef[0] * 0.1), "u_hover": float(-coef[1] / coef[0]),
                "lag_tau_s": float(tau)}
    if name.startswith("rate_roll"):
        tp, tm = ev["plus"], ev["minus"]
        rate = seg["rate_rad_s"] * R2D
        m = step_metrics(tr.t, _need(tr.rates)[:, 0] * R2D, tp, rate, tm, band_abs=0.1 * rate,
                         pre=0.08, ss_win=0.1)
        return {"rise_s": m["rise_s"], "t90_s": m["t90_s"], "overshoot_pct": m["overshoot_pct"]}
    if name.startswith("tilt_yaw"):
        te, tl = ev["tilt_yaw"], ev["level"]
        k = np.searchsorted(sp[:, 0], te)
        az_cmd = float(_thrust_dir_az(_q_ned_from_euler(sp[k:k + 1, 2:5]))[0])
        az = (_thrust_dir_az(_need(tr.q)) - az_cmd + 180) % 360 - 180
        tilt = _tilt_deg(_need(tr.q))
        yaw = np.unwrap(tr.euler[:, 2]) * R2D
        out = {}
        for dt in (0.2, 0.5, 0.75, 1.0):
            i = min(np.searchsorted(tr.t, te + dt), len(tr.t) - 1)
            out[f"yaw_{dt:g}s_deg"] = float(((yaw[i] - seg["yaw0_deg"]) + 180) % 360 - 180)
            out[f"az_err_{dt:g}s_deg"] = float(az[i])
        m = (tr.t >= te + 0.15) & (tr.t <= tl) & (tilt > 4.0)
        out["az_err_rms_deg"] = float(np.sqrt(np.mean(az[m] ** 2)))
        return out
    raise KeyError(name)


# --- tolerances ---------------------------------------------------------------------------------
# (absolute tolerance, or None = reported only).  Chosen from the spread of PX4's own repeats
# (e.g. f450 roll rise 0.38-0.43 s over four steps, yaw overshoot 21.0-21.5 %) and its EKF
# error (1-1.6 deg rms roll in hover), so that they test the shape and not the noise.
TOLERANCES: dict[str, dict[str, float | None]] = {
    "att_step": {"rise_s": 0.08, "t10_s": 0.04, "overshoot_pct": 4.0, "settle_band_s": 0.35,
                 "settle_2pct_s": None, "ss_error_deg": 0.5},
    "yaw_step": {"rise_s": 0.10, "t90_s": 0.12, "overshoot_pct": 6.0, "t_peak_s": 0.25,
                 "settle_5deg_s": 0.6, "peak_yaw_rate_deg_s": 20.0},
    "sine": {"gain_db": 1.0, "phase_lag_deg": 12.0},
    "thrust": {"K_per_0.1_m_s2": 0.15, "u_hover": 0.01, "lag_tau_s": None},
    "rate": {"rise_s": 0.04, "t90_s": 0.05, "overshoot_pct": 12.0},
    "tilt": {"yaw_0.2s_deg": 6.0, "yaw_0.5s_deg": 8.0, "yaw_0.75s_deg": 10.0,
             "yaw_1s_deg": 10.0, "az_err_0.2s_deg": 8.0, "az_err_0.5s_deg": 6.0,
             "az_err_0.75s_deg": 5.0, "az_err_1s_deg": 5.0, "az_err_rms_deg": 4.0},
}


def _group(name: str) -> str:
    if name.startswith(("roll_step", "pitch_step")):
        return "att_step"
    for p, g in (("yaw_step", "yaw_step"), ("roll_sine", "sine"), ("thrust", "thrust"),
                 ("rate_roll", "rate"), ("tilt_yaw", "tilt")):
        if name.startswith(p):
            return g
    raise KeyError(name)


@dataclass
class Row:
    """One metric of one recorded segment: PX4's value, the emulation's and the tolerance."""

    airframe: str
    segment: str
    metric: str
    px4: float | None
    emu: float | None
    tol: float | None

    @property
    def ok(self) -> bool | None:
        """Whether the emulation is within tolerance; None for a report-only metric."""
        if self.tol is None:
            return None
        if self.px4 is None or self.emu is None:
            return self.px4 is None and self.emu is None
        return abs(self.emu - self.px4) <= self.tol


def compare(fix: Fixture | None = None, inner_loop: str = "px4",
            px4_params: dict | None = None, airframes=AIRFRAMES,
            segments: tuple[str, ...] | None = None) -> list[Row]:
    """Replay every segment and compare emulated with PX4 metrics."""
    fix = fix or load_fixture()
    rows = []
    for af in airframes:
        meta = fix.meta[af]
        params = sih_airframe(meta["sih"])
        for name, seg in meta["segments"].items():
            if segments is not None and name not in segments:
                continue
            arr = {k.split("/", 1)[1]: v for k, v in fix.arrays[af].items()
                   if k.split("/", 1)[0] == name}
            sp = arr["sp"]
            truth = recorded(arr, truth=True) if "gt" in arr else None
            m_px4 = segment_metrics(name, seg, sp, recorded(arr), meta["sih"], truth)
            emu = replay(seg, arr, params, inner_loop, px4_params)
            m_emu = segment_metrics(name, seg, sp, emu, meta["sih"], emu)
            tol = TOLERANCES[_group(name)]
            for k, v in m_px4.items():
                rows.append(Row(af, name, k, v, m_emu[k], tol.get(k)))
    return rows


def _f(x, n=2):
    return "–" if x is None else f"{x:.{n}f}"


def table(rows: list[Row]) -> str:
    """Format the comparison rows as a Markdown table."""
    out = ["| airframe | segment | metric | PX4 SIH | sim_bridge | tolerance | ok |",
           "|---|---|---|---|---|---|---|"]
    for r in rows:
        ok = "" if r.ok is None else ("yes" if r.ok else "**NO**")
        out.append(f"| {r.airframe} | {r.segment} | {r.metric} | {_f(r.px4)} | {_f(r.emu)} | "
                   f"{'(report)' if r.tol is None else '±' + _f(r.tol)} | {ok} |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    """Run ``python -m sim_bridge.calibration``; exit 1 if a metric is out of tolerance."""
    ap = argparse.ArgumentParser(prog="python -m sim_bridge.calibration", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--inner-loop", default="px4", choices=("px4", "aiftsmc", "px4_pid"))
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--airframe", choices=AIRFRAMES, action="append")
    args = ap.parse_args(argv)
    params = {}
    for p in args.param:
        k, v = p.split("=", 1)
        params[k] = float(v)
    rows = compare(inner_loop=args.inner_loop, px4_params=params,
                   airframes=tuple(args.airframe or AIRFRAMES))
    print(table(rows))
    checked = [r for r in rows if r.ok is not None]
    bad = [r for r in checked if not r.ok]
    print(f"\n{len(checked) - len(bad)} / {len(checked)} metrics within tolerance")
    return 0 if not bad else 1


if __name__ == "__main__":
    raise SystemExit(main())
