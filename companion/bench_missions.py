"""Benchmark missions: a base mission scaled to n vehicles (`companion bench` scaling and fly)."""

from __future__ import annotations

import copy


def n_vehicle_mission(base: dict, n: int, duration_s: float) -> dict:
    """Return the n-vehicle base mission in a line (1 m apart, chain graph), cut at duration_s."""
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
    d.setdefault("sim", {})["duration_limit_s"] = duration_s
    d.setdefault("safety", {})["geofence_margin_m"] = float(n)
    return d
