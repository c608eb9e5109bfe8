"""Tier 1: coverage of any simple polygon with holes (boustrophedon cells, lane heading with the
fewest turns, transits inside the field and outside the holes), on the issue's test fields:
the rectangle (field160, planned exactly as before), an L, a U opening across the lanes, a
field with a hole, a 2 ha field and a polygon with collinear and nearly collinear vertices."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, Polygon
from test_coverage import FIELD160  # noqa: F401  (the same rectangle)

from companion.guidance.cells import boustrophedon_cells
from companion.guidance.coverage import swath_coverage_fraction
from companion.guidance.field_coverage import heading_candidates, plan_field_coverage
from companion.mission import load_mission
from companion.plan import build_flight_plan

OFFSETS = [(0.0, -1.0), (0.0, 1.0)]          # field160's line across the lanes
SWATH, OVERLAP = 1.6, 0.3
L_FIELD = [(0, 0), (20, 0), (20, 8), (8, 8), (8, 20), (0, 20)]
U_FIELD = [(0, 0), (24, 0), (24, 16), (16, 16), (16, 6), (8, 6), (8, 16), (0, 16)]
HOLE_FIELD = [(0, 0), (30, 0), (30, 20), (0, 20)]
POND = [(12, 7), (19, 8), (18, 13), (13, 13.5)]
# 2 ha: an irregular 170 m x 130 m plot with a pond and a barn
BIG = [(0, 0), (165, -8), (172, 60), (150, 128), (20, 122), (-6, 64)]
BIG_HOLES = [[(60, 50), (80, 46), (86, 62), (70, 72), (56, 64)],
             [(120, 20), (132, 20), (132, 30), (120, 30)]]
# collinear vertices on every edge, one 1 mm off its edge, two 1e-7 m apart in y
COLLINEAR = [(0, 0), (5, 0), (10, 0), (15, 0.001), (20, 0), (20, 5), (20, 10),
             (15, 10), (10, 10 + 1e-7), (10, 10), (5, 10), (0, 10), (0, 5)]


def _plan(boundary, holes=(), heading=None, **kw):
    return plan_field_coverage(boundary, holes, offsets_xy_enu_m=OFFSETS, swath_width_m=SWATH,
                               lane_overlap_m=OVERLAP, lane_direction=heading, **kw)


def _tracks(plan, kinds=("lane",), step_m=0.02):
    """Each vehicle's track over the segments of ``kinds`` (the leader plus its offsets)."""
    w = plan.waypoints_xy_enu_m
    out = []
    for off in [(0.0, 0.0)] + OFFSETS:
        for k, kind in enumerate(plan.segment_kinds):
            if kind in kinds:
                a, b = w[k], w[k + 1]
                n = max(2, int(np.hypot(*(b - a)) / step_m))
                out.append(np.linspace(a, b, n) + np.asarray(off))
    return out


def _coverage(plan, boundary, holes=()):
    return swath_coverage_fraction(boundary, _tracks(plan), SWATH, cell_m=0.05,
                                   exclude_polygons=holes)


def _min_hole_clearance(plan, holes):
    """Smallest distance of any vehicle's planned track (every segment) to a hole [m]."""
    if not holes:
        return math.inf
    hp = shapely.union_all([Polygon(h) for h in holes])
    w = plan.waypoints_xy_enu_m
    best = math.inf
    for off in [(0.0, 0.0)] + OFFSETS:
        line = LineString(w + np.asarray(off))
        best = min(best, line.distance(hp) if not line.intersects(hp) else -1.0)
    return best


def _lanes_inside(plan, boundary, overshoot=0.3 + 1e-6):
    """Every lane of every vehicle runs inside the field except its overshooting ends."""
    field = Polygon(boundary).buffer(1e-6)
    for a, b in plan.lanes_xy_enu_m:
        for off in [(0.0, 0.0)] + OFFSETS:
            line = LineString([a + np.asarray(off), b + np.asarray(off)])
            outside = line.difference(field)
            for g in getattr(outside, "geoms", [outside]):
                if g.is_empty:
                    continue
                pa, pb = shapely.get_point(g, 0), shapely.get_point(g, -1)
                # an outside piece must touch a lane end (the overshoot or a slanted edge)
                ends = [shapely.Point(line.coords[0]), shapely.Point(line.coords[-1])]
                if min(pa.distance(e) for e in ends) > 1e-6 and \
                        min(pb.distance(e) for e in ends) > 1e-6:
                    return False
    return True


# ----------------------------------------------------------------------------- rectangle
def test_that_field160_plans_exactly_as_before_the_cell_decomposition():
    plan = build_flight_plan(load_mission("missions/field160.yaml"))
    # waypoints, timeline and kinds as printed by main at fd41c5f (the old planner)
    assert plan.coverage.waypoints_xy_enu_m.tolist() == [
        [-0.3, -3.3000000000000003], [16.3, -3.3000000000000003], [16.3, 0.0], [-0.3, 0.0],
        [-0.3, 3.3000000000000003], [16.3, 3.3000000000000003]]
    assert plan.end_s == 86.4048902213793
    assert plan.coverage.lane_spacing_m == 3.3000000000000003
    assert plan.coverage.segment_kinds == ("lane", "turn", "lane", "turn", "lane")


def test_that_the_heading_with_the_fewest_turns_is_chosen():
    long_side = [(0, 0), (40, 0), (40, 12), (0, 12)]
    auto = _plan(long_side)
    # along the 40 m side: 4 lanes (12 m / 3.3 m); across it the band is 1.6 m wide: 31
    assert math.degrees(auto.lane_direction_rad) % 180 == pytest.approx(0.0, abs=1e-9)
    across = _plan(long_side, heading=math.pi / 2)
    assert auto.n_lanes == 4 and across.n_lanes > 20
    tilted = [(0, 0), (40 * math.cos(0.5), 40 * math.sin(0.5)),
              (40 * math.cos(0.5) - 12 * math.sin(0.5), 40 * math.sin(0.5) + 12 * math.cos(0.5)),
              (-12 * math.sin(0.5), 12 * math.cos(0.5))]
    t = _plan(tilted)
    assert t.lane_direction_rad == pytest.approx(0.5, abs=1e-9) and t.n_lanes == 4
    assert len(heading_candidates(Polygon(tilted))) == 2


# ----------------------------------------------------------------------------- shapes
@pytest.mark.parametrize("name, boundary, holes, heading, min_cells", [
    ("L", L_FIELD, (), 0.0, 1),
    ("U across the lanes", U_FIELD, (), 0.0, 3),
    ("hole", HOLE_FIELD, [POND], 0.0, 4),
    ("collinear", COLLINEAR, (), 0.0, 1),
    ("U, heading chosen", U_FIELD, (), None, 1),
    ("hole, heading chosen", HOLE_FIELD, [POND], None, 4),
])
def test_that_each_test_field_is_covered_on_the_lanes_and_clear_of_holes(
        name, boundary, holes, heading, min_cells):
    plan = _plan(boundary, holes, heading, start_xy_enu_m=(1.0, 1.0))
    cov = _coverage(plan, boundary, holes)
    assert cov >= 0.995, (name, cov)
    assert max(1, len(plan.cells_enu_m)) >= min_cells
    assert len(plan.segment_kinds) == len(plan.waypoints_xy_enu_m) - 1
    assert _lanes_inside(plan, boundary), name
    assert _min_hole_clearance(plan, holes) >= 0.3 - 1e-6, name
    assert not plan.warnings


def test_that_a_u_opening_across_the_lanes_is_split_and_never_crosses_the_gap():
    plan = _plan(U_FIELD, heading=0.0)
    gap = Polygon([(8.3 + 1e-3, 6.5), (15.7 - 1e-3, 6.5), (15.7, 16), (8.3, 16)])
    for off in [(0.0, 0.0)] + OFFSETS:
        line = LineString(plan.waypoints_xy_enu_m + np.asarray(off))
        assert not line.intersects(gap)
    # the two arms are cells of their own, joined by a transit through the base
    assert "transit" in plan.segment_kinds and len(plan.cells_enu_m) == 3


def test_that_transits_keep_every_vehicle_in_the_field_and_out_of_the_hole():
    plan = _plan(HOLE_FIELD, [POND], heading=0.0, start_xy_enu_m=(1.0, 1.0))
    field = Polygon(HOLE_FIELD).buffer(1e-6)
    hole = Polygon(POND).buffer(0.3 - 1e-6)
    w = plan.waypoints_xy_enu_m
    n_transit = 0
    for k, kind in enumerate(plan.segment_kinds):
        if kind != "transit":
            continue
        n_transit += 1
        for off in [(0.0, 0.0)] + OFFSETS:
            seg = LineString([w[k] + off, w[k + 1] + off])
            assert not seg.intersects(hole)
            # in and out of the strict region: only the first / last hop may start outside
            if 0 < k and plan.segment_kinds[k - 1] == "transit" and \
                    plan.segment_kinds[k + 1] == "transit":
                assert field.covers(seg), (k, off)
    assert n_transit >= 3


def test_that_a_2_ha_field_with_two_holes_plans_and_is_covered(capsys):
    t0 = time.perf_counter()
    plan = _plan(BIG, BIG_HOLES, start_xy_enu_m=(0.0, 0.0))
    dt = time.perf_counter() - t0
    area = Polygon(BIG, BIG_HOLES).area
    assert 19_000 < area < 21_500
    cov = swath_coverage_fraction(BIG, _tracks(plan, step_m=0.2), SWATH, cell_m=0.2,
                                  exclude_polygons=BIG_HOLES)
    with capsys.disabled():
        print(f"\n2 ha field: {area:.0f} m^2, {plan.n_lanes} lanes, {len(plan.cells_enu_m)} "
              f"cells, heading {math.degrees(plan.lane_direction_rad):.1f} deg, path "
              f"{plan.length_m:.0f} m, planned in {dt:.2f} s, coverage of the lanes "
              f"{100 * cov:.2f} %")
    assert cov >= 0.99
    assert _min_hole_clearance(plan, BIG_HOLES) >= 0.3 - 1e-6
    assert not plan.warnings


# ----------------------------------------------------------------------------- cells
def test_that_boustrophedon_cells_are_monotone_and_tile_the_field():
    field = Polygon(HOLE_FIELD, [POND])
    cells = boustrophedon_cells(field)
    assert len(cells) == 4            # below, left of, right of and above the pond
    assert sum(c.polygon_uv.area for c in cells) == pytest.approx(field.area, rel=1e-9)
    for c in cells:
        for v in np.linspace(c.v_min + 1e-3, c.v_max - 1e-3, 25):
            cut = c.polygon_uv.intersection(LineString([(-100, v), (100, v)]))
            assert isinstance(cut, LineString), (c.index, v)   # one interval per lane line
    # exactly collinear vertices add no cells; the 1 mm bump is a real (tiny) notch that
    # the planner removes by simplifying the field by 1 cm before cutting it
    exact = [p for p in COLLINEAR if p != (15, 0.001)]
    assert len(boustrophedon_cells(Polygon(exact))) == 1
    assert len(boustrophedon_cells(Polygon(COLLINEAR))) == 3
    assert len(boustrophedon_cells(Polygon(COLLINEAR).simplify(0.01))) == 1
    assert len(boustrophedon_cells(Polygon(U_FIELD))) == 3
