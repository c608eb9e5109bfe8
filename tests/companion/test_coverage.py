"""Tier 1: lawnmower planner and raster swath coverage."""

import numpy as np
import pytest

from companion.errors import MissionError
from companion.guidance.coverage import (
    formation_band,
    lane_spacing_for,
    plan_coverage,
    swath_coverage_fraction,
    swath_coverage_map,
)

FIELD160 = [[0, -5], [16, -5], [16, 5], [0, 5]]
L_FIELD = [[0, -5], [16, -5], [16, 0], [8, 0], [8, 5], [0, 5]]
U_FIELD = [[0, 0], [10, 0], [10, 10], [7, 10], [7, 3], [3, 3], [3, 10], [0, 10]]
OFFSETS = [(0.0, -1.0), (0.0, 1.0)]


def _formation_tracks(plan, step_m=0.02):
    pts = []
    for a, b in zip(plan.waypoints_xy_enu_m[:-1], plan.waypoints_xy_enu_m[1:]):
        n = max(2, int(np.hypot(*(b - a)) / step_m))
        pts.append(np.linspace(a, b, n))
    lead = np.vstack(pts)
    return [lead] + [lead + np.asarray(o) for o in OFFSETS]


def test_that_formation_band_and_spacing_follow_the_offsets_and_swath():
    band = formation_band(OFFSETS, 1.5)
    assert band == pytest.approx((-1.75, 1.75))
    assert lane_spacing_for(band, 0.15) == pytest.approx(3.35)
    assert formation_band(OFFSETS, 1.5, "y") == pytest.approx((-0.75, 0.75))


def test_that_field160_is_covered_in_three_lanes():
    band = formation_band(OFFSETS, 1.5)
    plan = plan_coverage(FIELD160, lane_spacing_for(band, 0.15), band_m=band,
                         start_xy_enu_m=(0.5, 0.5))
    assert plan.n_lanes == 3 and plan.lane_spacing_m == pytest.approx(3.35)
    assert plan.area_m2 == pytest.approx(160.0)
    assert plan.waypoints_xy_enu_m[0] == pytest.approx([-0.3, 3.35])
    assert swath_coverage_fraction(FIELD160, _formation_tracks(plan), 1.5) == 1.0


def test_that_an_l_shaped_field_is_covered_without_overflying_the_notch():
    band = formation_band(OFFSETS, 1.5)
    plan = plan_coverage(L_FIELD, lane_spacing_for(band, 0.15), band_m=band)
    assert swath_coverage_fraction(L_FIELD, _formation_tracks(plan), 1.5) >= 0.995
    upper = plan.waypoints_xy_enu_m[plan.waypoints_xy_enu_m[:, 1] > 2.9]
    assert upper[:, 0].max() <= 8.0 + 0.3 + 1e-9


def test_that_a_field_lanes_cannot_sweep_in_one_piece_is_refused_by_name():
    band = formation_band(OFFSETS, 1.0)
    with pytest.raises(MissionError, match=r"field.boundary_enu_m: non-convex.*\[4, 5\]"):
        plan_coverage(U_FIELD, 2.8, band_m=band)
    # swept along y the U is monotone; a single vehicle with a 1 m swath covers it
    plan = plan_coverage(U_FIELD, 0.9, band_m=(-0.5, 0.5), lane_direction="y")
    tracks = _formation_tracks(plan)[:1]
    assert swath_coverage_fraction(U_FIELD, tracks, 1.0) >= 0.995


@pytest.mark.parametrize("boundary, match", [
    ([[0, 0], [1, 0]], "at least 3"),
    ([[0, 0], [1, 0], [2, 0]], "no area"),
    ([[0, 0], [2, 2], [2, 0], [0, 2]], "self-intersecting: edge 0"),
    ([[0, 0], [1, 0], [1, 0], [0, 1]], "points 1 and 2"),
])
def test_that_invalid_boundaries_raise_with_the_problem(boundary, match):
    with pytest.raises(MissionError, match=match):
        plan_coverage(boundary, 1.0, band_m=(-1.0, 1.0))


def test_that_lane_spacing_wider_than_the_band_is_rejected():
    with pytest.raises(ValueError, match="unsprayed"):
        plan_coverage(FIELD160, 3.0, band_m=(-1.0, 1.0))


def test_that_one_pass_over_a_strip_covers_the_analytic_fraction():
    strip = [[0, -2], [10, -2], [10, 2], [0, 2]]
    track = np.array([[-1.0, 0.0], [11.0, 0.0]])
    assert swath_coverage_fraction(strip, [track], 2.0) == pytest.approx(0.5, abs=0.01)
    # excluding a disc of radius 0.5 inside the sprayed band from the field area
    frac = swath_coverage_fraction(strip, [track], 2.0, exclude_discs=[(5.0, 0.0, 0.5)])
    area = 40.0 - np.pi * 0.25
    assert frac == pytest.approx((20.0 - np.pi * 0.25) / area, abs=0.01)
    cmap = swath_coverage_map(strip, track, 2.0)
    assert cmap.covered.shape == cmap.field.shape and not np.any(cmap.covered & ~cmap.field)
