"""PlanClock: plan time with the fleet's holds taken out (companion/distributed/plan_clock.py)."""

from __future__ import annotations

import pytest

from companion.distributed.plan_clock import PlanClock, time_scaled


def _run(clock: PlanClock, t0: float, t1: float, dt: float = 0.01):
    out = []
    n = int(round((t1 - t0) / dt))
    for k in range(n + 1):
        out.append((t0 + k * dt, *clock.advance(t0 + k * dt)))
    return out


def test_that_a_clock_never_held_is_mission_time_to_the_last_bit():
    clock = PlanClock()
    for t in (0.0, 0.01, 0.1 + 0.2, 12.345678901, 86.0):
        assert clock.advance(t) == (t, 1.0, 0.0)


def test_that_a_hold_brakes_over_the_ramp_and_then_stands_still():
    clock = PlanClock(ramp_s=1.0)
    clock.advance(10.0)
    clock.hold(10.0)
    rows = _run(clock, 10.0, 13.0)
    taus = [r[1] for r in rows]
    assert all(b >= a for a, b in zip(taus, taus[1:]))         # never backwards
    # rate 1 -> 0 linearly over 1 s: tau advances by the ramp's area, 0.5 s
    assert taus[-1] == pytest.approx(10.5, abs=1e-9)
    mid = next(r for r in rows if r[0] >= 10.5 - 1e-9)
    assert mid[2] == pytest.approx(0.5, abs=1e-9) and mid[3] == pytest.approx(-1.0)
    assert rows[-1][2:] == (0.0, 0.0)
    assert clock.holding and not clock.running and clock.held_since_s == 10.0


def test_that_a_release_ramps_back_and_then_runs_at_rate_one_with_the_held_time_out():
    clock = PlanClock(ramp_s=1.0)
    clock.advance(0.0)
    clock.advance(5.0)
    clock.hold(5.0)
    _run(clock, 5.0, 8.0)                          # tau 5.5 when stopped
    clock.release()
    rows = _run(clock, 8.0, 10.0)
    assert rows[-1][2:] == (1.0, 0.0) and clock.running
    # ramp up adds 0.5 s, then 1 s at rate 1: 5.5 + 0.5 + 1.0
    assert rows[-1][1] == pytest.approx(7.0, abs=1e-9)
    assert clock.offset_s == pytest.approx(3.0, abs=1e-9)
    assert clock.advance(20.0)[0] == pytest.approx(17.0, abs=1e-9)


def test_that_a_release_in_mid_ramp_turns_the_rate_round_without_a_jump():
    clock = PlanClock(ramp_s=1.0)
    clock.advance(0.0)
    clock.hold(0.0)
    _run(clock, 0.0, 0.4)                          # rate 0.6
    assert clock.rate == pytest.approx(0.6)
    clock.release()
    tau, rate, rdot = clock.advance(0.41)
    assert rate == pytest.approx(0.61) and rdot == pytest.approx(1.0)


def test_that_sync_moves_a_running_clock_only():
    clock = PlanClock()
    clock.advance(1.0)
    clock.sync(1.0, 0.98)
    assert clock.advance(2.0)[0] == pytest.approx(1.98, abs=1e-12)
    clock.hold(2.0)
    clock.sync(2.0, 50.0)                          # ignored while held
    assert clock.advance(2.1)[0] < 3.0


def test_that_time_scaling_scales_velocity_and_adds_the_rate_change_to_acceleration():
    p, v, a = (1.0, 2.0, 3.0), (1.0, -2.0, 0.5), (0.1, 0.2, -0.3)
    assert time_scaled((p, v, a), 1.0, 0.0) == (p, v, a)
    ps, vs, acc = time_scaled((p, v, a), 0.5, -1.0)
    assert ps == p
    assert vs == pytest.approx((0.5, -1.0, 0.25))
    assert acc == pytest.approx((0.1 * 0.25 - 1.0, 0.2 * 0.25 + 2.0, -0.3 * 0.25 - 0.5))


@pytest.mark.parametrize("ramp", [0.0, -1.0, float("inf"), float("nan")])
def test_that_a_ramp_that_is_not_a_positive_time_is_refused(ramp):
    with pytest.raises(ValueError, match="ramp_s"):
        PlanClock(ramp_s=ramp)
