"""The UDP link-fault proxy: spec strings, the (pure) fault decisions, and each fault kind on
real loopback sockets -- what arrives is what the faults say (counted), seeded and repeatable.
Timing is asserted only as a lower bound (a delayed datagram can never arrive early)."""

from __future__ import annotations

import socket
import struct
import time

import pytest

from sim_bridge.faultproxy import (
    DirectionModel,
    FaultProxy,
    LinkFaults,
    Reboot,
    control_port_reboot_hook,
    parse_fault_spec,
)

from _sb_client import Client, free_port_block

pytestmark = pytest.mark.timeout(60)


# --- spec strings -------------------------------------------------------------------------------

def test_that_a_spec_string_sets_both_directions_or_one():
    spec = parse_fault_spec("loss=5,jitter=20ms,down.dup=1%,burst=10/0.5,outage=30+2,"
                            "up.outage=50s+1s,reboot=40@1/0.8,reboot=20@0,seed=3")
    assert spec.up.loss_pct == spec.down.loss_pct == 5.0
    assert spec.up.jitter_ms == spec.down.jitter_ms == 20.0
    assert (spec.up.duplicate_pct, spec.down.duplicate_pct) == (0.0, 1.0)
    assert spec.up.burst_every_s == 10.0 and spec.down.burst_s == 0.5
    assert spec.up.outages == ((30.0, 2.0), (50.0, 1.0)) and spec.down.outages == ((30.0, 2.0),)
    assert spec.reboots == (Reboot(20.0, 0, 0.5), Reboot(40.0, 1, 0.8)) and spec.seed == 3


@pytest.mark.parametrize("text, words", [
    ("lose=5", "unknown fault 'lose'"),
    ("loss=five", "'five' is not a number"),
    ("loss=120", "loss_pct = 120.0: must be a percentage"),
    ("sideways.loss=5", "direction 'sideways'"),
    ("burst=10", "burst=EVERY_S/LENGTH_S"),
    ("outage=5", "outage=START_S+LENGTH_S"),
    ("reboot=abc", "reboot=T@VEHICLE"),
    ("jitter", "expected key=value"),
])
def test_that_a_bad_spec_names_the_item(text, words):
    with pytest.raises(ValueError, match=words.replace("(", r"\(").replace("+", r"\+")
                       .replace(".", r"\.")):
        parse_fault_spec(text)


def test_that_a_reboot_needs_a_hook_and_an_existing_vehicle():
    with pytest.raises(ValueError, match="reboot hook"):
        FaultProxy(3, 1, 2, parse_fault_spec("reboot=1@0"))
    with pytest.raises(ValueError, match="there are 3"):
        FaultProxy(3, 1, 2, parse_fault_spec("reboot=1@3"), reboot_hook=lambda i, s: None)


# --- the decisions ------------------------------------------------------------------------------

def _run(faults: LinkFaults, times, seed: int = 0):
    m = DirectionModel(faults, seed)
    return m, [m.decide(t) for t in times]


def test_that_the_same_seed_gives_the_same_faults_and_another_seed_others():
    f = LinkFaults(loss_pct=20, jitter_ms=20, duplicate_pct=5, reorder_pct=5)
    times = [i * 0.001 for i in range(2000)]
    _, a = _run(f, times, 7)
    _, b = _run(f, times, 7)
    _, c = _run(f, times, 8)
    assert a == b and a != c


def test_that_random_loss_is_about_its_percentage():
    m, ds = _run(LinkFaults(loss_pct=20), [i * 0.001 for i in range(10000)])
    lost = sum(d.lost == "random" for d in ds)
    assert lost == m.stats["lost_random"] and 1800 < lost < 2200    # binomial: +-5 sigma


def test_that_jitter_delays_within_its_bounds_and_keeps_the_order():
    times = [i * 0.001 for i in range(3000)]
    _, ds = _run(LinkFaults(latency_ms=10, jitter_ms=20), times)
    release = [t + d.delays_s[0] for t, d in zip(times, ds)]
    assert release == sorted(release)                              # FIFO: never reordered
    delays = [d.delays_s[0] for d in ds]
    assert min(delays) >= 0.010 - 1e-12
    assert max(delays) <= 0.030 + 1e-12 and max(delays) > 0.025   # FIFO never adds past the max


def test_that_bursts_and_outages_drop_whole_stretches():
    times = [i * 0.001 for i in range(100_000)]                    # 100 s, 1 kHz
    m, ds = _run(LinkFaults(burst_every_s=10, burst_s=0.5, outages=((30.0, 2.0),)), times)
    out = [t for t, d in zip(times, ds) if d.lost == "outage"]
    assert len(out) == 2000 and out[0] == pytest.approx(30.0) and out[-1] < 32.0
    runs, start, prev = [], None, None
    for t, d in zip(times, ds):
        if d.lost == "burst":
            if start is None or t - prev > 0.0011:
                if start is not None:
                    runs.append(prev - start)
                start = t
            prev = t
    runs.append(prev - start)
    assert 4 <= len(runs) <= 20 and max(runs) <= 0.5 + 1e-9        # ~100 s / 10.5 s
    assert m.stats["lost_burst"] == sum(d.lost == "burst" for d in ds)


# --- real UDP on loopback -----------------------------------------------------------------------

class _Ends:
    """A 'vehicle' socket and a 'client' socket with a FaultProxy between them."""

    def __init__(self, spec_text: str, **proxy_kw) -> None:
        self.listen = free_port_block(1)
        self.target = free_port_block(1)
        self.client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.client.bind(("127.0.0.1", self.target))
        self.vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.vehicle.bind(("127.0.0.1", 0))
        for s in (self.client, self.vehicle):
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
            s.settimeout(5.0)
        self.spec = parse_fault_spec(spec_text)
        self.proxy = FaultProxy(1, self.listen, self.target, self.spec, **proxy_kw).start()
        self.sent_at: dict[int, float] = {}

    def close(self) -> None:
        self.proxy.stop()
        self.client.close()
        self.vehicle.close()
        assert self.proxy.error is None, self.proxy.error

    def down(self, n: int, period_s: float = 0.0) -> None:
        for i in range(n):
            self.sent_at[i] = time.monotonic()
            self.vehicle.sendto(struct.pack("<I", i) + b"x" * 40, ("127.0.0.1", self.listen))
            if period_s:
                time.sleep(period_s)

    def receive(self, sock: socket.socket, expect: int, quiet_s: float = 0.6) -> list:
        """(seq, arrival time) of every datagram until ``expect`` arrived, then ``quiet_s``
        more (to catch extras); a missing one waits out the socket timeout."""
        out = []
        while len(out) < expect:
            try:
                data, _ = sock.recvfrom(2048)
            except socket.timeout:
                break
            out.append((struct.unpack("<I", data[:4])[0], time.monotonic()))
        sock.settimeout(quiet_s)
        try:
            while True:
                data, _ = sock.recvfrom(2048)
                out.append((struct.unpack("<I", data[:4])[0], time.monotonic()))
        except socket.timeout:
            pass
        sock.settimeout(5.0)
        return out

    def model_for(self, direction: str) -> DirectionModel:
        """The same decisions as the proxy's (pure model, same seed)."""
        return DirectionModel(self.spec.direction(direction),
                              self.spec.seed * 1009 + ("up", "down").index(direction))

    def stats(self, direction: str = "down") -> dict:
        return self.proxy.stats()[f"vehicle0.{direction}"]


def _with(spec_text: str, fn, **kw):
    ends = _Ends(spec_text, **kw)
    try:
        return fn(ends)
    finally:
        ends.close()


N = 400


def test_that_loss_drops_exactly_the_datagrams_the_seeded_model_drops():
    def fn(e):
        e.down(N)
        got = [s for s, _ in e.receive(e.client, N)]
        model = e.model_for("down")
        expect = [i for i in range(N) if model.decide(0.0).lost is None]
        assert got == expect and 60 < N - len(got) < 100               # ~20 %
        assert e.stats()["lost_random"] == N - len(got) and e.stats()["sent"] == len(got)
    _with("loss=20,seed=4", fn)


def test_that_duplication_sends_the_chosen_datagrams_twice():
    def fn(e):
        e.down(N)
        got = [s for s, _ in e.receive(e.client, N)]
        dups = e.stats()["duplicated"]
        assert 20 < dups < 70 and len(got) == N + dups
        assert sorted(set(got)) == list(range(N))
        assert sum(got.count(i) == 2 for i in range(N)) == dups
    _with("dup=10,seed=1", fn)


def test_that_latency_delays_every_datagram_by_at_least_its_value():
    def fn(e):
        e.down(50, period_s=0.005)
        got = e.receive(e.client, 50)
        assert [s for s, _ in got] == list(range(50))
        assert min(t - e.sent_at[s] for s, t in got) >= 0.040
    _with("latency=40", fn)


def test_that_jitter_keeps_the_order():
    def fn(e):
        e.down(N)
        got = [s for s, _ in e.receive(e.client, N)]
        assert got == list(range(N))
    _with("jitter=30", fn)


def test_that_reordering_holds_the_chosen_datagrams_back_behind_two_later_ones():
    def fn(e):
        e.down(N)
        got = [s for s, _ in e.receive(e.client, N, quiet_s=2.5)]
        assert sorted(got) == list(range(N))
        # what the model decided, replayed through the proxy's hold rule offline
        model, expect, held = e.model_for("down"), [], []
        for i in range(N):
            d = model.decide(0.0)
            if d.hold:
                held.append([d.hold, i])
                continue
            expect.append(i)
            for h in held:
                h[0] -= 1
            expect += [h[1] for h in held if h[0] <= 0]
            held = [h for h in held if h[0] > 0]
        expect += [h[1] for h in held]                      # the end: released by deadline
        assert got == expect and e.stats()["reordered"] > 10
        assert got != sorted(got)
    _with("reorder=8,seed=2", fn, clock=time.monotonic)


def test_that_one_way_loss_stops_telemetry_but_not_commands():
    def fn(e):
        e.down(20)                                          # the proxy learns the vehicle
        assert e.receive(e.client, 1, quiet_s=0.3) == []
        for i in range(20):
            e.client.sendto(struct.pack("<I", 1000 + i), ("127.0.0.1", e.proxy._pairs[0]
                                                          .upstream.getsockname()[1]))
        got = [s for s, _ in e.receive(e.vehicle, 20)]
        assert got == list(range(1000, 1020))
        assert e.stats("down")["lost_random"] == 20 and e.stats("up")["sent"] == 20
    _with("down.loss=100", fn)


def test_that_an_outage_drops_a_contiguous_stretch_and_the_link_comes_back():
    def fn(e):
        e.down(100, period_s=0.01)                          # ~1 s, outage from 0.3 s for 0.3 s
        got = [s for s, _ in e.receive(e.client, 100)]
        lost = e.stats()["lost_outage"]
        assert lost > 5 and len(got) == 100 - lost
        missing = sorted(set(range(100)) - set(got))
        assert missing == list(range(missing[0], missing[-1] + 1))       # one stretch
        assert 0 < missing[0] and missing[-1] < 99
    _with("outage=0.3+0.3", fn)


@pytest.mark.timeout(240)          # the first SimBridge of a run may compile its kernels
def test_that_a_reboot_restarts_the_vehicles_time_boot_ms_through_the_control_port():
    from sim_bridge.bridge import SimBridge
    from sim_bridge.config import BridgeConfig

    local, proxy_in, client_port = (free_port_block(1) for _ in range(3))
    cfg = BridgeConfig(n_vehicles=1, speed=2.0, local_base_port=local,
                       remote_base_port=proxy_in, gcs_remote_port=None, control_port=0)
    bridge = SimBridge(cfg)
    bridge.open()
    client = Client(client_port)
    proxy = FaultProxy(1, proxy_in, client_port, parse_fault_spec("reboot=1.5@0/0.5"),
                       reboot_hook=control_port_reboot_hook(bridge.control_port()))
    proxy.open()
    bridge.start()
    proxy.start()
    try:
        times = [m.time_boot_ms for m in client.collect(3.5, "ATTITUDE")]
    finally:
        proxy.stop()
        client.close()
        bridge.stop()
    assert proxy.error is None and bridge.error is None
    assert len(bridge.reboots) == 1 and bridge.control_stats["reboot"] == 1
    drops = [(a, b) for a, b in zip(times, times[1:]) if b < a]
    assert len(drops) == 1, drops
    before, after = drops[0]
    # ~3 s of vehicle time at 2x (less on a loaded machine), then from 0 again
    assert before >= 500 and after <= 100
    assert times[-1] > after                               # and counting from there
