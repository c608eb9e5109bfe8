"""Checks across mission sections, run after every section was read.

Running them last makes the first error reported the most local one.  They check
separations, starts, obstacles in the field, heights, rates, wind table length, thrust margin.
"""

from __future__ import annotations

import math

from companion.errors import MissionError
from companion.mission import geometry
from companion.mission.convert import fail
from companion.mission.schema import (
    WIND_MODEL_KEYS,
    Mission,
)


def _check_field_fits_formation(m: Mission) -> None:
    """Reject a field narrower everywhere than the formation's sprayed width: it cannot be flown."""
    from companion.fields.import_field import widest_inscribed_circle_m

    fld = m.field
    offs = [o.offset_enu_m for o in m.formation.offsets]
    span = max((math.dist(a[:2], b[:2]) for a in offs for b in offs), default=0.0)
    need = span + fld.swath_width_m
    have = widest_inscribed_circle_m(fld.boundary_enu_m, fld.holes_enu_m)
    if have < need:
        src = fld.source
        where = f"{src.file} {src.feature}: " if src is not None else ""
        minus = " minus its holes" if fld.holes_enu_m else ""
        raise MissionError("field.boundary" if src is not None else "field.boundary_enu_m",
                           f"{where}too small for the formation: the widest circle that fits "
                           f"in the field{minus} is {have:.2f} m across, the formation needs "
                           f"{need:.2f} m (vehicles {span:.2f} m apart plus a "
                           f"{fld.swath_width_m:g} m swath)")


def cross_check(m: Mission) -> None:
    """Check the mission across sections; raise MissionError naming the key path at fault."""
    safety, fld = m.safety, m.field
    # formation: distinct places, at least min_separation_m apart
    offs = m.formation.offsets
    for i, a in enumerate(offs):
        for b in offs[i + 1:]:
            d = math.dist(a.offset_enu_m, b.offset_enu_m)
            p = f"formation.offsets_enu_m.{b.vehicle_id}"
            if d < 1e-9:
                raise fail(p, f"{b.vehicle_id} and {a.vehicle_id} have the same offset: "
                               "two vehicles in the same place", list(b.offset_enu_m))
            if d < safety.min_separation_m:
                raise fail(p, f"{b.vehicle_id} is {d:.3g} m from {a.vehicle_id}, closer than "
                               f"safety.min_separation_m ({safety.min_separation_m:g})",
                           list(b.offset_enu_m))
    _check_field_fits_formation(m)
    # start positions: apart, inside the geofence, not inside an obstacle
    vs = m.vehicles
    for i, va in enumerate(vs):
        for j in range(i + 1, len(vs)):
            vb = vs[j]
            d = math.dist(va.start_enu_m, vb.start_enu_m)
            if d < safety.min_separation_m:
                raise fail(f"vehicles[{j}].start_enu_m",
                           f"{vb.id} starts {d:.3g} m from {va.id}, closer than "
                           f"safety.min_separation_m ({safety.min_separation_m:g})",
                           list(vb.start_enu_m))
    for j, v in enumerate(vs):
        out_by = geometry.distance_outside_polygon(v.start_enu_m[:2], fld.boundary_enu_m)
        if out_by > safety.geofence_margin_m:
            raise fail(f"vehicles[{j}].start_enu_m",
                       f"{v.id} starts {out_by:.3g} m outside the field, beyond "
                       f"safety.geofence_margin_m ({safety.geofence_margin_m:g})",
                       list(v.start_enu_m))
        for ob in m.obstacles:
            gap_m = math.dist(v.start_enu_m[:2], ob.center_enu_m) - ob.radius_m
            if gap_m < safety.min_separation_m / 2:
                raise fail(f"vehicles[{j}].start_enu_m",
                           f"{v.id} starts on obstacle {ob.id}", list(v.start_enu_m))
    # obstacles inside the field
    for k, ob in enumerate(m.obstacles):
        if not geometry.point_in_polygon(ob.center_enu_m, fld.boundary_enu_m):
            raise fail(f"obstacles[{k}].center_enu_m",
                       f"obstacle {ob.id} is outside the field boundary", list(ob.center_enu_m))
    # heights and tilts
    if fld.working_height_m > safety.max_altitude_m:
        raise fail("field.working_height_m",
                   f"must be <= safety.max_altitude_m ({safety.max_altitude_m:g})",
                   fld.working_height_m)
    if m.control.max_tilt_deg >= safety.max_tilt_deg:
        raise fail("control.max_tilt_deg",
                   f"must be < safety.max_tilt_deg ({safety.max_tilt_deg:g}), or every "
                   "saturated command would trigger the tilt failsafe", m.control.max_tilt_deg)
    # rates: whole number of physics steps per control tick
    ratio = m.autopilot.physics_rate_hz / m.control.rate_hz
    if abs(ratio - round(ratio)) > 1e-9:
        raise fail("control.rate_hz",
                   f"must divide autopilot.physics_rate_hz ({m.autopilot.physics_rate_hz:g}) "
                   "into a whole number of physics steps", m.control.rate_hz)
    # precomputed wind tables must last the whole run
    if "horizon_s" in WIND_MODEL_KEYS[m.wind.model] and m.wind.horizon_s < m.sim.duration_limit_s:
        raise fail("wind.horizon_s", f"must be >= sim.duration_limit_s "
                                      f"({m.sim.duration_limit_s:g}) so the table lasts the run",
                   m.wind.horizon_s)
    # the position law takes one value per gain for x, y, z
    m.position_smc_kwargs()
    # hover must be possible with the thrust limit
    vm = m.vehicle_model
    t_avail = 4.0 * vm.max_thrust_per_motor_n * m.control.max_thrust_fraction
    if t_avail <= vm.mass_kg * vm.gravity_m_s2:
        raise fail("vehicle_model.max_thrust_per_motor_n",
                   f"4 motors x {vm.max_thrust_per_motor_n:g} N x control.max_thrust_fraction "
                   f"({m.control.max_thrust_fraction:g}) cannot lift "
                   f"{vm.mass_kg:g} kg x {vm.gravity_m_s2:g} m/s^2", vm.max_thrust_per_motor_n)
