"""How each vehicle ended a flight, read back from the companion's own ``mavlink-*.tlog``.

The fault table and the soak use this to show that no vehicle was left armed and unattended:
the last HEARTBEAT of every vehicle must say disarmed, it must be on the ground then, and no
vehicle may have been disarmed in the air (a disarm above ground is a fall).  Only the
vehicles' own autopilot messages count (component 1, system ids below 250: not the GCS or the
companion's echoes).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

#: Above this height [m] a vehicle is "in the air" (LOCAL_POSITION_NED z is the EKF's, which
#: reads a few cm off on the ground).
AIRBORNE_M = 0.3

_ARMED_BIT = 128            # MAV_MODE_FLAG_SAFETY_ARMED


@dataclass(frozen=True)
class VehicleEndStates:
    """How the vehicles of a MAVLink flight ended, judged from its tlogs."""

    safe: bool                      # every vehicle ended disarmed on the ground, none fell
    problems: tuple[str, ...]       # what was not safe, per vehicle ("sysid 2 still armed ...")
    ever_armed: bool                # any vehicle armed at all during the flight
    vehicles: int                   # vehicles seen in the tlogs

    @property
    def detail(self) -> str:
        """The problems as one line ("; "-separated), empty when safe."""
        return "; ".join(self.problems)


def vehicle_end_states(out_dir: Path) -> VehicleEndStates:
    """Judge the vehicles' end states from every ``mavlink-*.tlog`` in *out_dir*.

    No tlog at all is a problem (nothing to judge by).
    """
    from pymavlink import mavutil

    problems: list[str] = []
    ever_armed = False
    seen: set[int] = set()
    tlogs = sorted(Path(out_dir).glob("mavlink-*.tlog"))
    for path in tlogs:
        conn = mavutil.mavlink_connection(str(path))
        heights: dict[int, float] = {}
        armed: dict[int, bool] = {}
        try:
            while (m := conn.recv_match()) is not None:
                src = m.get_srcSystem()
                if src >= 250:
                    continue
                kind = m.get_type()
                if kind == "LOCAL_POSITION_NED":
                    heights[src] = -float(m.z)
                elif kind == "HEARTBEAT" and m.get_srcComponent() == 1:
                    now = bool(m.base_mode & _ARMED_BIT)
                    if armed.get(src) and not now and heights.get(src, 0.0) > AIRBORNE_M:
                        problems.append(f"sysid {src} disarmed {heights[src]:.1f} m up")
                    armed[src] = now
                    ever_armed = ever_armed or now
        finally:
            conn.close()
        for src, a in armed.items():
            seen.add(src)
            if a:
                problems.append(f"sysid {src} still armed at the end")
            elif heights.get(src, 0.0) > AIRBORNE_M:
                problems.append(f"sysid {src} ended {heights[src]:.1f} m up")
    if not tlogs:
        problems.append(f"no mavlink-*.tlog in {out_dir}")
    return VehicleEndStates(not problems, tuple(problems), ever_armed, len(seen))
