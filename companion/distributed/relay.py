"""A UDP fan-out relay between companions, for ``companion fly --sitl --distributed``.

What mavlink-router does on the drones' network, small enough for one machine.

It binds one UDP port; every datagram that arrives is sent on to every *other* address that
has sent something (each companion's ``--peers udpout:127.0.0.1:PORT``).  Why a relay and not
``udpin``/``udpout`` pairs: a pymavlink ``udpin`` link answers only the last peer it heard and
forwards nothing, so three companions would need a full mesh of 6 links; one relay gives each
companion one link, as a router does on the real network.

Fault injection for the tests (``--drop SYSID@T0-T1``): nothing is delivered *to* the companion
with that system id while the leader's plan progress (its ``T_MISSION``, read from the
datagrams passing through) is in [T0, T1): a neighbour link dropped and restored by mission
time, repeatable whatever the machine's load.

    python -m companion.distributed.relay --port 14600 [--drop 3@8-10 --leader-sysid 1]
"""

from __future__ import annotations

import argparse
import json
import os
import select
import signal
import socket
import sys
from pathlib import Path

from companion.exit_codes import EXIT_USAGE
from companion.transport.mavlink_codec import Codec
from companion.transport.neighbour_exchange import COMPANION_COMPONENT_ID, T_MISSION_NAME


def parse_drop(text: str) -> tuple[int, float, float]:
    """``SYSID@T0-T1`` -> (sysid, t0, t1); ValueError naming the part that is wrong."""
    try:
        sid, span = text.split("@", 1)
        a, b = span.split("-", 1)
        out = (int(sid), float(a), float(b))
    except ValueError:
        raise ValueError(f"--drop {text!r}: expected SYSID@T0-T1, e.g. 3@8-10") from None
    if not out[1] < out[2]:
        raise ValueError(f"--drop {text!r}: T0 must be < T1")
    return out


class Relay:
    """The fan-out loop (module docstring); counters in :attr:`stats`."""

    def __init__(self, port: int, host: str = "127.0.0.1",
                 drop: tuple[int, float, float] | None = None, leader_sysid: int = 1) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))
        self.port = self.sock.getsockname()[1]
        self.peers: dict[tuple, int | None] = {}      # address -> system id heard from it
        self.drop = drop
        self.leader_sysid = leader_sysid
        self.leader_t_mission: float | None = None
        self.codec = Codec(0, 0)
        self.stats = {"received": 0, "forwarded": 0, "dropped_fault": 0, "peers": 0}
        self.stop = False

    def _dropping(self, sysid: int | None) -> bool:
        d = self.drop
        t = self.leader_t_mission
        return d is not None and sysid == d[0] and t is not None and d[1] <= t < d[2]

    def handle(self, data: bytes, addr) -> None:
        """Forward one datagram to every other peer (unless a drop holds for it)."""
        self.stats["received"] += 1
        for msg in self.codec.parse(data):
            if msg.get_srcComponent() != COMPANION_COMPONENT_ID:
                continue
            if self.peers.get(addr) is None:
                self.peers[addr] = msg.get_srcSystem()
            if (msg.get_type() == "NAMED_VALUE_FLOAT" and msg.get_srcSystem() == self.leader_sysid
                    and _text(msg.name) == T_MISSION_NAME):
                self.leader_t_mission = float(msg.value)
        self.peers.setdefault(addr, None)
        self.stats["peers"] = len(self.peers)
        for dst, sysid in self.peers.items():
            if dst == addr:
                continue
            if self._dropping(sysid):
                self.stats["dropped_fault"] += 1
                continue
            try:
                self.sock.sendto(data, dst)
                self.stats["forwarded"] += 1
            except OSError:
                pass                    # a peer gone: it is still listed, harmless

    def run(self, parent_pid: int | None = None) -> None:
        """Relay until :attr:`stop` is set or the parent process is gone."""
        while not self.stop:
            r, _, _ = select.select([self.sock], [], [], 0.5)
            if r:
                while True:
                    try:
                        data, addr = self.sock.recvfrom(65535, socket.MSG_DONTWAIT)
                    except (BlockingIOError, InterruptedError):
                        break
                    except ConnectionRefusedError:
                        continue
                    self.handle(data, addr)
            if parent_pid is not None and os.getppid() != parent_pid:
                return                  # the launcher is gone: do not outlive it


def _text(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).rstrip("\x00")


def main(argv=None) -> int:
    """Run the relay process (``python -m companion.distributed.relay``)."""
    ap = argparse.ArgumentParser(prog="python -m companion.distributed.relay")
    ap.add_argument("--port", type=int, default=0)
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--drop", default=None, metavar="SYSID@T0-T1")
    ap.add_argument("--leader-sysid", type=int, default=1)
    ap.add_argument("--ready-file", type=Path, default=None)
    ap.add_argument("--stats-file", type=Path, default=None)
    ap.add_argument("--parent-pid", type=int, default=None)
    a = ap.parse_args(argv)
    try:
        drop = parse_drop(a.drop) if a.drop else None
    except ValueError as exc:
        print(f"relay: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    relay = Relay(a.port, a.host, drop, a.leader_sysid)

    def _stop(signum, frame) -> None:
        relay.stop = True

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, signal.SIG_IGN)    # the launcher stops it, after the landing
    if a.ready_file is not None:
        a.ready_file.write_text(json.dumps({"port": relay.port}))
    print(f"relay on {a.host}:{relay.port}" + (f", drop {a.drop}" if a.drop else ""),
          flush=True)
    try:
        relay.run(a.parent_pid)
    finally:
        if a.stats_file is not None:
            a.stats_file.write_text(json.dumps(relay.stats))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
