"""UDP link-fault proxy between a MAVLink client (the companion) and the vehicles.

The vehicles are sim_bridge or PX4 SITL.  Faults: loss, latency + jitter, reordering,
duplication, loss bursts, outages, one-way faults, and a vehicle "reboot" (its time_boot_ms
restarts, through sim_bridge's control port).

Layout, per vehicle i: the vehicle sends to ``listen_base + i`` (where the client would have
listened); the proxy forwards that to ``target_host:target_base + i`` (where the client now
listens) from a socket of its own, and forwards what the client answers back to the address the
vehicle sent from.  *down* is vehicle -> client (telemetry), *up* is client -> vehicle
(setpoints, commands).  Faults act on whole datagrams (sim_bridge packs a tick's telemetry into
one).  Their times and durations are vehicle time: with ``speed`` K (the plant's ``--speed``)
a 20 ms latency is 20 ms / K of wall time and an outage at 40 s comes 40 s / K after the start,
so a row of the fault table means the same flight at any speed.

Per direction, in this order: an outage window or a loss burst drops everything; otherwise a
datagram is lost with ``loss_pct``; a kept one is delayed by ``latency_ms`` plus a uniform
``[0, jitter_ms]`` while keeping the order (a radio's FIFO: jitter alone never reorders); with
``reorder_pct`` it is instead held back until ``reorder_depth`` later datagrams have gone (at most
``reorder_max_hold_ms``); with ``duplicate_pct`` it is sent twice.  Every decision comes from a
random generator seeded from (``seed``, vehicle, direction), so one packet sequence always meets
the same faults.

Spec strings (``--faults`` here, ``companion fly --sitl --link-faults``): comma-separated
``key=value``, a key applies to both directions unless prefixed ``up.`` or ``down.``::

    loss=5            % of datagrams lost            latency=20     ms added
    jitter=20         ms, uniform, order kept        reorder=2      % held back ...
    reorder_depth=2   ... behind this many           dup=1          % sent twice
    burst=10/0.5      every ~10 s (exponential) all lost for 0.5 s
    outage=30+2       all lost from 30 s after start, for 2 s (repeatable)
    reboot=40@1/0.5   at 40 s, vehicle index 1 reboots, silent 0.5 s (repeatable; both-way)
    seed=3

e.g. ``loss=5,jitter=20`` or ``down.loss=30`` (one-way) or ``outage=25+3,reboot=40@0``.
"""

from __future__ import annotations

import argparse
import heapq
import itertools
import json
import math
import os
import random
import selectors
import signal
import socket
import sys
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Callable

from sim_bridge.background import BackgroundLoop

DIRECTIONS = ("up", "down")


@dataclass(frozen=True)
class LinkFaults:
    """The faults of one direction (see module docstring)."""

    loss_pct: float = 0.0
    latency_ms: float = 0.0
    jitter_ms: float = 0.0
    reorder_pct: float = 0.0
    reorder_depth: int = 2
    reorder_max_hold_ms: float = 200.0
    duplicate_pct: float = 0.0
    burst_every_s: float = 0.0          # 0: no bursts
    burst_s: float = 0.0
    outages: tuple[tuple[float, float], ...] = ()   # (start, length) [s since proxy start]

    def __post_init__(self) -> None:
        for name in ("loss_pct", "reorder_pct", "duplicate_pct"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 100.0):
                raise ValueError(f"{name} = {v!r}: must be a percentage in [0, 100]")
        for name in ("latency_ms", "jitter_ms", "reorder_max_hold_ms", "burst_every_s",
                     "burst_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} = {v!r}: must be >= 0")
        if self.reorder_depth < 1:
            raise ValueError(f"reorder_depth = {self.reorder_depth}: must be >= 1")
        if (self.burst_every_s > 0) != (self.burst_s > 0):
            raise ValueError("burst needs both the mean interval and the length (burst=EVERY/LEN)")
        for start, length in self.outages:
            if not (math.isfinite(start) and start >= 0 and math.isfinite(length) and length > 0):
                raise ValueError(f"outage {start}+{length}: start >= 0 and length > 0 [s]")

    @property
    def clean(self) -> bool:
        """Whether these are no faults at all (every field at its default)."""
        return self == LinkFaults()


@dataclass(frozen=True)
class Reboot:
    """At ``at_s`` (since proxy start) vehicle ``vehicle`` reboots, silent for ``silent_s``."""

    at_s: float
    vehicle: int
    silent_s: float = 0.5


@dataclass(frozen=True)
class FaultSpec:
    """Both directions' faults, the reboots, and the seed."""

    up: LinkFaults = LinkFaults()
    down: LinkFaults = LinkFaults()
    reboots: tuple[Reboot, ...] = ()
    seed: int = 0
    text: str = ""                      # the spec string it was parsed from, if any

    def direction(self, name: str) -> LinkFaults:
        """Return the faults of direction ``name`` ("up" or "down")."""
        return self.up if name == "up" else self.down


# --- spec strings -------------------------------------------------------------------------------

_KEYS = {"loss": "loss_pct", "latency": "latency_ms", "jitter": "jitter_ms",
         "reorder": "reorder_pct", "reorder_depth": "reorder_depth", "dup": "duplicate_pct",
         "burst": None, "outage": None}
_UNITS = {"loss_pct": "%", "reorder_pct": "%", "duplicate_pct": "%", "latency_ms": "ms",
          "jitter_ms": "ms"}


def _number(text: str, unit: str, item: str) -> float:
    t = text.strip()
    if unit and t.endswith(unit):
        t = t[:-len(unit)]
    try:
        v = float(t)
    except ValueError:
        raise ValueError(f"{item!r}: {text!r} is not a number"
                         + (f" (in {unit})" if unit else "")) from None
    if not math.isfinite(v):
        raise ValueError(f"{item!r}: {text!r} is not finite")
    return v


def parse_fault_spec(text: str) -> FaultSpec:
    """Parse a spec string (module docstring); ``ValueError`` names the offending item."""
    per: dict[str, dict] = {"up": {}, "down": {}}
    outages: dict[str, list] = {"up": [], "down": []}
    reboots: list[Reboot] = []
    seed = 0
    for raw in text.split(","):
        item = raw.strip()
        if not item:
            continue
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not value.strip():
            raise ValueError(f"{item!r}: expected key=value")
        if key == "seed":
            try:
                seed = int(value)
            except ValueError:
                raise ValueError(f"{item!r}: the seed is an integer") from None
            continue
        if key == "reboot":
            try:
                at, _, rest = value.partition("@")
                veh, _, silent = rest.partition("/")
                reboots.append(Reboot(_number(at, "s", item), int(veh),
                                      _number(silent, "s", item) if silent else 0.5))
            except ValueError as exc:
                raise ValueError(f"{item!r}: expected reboot=T@VEHICLE[/SILENT_S] ({exc})") \
                    from None
            continue
        dirs: tuple[str, ...] = DIRECTIONS
        if "." in key:
            d, _, key = key.partition(".")
            if d not in DIRECTIONS:
                raise ValueError(f"{item!r}: direction {d!r} must be up or down")
            dirs = (d,)
        if key not in _KEYS:
            raise ValueError(f"{item!r}: unknown fault {key!r} (known: "
                             f"{', '.join(list(_KEYS) + ['reboot', 'seed'])})")
        for d in dirs:
            if key == "burst":
                every, slash, length = value.partition("/")
                if not slash:
                    raise ValueError(f"{item!r}: expected burst=EVERY_S/LENGTH_S")
                per[d]["burst_every_s"] = _number(every, "s", item)
                per[d]["burst_s"] = _number(length, "s", item)
            elif key == "outage":
                start, plus, length = value.partition("+")
                if not plus:
                    raise ValueError(f"{item!r}: expected outage=START_S+LENGTH_S")
                outages[d].append((_number(start, "s", item), _number(length, "s", item)))
            elif key == "reorder_depth":
                per[d]["reorder_depth"] = int(_number(value, "", item))
            else:
                name = str(_KEYS[key])          # burst and outage were handled above
                per[d][name] = _number(value, _UNITS.get(name, ""), item)
    try:
        up = LinkFaults(**per["up"], outages=tuple(outages["up"]))
        down = LinkFaults(**per["down"], outages=tuple(outages["down"]))
        for r in reboots:
            if r.vehicle < 0 or r.at_s < 0 or r.silent_s < 0:
                raise ValueError(f"reboot {r.at_s}@{r.vehicle}: time, vehicle index and "
                                 "silence must be >= 0")
    except ValueError as exc:
        raise ValueError(f"fault spec {text!r}: {exc}") from None
    return FaultSpec(up, down, tuple(sorted(reboots, key=lambda r: r.at_s)), seed, text)


# --- the decisions (pure: a time series in, delays out) -----------------------------------------

@dataclass
class Decision:
    """What happens to one datagram.

    ``delays_s`` per copy sent (empty: lost), ``hold`` (held back behind this many later
    datagrams; 0: not reordered), and why it was lost.
    """

    delays_s: list[float] = field(default_factory=list)
    hold: int = 0
    lost: str | None = None


class DirectionModel:
    """The fault decisions of one direction of one vehicle's link."""

    def __init__(self, faults: LinkFaults, seed: int) -> None:
        self.f = faults
        self.rng = random.Random(seed)
        self._fifo_s = -math.inf            # release time of the previous datagram
        self._burst_start = self._burst_end = math.inf
        if faults.burst_every_s > 0:
            self._burst_start = self.rng.expovariate(1.0 / faults.burst_every_s)
            self._burst_end = self._burst_start + faults.burst_s
        self.stats: Counter = Counter()

    def _in_burst(self, t_s: float) -> bool:
        f = self.f
        while t_s >= self._burst_end:       # next burst, after this one ended
            self._burst_start = self._burst_end + self.rng.expovariate(1.0 / f.burst_every_s)
            self._burst_end = self._burst_start + f.burst_s
        return t_s >= self._burst_start

    def decide(self, t_s: float) -> Decision:
        """Decision for a datagram that arrived at ``t_s`` [s since proxy start]."""
        f, rng, st = self.f, self.rng, self.stats
        st["received"] += 1
        if any(start <= t_s < start + length for start, length in f.outages):
            st["lost_outage"] += 1
            return Decision(lost="outage")
        if f.burst_every_s > 0 and self._in_burst(t_s):
            st["lost_burst"] += 1
            return Decision(lost="burst")
        if f.loss_pct > 0 and rng.random() * 100.0 < f.loss_pct:
            st["lost_random"] += 1
            return Decision(lost="random")
        delay = f.latency_ms * 1e-3
        if f.jitter_ms > 0:
            delay += rng.uniform(0.0, f.jitter_ms * 1e-3)
        hold = 0
        if f.reorder_pct > 0 and rng.random() * 100.0 < f.reorder_pct:
            hold = f.reorder_depth
            st["reordered"] += 1
        else:
            # FIFO: never before the previous datagram of this direction
            release = max(t_s + delay, self._fifo_s)
            delay = release - t_s
            self._fifo_s = release
        copies = 2 if f.duplicate_pct > 0 and rng.random() * 100.0 < f.duplicate_pct else 1
        if copies == 2:
            st["duplicated"] += 1
        return Decision([delay] * copies, hold)


# --- the proxy ----------------------------------------------------------------------------------

class _Pair:
    """Two sockets of one vehicle's link."""

    def __init__(self, index: int, listen: tuple[str, int], target: tuple[str, int],
                 spec: FaultSpec) -> None:
        self.index = index
        self.target = target
        self.vehicle_addr: tuple[str, int] | None = None
        self.listen = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.upstream = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.listen.bind(listen)
            self.upstream.bind((listen[0], 0))
        except OSError:
            self.close()
            raise
        for s in (self.listen, self.upstream):
            s.setblocking(False)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        # a stable seed per (spec seed, vehicle, direction): not hash(), which is salted per run
        self.models = {d: DirectionModel(spec.direction(d), spec.seed * 1009 + 2 * index + k)
                       for k, d in enumerate(DIRECTIONS)}
        # held-back datagrams: [later ones still to go, deadline, arrival number, data]
        self.held: dict[str, list[list]] = {d: [] for d in DIRECTIONS}
        self.sent: Counter = Counter()

    def close(self) -> None:
        self.listen.close()
        self.upstream.close()


class FaultProxy(BackgroundLoop):
    """The proxy for ``n`` vehicle links; :meth:`start` runs it in a thread, :meth:`stop` ends it.

    ``listen_base`` + i is where vehicle i sends, ``target_base`` + i where the client listens.
    ``reboot_hook(vehicle_index, silent_s)`` carries out :class:`Reboot` s (sim_bridge's
    ``SimBridge.reboot_vehicle`` or its control port).  ``speed``: vehicle seconds per wall
    second (fault times are vehicle time).  ``clock`` is injectable (monotonic wall s).
    """

    thread_name = "faultproxy"

    def __init__(self, n: int, listen_base: int, target_base: int, spec: FaultSpec, *,
                 listen_host: str = "127.0.0.1", target_host: str = "127.0.0.1",
                 reboot_hook: Callable[[int, float], None] | None = None,
                 clock: Callable[[], float] = time.monotonic, speed: float = 1.0) -> None:
        if not (math.isfinite(speed) and speed > 0):
            raise ValueError(f"speed {speed!r}: the fault proxy needs a paced plant (> 0, finite)")
        self.speed = float(speed)
        if spec.reboots and reboot_hook is None:
            raise ValueError("the fault spec reboots a vehicle but nothing can carry it out "
                             "(no reboot hook / sim_bridge control port)")
        for r in spec.reboots:
            if r.vehicle >= n:
                raise ValueError(f"reboot of vehicle {r.vehicle}: there are {n} (0..{n - 1})")
        self.spec = spec
        self.n = n
        self.listen_base = listen_base
        self.target_base = target_base
        self._hosts = (listen_host, target_host)
        self._reboot_hook = reboot_hook
        self._clock = clock
        self._pairs: list[_Pair] = []
        self._heap: list = []
        self._seq = itertools.count()           # heap tie-breaker
        self._arrivals = itertools.count()      # datagrams in arrival order
        self._init_background()
        self._t0 = 0.0
        self._reboots_todo = list(spec.reboots)
        self.reboots_done: list[tuple[float, int]] = []

    # lifecycle
    def open(self) -> None:
        """Bind every vehicle's pair of sockets (no-op if open; all or none on OSError)."""
        if self._pairs:
            return
        try:
            for i in range(self.n):
                self._pairs.append(_Pair(i, (self._hosts[0], self.listen_base + i),
                                         (self._hosts[1], self.target_base + i), self.spec))
        except OSError:
            self.close()
            raise

    def close(self) -> None:
        """Close the sockets (the counters stay readable; a closed proxy does not reopen)."""
        for p in self._pairs:
            p.close()

    def _run_loop(self, stop: threading.Event) -> None:
        self.run(stop)

    # the loop
    def run(self, stop: threading.Event) -> None:
        """Forward until ``stop`` is set (the thread of :meth:`start` runs this).

        Fault times (outages, bursts, reboots) count from here.
        """
        self.open()
        self._t0 = self._clock()
        sel = selectors.DefaultSelector()
        for p in self._pairs:
            sel.register(p.listen, selectors.EVENT_READ, (p, "down"))
            sel.register(p.upstream, selectors.EVENT_READ, (p, "up"))
        try:
            while not stop.is_set():
                now = self._clock()
                self._do_reboots((now - self._t0) * self.speed)
                self._release_due(now)
                timeout = 0.05
                if self._heap:
                    timeout = min(timeout, max(0.0, self._heap[0][0] - now))
                for key, _ in sel.select(timeout):
                    p, direction = key.data
                    self._read(p, direction)
        finally:
            sel.close()

    def _read(self, p: _Pair, direction: str) -> None:
        sock = p.listen if direction == "down" else p.upstream
        while True:
            try:
                data, addr = sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:                     # ICMP port unreachable of an earlier send
                return
            now = self._clock()
            if direction == "down":
                p.vehicle_addr = addr
            k = self.speed
            d = p.models[direction].decide((now - self._t0) * k)      # vehicle time
            arrival = next(self._arrivals)
            delays = d.delays_s
            if d.hold and delays:
                max_hold_s = p.models[direction].f.reorder_max_hold_ms * 1e-3 / k
                p.held[direction].append([d.hold, now + max_hold_s, arrival, data])
                delays = delays[1:]             # a duplicate of it still goes the normal way
            for delay in delays:
                heapq.heappush(self._heap, (now + delay / k, next(self._seq), arrival, p,
                                            direction, data))

    def _send(self, p: _Pair, direction: str, data: bytes) -> None:
        try:
            if direction == "down":
                p.upstream.sendto(data, p.target)
            elif p.vehicle_addr is not None:
                p.listen.sendto(data, p.vehicle_addr)
            else:
                p.sent["up_no_vehicle_yet"] += 1
                return
            p.sent[direction] += 1
        except OSError:
            p.sent[f"{direction}_send_error"] += 1

    def _release_due(self, now: float) -> None:
        heap = self._heap
        while heap and heap[0][0] <= now:
            _, _, arrival, p, direction, data = heapq.heappop(heap)
            self._send(p, direction, data)
            self._tick_held(p, direction, now, arrival)
        for p in self._pairs:
            for direction in DIRECTIONS:
                self._tick_held(p, direction, now, None)

    def _tick_held(self, p: _Pair, direction: str, now: float, sent_arrival: int | None) -> None:
        """Count a datagram that went out after the held ones (``sent_arrival``).

        Each held one then waits for one fewer; a held one goes when none is left or its
        deadline passed.
        """
        held = p.held[direction]
        if not held:
            return
        keep = []
        for h in held:
            if sent_arrival is not None and sent_arrival > h[2]:
                h[0] -= 1
            if h[0] <= 0 or now >= h[1]:
                self._send(p, direction, h[3])
            else:
                keep.append(h)
        p.held[direction] = keep

    def _do_reboots(self, t_s: float) -> None:
        while self._reboots_todo and self._reboots_todo[0].at_s <= t_s:
            r = self._reboots_todo.pop(0)
            assert self._reboot_hook is not None      # __init__ refuses reboots without one
            self._reboot_hook(r.vehicle, r.silent_s)
            self.reboots_done.append((t_s, r.vehicle))

    # reporting
    def stats(self) -> dict:
        """Per vehicle and direction: received, lost (by cause), reordered, duplicated, sent."""
        out: dict[str, Any] = {}
        for p in self._pairs:
            for d in DIRECTIONS:
                st = dict(p.models[d].stats)
                st["sent"] = p.sent[d]
                # still delayed / held back when asked (at the end: dropped by the stop)
                st["pending"] = sum(1 for e in self._heap if e[3] is p and e[4] == d) + \
                    len(p.held[d])
                for k in (f"{d}_send_error", "up_no_vehicle_yet"):
                    if p.sent[k] and (d == "up" or k.startswith(d)):
                        st[k] = p.sent[k]
                out[f"vehicle{p.index}.{d}"] = st
        out["reboots"] = list(self.reboots_done)
        return out


def control_port_reboot_hook(port: int, host: str = "127.0.0.1") -> Callable[[int, float], None]:
    """Return a reboot hook that asks sim_bridge's ``--control-port`` to reboot a vehicle."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def hook(vehicle: int, silent_s: float) -> None:
        sock.sendto(json.dumps({"reboot": vehicle, "silent_s": silent_s}).encode(), (host, port))

    return hook


# --- CLI ----------------------------------------------------------------------------------------

def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m sim_bridge.faultproxy",
        description="UDP link-fault proxy between a MAVLink client and its vehicles.",
        epilog=__doc__.split("Spec strings", 1)[1].split("\n", 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--faults", required=True, metavar="SPEC", help="fault spec (below)")
    p.add_argument("--vehicles", type=int, default=1)
    p.add_argument("--listen-base", type=int, default=14540,
                   help="vehicle i sends to this port + i (PX4 SITL / sim_bridge: 14540)")
    p.add_argument("--target-base", type=int, required=True,
                   help="the client listens on this port + i (udpin:0.0.0.0:PORT)")
    p.add_argument("--target-host", default="127.0.0.1")
    p.add_argument("--control-port", type=int, default=None,
                   help="sim_bridge's --control-port, for reboot=...")
    p.add_argument("--speed", type=float, default=1.0,
                   help="the plant's --speed: fault times are vehicle seconds (wall = / speed)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop after S wall seconds")
    p.add_argument("--stats-file", default=None, metavar="PATH",
                   help="write the counters as JSON on exit")
    p.add_argument("--ready-file", default=None, metavar="PATH",
                   help="write {\"pid\": ...} once every socket is bound")
    p.add_argument("--parent-pid", type=int, default=None, metavar="PID",
                   help="stop when PID is no longer this process's parent")
    return p


def main(argv: list[str] | None = None) -> int:
    """Run ``python -m sim_bridge.faultproxy`` until SIGTERM or ``--duration`` (2: bad input)."""
    args = _parser().parse_args(argv)
    try:
        spec = parse_fault_spec(args.faults)
        hook = control_port_reboot_hook(args.control_port) if args.control_port else None
        proxy = FaultProxy(args.vehicles, args.listen_base, args.target_base, spec,
                           target_host=args.target_host, reboot_hook=hook, speed=args.speed)
        proxy.open()
    except (ValueError, OSError) as exc:
        print(f"faultproxy: {exc}", file=sys.stderr)
        return 2
    print(f"faultproxy: {args.vehicles} link(s), vehicles -> {args.listen_base}.., client on "
          f"{args.target_host}:{args.target_base}..; faults: {args.faults}", flush=True)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    if args.duration is not None:
        threading.Timer(args.duration, stop.set).start()
    if args.parent_pid is not None:
        def watch() -> None:
            while not stop.wait(0.25):
                if os.getppid() != args.parent_pid:
                    stop.set()
        threading.Thread(target=watch, daemon=True).start()
    if args.ready_file:
        tmp = f"{args.ready_file}.tmp{os.getpid()}"
        with open(tmp, "w") as f:
            json.dump({"pid": os.getpid()}, f)
        os.replace(tmp, args.ready_file)
    try:
        proxy.run(stop)
    except KeyboardInterrupt:
        pass
    finally:
        stats = proxy.stats()
        proxy.close()
        text = json.dumps(stats, indent=1, sort_keys=True)
        if args.stats_file:
            tmp = f"{args.stats_file}.tmp{os.getpid()}"
            with open(tmp, "w") as f:
                f.write(text)
            os.replace(tmp, args.stats_file)
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
