"""LockstepClock: moves only when every vehicle reported the period; stamps the period."""

from __future__ import annotations

import pytest

from companion.transport.clock import LockstepClock


def test_that_the_lockstep_clock_waits_for_every_vehicle_and_stamps_the_period():
    wall = [0.0]
    clock = LockstepClock([1, 2], period_s=0.01, wall=lambda: wall[0])
    feed = iter([(1, 5), (2, 5), (1, 10), (2, 10), (1, 20), (2, 20)])

    def pump(timeout_s):
        wall[0] += 0.001
        sysid, ms = next(feed)
        clock.observe_boot_ms(sysid, ms)

    clock.attach_pump(pump)
    assert clock.now_s() == 0.0 and not clock.synced
    clock.sleep_until(0.01)
    assert clock.now_s() == pytest.approx(0.010) and clock.stamp_ms(clock.now_s()) == 10
    clock.observe_boot_ms(3, 999_999)           # not one of ours: ignored
    clock.sleep_until(0.02)
    assert clock.now_s() == pytest.approx(0.020) and clock.stamp_ms() == 20
    assert clock.stalls == 0


def test_that_a_stalled_plant_lets_the_clock_run_on_at_wall_rate():
    wall = [0.0]
    clock = LockstepClock([1], period_s=0.01, stall_timeout_s=0.5, wall=lambda: wall[0])

    def pump(timeout_s):
        wall[0] += timeout_s

    clock.attach_pump(pump)
    clock.sleep_until(0.01)                     # nothing arrives: stall after 0.5 s wall
    assert clock.stalls == 1 and clock.now_s() == pytest.approx(0.01)
    w = wall[0]
    clock.sleep_until(0.02)                     # then one period per period of wall time
    assert wall[0] - w == pytest.approx(0.01, abs=1e-6) and clock.now_s() == pytest.approx(0.02)
