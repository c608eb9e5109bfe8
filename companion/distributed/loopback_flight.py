"""The distributed law with the network in the loop, deterministic, against the in-process plant.

One `VehiclePilot` per vehicle, exchanging over real MAVLink bytes on loopback UDP.

Every tick each companion encodes its message (`neighbour_exchange`, its own system id,
component 191) and sends the bytes on a UDP socket to every other companion's socket; each
receiver parses what arrives into its `ExchangeReceiver` and flies from what it has heard.
Faults are applied on the wire, by mission time (so runs are repeatable):

* ``delay_s``: every datagram is handed to the socket ``delay_s`` after it was produced
  (rounded to whole ticks);
* ``drop``: ``{vehicle_id: (t_from_s, t_to_s)}``: nothing reaches that vehicle in the window;
* ``kill``: ``{vehicle_id: t_s}``: that companion stops at ``t_s`` (no step, no message); its
  PX4 holds the last setpoint for ``offboard_loss_s`` (COM_OF_LOSS_T) and then lands
  (COM_OBL_RC_ACT = Land), modelled as PX4's Land does it: brake to zero horizontal speed,
  descend at 0.7 m/s (MPC_LAND_SPEED), at the last heading.

The exchange runs every ``exchange_every`` control ticks (default 2: 50 Hz at 100 Hz control,
what docs/deployment.md recommends for a Wi-Fi mesh).  A companion that decides to land
(``VehiclePilot`` mode ``land``) gets the same descent.

Used by the fault and delay tests and the delay table in docs/deployment.md
(``python -m companion.distributed.loopback_flight``).
"""

from __future__ import annotations

import argparse
import select
import socket
import sys
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from companion.distributed.vehicle_pilot import (
    DEFAULT_LAND_AFTER_S,
    DEFAULT_MAX_NEIGHBOUR_AGE_S,
    LAND,
    VehiclePilot,
)
from companion.formation.agent import AgentState, NeighbourMessage
from companion.formation.position import thrust_attitude_from_accel
from companion.mission.schema import Mission
from companion.plan import FlightPlan, build_flight_plan
from companion.plant import fleet_for
from companion.recording import TickRecorder
from companion.report.log import TickLog
from companion.transport.mavlink_codec import Codec
from companion.transport.neighbour_exchange import (
    COMPANION_COMPONENT_ID,
    ExchangeDecodeError,
    ExchangeReceiver,
    encode_neighbour_message,
)
from companion.velocity_blend import VelocityBlend

#: Fleet time of mission time 0 [s] (stamps are uint32 ms of fleet time, never negative).
FLEET_EPOCH_S = 1000.0


@dataclass
class LoopbackResult:
    """The log, the plan, and per vehicle its modes' first times and its land request."""

    log: TickLog
    plan: FlightPlan
    hold_started_s: dict[str, float] = field(default_factory=dict)
    hold_ended_s: dict[str, float] = field(default_factory=dict)
    land_requested_s: dict[str, float] = field(default_factory=dict)
    datagrams: int = 0
    decode_errors: list[str] = field(default_factory=list)


class _Wire:
    """Loopback UDP sockets, one per companion; sends are queued by mission time."""

    def __init__(self, ids) -> None:
        self.ids = tuple(ids)
        self.socks = {}
        for vid in self.ids:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            self.socks[vid] = s
        self.tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.queue: deque[tuple[float, str, bytes]] = deque()
        self.sent = 0

    def post(self, due_s: float, dst: str, data: bytes) -> None:
        self.queue.append((due_s, dst, data))

    def deliver(self, t_s: float, blocked) -> dict[str, list[bytes]]:
        """Send every datagram due by ``t_s`` and read them back from the receivers' sockets.

        A datagram whose receiver is blocked is not sent; the read waits until all arrived
        (loopback, 1 s cap).
        """
        expect = {vid: 0 for vid in self.ids}
        while self.queue and self.queue[0][0] <= t_s + 1e-9:
            _, dst, data = self.queue.popleft()
            if blocked(dst):
                continue
            self.tx.sendto(data, self.socks[dst].getsockname())
            expect[dst] += 1
            self.sent += 1
        got: dict[str, list[bytes]] = {vid: [] for vid in self.ids}
        for vid, n in expect.items():
            s = self.socks[vid]
            while len(got[vid]) < n:
                r, _, _ = select.select([s], [], [], 1.0)
                if not r:
                    raise RuntimeError(f"loopback UDP to {vid}: {len(got[vid])} of {n} "
                                       "datagrams arrived within 1 s")
                got[vid].append(s.recv(65535))
        return got

    def close(self) -> None:
        for s in (*self.socks.values(), self.tx):
            s.close()


def fly_loopback(mission: Mission, *, delay_s: float = 0.0, drop=None, kill=None,
                 duration_s: float | None = None, exchange_every: int = 2,
                 offboard_loss_s: float = 0.5,
                 max_neighbour_age_s: float = DEFAULT_MAX_NEIGHBOUR_AGE_S,
                 land_after_s: float = DEFAULT_LAND_AFTER_S) -> LoopbackResult:
    """Fly ``mission`` with one `VehiclePilot` per vehicle (module docstring)."""
    drop = dict(drop or {})
    kill = dict(kill or {})
    if exchange_every < 1:
        raise ValueError(f"exchange_every must be >= 1, got {exchange_every}")
    plan = build_flight_plan(mission)
    ids = tuple(v.id for v in mission.vehicles)
    sysid = {v.id: v.mavlink.system_id for v in mission.vehicles}
    for what, d in (("drop", drop), ("kill", kill)):
        unknown = sorted(set(d) - set(ids))
        if unknown:
            raise ValueError(f"{what}: unknown vehicle(s) {unknown} (vehicles: {list(ids)})")
    pilots = {vid: VehiclePilot(mission, vid, plan, max_neighbour_age_s=max_neighbour_age_s,
                                land_after_s=land_after_s) for vid in ids}
    codecs = {vid: Codec(sysid[vid], COMPANION_COMPONENT_ID) for vid in ids}
    parsers = {vid: Codec(0, 0) for vid in ids}
    receivers = {vid: ExchangeReceiver({s: v for v, s in sysid.items() if v != vid})
                 for vid in ids}
    fleet = fleet_for(mission)
    rate = float(mission.control.rate_hz)
    n_sub = int(round(fleet.physics_rate_hz / rate))
    dt = n_sub / fleet.physics_rate_hz
    delay_ticks = int(round(delay_s / dt))
    n = len(ids)
    vm = mission.vehicle_model
    end = plan.end_s + 5.0 if duration_s is None else float(duration_s)
    recorder = TickRecorder(ids, pilots[ids[0]].leader_id,
                            [(o.center_enu_m[0], o.center_enu_m[1], o.radius_m, o.height_m)
                             for o in mission.obstacles],
                            4.0 * vm.max_thrust_per_motor_n,
                            capacity_ticks=int(end / dt) + 16)
    blend = VelocityBlend(n, mission.control.velocity_blend_omega_rad_s)
    wire = _Wire(ids)
    result = LoopbackResult(recorder.log, plan)

    def blocked_at(t):
        return lambda dst: dst in drop and drop[dst][0] <= t < drop[dst][1]

    def states(t, rows):
        return {vid: AgentState(t, rows[i, 0:3].tolist(), rows[i, 3:6].tolist(),
                                rows[i, 6:9].tolist()) for i, vid in enumerate(ids)}

    def broadcast(t, src, msg: NeighbourMessage):
        data = b"".join(codecs[src].encode(s)
                        for s in encode_neighbour_message(FLEET_EPOCH_S + t, msg))
        for dst in ids:
            if dst != src:
                wire.post(t + delay_ticks * dt, dst, data)

    def heard(vid) -> dict[str, NeighbourMessage]:
        out = {}
        for src, r in receivers[vid].latest.items():
            m = r.message
            out[src] = NeighbourMessage(src, m.t_s - FLEET_EPOCH_S, m.pos_enu_m, m.vel_enu_m_s,
                                        m.acc_enu_m_s2, m.offset_enu_m, m.offset_vel,
                                        m.offset_acc)
        return out

    try:
        rows = fleet.estimates.copy()
        rows[:, 3:6] = blend.update(0.0, rows[:, 0:3], rows[:, 3:6])
        st0 = states(0.0, rows)
        # before the start: every companion's initial message goes out and arrives
        for vid in ids:
            p = pilots[vid]
            broadcast(0.0, vid, p.agent.initial_message(0.0, st0[vid], (
                (0, 0, 0), (0, 0, 0), (0, 0, 0), (0, 0, 0), (0, 0, 0), (0, 0, 0), 0.0)))
        errors = result.decode_errors
        _receive(wire.deliver(delay_ticks * dt, lambda d: False), parsers, receivers, errors)
        for vid in ids:
            pilots[vid].reset(0.0, st0[vid], heard(vid))
        landing = {vid: False for vid in ids}
        outputs: dict = {}
        k = 0
        while True:
            t = k * dt
            if t > end + 1e-9:
                break
            rows = fleet.estimates.copy()
            rows[:, 3:6] = blend.update(t, rows[:, 0:3], rows[:, 3:6])
            st = states(t, rows)
            if k > 0:
                _receive(wire.deliver(t, blocked_at(t)), parsers, receivers, errors)
            for i, vid in enumerate(ids):
                if vid in kill and t >= kill[vid]:
                    if t >= kill[vid] + offboard_loss_s:
                        landing[vid] = True          # PX4's offboard-loss Land
                    c = outputs[vid].command         # PX4 holds the last setpoint
                else:
                    step = pilots[vid].step(t, st[vid], heard(vid))
                    outputs[vid] = step.output
                    _note_mode(result, vid, t, step.mode)
                    if step.mode == LAND:
                        landing[vid] = True
                    if k % exchange_every == 0:
                        broadcast(t, vid, step.output.message)
                    c = step.output.command
                if landing[vid]:     # PX4 flies Land
                    thrust, euler = land_setpoint(rows[i], c.euler_d_rad[2], vm.mass_kg)
                    fleet.set_setpoint(i, thrust, euler)
                else:
                    fleet.set_setpoint(i, c.thrust_n, np.asarray(c.euler_d_rad))
            recorder.record(t, plan.phase(t), np.zeros(n, dtype=bool), rows[:, 0:9], outputs)
            fleet.step(n_sub)
            k += 1
    finally:
        wire.close()
    result.datagrams = wire.sent
    return result


def land_setpoint(row, yaw_rad: float, mass_kg: float, g: float = 9.81):
    """Return PX4's Land as an attitude/thrust setpoint.

    It brakes horizontally (1/s), descends at 0.7 m/s (MPC_LAND_SPEED), motors off below 5 cm.
    """
    if row[2] < 0.05:
        return 0.0, np.array([0.0, 0.0, yaw_rad])
    a = np.array([-1.0 * row[3], -1.0 * row[4], 1.5 * (-0.7 - row[5])])
    h = float(np.hypot(a[0], a[1]))
    if h > 2.0:
        a[0:2] *= 2.0 / h
    thrust, roll, pitch = thrust_attitude_from_accel((float(a[0]), float(a[1]), float(a[2])),
                                                     float(yaw_rad), mass_kg, g)
    return thrust, np.array([roll, pitch, yaw_rad])


def _receive(got, parsers, receivers, errors: list[str]) -> None:
    """Parse what each companion received into its receiver.

    A message it cannot use is dropped and its error kept (a peer's bad message must not stop
    this companion).
    """
    for vid, chunks in got.items():
        for data in chunks:
            for msg in parsers[vid].parse(data):
                try:
                    receivers[vid].feed(msg)
                except ExchangeDecodeError as exc:
                    errors.append(f"{vid}: {exc}")


def _note_mode(result: LoopbackResult, vid: str, t: float, mode: str) -> None:
    if mode != "ok" and vid not in result.hold_started_s:
        result.hold_started_s[vid] = t
    if mode == "ok" and vid in result.hold_started_s and vid not in result.hold_ended_s:
        result.hold_ended_s[vid] = t
    if mode == LAND and vid not in result.land_requested_s:
        result.land_requested_s[vid] = t


def flight_metrics(mission: Mission, result: LoopbackResult):
    """Compute the usual metrics (companion.report.metrics) of a loopback flight."""
    from companion.report.info import mission_info_from_mission
    from companion.report.metrics import compute_metrics

    info = mission_info_from_mission(mission, takeoff_end_s=result.plan.takeoff_end_s,
                                     landing_start_s=result.plan.landing_start_s)
    return compute_metrics(result.log.to_arrays(), info)


def formation_rms(metrics) -> dict[str, float]:
    """Each follower's 3-D formation RMS [m] (root of the sum of its per-axis RMS^2)."""
    return {vid: float(np.sqrt(sum(s.rms_m ** 2 for s in metrics.formation[vid].values())))
            for vid in metrics.follower_ids}


def slot_error_rms(mission: Mission, result: LoopbackResult, after_s: float) -> dict[str, float]:
    """Return each follower's RMS of |pos - pos_leader - offset| [m] after ``after_s``.

    3-D, from the logged positions: the geometry actually flown, not the controller's own
    error.
    """
    from companion.report.metrics import align_fleet

    ids = tuple(v.id for v in mission.vehicles)
    leader = next(v.id for v in mission.vehicles if v.role == "leader")
    al = align_fleet(result.log.to_arrays(), ids)
    win = al.t_s > after_s
    off = {o.vehicle_id: np.asarray(o.offset_enu_m) for o in mission.formation.offsets}
    lead = al.pos_enu_m[win, ids.index(leader)]
    return {vid: float(np.sqrt(np.mean(np.sum(
        (al.pos_enu_m[win, ids.index(vid)] - lead - off[vid]) ** 2, axis=1))))
        for vid in ids if vid != leader}


def main(argv=None) -> int:
    """Delay table: per follower the formation RMS (metrics) and the slot error RMS."""
    from companion.mission.load import load_mission

    ap = argparse.ArgumentParser(prog="python -m companion.distributed.loopback_flight")
    ap.add_argument("mission")
    ap.add_argument("--delays-ms", default="0,50,100,150,200")
    ap.add_argument("--duration-s", type=float, default=None)
    ap.add_argument("--slot-after-s", type=float, default=10.0)
    a = ap.parse_args(argv)
    mission = load_mission(a.mission)
    fol = [v.id for v in mission.vehicles if v.role != "leader"]
    print("| delay [ms] | " + " | ".join(f"{v} formation RMS [m]" for v in fol) + " | "
          + " | ".join(f"{v} slot error RMS [m]" for v in fol) + " | min separation [m] |")
    print("|---|" + "---|" * (2 * len(fol) + 1))
    for d in (float(x) for x in a.delays_ms.split(",")):
        r = fly_loopback(mission, delay_s=d / 1000.0, duration_s=a.duration_s)
        m = flight_metrics(mission, r)
        rms = formation_rms(m)
        slot = slot_error_rms(mission, r, a.slot_after_s)
        print(f"| {d:.0f} | " + " | ".join(f"{rms[v]:.3f}" for v in fol) + " | "
              + " | ".join(f"{slot[v]:.3f}" for v in fol) + f" | {m.min_separation_m:.2f} |")
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
