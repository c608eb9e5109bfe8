"""Tier 1: connection strings, links on loopback UDP (timeouts raise, .tlog), and clocks."""

from __future__ import annotations

import pytest

from companion.errors import LinkTimeoutError
from companion.transport import mavlink_codec as codec
from companion.transport.clock import FakeClock, VehicleClock
from companion.transport.link import LinkOpenError, MavLink, parse_connection


@pytest.mark.parametrize("url, kind, host, port", [
    ("udpin:0.0.0.0:14540", "udpin", "0.0.0.0", 14540),
    ("udp:127.0.0.1:14541", "udpin", "127.0.0.1", 14541),
    ("udpin://0.0.0.0:14542", "udpin", "0.0.0.0", 14542),
    ("udpout:192.168.1.5:14580", "udpout", "192.168.1.5", 14580),
    ("tcp:127.0.0.1:5760", "tcp", "127.0.0.1", 5760),
])
def test_that_network_connection_strings_parse(url, kind, host, port):
    spec = parse_connection(url)
    assert (spec.kind, spec.host, spec.port) == (kind, host, port)


def test_that_serial_connection_strings_parse():
    assert parse_connection("serial:/dev/ttyAMA0:921600").baud == 921600
    s = parse_connection("/dev/ttyUSB0,57600")
    assert (s.kind, s.device, s.baud) == ("serial", "/dev/ttyUSB0", 57600)


@pytest.mark.parametrize("url", ["udpin:14540", "bogus:1:2", "udpin:host:port", "udp:h:70000"])
def test_that_bad_connection_strings_are_refused(url):
    with pytest.raises(LinkOpenError, match="link"):
        parse_connection(url)


def test_that_the_constructor_opens_nothing():
    link = MavLink("udpin:127.0.0.1:0")
    assert not link.is_open
    with pytest.raises(LinkOpenError, match="not connected"):
        link.send(codec.encode_heartbeat_companion())


def test_that_an_unbindable_address_is_a_link_open_error():
    with pytest.raises(LinkOpenError, match="cannot open"):
        MavLink("udpin:203.0.113.7:14540").connect()


def test_that_a_receive_timeout_raises(tmp_path):
    with MavLink("udpin:127.0.0.1:0") as link:
        with pytest.raises(LinkTimeoutError, match="within 0.1 s"):
            link.recv(0.1)


def test_that_two_links_talk_and_log_both_directions(tmp_path):
    from pymavlink import mavutil
    server = MavLink("udpin:127.0.0.1:0", source_system=250, tlog_path=tmp_path / "s.tlog")
    server.connect()
    port = server._transport._sock.getsockname()[1]
    with MavLink(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1) as client:
        client.send(codec.encode_heartbeat_companion())
        msg = server.recv_match(lambda m: m.get_type() == "HEARTBEAT", 2.0)
        assert msg.get_srcSystem() == 1 and server.seen_systems == {1: {1}}
        server.send(codec.encode_land(1, 1))      # goes back to the learned peer
        ack = client.recv_match(lambda m: m.get_type() == "COMMAND_LONG", 2.0)
        assert ack.command == 21 and ack.get_srcSystem() == 250
    server.close()
    log = mavutil.mavlink_connection(str(tmp_path / "s.tlog"))
    types = []
    while (m := log.recv_match()) is not None:
        types.append(m.get_type())
    assert types == ["HEARTBEAT", "COMMAND_LONG"]


def test_that_the_heartbeat_is_sent_once_per_period():
    sent = []

    class Probe(MavLink):
        def send(self, spec):
            sent.append(spec[0])
    link = Probe("udpin:127.0.0.1:0")
    for k in range(350):
        link.service(k * 0.01)
    assert sent == ["heartbeat"] * 4          # t = 0, 1, 2, 3 s


def test_that_vehicle_clock_follows_a_fast_vehicle():
    wall = [100.0]
    clock = VehicleClock(wall=lambda: wall[0])
    for k in range(200):                      # vehicle runs 5x: 50 ms of boot time per 10 ms
        wall[0] += 0.01
        clock.observe_boot_ms(1, 20_000 + k * 50)
        clock.observe_boot_ms(2, 999_999)     # another vehicle, on its own boot time, stopped
    assert clock.rate == pytest.approx(5.0, rel=1e-6)
    t0 = clock.now_s()
    wall[0] += 0.01                           # between samples: runs on at the rate ...
    assert clock.now_s() - t0 == pytest.approx(0.05, rel=1e-6)
    wall[0] += 0.1                            # ... up to lead_s past the newest sample
    assert clock.now_s() - t0 == pytest.approx(clock.lead_s, rel=1e-6)


def test_that_a_quiet_reference_link_does_not_stop_the_clock_while_others_report():
    """A 0.5 s loss burst on the first vehicle's downlink (the reference) while two others on
    the same time base report on: the clock follows them, nothing is stale.  The old clock
    read the reference only, stood still at lead_s and reported 0.4 s stale, so the runner
    held the mission while the fleet flew on (docs/reliability.md, the 0.5 s-burst row)."""
    wall = [0.0]
    clock = VehicleClock(wall=lambda: wall[0], max_rate=1.0)
    worst = 0.0
    for k in range(300):
        wall[0] += 0.01
        tb = 5000 + k * 10
        if not 150 <= k < 200:
            clock.observe_boot_ms(1, tb)
        clock.observe_boot_ms(2, tb)
        clock.observe_boot_ms(3, tb - 2)      # 2 ms later on the same base
        worst = max(worst, clock.staleness_s())
        assert clock.now_s() == pytest.approx(k * 0.01, abs=0.011)
    assert worst < 0.02


def test_that_a_vehicle_on_its_own_boot_time_counts_from_where_it_joined():
    """Real PX4s boot at different times: a second vehicle 900 s ahead is anchored at the axis
    time of its first sample and then moves the clock like the first."""
    wall = [0.0]
    clock = VehicleClock(wall=lambda: wall[0], max_rate=1.0)
    for k in range(100):
        wall[0] += 0.01
        clock.observe_boot_ms(1, 5000 + k * 10)
        clock.observe_boot_ms(2, 905_000 + k * 10)
    t = clock.now_s()
    for k in range(100, 150):                 # the first vehicle goes quiet
        wall[0] += 0.01
        clock.observe_boot_ms(2, 905_000 + k * 10)
    assert clock.now_s() - t == pytest.approx(0.5, abs=0.02)
    assert clock.staleness_s() < 0.02
    assert clock.resyncs == 0


def test_that_vehicle_clock_never_goes_backwards():
    wall = [0.0]
    clock = VehicleClock(wall=lambda: wall[0])
    last = clock.now_s()
    for k in range(100):
        wall[0] += 0.01
        clock.observe_boot_ms(1, 5000 + k * 10 + (30 if k % 7 == 0 else 0))   # jittery
        t = clock.now_s()
        assert t >= last
        last = t


def test_that_fake_clock_jumps_and_calls_its_hook():
    seen = []
    clock = FakeClock(on_advance=seen.append)
    clock.sleep_until(1.5)
    clock.sleep_until(1.0)                    # in the past: no-op
    assert clock.now_s() == 1.5 and seen == [1.5]
    with pytest.raises(ValueError):
        clock.advance(-1.0)


def _feed(clock, wall, t_boot_ms, n, step_wall_s, step_boot_ms):
    for _ in range(n):
        wall[0] += step_wall_s
        t_boot_ms += step_boot_ms
        clock.observe_boot_ms(1, t_boot_ms)
    return t_boot_ms


@pytest.mark.parametrize("speed", [1.0, 10.0])
def test_that_a_telemetry_burst_after_a_read_stall_neither_speeds_nor_slows_the_clock(speed):
    """The companion did not read for 3 s of wall time, then got 3 s of buffered telemetry
    in one go: the clock ends at the vehicle's time and keeps the vehicle's rate."""
    wall = [50.0]
    clock = VehicleClock(wall=lambda: wall[0], max_rate=speed)
    dw = 0.01 / speed
    tb = _feed(clock, wall, 1000, int(3.0 / dw), dw, 10)
    assert clock.rate == pytest.approx(speed, rel=1e-3)
    v_before, bursts_before = clock.now_s(), clock.bursts
    wall[0] += 3.0                                   # read stall: 3 s of wall time
    t_run_on = clock.now_s()                         # the loop reads the clock: it ran on
    assert clock.stalls == 1 and t_run_on > v_before + 2.0 * speed
    for _ in range(int(3.0 * speed / 0.01)):         # ... then everything at once
        tb += 10
        clock.observe_boot_ms(1, tb)
    assert clock.now_s() - v_before == pytest.approx(3.0 * speed, abs=0.02 * speed)
    assert clock.bursts == bursts_before + 1 and clock.resyncs == 0
    tb = _feed(clock, wall, tb, int(3.0 / dw), dw, 10)
    assert clock.rate == pytest.approx(speed, rel=1e-3)
    assert clock.staleness_s() < 1e-9


@pytest.mark.parametrize("speed", [1.0, 10.0])
def test_that_a_paused_vehicle_stops_the_clock_then_it_runs_on_then_follows_again(speed):
    """The plant stops for 4 s of wall time (its time stands still), then resumes."""
    wall = [0.0]
    clock = VehicleClock(wall=lambda: wall[0], max_rate=speed)
    dw = 0.01 / speed
    tb = _feed(clock, wall, 0, int(3.0 / dw), dw, 10)
    v_last = clock.now_s()
    wall[0] += 0.2                                   # silent, within stall_timeout_s
    assert clock.now_s() == pytest.approx(v_last + clock.lead_s)
    assert clock.stalls == 0
    wall[0] += 3.8                                   # ... then it runs on, timeouts fire
    assert clock.now_s() == pytest.approx(v_last + clock.lead_s + 3.75 * speed)
    assert clock.stalls == 1 and clock.staleness_s() == pytest.approx(4.0 * speed)
    last = clock.now_s()
    for _ in range(int(1.0 / dw)):                   # resumed: never backwards, then follows
        wall[0] += dw
        tb += 10
        clock.observe_boot_ms(1, tb)
        t = clock.now_s()
        assert t >= last
        last = t
    assert clock.resyncs == 1
    t0, v0 = clock.now_s(), tb
    tb = _feed(clock, wall, tb, int(0.5 / dw), dw, 10)
    assert clock.now_s() - t0 == pytest.approx((tb - v0) * 1e-3, abs=1e-6)


def test_that_the_clock_never_exceeds_the_declared_speed_nor_leads_the_vehicles():
    """A plant that bursts (catches up 2 s every half second) cannot make the clock run
    away: the rate stays at most the declared speed, and between samples the clock never
    runs more than lead_s past the newest vehicle time."""
    wall = [0.0]
    clock = VehicleClock(wall=lambda: wall[0], max_rate=1.0)
    tb = 0
    for k in range(400):
        wall[0] += 0.01
        tb += 10 if k % 50 else 2000
        clock.observe_boot_ms(1, tb)
        assert clock.rate <= 1.0
    t_newest = clock.now_s()
    wall[0] += 0.2
    assert clock.now_s() <= t_newest + clock.lead_s + 1e-9


def test_that_a_waiting_vehicle_clock_pumps_the_links_for_news():
    """At its lead limit the clock does not sleep blindly: it asks the pump, and returns as
    soon as newer vehicle time arrived."""
    wall = [0.0]

    def sleep(dt):
        wall[0] += max(dt, 1e-5)              # sleep(0) yields: a little wall time passes

    clock = VehicleClock(wall=lambda: wall[0], max_rate=1.0, lead_s=0.02, sleep=sleep)
    tb = _feed(clock, wall, 0, 300, 0.01, 10)
    calls = []

    def pump(timeout_s):
        calls.append(timeout_s)
        wall[0] += 0.01
        clock.observe_boot_ms(1, tb + 10 * len(calls))

    clock.attach_pump(pump)
    target = clock.now_s() + 0.05
    clock.sleep_until(target)
    assert clock.now_s() >= target and 3 <= len(calls) <= 6
