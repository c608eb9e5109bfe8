"""Inner (attitude) loop of the simulated autopilot, run inside the 1 kHz plant kernel.

Pipeline per physics step and vehicle::

    held setpoint --(2nd-order command filter)--> (eta_d, eta_d', eta_d'')
        --(attitude AIFTSMC eqs. 24-31 | PX4-style attitude P + rate PID)--> torques
        --(inverse of eq. 2 + PX4-like desaturation)--> motor thrust commands [0, T_max]

Setpoint modes: ``MODE_ATTITUDE`` (collective thrust + Euler angles, as SET_ATTITUDE_TARGET),
``MODE_RATES`` (collective thrust + Euler-rate setpoint; rate PID only, for both kinds) and
``MODE_DISARMED`` (motors commanded to 0, controller memory reset).

All kernel functions are pure numba functions of (setpoint, plant row, packed vehicle
parameters, packed config, explicit memory row); memory layout is given by the ``M_*``
indices.  The plant model is the paper's: Euler rates are treated as the body rates, so the
rate loop and the AIFTSMC both act on ``euler_rate_rad_s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from flightcore.jit import kernel
from flightcore.sliding import adapt_gain, sig_smooth
from flightcore.vehicle import (
    P_ARM,
    P_JR,
    P_JX,
    P_JY,
    P_JZ,
    P_KAPPA,
    P_KF,
    P_KPHI,
    P_KPSI,
    P_KTHETA,
    P_TMAX,
    QuadrotorParams,
)

# LLVM fast-math subset without nnan/ninf (the paper variant uses k_max = inf).
_FASTMATH = {"contract", "nsz", "arcp", "reassoc", "afn"}

MODE_DISARMED = 0
MODE_ATTITUDE = 1
MODE_RATES = 2

KIND_AIFTSMC = 0
KIND_PX4_PID = 1
KIND_PX4 = 2       # PX4-faithful loop: sim_bridge.autopilot.px4_control (own kernel)
_KINDS = {"aiftsmc": KIND_AIFTSMC, "px4_pid": KIND_PX4_PID, "px4": KIND_PX4}

# --- packed config indices (InnerLoopConfig.to_array) -----------------------------------------
C_KIND = 0
C_C1, C_C2, C_C3, C_ALPHA, C_LAM = 1, 4, 7, 10, 13
C_RHO1, C_RHO2, C_K1I, C_K2I = 16, 19, 22, 25
C_EPS_E, C_EPS_S, C_LEAK, C_K1MAX, C_K2MAX, C_WF = 28, 29, 30, 31, 32, 33
C_ATTP, C_RP, C_RI, C_RD, C_RIL, C_RMAX, C_TSC = 34, 37, 40, 43, 46, 49, 52
N_CFG = 55

# --- memory row indices ------------------------------------------------------------------------
M_FILT = 0        # (3) filtered desired angles eta_d [rad]
M_FILTD = 3       # (3) eta_d' [rad/s]
M_INTE = 6        # (3) integral of sig(e, alpha) (eq. 25)
M_K1 = 9          # (3) adaptive k1_hat (eq. 29)
M_K2 = 12         # (3) adaptive k2_hat
M_PIDI = 15       # (3) rate-PID integrators (normalised units)
M_PREV = 18       # (3) previous rates for the D term [rad/s]
M_S = 21          # (3) last sliding surface s (diagnostic)
M_TAU = 24        # (3) last torque demand before allocation [N m] (diagnostic)
M_MODE = 27       # mode of the previous step (-1: fresh)
MEM_WIDTH = 32

_DEG = math.pi / 180.0


def _vec3(v: Any, name: str) -> tuple[float, float, float]:
    t = tuple(float(x) for x in v)
    if len(t) != 3 or not all(math.isfinite(x) for x in t):
        raise ValueError(f"{name}: must be 3 finite numbers (got {v!r})")
    return t


@dataclass(frozen=True, slots=True)
class InnerLoopConfig:
    """Inner-loop selection and gains (per axis roll, pitch, yaw).

    ``kind="aiftsmc"`` (default): the paper's attitude law, eqs. (24)-(31), theta row of (31)
    corrected, Table I gains (c1, c2, c3, alpha, rho1, rho2).  Variants: ``lam`` (Table I says
    1.2, the text requires 0 < lambda < 1: default 0.8), ``smooth_sig`` (C1 ``sig_smooth``
    with the ``sig_eps_*`` widths, or the literal ``|x|^a sgn(x)``), ``bounded_gains``
    (leakage ``gain_leak_per_s`` toward the initial gains + clamp at ``k*_max``, or the
    paper's ever-increasing law).  The paper gives no initial gains; ``k1_init``/``k2_init``
    are ours.  ``cmd_filter_omega_rad_s`` is the bandwidth of the critically damped
    command filter that supplies eta_d' and eta_d'' to eq. (27).

    ``kind="px4_pid"``: PX4 mc_att_control P (``att_p`` = MC_ROLL_P, MC_PITCH_P, MC_YAW_P)
    with rate limits ``rate_max_rad_s`` and mc_rate_control PID (``rate_p/i/d``,
    ``rate_int_lim``) whose normalised output is turned into torque by ``torque_scale_n_m``
    (default from the vehicle, see :meth:`torque_scale_for`).  The rate PID also serves the
    RATES setpoint mode for both kinds.
    """

    kind: str = "aiftsmc"
    c1: tuple[float, float, float] = (1.5, 1.5, 1.5)
    c2: tuple[float, float, float] = (12.0, 12.0, 12.0)
    c3: tuple[float, float, float] = (0.2, 0.2, 0.2)
    alpha: tuple[float, float, float] = (0.2, 0.2, 0.2)
    lam: tuple[float, float, float] = (0.8, 0.8, 0.8)
    rho1: tuple[float, float, float] = (2.0, 2.0, 2.0)
    rho2: tuple[float, float, float] = (4.0, 4.0, 4.0)
    k1_init: tuple[float, float, float] = (15.0, 15.0, 15.0)
    k2_init: tuple[float, float, float] = (5.0, 5.0, 5.0)
    smooth_sig: bool = True
    sig_eps_e_rad: float = 0.005
    sig_eps_s: float = 0.01
    bounded_gains: bool = True
    gain_leak_per_s: float = 0.1
    k1_max: float = 40.0
    k2_max: float = 20.0
    cmd_filter_omega_rad_s: float = 25.0
    att_p: tuple[float, float, float] = (6.5, 6.5, 2.8)
    rate_p: tuple[float, float, float] = (0.15, 0.15, 0.2)
    rate_i: tuple[float, float, float] = (0.2, 0.2, 0.1)
    rate_d: tuple[float, float, float] = (0.003, 0.003, 0.0)
    rate_int_lim: tuple[float, float, float] = (0.3, 0.3, 0.3)
    rate_max_rad_s: tuple[float, float, float] = (220.0 * _DEG, 220.0 * _DEG, 200.0 * _DEG)
    torque_scale_n_m: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        if self.kind not in _KINDS:
            raise ValueError(f"kind: must be one of {sorted(_KINDS)} (got {self.kind!r})")
        for name in ("c1", "c2", "c3", "alpha", "lam", "rho1", "rho2", "k1_init", "k2_init",
                     "att_p", "rate_p", "rate_i", "rate_d", "rate_int_lim", "rate_max_rad_s"):
            vec = _vec3(getattr(self, name), name)
            object.__setattr__(self, name, vec)
            if any(x < 0.0 for x in vec):
                raise ValueError(f"{name}: must be >= 0 (got {vec})")
        if any(x <= 0.0 for x in self.c1):
            raise ValueError(f"c1: must be > 0 (got {self.c1})")
        if any(not 0.0 < a < 1.0 for a in self.alpha):
            raise ValueError(f"alpha: the paper requires 0 < alpha < 1 (got {self.alpha})")
        if self.cmd_filter_omega_rad_s <= 0.0:
            raise ValueError("cmd_filter_omega_rad_s: must be > 0")
        if self.torque_scale_n_m is not None:
            object.__setattr__(self, "torque_scale_n_m",
                               _vec3(self.torque_scale_n_m, "torque_scale_n_m"))

    @classmethod
    def paper_literal(cls, **overrides: Any) -> InnerLoopConfig:
        """Return the paper as printed: literal sig, unbounded adaptive gains, lambda = 1.2."""
        base = cls(smooth_sig=False, bounded_gains=False, lam=(1.2, 1.2, 1.2))
        return replace(base, **overrides) if overrides else base

    @staticmethod
    def torque_scale_for(params: QuadrotorParams) -> tuple[float, float, float]:
        """Torque [N m] per unit of normalised rate-PID output: (2 l T_max, 2 l T_max, 4 k T_max).

        Roll/pitch: a unit command moves the two sides by +-T_max/2 (PX4's normalised
        allocation of a symmetric quad X); yaw: the diagonal pairs by +-T_max.  In angular
        acceleration this is (2 l T_max / J_x, 2 l T_max / J_y, 4 k T_max / J_z) per unit.
        """
        l, k, t = params.arm_length_m, params.yaw_moment_coeff_m, params.max_thrust_per_motor_n
        return (2.0 * l * t, 2.0 * l * t, 4.0 * k * t)

    def to_array(self, params: QuadrotorParams) -> np.ndarray:
        """Pack into a float64 vector indexed by the ``C_*`` constants."""
        a = np.zeros(N_CFG)
        a[C_KIND] = _KINDS[self.kind]
        for idx, name in ((C_C1, "c1"), (C_C2, "c2"), (C_C3, "c3"), (C_ALPHA, "alpha"),
                          (C_LAM, "lam"), (C_RHO1, "rho1"), (C_RHO2, "rho2"),
                          (C_K1I, "k1_init"), (C_K2I, "k2_init"), (C_ATTP, "att_p"),
                          (C_RP, "rate_p"), (C_RI, "rate_i"), (C_RD, "rate_d"),
                          (C_RIL, "rate_int_lim"), (C_RMAX, "rate_max_rad_s")):
            a[idx:idx + 3] = getattr(self, name)
        a[C_EPS_E] = self.sig_eps_e_rad if self.smooth_sig else 0.0
        a[C_EPS_S] = self.sig_eps_s if self.smooth_sig else 0.0
        a[C_LEAK] = self.gain_leak_per_s if self.bounded_gains else 0.0
        a[C_K1MAX] = self.k1_max if self.bounded_gains else np.inf
        a[C_K2MAX] = self.k2_max if self.bounded_gains else np.inf
        a[C_WF] = self.cmd_filter_omega_rad_s
        tsc = self.torque_scale_n_m or self.torque_scale_for(params)
        a[C_TSC:C_TSC + 3] = tsc
        return a


# --- kernel functions ------------------------------------------------------------------------

@kernel(fastmath=_FASTMATH)
def wrap_pi(a: float) -> float:
    """Wrap to [-pi, pi) (fast path for angles already inside)."""
    if -math.pi <= a < math.pi:
        return a
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@kernel(fastmath=_FASTMATH)
def reset_memory(mem: np.ndarray, x: np.ndarray, cfg: np.ndarray) -> None:
    """Reset the controller memory to a vehicle at rest in plant state ``x``."""
    for k in range(3):
        mem[M_FILT + k] = x[6 + k]
        mem[M_FILTD + k] = 0.0
        mem[M_INTE + k] = 0.0
        mem[M_K1 + k] = cfg[C_K1I + k]
        mem[M_K2 + k] = cfg[C_K2I + k]
        mem[M_PIDI + k] = 0.0
        mem[M_PREV + k] = x[9 + k]
        mem[M_S + k] = 0.0
        mem[M_TAU + k] = 0.0
    mem[M_MODE] = MODE_DISARMED


@kernel(fastmath=_FASTMATH)
def command_filter_step(mem: np.ndarray, ref: np.ndarray, omega: float, dt: float,
                        dd_out: np.ndarray) -> None:
    """Critically damped 2nd-order filter ``f'' = w^2 (r - f) - 2 w f'`` (semi-implicit Euler).

    Updates eta_d (``M_FILT``) and eta_d' (``M_FILTD``) and writes eta_d'' to ``dd_out``.
    The yaw channel filters the wrapped error, so a setpoint across +-pi turns the short way.
    """
    w2 = omega * omega
    for k in range(3):
        e = ref[k] - mem[M_FILT + k]
        if k == 2:
            e = wrap_pi(e)
        dd = w2 * e - 2.0 * omega * mem[M_FILTD + k]
        mem[M_FILTD + k] += dd * dt
        f = mem[M_FILT + k] + mem[M_FILTD + k] * dt
        mem[M_FILT + k] = wrap_pi(f) if k == 2 else f
        e = ref[k] - mem[M_FILT + k]
        if k == 2:
            e = wrap_pi(e)
        dd_out[k] = w2 * e - 2.0 * omega * mem[M_FILTD + k]


@kernel(fastmath=_FASTMATH)
def rotor_omega_bar(x: np.ndarray, par: np.ndarray) -> float:
    """Omega_bar = Omega1 + Omega2 - Omega3 - Omega4 from the rotor thrusts in row ``x``."""
    kf = par[P_KF]
    w = 0.0
    for i in range(4):
        t = x[12 + i]
        om = math.sqrt(t / kf) if t > 0.0 else 0.0
        w += om if i < 2 else -om
    return w


@kernel(fastmath=_FASTMATH)
def aiftsmc_torque(x: np.ndarray, eta_d: np.ndarray, deta_d: np.ndarray, ddeta_d: np.ndarray,
                   par: np.ndarray, cfg: np.ndarray, mem: np.ndarray, dt: float, adapt: bool,
                   tau_out: np.ndarray) -> None:
    """Attitude AIFTSMC, eqs. (24)-(31), with the theta row of (31) corrected.

    ``u_k = J_k/c1 (-c1 N_k - c2 e' - c3 sig(e, alpha) + c1 eta_d'' - k1 s - k2 sig(s, lam))``
    with the model terms N (eq. 1 without inputs and disturbances)::

        N_phi   = [(J_y - J_z) q r - J_r q Omega_bar - k_phi   p|p|] / J_x
        N_theta = [(J_z - J_x) p r + J_r p Omega_bar - k_theta q|q|] / J_y   (corrected row)
        N_psi   = [(J_x - J_y) p q                   - k_psi   r|r|] / J_z

    so that ``s' = -k1 s - k2 sig(s, lam) + c1 d/J``.  After computing the torque, the
    integral of sig(e) and the adaptive gains (29) step forward by ``dt`` if ``adapt``.
    """
    jx, jy, jz = par[P_JX], par[P_JY], par[P_JZ]
    p, q, r = x[9], x[10], x[11]
    wb = rotor_omega_bar(x, par)
    jr = par[P_JR]
    n0 = ((jy - jz) * q * r - jr * q * wb - par[P_KPHI] * p * abs(p)) / jx
    n1 = ((jz - jx) * p * r + jr * p * wb - par[P_KTHETA] * q * abs(q)) / jy
    n2 = ((jx - jy) * p * q - par[P_KPSI] * r * abs(r)) / jz
    eps_e = cfg[C_EPS_E]
    eps_s = cfg[C_EPS_S]
    leak = cfg[C_LEAK]
    for k in range(3):
        if k == 0:
            jk, nk = jx, n0
        elif k == 1:
            jk, nk = jy, n1
        else:
            jk, nk = jz, n2
        c1 = cfg[C_C1 + k]
        c2 = cfg[C_C2 + k]
        c3 = cfg[C_C3 + k]
        lam = cfg[C_LAM + k]
        e = x[6 + k] - eta_d[k]
        if k == 2:
            e = wrap_pi(e)
        de = x[9 + k] - deta_d[k]
        sig_e = sig_smooth(e, cfg[C_ALPHA + k], eps_e)
        s = c1 * de + c2 * e + c3 * mem[M_INTE + k]
        k1 = mem[M_K1 + k]
        k2 = mem[M_K2 + k]
        sig_s = sig_smooth(s, lam, eps_s)
        tau_out[k] = jk / c1 * (-c1 * nk - c2 * de - c3 * sig_e + c1 * ddeta_d[k]
                                - k1 * s - k2 * sig_s)
        mem[M_S + k] = s
        if adapt:
            mem[M_INTE + k] += sig_e * dt
            # |s|^(lam+1) = s * sig(s, lam) exactly for the literal sig (and its C1 version
            # for the smooth variant); saves a pow() per axis.
            mem[M_K1 + k] = adapt_gain(k1, s * s, cfg[C_RHO1 + k], dt, leak,
                                       cfg[C_K1I + k], 0.0, cfg[C_K1MAX])
            mem[M_K2 + k] = adapt_gain(k2, s * sig_s, cfg[C_RHO2 + k], dt, leak,
                                       cfg[C_K2I + k], 0.0, cfg[C_K2MAX])


@kernel(fastmath=_FASTMATH)
def rate_pid_torque(x: np.ndarray, rate_sp: np.ndarray, cfg: np.ndarray, mem: np.ndarray,
                    dt: float, integrate: bool, tau_out: np.ndarray) -> None:
    """Run a PX4 mc_rate_control-style PID on the rates: D on the measurement, integrator clamped.

    The normalised output times ``torque_scale_n_m`` is the torque.
    """
    for k in range(3):
        rate = x[9 + k]
        err = rate_sp[k] - rate
        d = (rate - mem[M_PREV + k]) / dt
        u = cfg[C_RP + k] * err + mem[M_PIDI + k] - cfg[C_RD + k] * d
        tau_out[k] = u * cfg[C_TSC + k]
        mem[M_PREV + k] = rate
        if integrate:
            lim = cfg[C_RIL + k]
            i_new = mem[M_PIDI + k] + cfg[C_RI + k] * err * dt
            mem[M_PIDI + k] = min(max(i_new, -lim), lim)


@kernel(fastmath=_FASTMATH)
def allocate(thrust_n: float, tau: np.ndarray, par: np.ndarray, out: np.ndarray) -> None:
    """Invert eq. (2) with PX4-like (airmode-off) desaturation to per-motor [0, T_max].

    Priority: collective thrust and roll/pitch first, yaw last.  Roll/pitch are mixed around
    the collective; if a motor would go below 0 the roll/pitch part is scaled down (thrust is
    never raised); if one would exceed T_max the collective is lowered first and roll/pitch
    scaled only if their spread alone exceeds T_max.  Yaw then gets the largest fraction of
    its demand that keeps every motor inside [0, T_max].  Without saturation this is exactly
    the inverse of eq. (2).
    """
    tmax = par[P_TMAX]
    l = par[P_ARM]
    kap = par[P_KAPPA]
    c = 0.25 * thrust_n
    if c < 0.0:
        c = 0.0
    elif c > tmax:
        c = tmax
    r = 0.25 * tau[0] / l
    p = 0.25 * tau[1] / l
    y = 0.25 * tau[2] / kap
    d0 = -r + p
    d1 = r - p
    d2 = r + p
    d3 = -r - p
    dmax = max(max(d0, d1), max(d2, d3))
    dmin = min(min(d0, d1), min(d2, d3))
    s = 1.0
    if c + dmin < 0.0:
        s = c / (-dmin)
    if c + s * dmax > tmax:
        span = dmax - dmin
        if s * span > tmax:
            s = tmax / span
        c = min(c, tmax - s * dmax)
    b0 = c + s * d0
    b1 = c + s * d1
    b2 = c + s * d2
    b3 = c + s * d3
    sy = 1.0
    if y > 0.0:      # motors 3, 4 up by y; motors 1, 2 down by y
        sy = min(sy, (tmax - b2) / y, (tmax - b3) / y, b0 / y, b1 / y)
    elif y < 0.0:
        sy = min(sy, b2 / -y, b3 / -y, (tmax - b0) / -y, (tmax - b1) / -y)
    if sy < 0.0:
        sy = 0.0
    out[0] = min(max(b0 - sy * y, 0.0), tmax)
    out[1] = min(max(b1 - sy * y, 0.0), tmax)
    out[2] = min(max(b2 + sy * y, 0.0), tmax)
    out[3] = min(max(b3 + sy * y, 0.0), tmax)


@kernel(fastmath=_FASTMATH)
def inner_loop_step(mode: int, setpoint: np.ndarray, x: np.ndarray, landed: bool,
                    par: np.ndarray, cfg: np.ndarray, mem: np.ndarray, dt: float,
                    scratch: np.ndarray, motor_cmd_out: np.ndarray) -> None:
    """Run one inner-loop update: setpoint row -> motor thrust commands (4,) [N].

    The setpoint row is ``[mode, thrust_n, a0, a1, a2, ...]`` (angles in ATTITUDE mode, rates in
    RATES mode).

    ``scratch`` is a (>= 12,) work array.  Integrators and adaptive gains are frozen while
    ``landed`` (PX4 freezes its rate integrators on the ground likewise).
    """
    if mode == MODE_DISARMED:
        reset_memory(mem, x, cfg)
        for i in range(4):
            motor_cmd_out[i] = 0.0
        return
    tau = scratch[0:3]
    dd = scratch[3:6]
    ref = scratch[6:9]
    rsp = scratch[9:12]
    thrust = setpoint[1]
    adapt = not landed
    if mode == MODE_ATTITUDE:
        if mem[M_MODE] != MODE_ATTITUDE:         # bumpless entry: filter starts at the state
            for k in range(3):
                mem[M_FILT + k] = x[6 + k]
                mem[M_FILTD + k] = x[9 + k]
                mem[M_INTE + k] = 0.0
        for k in range(3):
            ref[k] = setpoint[2 + k]
        command_filter_step(mem, ref, cfg[C_WF], dt, dd)
        if cfg[C_KIND] == KIND_AIFTSMC:
            aiftsmc_torque(x, mem[M_FILT:M_FILT + 3], mem[M_FILTD:M_FILTD + 3], dd, par, cfg,
                           mem, dt, adapt, tau)
            for k in range(3):                   # keep the D-term memory current
                mem[M_PREV + k] = x[9 + k]
        else:
            for k in range(3):                   # PX4 acts on the raw setpoint
                e = ref[k] - x[6 + k]
                if k == 2:
                    e = wrap_pi(e)
                v = cfg[C_ATTP + k] * e
                lim = cfg[C_RMAX + k]
                rsp[k] = min(max(v, -lim), lim)
            rate_pid_torque(x, rsp, cfg, mem, dt, adapt, tau)
    else:  # MODE_RATES
        for k in range(3):
            rsp[k] = setpoint[2 + k]
            mem[M_FILT + k] = x[6 + k]
            mem[M_FILTD + k] = x[9 + k]
        rate_pid_torque(x, rsp, cfg, mem, dt, adapt, tau)
    mem[M_MODE] = mode
    for k in range(3):
        mem[M_TAU + k] = tau[k]
    allocate(thrust, tau, par, motor_cmd_out)
