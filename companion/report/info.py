"""What the report needs to know about a mission, independent of the mission loader.

The CLI builds a :class:`MissionInfo` from the loaded ``Mission``; the metrics and plots
read only this and the log, so the report can be tested (and re-run on an old CSV)
without the rest of the stack.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from companion.obstacle import Obstacle


@dataclass(frozen=True, slots=True)
class MissionInfo:
    """Mission facts used by metrics and plots (SI units, ENU world frame).

    Attributes
    ----------
    field_boundary_enu_m
        Field polygon vertices ``(K, 2)`` [m; ENU x, y], not closed (first != last).
    obstacles
        Cylinder obstacles.
    vehicle_ids, leader_id
        Vehicle ids (log ``vehicle`` column values) and which one is the leader.
    swath_width_m
        Spray swath width of one vehicle [m] (full width, centred on its track).
    max_thrust_per_motor_n
        Motor thrust limit T_max [N]; the collective limit is ``4 * T_max``.
    takeoff_end_s, landing_start_s
        Planned phase times [s] (optional; only drawn in the plots).
    transient_s
        Initial transient excluded from formation/tracking RMS, max and chattering [s].
    receive_weights
        The formation graph, ``{follower_id: {source_id: weight}}`` (the mission's
        ``formation.receive_from``: ``b_i`` for the leader as source, ``a_ij`` otherwise);
        every follower needs a row.  The metrics recompute eq. (11) from it.
    """

    field_boundary_enu_m: tuple[tuple[float, float], ...]
    obstacles: tuple[Obstacle, ...]
    vehicle_ids: tuple[str, ...]
    leader_id: str
    swath_width_m: float
    max_thrust_per_motor_n: float
    takeoff_end_s: float | None = None
    landing_start_s: float | None = None
    name: str = ""
    transient_s: float = 10.0
    tilt_clamp_rad: float = math.nan   # control.max_tilt_deg: clamp of the commanded tilt
    extra: dict = field(default_factory=dict, compare=False)  # free-form, e.g. control rate
    # holes of the field [m; ENU]: no-fly, no-spray, not part of the sprayable area
    holes_enu_m: tuple[tuple[tuple[float, float], ...], ...] = ()
    # True when the mission commands the spray per vehicle (a spray section): then spraying
    # outside the sprayable area is a checked failure
    spray_gated: bool = False
    receive_weights: Mapping[str, Mapping[str, float]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        b = tuple((float(x), float(y)) for x, y in np.asarray(self.field_boundary_enu_m, float))
        if len(b) >= 2 and b[0] == b[-1]:
            b = b[:-1]
        if len(b) < 3:
            raise ValueError(f"field_boundary_enu_m needs >= 3 vertices, got {len(b)}")
        object.__setattr__(self, "field_boundary_enu_m", b)
        object.__setattr__(self, "vehicle_ids", tuple(str(v) for v in self.vehicle_ids))
        obs = tuple(o if isinstance(o, Obstacle) else Obstacle(*o) for o in self.obstacles)
        object.__setattr__(self, "obstacles", obs)
        object.__setattr__(self, "holes_enu_m", tuple(
            tuple((float(x), float(y)) for x, y in np.asarray(h, float)) for h in self.holes_enu_m))
        if self.leader_id not in self.vehicle_ids:
            raise ValueError(f"leader_id {self.leader_id!r} not in vehicle_ids {self.vehicle_ids}")
        if not self.swath_width_m > 0 or not self.max_thrust_per_motor_n > 0:
            raise ValueError("swath_width_m and max_thrust_per_motor_n must be > 0")
        object.__setattr__(self, "receive_weights", self._checked_graph())

    def _checked_graph(self) -> dict[str, dict[str, float]]:
        ids = self.vehicle_ids
        graph = {str(f): {str(s): float(w) for s, w in dict(row).items()}
                 for f, row in dict(self.receive_weights).items()}
        for fid, row in graph.items():
            if fid not in self.follower_ids:
                raise ValueError(f"receive_weights[{fid!r}]: not a follower {self.follower_ids}")
            for src, w in row.items():
                if src not in ids or src == fid:
                    raise ValueError(f"receive_weights[{fid!r}][{src!r}]: source must be another"
                                     f" vehicle of {ids}")
                if not (math.isfinite(w) and w > 0.0):
                    raise ValueError(f"receive_weights[{fid!r}][{src!r}]: weight must be finite"
                                     f" and > 0, got {w}")
        missing = [f for f in self.follower_ids if not graph.get(f)]
        if missing:
            raise ValueError(f"receive_weights: followers {missing} have no graph row (the "
                             "metrics recompute eq. (11) from the graph)")
        return graph

    @property
    def boundary_array(self) -> np.ndarray:
        """Field polygon as a ``(K, 2)`` float array [m; ENU]."""
        return np.asarray(self.field_boundary_enu_m, dtype=float)

    @property
    def hole_arrays(self) -> list[np.ndarray]:
        """Holes as ``(M, 2)`` float arrays [m; ENU]."""
        return [np.asarray(h, dtype=float) for h in self.holes_enu_m]

    @property
    def follower_ids(self) -> tuple[str, ...]:
        """All vehicle ids except the leader, in order."""
        return tuple(v for v in self.vehicle_ids if v != self.leader_id)


def mission_info_from_mission(mission, *, takeoff_end_s: float | None = None,
                              landing_start_s: float | None = None) -> MissionInfo:
    """Build a :class:`MissionInfo` from a loaded ``companion.mission`` ``Mission``.

    Duck-typed (reads ``field``, ``obstacles``, ``vehicles``, ``vehicle_model``, ``timing``,
    ``formation``)
    so that the report does not import the mission package.
    """
    leader = next(v.id for v in mission.vehicles if v.role == "leader")
    return MissionInfo(
        field_boundary_enu_m=tuple(tuple(p) for p in mission.field.boundary_enu_m),
        obstacles=tuple(mission.obstacles),
        vehicle_ids=tuple(v.id for v in mission.vehicles),
        leader_id=leader,
        swath_width_m=float(mission.field.swath_width_m),
        max_thrust_per_motor_n=float(mission.vehicle_model.max_thrust_per_motor_n),
        takeoff_end_s=takeoff_end_s,
        landing_start_s=landing_start_s,
        name=str(mission.name),
        transient_s=float(getattr(mission.timing, "transient_s", 10.0)),
        tilt_clamp_rad=math.radians(float(mission.control.max_tilt_deg)),
        holes_enu_m=tuple(tuple(h) for h in getattr(mission.field, "holes_enu_m", ())),
        spray_gated=getattr(mission, "spray", None) is not None,
        receive_weights=mission.formation.receive_map(),
    )
