"""``python -m sim_bridge --bench``: speed factor and real-time vehicle capacity.

Set-up: the bridge runs in this process at 1 kHz physics with full onboard-link telemetry
(~430 messages per simulated second per vehicle) and the GCS link off.  A client *process*
binds every vehicle's offboard port, reads the vehicle clock from the ATTITUDE stamps in the
raw datagrams (no full MAVLink decode, so the client is not the bottleneck) and answers with
one SET_ATTITUDE_TARGET (hover thrust) per 10 ms of simulated time: 100 Hz of vehicle time.

1. Speed factor: 3 vehicles, unpaced (``speed=inf``) and lockstep on, so every 10 ms control
   period waits for each vehicle's setpoint: simulated seconds per wall second.
2. Capacity: unpaced, no lockstep, N vehicles; the largest N whose speed factor is >= 1 is the
   number of vehicles the machine sustains in real time.
"""

from __future__ import annotations

import argparse
import math
import socket
import struct
import subprocess
import sys
import time

from pymavlink.dialects.v20 import common as mavlink

from sim_bridge.bridge import MAX_CATCH_UP_WALL_S, SimBridge
from sim_bridge.config import BridgeConfig, free_udp_port_block

_ATTITUDE_ID = mavlink.MAVLINK_MSG_ID_ATTITUDE
_TIME_BOOT = struct.Struct("<I")


def _attitude_stamps_ms(datagram: bytes):
    """time_boot_ms of every MAVLink 2 ATTITUDE packet in a datagram (framing only, no CRC)."""
    i, n = 0, len(datagram)
    while i + 12 <= n:
        if datagram[i] != 0xFD:
            return
        length = datagram[i + 1]
        msg_id = datagram[i + 7] | (datagram[i + 8] << 8) | (datagram[i + 9] << 16)
        if msg_id == _ATTITUDE_ID and length >= 4:
            yield _TIME_BOOT.unpack_from(datagram, i + 10)[0]
        i += 12 + length + (13 if datagram[i + 2] & 1 else 0)


def run_client(remote_base: int, local_base: int, n: int, duration_s: float,
               period_ms: int = 10) -> None:
    """Client loop (runs in its own process): answer each vehicle's clock with setpoints."""
    import selectors
    sel = selectors.DefaultSelector()
    socks = []
    for i in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        s.bind(("127.0.0.1", remote_base + i))
        s.setblocking(False)
        sel.register(s, selectors.EVENT_READ, i)
        socks.append(s)
    encs = [mavlink.MAVLink(None, srcSystem=255, srcComponent=190) for _ in range(n)]
    next_ms = [0] * n
    print("ready", flush=True)          # sockets bound: the bridge may start
    targets = [("127.0.0.1", local_base + i) for i in range(n)]
    end = time.monotonic() + duration_s
    while time.monotonic() < end:
        for key, _ in sel.select(0.1):
            i = key.data
            s = socks[i]
            while True:
                try:
                    data = s.recv(65535)
                except BlockingIOError:
                    break
                for t_ms in _attitude_stamps_ms(data):
                    if t_ms >= next_ms[i]:
                        next_ms[i] = (t_ms // period_ms + 1) * period_ms
                        msg = mavlink.MAVLink_set_attitude_target_message(
                            t_ms, i + 1, 1, 0x07, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.5)
                        s.sendto(msg.pack(encs[i]), targets[i])
                        encs[i].seq = (encs[i].seq + 1) & 0xFF
    for s in socks:
        s.close()


def _measure(n: int, lockstep: bool, sim_s: float, warmup_s: float = 1.0,
             speed: float = math.inf) -> tuple[float, SimBridge]:
    local = free_udp_port_block(n)
    remote = free_udp_port_block(n, start=local + n + 13)
    cfg = BridgeConfig(n_vehicles=n, speed=speed, lockstep=lockstep, local_base_port=local,
                       remote_base_port=remote, gcs_remote_port=None, boot_ready_s=0.5)
    bridge = SimBridge(cfg)
    bridge.open()
    client = subprocess.Popen([sys.executable, "-m", "sim_bridge.bench", "--client", str(remote),
                               str(local), str(n), str(sim_s * 20 + 30)],
                              stdout=subprocess.PIPE, text=True)
    try:
        # Its imports take seconds on a loaded machine: start only once it listens.
        assert client.stdout is not None
        if client.stdout.readline().strip() != "ready":
            raise RuntimeError("sim_bridge bench client did not start")
        bridge.run(duration_s=warmup_s)                   # JIT, first setpoints
        t0, s0 = time.perf_counter(), bridge.t_s
        bridge.run(duration_s=sim_s)
        factor = (bridge.t_s - s0) / (time.perf_counter() - t0)
    finally:
        client.terminate()
        try:
            client.wait(2.0)
        except subprocess.TimeoutExpired:
            client.kill()
        bridge.close()
    return factor, bridge


def bench(sim_s: float = 10.0, max_vehicles: int = 200, out=print) -> dict:
    """Run both measurements; print and return the numbers."""
    out("sim_bridge bench: 1 kHz physics (RK4 + AIFTSMC inner loop), full onboard telemetry, "
        "client setpoints at 100 Hz of vehicle time")
    factor3, b3 = _measure(3, True, sim_s)
    st = b3.stats()["sysid1"]
    out(f"  3 vehicles, lockstep, unpaced : {factor3:6.1f}x real time "
        f"(setpoints accepted/vehicle {st.get('setpoints_accepted', 0)}, "
        f"lockstep timeouts {b3.lockstep_timeouts})")
    factor3_free, _ = _measure(3, False, sim_s)
    out(f"  3 vehicles, free-running      : {factor3_free:6.1f}x real time")
    # Capacity: speed factor ~ 1/N; bracket, then bisect on N.
    results = {}

    def factor(n: int) -> float:
        if n not in results:
            results[n], _ = _measure(n, False, min(sim_s, 4.0), warmup_s=0.5)
            out(f"  {n:3d} vehicles, free-running    : {results[n]:6.2f}x real time")
        return results[n]

    lo, hi = 3, None
    guess = max(4, int(factor3_free * 3 * 0.8))
    while hi is None:
        guess = min(guess, max_vehicles)
        if factor(guess) >= 1.0:
            lo = guess
            if guess >= max_vehicles:
                break
            guess = int(guess * 1.5) + 1
        else:
            hi = guess
    while hi is not None and hi - lo > max(1, lo // 20):
        mid = (lo + hi) // 2
        if factor(mid) >= 1.0:
            lo = mid
        else:
            hi = mid
    out(f"  vehicles sustained in real time: {lo}")
    paced, bp = _measure(lo, False, 5.0, warmup_s=0.5, speed=1.0)
    out(f"  check, {lo} vehicles paced at 1x: achieved {paced:.3f}x, "
        f"ticks > {MAX_CATCH_UP_WALL_S * 1e3:g} ms late (lag dropped): {bp.ticks_behind}")
    return {"speed_factor_3_lockstep": factor3, "speed_factor_3_free": factor3_free,
            "realtime_vehicles": lo, "factors": results, "paced_check": paced}


def main(argv: list[str] | None = None) -> int:
    """Run ``python -m sim_bridge.bench``: the plant benchmark, or with ``--client`` its client."""
    p = argparse.ArgumentParser(prog="python -m sim_bridge.bench")
    p.add_argument("--client", nargs=4, metavar=("REMOTE_BASE", "LOCAL_BASE", "N", "DURATION_S"))
    p.add_argument("--sim-seconds", type=float, default=10.0)
    args = p.parse_args(argv)
    if args.client:
        rb, lb, n, d = args.client
        run_client(int(rb), int(lb), int(n), float(d))
        return 0
    bench(args.sim_seconds)
    return 0


run_bench = bench      # name used by ``companion bench``

if __name__ == "__main__":
    sys.exit(main())
