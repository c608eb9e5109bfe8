"""PX4 position controller (sim_bridge/autopilot/px4_position.py): the documented structure."""

from __future__ import annotations

import math

import pytest

from sim_bridge.autopilot.px4_position import (
    G_M_S2,
    Px4PositionControl,
    Px4PositionParams,
    _constrain_xy,
)


def _fly_point_mass(ctl, pos_sp, t_end_s=30.0, dt=0.01, hover=0.5):
    """An ideal point mass whose specific force is the controller's thrust vector."""
    pos, vel = [0.0, 0.0, 10.0], [0.0, 0.0, 0.0]
    log = []
    for _ in range(int(t_end_s / dt)):
        thrust, (roll, pitch, yaw) = ctl.update(dt, pos, vel, pos_sp, (0, 0, 0), (0, 0, 0), 0.0)
        f = thrust * G_M_S2 / hover                  # linear thrust model, hover at `hover`
        # z_body of R = Rz(yaw) Ry(pitch) Rx(roll) with yaw = 0
        ax = f * math.cos(roll) * math.sin(pitch)
        ay = -f * math.sin(roll)
        az = f * math.cos(roll) * math.cos(pitch) - G_M_S2
        for k, a in enumerate((ax, ay, az)):
            vel[k] += a * dt
            pos[k] += vel[k] * dt
        log.append((tuple(pos), tuple(vel), ctl.last_vel_sp, math.degrees(math.hypot(roll, pitch))))
    return log


def test_a_far_position_step_is_flown_at_mpc_xy_vel_max_and_settles():
    p = Px4PositionParams()
    log = _fly_point_mass(Px4PositionControl(p), (120.0, 0.0, 10.0), t_end_s=40.0)
    vel_sp = [math.hypot(v[0], v[1]) for _, _, v, _ in log]
    speed = [math.hypot(v[0], v[1]) for _, v, _, _ in log]
    assert vel_sp[0] == pytest.approx(p.mpc_xy_vel_max)            # 0.95 * 120 m > 12 m/s
    assert max(vel_sp) <= p.mpc_xy_vel_max + 1e-12
    # the velocity PI overshoots its setpoint a little (integral built while accelerating),
    # then cruises at the limit for seconds before the P loop slows it down
    assert p.mpc_xy_vel_max < max(speed) < 1.1 * p.mpc_xy_vel_max
    cruise = [s for s in speed if abs(s - p.mpc_xy_vel_max) < 0.03 * p.mpc_xy_vel_max]
    assert len(cruise) * 0.01 >= 1.0
    assert max(t for *_, t in log) <= p.mpc_tiltmax_air_deg + 1e-9
    assert log[-1][0][0] == pytest.approx(120.0, abs=0.05)


def test_a_climb_step_is_limited_to_mpc_z_vel_max_up_and_a_descent_to_dn():
    p = Px4PositionParams()
    up = _fly_point_mass(Px4PositionControl(p), (0.0, 0.0, 30.0), t_end_s=20.0)
    assert p.mpc_z_vel_max_up < max(v[2] for _, v, _, _ in up) < 1.1 * p.mpc_z_vel_max_up
    assert max(v[2] for _, _, v, _ in up) == pytest.approx(p.mpc_z_vel_max_up)
    dn = _fly_point_mass(Px4PositionControl(p), (0.0, 0.0, 2.0), t_end_s=20.0)
    assert min(v[2] for _, _, v, _ in dn) == pytest.approx(-p.mpc_z_vel_max_dn)
    assert -1.1 * p.mpc_z_vel_max_dn < min(v[2] for _, v, _, _ in dn) < -0.9 * p.mpc_z_vel_max_dn
    assert dn[-1][0][2] == pytest.approx(2.0, abs=0.05)


def test_small_step_is_the_p_loop_and_the_integral_removes_a_hover_thrust_error():
    # the controller believes hover = 0.5, the vehicle needs 0.6: the z integral compensates
    ctl = Px4PositionControl(Px4PositionParams(mpc_thr_hover=0.5))
    log = _fly_point_mass(ctl, (1.0, 0.0, 10.0), t_end_s=40.0, hover=0.6)
    assert log[0][2][0] == pytest.approx(0.95 * 1.0)               # v_sp = MPC_XY_P * e
    assert log[-1][0][0] == pytest.approx(1.0, abs=0.01)
    assert log[-1][0][2] == pytest.approx(10.0, abs=0.01)


def test_constrain_xy_keeps_the_position_correction_and_cuts_the_feed_forward():
    assert _constrain_xy(3.0, 0.0, 0.0, 10.0, 5.0) == pytest.approx((3.0, 4.0))
    assert _constrain_xy(6.0, 8.0, 5.0, 0.0, 5.0) == pytest.approx((3.0, 4.0))
    assert _constrain_xy(1.0, 0.0, 1.0, 0.0, 5.0) == pytest.approx((2.0, 0.0))
