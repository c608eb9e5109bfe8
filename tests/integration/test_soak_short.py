"""Tier 3 (MAVLink): the 5-minute soak -- tools/soak.py's own code, field160 again and again in
this process through the fault proxy, faults drawn at random (fixed seed), until the flights add
up to 5 minutes of vehicle time.  The hour-long run and its numbers: docs/reliability.md.

What must hold whatever the faults did to a flight (and whatever the machine's load did to the
paced companion): no log row lost (rows the recorder held = rows read back from log.csv), every
flight ended with every vehicle disarmed on the ground (none left armed, none disarmed in the
air), no flight ended in a crash of the companion (INTERNAL_ERROR) or a landing that did not
finish, and nothing grew from flight to flight: open file descriptors and threads the same
after the last flight as after the first, resident memory within a bound.  Fails on timeout.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

#: Resident-memory growth allowed from the end of the first flight (kernels loaded, caches warm)
#: to the end of the last [MB].  The allocator keeps freed flight buffers for a while: over 17
#: flights in one process RSS moved between 253 and 331 MB with no trend (docs/reliability.md
#: section 4), and this test's four flights alone grew 297.5 -> 360.5 MB in one run (+63 MB)
#: while the same test in the CI process shrank (689.6 -> 646.7 MB).  So five minutes only
#: catch a gross leak, of ~30 MB or more per flight (a flight's log or links every flight);
#: slow leaks are for the hour-long soak's per-flight numbers.
RSS_GROWTH_LIMIT_MB = 120.0

_ENDED = {"COMPLETED", "PREFLIGHT_FAILED", "REJECTED", "LINK_LOST", "PX4_FAILSAFE",
          "SAFETY_LANDED"}


def _soak_module():
    spec = importlib.util.spec_from_file_location("soak", ROOT / "tools" / "soak.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


#: Real time: at 2x and 4x on the loaded 2-core machine most flights failed pre-flight (the
#: starved companion could not keep up with 2-4x the telemetry; each failed safely, but then
#: nothing was soaked); at 1x they fly.  Three flights, about 6-7 min of wall time.
SPEED = 1.0


@pytest.mark.timeout(1200)
def test_that_a_five_vehicle_minute_soak_loses_nothing_leaves_nothing_armed_and_grows_nothing(
        tmp_path):
    soak = _soak_module()
    s = soak.run_soak(vehicle_minutes=5.0, speed=SPEED, seed=1, out=tmp_path / "soak",
                      command="tests/integration/test_soak_short.py")
    flights = s["per_flight"]
    assert s["finished"] and s["vehicle_time_s"] >= 300.0, s
    assert len(flights) >= 2, "one flight cannot show growth from flight to flight"
    assert s["flights_with_lost_rows"] == [], [(f["flight"], f["rows_expected"],
                                                f["rows_written"]) for f in flights]
    assert s["flights_unsafe"] == [], [(f["flight"], f["spec"], f["safety_detail"])
                                       for f in flights if not f["vehicles_safe"]]
    for f in flights:
        assert f["status"] in _ENDED, (f["flight"], f["spec"], f["status"], f["message"])
    assert s["flights_flown"] >= 1, ("no flight took off: nothing soaked",
                                     [(f["spec"], f["status"], f["message"]) for f in flights])
    assert s["rows_expected"] > 0 and s["rows_written"] == s["rows_expected"]
    first, end = s["usage"]["after_first_flight"], s["usage"]["end"]
    # no growth: the test process also holds other tests' fds and threads, which the garbage
    # collector may close during the soak (CI: 19 fds after the first flight, 17 at the end)
    assert end["open_fds"] <= first["open_fds"], s["usage"]
    assert end["threads"] <= first["threads"], s["usage"]
    assert end["rss_mb"] - first["rss_mb"] <= RSS_GROWTH_LIMIT_MB, [
        f["usage_after"]["rss_mb"] for f in flights]
