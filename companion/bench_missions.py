"""Benchmark missions: a base mission scaled to n vehicles (`companion bench` scaling and fly)."""

from __future__ import annotations

import copy

# room left between the formation's sprayed width and the field edge when the field is widened
_FIELD_MARGIN_M = 1.0


def n_vehicle_mission(base: dict, n: int, duration_s: float) -> dict:
    """Return the n-vehicle base mission in a line (1 m apart, chain graph), cut at duration_s.

    A field narrower than the line's sprayed width is widened about its centre (the loader
    rejects a field the formation cannot fit in); a field that fits is left as it is.
    """
    d = copy.deepcopy(base)
    leader = d["vehicles"][0]
    vehicles, offsets, receive = [], {}, {}
    for k in range(n):
        vid = f"uav{k + 1}"
        side = (k + 1) // 2 * (1 if k % 2 else -1)
        v = copy.deepcopy(leader)
        v["id"] = vid
        v["role"] = "leader" if k == 0 else "follower"
        v["start_enu_m"] = [leader["start_enu_m"][0], leader["start_enu_m"][1] + side * 1.0, 0.01]
        v["mavlink"] = {"system_id": k + 1}
        vehicles.append(v)
        offsets[vid] = [0.0, float(side), 0.0]
        if k > 0:
            prev = "uav1" if k <= 2 else f"uav{k - 1}"
            receive[vid] = {prev: 1.0}
    d["vehicles"] = vehicles
    d["formation"] = {"offsets_enu_m": offsets, "receive_from": receive}
    d["obstacles"] = []
    _widen_field(d["field"], span_m=float(n - 1))
    d.setdefault("sim", {})["duration_limit_s"] = duration_s
    d.setdefault("safety", {})["geofence_margin_m"] = float(n)
    return d


def _widen_field(field: dict, span_m: float) -> None:
    """Grow the field's boundary box about its centre to fit a line of ``span_m`` plus swath.

    "Fits" is the loader's own measure (the widest circle inside the field and outside its
    holes), so a field left as it is always loads.
    """
    from companion.fields.import_field import widest_inscribed_circle_m

    swath_m = float(field.get("swath_width_m", 0.0))
    if widest_inscribed_circle_m(field["boundary_enu_m"],
                                 field.get("holes_enu_m", [])) >= span_m + swath_m:
        return
    need = span_m + swath_m + _FIELD_MARGIN_M
    xs = [p[0] for p in field["boundary_enu_m"]]
    ys = [p[1] for p in field["boundary_enu_m"]]
    cx, cy = (max(xs) + min(xs)) / 2.0, (max(ys) + min(ys)) / 2.0
    hx, hy = max(max(xs) - min(xs), need) / 2.0, max(max(ys) - min(ys), need) / 2.0
    field["boundary_enu_m"] = [[cx - hx, cy - hy], [cx + hx, cy - hy], [cx + hx, cy + hy],
                               [cx - hx, cy + hy]]
