"""A companion's link to the other companions (``--peers URL``).

It carries the neighbour exchange on a real MAVLink connection, from the vehicle's system id
and component 191.

The building block of the per-vehicle companion process (not built yet, docs/deployment.md
section 8): it publishes this vehicle's neighbour message (and, on the leader, the plan
progress), and collects what the other companions publish.  ``URL`` is any `MavLink`
connection string: usually ``udpout:ROUTER:PORT`` to a mavlink-router that forwards between
all companions (a plain ``udpin`` link replies to every peer it has heard, but forwards
nothing between them).
"""

from __future__ import annotations

from companion.formation.agent import NeighbourMessage
from companion.mission.schema import Mission
from companion.transport.link import MavLink
from companion.transport.neighbour_exchange import (
    COMPANION_COMPONENT_ID,
    ExchangeDecodeError,
    ExchangeReceiver,
    encode_land_all,
    encode_neighbour_message,
    encode_plan_progress,
)


class PeerExchange:
    """One vehicle's side of the exchange on one MAVLink link (module docstring)."""

    def __init__(self, mission: Mission, vehicle_id: str, url: str, *,
                 tlog_path=None) -> None:
        sysids = {v.id: v.mavlink.system_id for v in mission.vehicles}
        if vehicle_id not in sysids:
            raise ValueError(f"--vehicle {vehicle_id!r} is not in the mission "
                             f"(vehicles: {list(sysids)})")
        self.vehicle_id = vehicle_id
        self.link = MavLink(url, source_system=sysids[vehicle_id],
                            source_component=COMPANION_COMPONENT_ID, tlog_path=tlog_path)
        self.receiver = ExchangeReceiver({s: v for v, s in sysids.items() if v != vehicle_id})
        self.decode_errors: list[str] = []

    def connect(self) -> "PeerExchange":
        """Open the MAVLink connection; return self."""
        self.link.connect()
        return self

    def close(self) -> None:
        """Close the MAVLink connection."""
        self.link.close()

    def publish(self, stamp_s: float, msg: NeighbourMessage) -> None:
        """Send this vehicle's message stamped at fleet time ``stamp_s`` [s]."""
        if msg.vehicle_id != self.vehicle_id:
            raise ValueError(f"{self.vehicle_id}: will not publish a message of "
                             f"{msg.vehicle_id!r}")
        for spec in encode_neighbour_message(stamp_s, msg):
            self.link.send(spec)

    def publish_progress(self, stamp_s: float, mission_t_s: float, phase: str) -> None:
        """Send the leader's plan progress (mission time and phase at fleet time ``stamp_s``)."""
        for spec in encode_plan_progress(stamp_s, mission_t_s, phase):
            self.link.send(spec)

    def land_all(self) -> None:
        """Broadcast "land all"."""
        self.link.send(encode_land_all())

    def poll(self) -> list[str]:
        """Read what arrived; return the vehicles whose message completed.

        A message this companion cannot use is dropped and its error kept in
        ``decode_errors``.
        """
        done = []
        for msg in self.link.poll():
            try:
                vid = self.receiver.feed(msg)
            except ExchangeDecodeError as exc:
                self.decode_errors.append(str(exc))
                continue
            if vid is not None:
                done.append(vid)
        return done

    def heard(self, mission_start_fleet_s: float) -> dict[str, NeighbourMessage]:
        """Return the latest complete message of every vehicle heard, ``t_s`` in mission time.

        Mission time is the fleet stamp minus the fleet time at which the mission started.
        """
        out = {}
        for vid, r in self.receiver.latest.items():
            m = r.message
            out[vid] = NeighbourMessage(vid, r.stamp_s - mission_start_fleet_s, m.pos_enu_m,
                                        m.vel_enu_m_s, m.acc_enu_m_s2, m.offset_enu_m,
                                        m.offset_vel, m.offset_acc)
        return out
