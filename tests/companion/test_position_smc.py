"""Position AIFTSMC (eqs. 11-19), eq. (4) and the saturation: unit and closed-loop tests.

The closed-loop tests use a pure-Python point-mass plant ``xi'' = f - (k/m) xi' + d/m``
(eq. 1 with the virtual input of eq. 3), f held over a control period (zero-order hold),
integrated with semi-implicit Euler substeps.
"""

import math
import random
from dataclasses import replace

import numpy as np
import pytest

from companion.formation.position import (
    ConsensusError,
    PositionSmcMemory,
    PositionSmcParams,
    accel_from_thrust_attitude,
    consensus_error,
    position_control,
    saturate_accel,
    thrust_attitude_from_accel,
)
from companion.frames import euler_zyx_to_rotmat

Z3 = (0.0, 0.0, 0.0)
DRAG = (0.3, 0.3, 0.45)


def _tracking_error(pos, vel, ref=Z3, ref_vel=Z3, ref_acc=Z3):
    return consensus_error(tuple(pos), tuple(vel), Z3, Z3, Z3,
                           ((1.0, ref, ref_vel, ref_acc, Z3, Z3, Z3),))


def _fly(params, t_end_s, dt_s, pos0, disturbance_n=lambda t: Z3, substeps=10):
    """Regulate a point mass to the origin; returns per-tick lists (t, pos, f, s, memory)."""
    p = params
    kd = p._drag_over_m
    x, v = list(pos0), [0.0, 0.0, 0.0]
    mem = PositionSmcMemory.initial(p)
    t = 0.0
    log = []
    for i in range(int(round(t_end_s / dt_s))):
        f, mem_next, diag = position_control(t, dt_s if i else 0.0, _tracking_error(x, v), mem, p)
        log.append((t, tuple(x), f, diag, mem))
        mem = mem_next
        h = dt_s / substeps
        for _ in range(substeps):
            d = disturbance_n(t)
            for k in range(3):
                v[k] += h * (f[k] - kd[k] * v[k] + d[k] / p.mass_kg)
                x[k] += h * v[k]
            t += h
    return log


# --- eq. (4) and saturation -----------------------------------------------------------------

def test_that_eq_4_inverts_eq_3_exactly_for_random_commands():
    rng = random.Random(4)
    m, g = 1.6, 9.8
    for _ in range(2000):
        f = (rng.uniform(-6, 6), rng.uniform(-6, 6), rng.uniform(-8, 8))
        yaw = rng.uniform(-math.pi, math.pi)
        thrust, roll, pitch = thrust_attitude_from_accel(f, yaw, m, g)
        back = accel_from_thrust_attitude(thrust, (roll, pitch, yaw), m, g)
        np.testing.assert_allclose(back, f, rtol=0, atol=1e-12)
        # independent check of the frame convention: thrust along column 3 of R_body2enu
        r = euler_zyx_to_rotmat(roll, pitch, yaw)
        np.testing.assert_allclose(r[:, 2] * thrust / m - [0, 0, g], f, atol=1e-12)


def test_that_positive_pitch_accelerates_east_and_positive_roll_accelerates_south_at_yaw_0():
    _, roll, pitch = thrust_attitude_from_accel((1.0, 0.0, 0.0), 0.0, 1.6, 9.8)
    assert pitch > 0 and roll == 0
    _, roll, pitch = thrust_attitude_from_accel((0.0, -1.0, 0.0), 0.0, 1.6, 9.8)
    assert roll > 0 and pitch == 0


def test_that_eq_4_refuses_a_command_without_upward_thrust():
    with pytest.raises(ValueError, match="f_z \\+ g > 0"):
        thrust_attitude_from_accel((0.0, 0.0, -9.8), 0.0, 1.6, 9.8)


def test_that_hover_with_zero_error_gives_weight_thrust_and_level_attitude():
    p = PositionSmcParams(drag_n_s_m=DRAG)
    mem0 = PositionSmcMemory.initial(p)
    f, mem, diag = position_control(0.0, 0.01, _tracking_error(Z3, Z3), mem0, p)
    thrust, roll, pitch = thrust_attitude_from_accel(f, 0.3, p.mass_kg, p.gravity_m_s2)
    assert f == (0.0, 0.0, 0.0) and not diag.saturated
    assert thrust == pytest.approx(1.6 * 9.8, abs=1e-12)
    assert roll == 0.0 and pitch == 0.0
    assert mem == PositionSmcMemory.initial(p)  # nothing to integrate or adapt at equilibrium


@pytest.mark.parametrize("f", [(30.0, -20.0, 0.0), (0.0, 0.0, 40.0), (3.0, 4.0, 30.0),
                               (2.0, 1.0, -30.0), (-8.0, 0.5, 6.0)])
def test_that_saturation_respects_tilt_and_thrust_limits_and_keeps_the_vertical(f):
    p = PositionSmcParams()
    (fx, fy, fz), sat = saturate_accel(f, p)
    assert sat
    thrust, roll, pitch = thrust_attitude_from_accel((fx, fy, fz), 0.0, p.mass_kg, p.gravity_m_s2)
    tilt = math.acos(math.cos(roll) * math.cos(pitch))
    assert tilt <= p.max_tilt_rad + 1e-12
    assert p.thrust_min_n - 1e-9 <= thrust <= p.thrust_max_n + 1e-9
    az_wanted = min(max(f[2] + p.gravity_m_s2, p.thrust_min_n / p.mass_kg),
                    p.thrust_max_n / p.mass_kg)
    assert fz + p.gravity_m_s2 == pytest.approx(az_wanted)  # vertical kept, horizontal cut first
    if math.hypot(fx, fy) > 0:  # direction of the horizontal command is kept
        assert math.atan2(fy, fx) == pytest.approx(math.atan2(f[1], f[0]))


def test_that_a_command_within_limits_is_not_touched():
    p = PositionSmcParams()
    assert saturate_accel((1.0, -2.0, 3.0), p) == ((1.0, -2.0, 3.0), False)


# --- the law itself -------------------------------------------------------------------------

def test_that_the_law_matches_eq_19_with_time_varying_offsets_and_drag_over_mass():
    """Compare with (19) written out by hand for a follower with two neighbours."""
    p = PositionSmcParams(drag_n_s_m=(0.32, 0.32, 0.32), sig_mode="literal", sign_mode="literal")
    pos, vel = (1.0, 2.0, 3.0), (0.1, -0.2, 0.3)
    o, ov, oa = (0.0, -1.0, 0.0), (0.05, 0.0, 0.0), (0.01, 0.02, -0.03)
    n1 = (1.0, (0.8, 3.1, 2.9), (0.0, 0.1, 0.0), (0.2, 0.0, -0.1), Z3, Z3, Z3)
    n2 = (0.5, (1.1, 1.2, 3.2), (0.1, 0.0, 0.2), (0.0, 0.3, 0.0), (0.0, -2.0, 0.1),
          (0.0, 0.1, 0.0), (0.0, 0.0, 0.2))
    err = consensus_error(pos, vel, o, ov, oa, (n1, n2))
    mem = PositionSmcMemory((0.1, -0.2, 0.05), (2.5, 2.0, 1.5), (0.7, 0.5, 0.9))
    f, _, diag = position_control(0.0, 0.0, err, mem, p)
    for k in range(3):
        e = sum(w * (pos[k] - o[k] - (pj[k] - oj[k])) for w, pj, _, _, oj, _, _ in (n1, n2))
        ed = sum(w * (vel[k] - ov[k] - (vj[k] - ovj[k])) for w, _, vj, _, _, ovj, _ in (n1, n2))
        d = 1.5
        sum_acc = sum(w * (aj[k] - oaj[k]) for w, _, _, aj, _, _, oaj in (n1, n2))
        s = p.c1 * ed + p.c2 * e + p.c3 * mem.integral[k]
        sig_e = math.copysign(abs(e) ** p.alpha, e)
        f_hand = (0.32 / 1.6 * vel[k] + oa[k] + sum_acc / d
                  + (-p.c2 * ed - p.c3 * sig_e - mem.k1_hat[k] * s
                     - mem.k2_hat[k] * math.copysign(abs(s) ** p.lam, s)) / (p.c1 * d))
        assert err.e_enu_m[k] == pytest.approx(e) and err.e_dot_enu_m_s[k] == pytest.approx(ed)
        assert diag.s[k] == pytest.approx(s)
        assert f[k] == pytest.approx(f_hand, abs=1e-12)


def test_that_the_sliding_surface_is_reached_within_lemma_1_time_bound():
    """Fixed k1, k2 > 0 (rho = 0), 0 < lambda < 1, literal law, no disturbance: Lemma 1 applies.

    Reaching law s' = -k1 s - k2 |s|^lam sgn(s).  Eq. (23) (paper) and the exact settling time
    T = ln(1 + k1 |s0|^(1-lam) / k2) / ((1-lam) k1) (Lemma 1 with the constants of eq. 22, see
    notes) both bound the time at which |s| first drops below 1e-3.
    """
    k1, k2, lam = 2.0, 1.0, 0.5
    p = PositionSmcParams(sig_mode="literal", sign_mode="literal", rho1=0.0, rho2=0.0,
                          k1_init=k1, k2_init=k2, lam=lam, drag_n_s_m=DRAG,
                          max_tilt_rad=math.radians(60))
    dt = 1e-3
    log = _fly(p, 3.0, dt, (1.0, 0.0, 0.0))
    s0 = log[0][3].s[0]
    assert s0 == pytest.approx(p.c2 * 1.0)
    assert not any(rec[3].saturated for rec in log)  # Lemma 1 is about the unsaturated law
    t_reach = next(t for t, _, _, diag, _ in log if abs(diag.s[0]) < 1e-3)
    v0 = 0.5 * s0 ** 2
    t_eq23 = 2.0 / (k1 * (1 - lam)) * math.log((k2 + k1 * v0 ** ((1 - lam) / 2)) / k2)
    t_exact = math.log(1 + k1 * abs(s0) ** (1 - lam) / k2) / ((1 - lam) * k1)
    assert t_reach <= t_eq23
    assert t_reach <= t_exact + 2 * dt
    assert t_exact < t_eq23  # eq. 23 is conservative (factor 2 and constants, see notes)
    # once on the surface it stays there and the error keeps converging
    assert max(abs(d.s[0]) for t, _, _, d, _ in log if t > t_reach + 0.05) < 1e-3
    assert abs(log[-1][1][0]) < abs(log[int(t_reach / dt)][1][0])


def _total_variation(log, t_from_s):
    fs = [f for t, _, f, _, _ in log if t >= t_from_s]
    return sum(abs(b[k] - a[k]) for a, b in zip(fs, fs[1:]) for k in range(3))


def test_that_smooth_sig_and_tanh_sign_chatter_less_than_the_literal_law():
    """Regulate to mm/um errors at 100 Hz; chattering index = total variation of f, last 5 s."""
    smooth = PositionSmcParams(drag_n_s_m=DRAG)
    literal = replace(smooth, sig_mode="literal", sign_mode="literal")
    tv = {}
    for name, p in (("smooth", smooth), ("literal", literal)):
        log = _fly(p, 20.0, 0.01, (0.5, -0.3, 0.2), substeps=4)
        assert max(abs(c) for c in log[-1][1]) < 1e-3  # errors are (sub)millimetre
        tv[name] = _total_variation(log, 15.0)
    assert tv["smooth"] < 0.01 * tv["literal"], tv
    assert tv["literal"] > 1.0  # the literal law does chatter: > 1 m/s^2 of switching in 5 s


def _paperish_disturbance_n(t):
    return (1.0 + 0.5 * math.cos(0.5 * t), 0.8 + 0.6 * math.sin(0.2 * t),
            -0.5 + 0.5 * math.cos(0.5 * t))


def test_that_bounded_adaptive_gains_stay_bounded_while_the_paper_law_keeps_growing():
    bounded = PositionSmcParams(drag_n_s_m=DRAG)
    paper = replace(bounded, adaptive_mode="paper")
    hist = {}
    for name, p in (("bounded", bounded), ("paper", paper)):
        log = _fly(p, 120.0, 0.01, (0.3, 0.3, -0.3), _paperish_disturbance_n, substeps=2)
        k = np.array([m.k1_hat + m.k2_hat for _, _, _, _, m in log])  # (n, 6)
        hist[name] = k
        assert max(abs(c) for c in log[-1][1]) < 0.05  # both still regulate
    half = len(hist["paper"]) // 2
    kp, kb = hist["paper"], hist["bounded"]
    assert np.all(np.diff(kp, axis=0) >= 0)  # (17) can only increase ...
    assert np.all(kp[-1] - kp[half] > 0.03)  # ... and does,
    assert np.all(kp[-1, 3:] - kp[half, 3:] > 0.5)  # k2 by a lot
    assert np.all(kb[:, :3] <= bounded.k1_max) and np.all(kb[:, 3:] <= bounded.k2_max)
    assert np.all(kb >= [bounded.k1_init] * 3 + [bounded.k2_init] * 3)
    # no growth trend: over 60-120 s the peak is that of 0-60 s (periodic disturbance)
    assert np.all(kb[half:].max(axis=0) <= kb[:half].max(axis=0) + 0.01)


def test_that_the_integral_is_not_wound_up_while_saturated():
    p = PositionSmcParams(drag_n_s_m=DRAG)
    err = ConsensusError((-20.0, 0.0, 0.0), Z3, Z3, Z3, 1.0)  # far behind: f_x saturates high
    mem = PositionSmcMemory.initial(p)
    for _ in range(100):
        f, mem, diag = position_control(0.0, 0.01, err, mem, p)
        assert diag.saturated
    assert mem.integral == Z3  # integrating sig(e) < 0 would raise f_x further: frozen
    assert mem.k1_hat == (p.k1_init,) * 3  # bounded mode: adaptation frozen too
    p_off = replace(p, anti_windup=False)
    _, mem_off, _ = position_control(0.0, 0.01, err, PositionSmcMemory.initial(p_off), p_off)
    assert mem_off.integral[0] < 0.0


def test_that_invalid_params_are_rejected_with_the_field_name():
    with pytest.raises(ValueError, match="alpha"):
        PositionSmcParams(alpha=1.5)
    with pytest.raises(ValueError, match="sig_mode"):
        PositionSmcParams(sig_mode="fancy")
    with pytest.raises(ValueError, match="thrust_max_n"):
        PositionSmcParams(thrust_max_n=10.0)
    assert PositionSmcParams.paper_literal().lam == 1.2


def test_that_the_adaptation_dead_zone_stops_noise_from_ratcheting_the_gains():
    """|s| kept at ~0.1 m/s by velocity noise raises k1, k2 without a dead zone, not with one."""
    rng = np.random.default_rng(5)
    out = {}
    for width in (0.0, 0.4):
        p = PositionSmcParams(drag_n_s_m=DRAG, adapt_dead_zone_m_s=width)
        mem = PositionSmcMemory.initial(p)
        for i in range(2000):                       # 20 s at 100 Hz, zero true error
            noise = tuple(rng.normal(0.0, 0.1, 3))
            _, mem, _ = position_control(i * 0.01, 0.01, _tracking_error(Z3, noise), mem, p)
        out[width] = np.array(mem.k1_hat + mem.k2_hat)
    init = np.array([2.0] * 3 + [0.5] * 3)
    assert np.all(out[0.0] - init > 0.05)
    assert np.all(out[0.4] - init < 0.01)
