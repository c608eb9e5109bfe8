"""Tier 1: leader path reference (continuity, bounds, phases, coverage)."""

import numpy as np
import pytest

from companion.guidance.coverage import (
    formation_band,
    lane_spacing_for,
    plan_coverage,
    swath_coverage_fraction,
)
from companion.guidance.reference import PathReference, mission_path

FIELD160 = [[0, -5], [16, -5], [16, 5], [0, 5]]


@pytest.fixture(scope="module")
def ref():
    band = formation_band([(0, -1), (0, 1)], 1.5)
    plan = plan_coverage(FIELD160, lane_spacing_for(band, 0.15), band_m=band,
                         start_xy_enu_m=(0.5, 0.5))
    return mission_path(plan, (0.5, 0.5, 0.01), working_height_m=2.0, cruise_speed_m_s=1.0,
                        vertical_speed_m_s=0.5, max_accel_m_s2=1.0, max_jerk_m_s3=2.0)


def test_that_velocity_and_acceleration_are_the_derivatives_and_continuous(ref):
    h = 1e-4
    t = np.arange(0.0, ref.duration_s, 0.05) + 0.0123
    s = ref.sample_many(t)
    sp, sm = ref.sample_many(t + h), ref.sample_many(t - h)
    np.testing.assert_allclose((sp[:, 0:3] - sm[:, 0:3]) / (2 * h), s[:, 3:6], atol=1e-6)
    np.testing.assert_allclose((sp[:, 3:6] - sm[:, 3:6]) / (2 * h), s[:, 6:9], atol=1e-4)
    # no jumps anywhere (fine grid across every segment boundary)
    fine = ref.sample_many(np.arange(0.0, ref.duration_s, 0.001))
    assert np.abs(np.diff(fine[:, 3:6], axis=0)).max() < 2.5e-3
    assert np.abs(np.diff(fine[:, 6:9], axis=0)).max() < 5e-3


def test_that_speed_and_acceleration_respect_the_limits(ref):
    s = ref.sample_many(np.arange(0.0, ref.duration_s, 0.01))
    assert np.hypot(s[:, 3], s[:, 4]).max() <= 1.0 + 1e-9
    assert np.abs(s[:, 5]).max() <= 0.5 + 1e-9
    assert np.linalg.norm(s[:, 6:9], axis=1).max() <= 1.0 + 1e-9


def test_that_the_phases_run_takeoff_transit_coverage_landing(ref):
    assert [p.name for p in ref.phases] == ["takeoff", "transit", "coverage", "landing"]
    p, v, _ = ref.sample(0.0)
    assert p == pytest.approx([0.5, 0.5, 0.01]) and v == pytest.approx([0, 0, 0])
    assert ref.sample(ref.phase("transit").t_start_s)[0][2] == pytest.approx(2.0)
    assert ref.sample(ref.duration_s + 1.0)[0][2] == pytest.approx(0.0)
    assert ref.phase_at(ref.phase("coverage").t_start_s + 1.0) == "coverage"


def test_that_leader_and_offset_tracks_cover_the_field(ref):
    c = ref.phase("coverage")
    t = np.arange(c.t_start_s, c.t_end_s, 0.02)
    lead = ref.sample_many(t)[:, 0:2]
    tracks = [lead, lead + [0.0, -1.0], lead + [0.0, 1.0]]
    assert swath_coverage_fraction(FIELD160, tracks, 1.5) >= 0.995


def test_that_short_segments_and_bad_inputs_are_handled():
    r = PathReference([[0, 0, 0], [0.1, 0, 0]], max_accel_m_s2=1.0, max_jerk_m_s3=2.0)
    assert r.sample(r.duration_s)[0] == pytest.approx([0.1, 0, 0])
    assert np.abs(r.sample_many(np.linspace(0, r.duration_s, 200))[:, 6]).max() <= 1.0 + 1e-9
    with pytest.raises(ValueError, match="cruise_speed_m_s"):
        PathReference([[0, 0, 0], [1, 0, 0]], cruise_speed_m_s=0.0)
