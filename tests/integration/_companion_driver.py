"""Runs the companion's fleet runner (real sockets, wall clock) with a hover controller.

Used as a subprocess by the integration tests so that SIGINT/SIGTERM are real signals.
Prints one JSON line with the result and exits with its exit code.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np

from companion.offboard.lifecycle import LifecycleConfig
from companion.offboard.runner import LinkLossAction, RunnerConfig, VehicleEndpoint, fly
from companion.offboard.state_estimate import FrameMode, GeodeticOrigin, StateEstimator
from companion.transport.clock import VehicleClock, WallClock
from companion.transport.link import MavLink

MASS_KG, G = 1.6, 9.8


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--connect", action="append", required=True)
    ap.add_argument("--sysid", action="append", type=int, required=True)
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--tlog", default=None)
    ap.add_argument("--land-others", action="store_true")
    ap.add_argument("--z-ref", type=float, default=3.0)
    ap.add_argument("--vehicle-clock", action="store_true")
    ap.add_argument("--start-east", type=float, action="append", default=None)
    a = ap.parse_args()
    links: dict[str, MavLink] = {}
    eps = []
    for i, (url, sysid) in enumerate(zip(a.connect, a.sysid)):
        if url not in links:
            tlog = None if a.tlog is None else f"{a.tlog}.{len(links)}.tlog"
            links[url] = MavLink(url, tlog_path=tlog)
        eps.append(VehicleEndpoint(f"uav{i + 1}", sysid, links[url]))
    origin = GeodeticOrigin(47.397742, 8.545594, 489.4)
    ests = {e.vehicle_id: StateEstimator(e.vehicle_id, e.sysid, mode=FrameMode.GEODETIC,
                                         origin=origin) for e in eps}

    def controller(t_s, states):
        out = {}
        for vid, s in states.items():
            acc = 2.0 * (a.z_ref - s.pos_enu_m[2]) - 2.5 * s.vel_enu_m_s[2]
            out[vid] = (MASS_KG * (G + acc), np.array([0.0, 0.0, math.pi / 2]))
        return out
    cfg = RunnerConfig(
        lifecycle=LifecycleConfig(mass_kg=MASS_KG, gravity_m_s2=G, setpoint_rate_hz=a.rate,
                                  land_timeout_s=30.0),
        mission_duration_s=a.duration, hold_before_land_s=2.0,
        link_loss_action=LinkLossAction.LAND if a.land_others else LinkLossAction.HOLD)
    clock = VehicleClock() if a.vehicle_clock else WallClock()
    res = fly(eps, controller, ests, cfg, clock)
    print(json.dumps({"status": res.status.name, "message": res.message,
                      "exit_code": res.exit_code, "armed_any": res.armed_any,
                      "clock_rate": getattr(clock, "rate", 1.0),
                      "mission_time_s": res.mission_time_s,
                      "phases": {v: o.phase.value for v, o in res.vehicles.items()}}), flush=True)
    return res.exit_code


if __name__ == "__main__":
    sys.exit(main())
