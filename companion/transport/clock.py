"""Clocks: the companion's notion of time, injected everywhere (never ``time.time()`` in logic).

* :class:`WallClock` -- real time (monotonic), for real vehicles.
* :class:`VehicleClock` -- follows the vehicles' own time (``time_boot_ms`` of their telemetry and
  TIMESYNC ``ts1``), so the same companion code runs at sim_bridge's ``--speed K``: one second
  of :meth:`now_s` is one second of *vehicle* time, whatever the wall rate.
* :class:`LockstepClock` -- the time of a lockstep plant (``sim_bridge --lockstep``): it moves
  only when every vehicle reported that time, and setpoints are stamped with the vehicle time
  they answer, so plant and companion advance one control period at a time.
* :class:`FakeClock` -- manual time for tests; ``sleep_until`` jumps and runs a hook.

All times are seconds [s] on the clock's own axis (arbitrary origin).
"""

from __future__ import annotations

import collections
import math
import time
from typing import Callable, Protocol


class Clock(Protocol):
    """What the companion needs of a clock."""

    def now_s(self) -> float:
        """Return the current time [s]."""
        ...

    def sleep_until(self, t_s: float) -> None:
        """Block until ``now_s() >= t_s`` (return at once if already past)."""
        ...


class WallClock:
    """Monotonic real time, zero at construction."""

    def __init__(self) -> None:
        self._t0 = time.monotonic()

    def now_s(self) -> float:
        """Seconds since construction."""
        return time.monotonic() - self._t0

    def sleep_until(self, t_s: float) -> None:
        """Sleep until ``t_s``; a final short spin keeps the wake-up jitter small."""
        while True:
            dt = t_s - self.now_s()
            if dt <= 0.0:
                return
            if dt > 0.002:
                time.sleep(dt - 0.001)
            else:
                time.sleep(0)


class VehicleClock:
    """Time that follows the vehicles' own time (``time_boot_ms``), at whatever rate they run.

    ``observe_boot_ms`` is fed with the ``time_boot_ms`` of incoming telemetry of every vehicle.
    The first system id seen is the reference (``boot_offset_s`` is its offset); another system
    that reports on the same time base (within ``same_base_s`` of the axis: one sim_bridge
    process) uses that offset, one on its own boot time gets its own, anchored at the axis time
    of its first sample.  News from any vehicle moves the clock: a link that goes quiet (a loss
    burst, a reboot) does not stop the fleet's time while the others report.  The clock reads
    the newest vehicle time received, run on by the wall time since it arrived at the vehicles'
    rate -- but never more than ``lead_s`` past it.  So it cannot run away from the vehicles,
    whatever the delivery does:

    * a burst (telemetry buffered during a read stall, delivered at once) moves the clock to the
      newest vehicle time in it, which is where the vehicles are; the rate is not disturbed;
    * while no telemetry arrives (a paused or overloaded plant), the clock stands at ``lead_s``
      past the last vehicle time, and :meth:`sleep_until` pumps the links (``attach_pump``) for
      news instead of sleeping; after ``stall_timeout_s`` of wall silence it runs on at the
      last rate, so the flight loop's link timeouts still fire (:attr:`stalls` counts those);
    * a vehicle time that comes back far behind the clock after such a run-on (judged on the
      newest time once the links were read, so a burst's old samples do not count), or after
      a reboot, re-anchors the axis there (:attr:`resyncs`), without the clock going back.

    ``rate`` is the vehicles' time per wall second over the last ``window_s``, at most
    ``max_rate`` (the speed the plant declared; 1 for real PX4).  :meth:`staleness_s` is how long
    no newer vehicle time arrived.  The axis starts near 0 like the other clocks
    (``vehicle_boot_s = now_s() + boot_offset_s``).
    """

    def __init__(self, window_s: float = 2.0, wall: Callable[[], float] = time.monotonic,
                 refit_s: float = 0.1, *, max_rate: float = math.inf, lead_s: float = 0.1,
                 stall_timeout_s: float = 0.25, resume_settle_s: float = 0.05,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        if not max_rate > 0.0:
            raise ValueError(f"max_rate: must be > 0 (got {max_rate})")
        self._wall = wall
        self._sleep = sleep
        self._window_s = float(window_s)
        self._refit_s = float(refit_s)
        self.max_rate = float(max_rate)
        self.lead_s = float(lead_s)
        self.stall_timeout_s = float(stall_timeout_s)
        self.resume_settle_s = float(resume_settle_s)
        self._w0 = wall()
        self._rate = min(1.0, self.max_rate)     # until measured
        self._ref_sysid: int | None = None
        self._offsets: dict[int, float] = {}    # sysid -> its boot time minus the axis [s]
        self._newest_by_sysid: dict[int, float] = {}
        self.same_base_s = 1.0
        self._newest: list[float] | None = None  # [wall s, vehicle s on the axis]
        self._history: collections.deque[tuple[float, float]] = collections.deque()
        self._next_fit_w = -math.inf
        self._last_now = 0.0
        self._w_last = 0.0
        self._stalled = False
        self._stall_w = self._stall_v = 0.0     # newest sample when the run-on began
        self._resumed = False
        self._resume_w = 0.0
        self._in_burst = False
        self._pump: Callable[[float], None] | None = None
        self.boot_offset_s: float = 0.0
        self.stalls = 0
        self.resyncs = 0
        self.bursts = 0

    @property
    def rate(self) -> float:
        """Vehicle seconds per wall second (1, or the declared speed if lower, until measured)."""
        return self._rate

    @property
    def synced(self) -> bool:
        """True once a vehicle time sample arrived."""
        return self._newest is not None

    def attach_pump(self, pump: Callable[[float], None]) -> None:
        """Attach ``pump(timeout_s)``, which the clock calls while it waits for news.

        The pump waits up to ``timeout_s`` [wall s] for data on the links and dispatches it
        (calling :meth:`observe_boot_ms`).
        """
        self._pump = pump

    def observe_boot_ms(self, sysid: int, time_boot_ms: int) -> None:
        """Feed one ``time_boot_ms`` [ms] from system ``sysid``."""
        self.observe_boot_s(sysid, time_boot_ms * 1e-3)

    def observe_boot_s(self, sysid: int, t_boot_s: float) -> None:
        """Feed one vehicle boot time [s] (e.g. TIMESYNC ts1 * 1e-9)."""
        if self._ref_sysid is None:
            self._ref_sysid = sysid
        if sysid != self._ref_sysid:
            self._observe_other(sysid, t_boot_s)
            return
        w = self._wall() - self._w0
        newest = self._newest
        if newest is None:
            # Start the axis at the current companion time so now_s() stays continuous.
            self.boot_offset_s = t_boot_s - self.now_s()
        v = t_boot_s - self.boot_offset_s
        if newest is not None and v < self._newest_by_sysid.get(sysid, v) - 1.0:
            # Rebooted: follow the new boot time from here.
            self.resyncs += 1
            self.boot_offset_s = t_boot_s - self.now_s()
            v = self._last_now
            self._history.clear()
            self._newest = None                 # _advance starts the newest sample afresh
        self._newest_by_sysid[sysid] = v
        self._advance(w, v)

    def _observe_other(self, sysid: int, t_boot_s: float) -> None:
        """Map a non-reference vehicle's time onto the axis, then advance as for the reference."""
        if self._newest is None:
            return                                  # the reference anchors the axis first
        off = self._offsets.get(sysid)
        if off is None:
            off = self.boot_offset_s
            if abs(t_boot_s - off - self.now_s()) > self.same_base_s:
                off = t_boot_s - self.now_s()       # its own boot time: anchored here
            self._offsets[sysid] = off
        v = t_boot_s - off
        if v < self._newest_by_sysid.get(sysid, v) - 1.0:
            # rebooted: anchored afresh, the axis is not moved
            self._offsets[sysid] = t_boot_s - self.now_s()
            self._newest_by_sysid[sysid] = self.now_s()
            return
        self._newest_by_sysid[sysid] = v
        self._advance(self._wall() - self._w0, v)

    def _advance(self, w: float, v: float) -> None:
        newest = self._newest
        if self._stalled and not self._resumed:
            self._resumed, self._resume_w = True, w     # decided once the links settled
        if newest is None:
            self._newest = [w, v]
        elif v > newest[1]:
            if v > self._last_now + self.lead_s and not self._in_burst:
                self._in_burst = True       # vehicle time moved on past what we last showed
                self.bursts += 1
            newest[0], newest[1] = w, v
        else:
            return
        self._history.append((w, v))
        while w - self._history[0][0] > self._window_s:
            self._history.popleft()
        if w >= self._next_fit_w:
            self._next_fit_w = w + self._refit_s
            w_first, v_first = self._history[0]
            if w - w_first > 0.5 * self._window_s and v > v_first:
                self._rate = min((v - v_first) / (w - w_first), self.max_rate)

    def staleness_s(self) -> float:
        """How long [vehicle s, at the measured rate] no newer vehicle time has arrived."""
        if self._newest is None:
            return 0.0
        return max(0.0, (self._wall() - self._w0 - self._newest[0]) * self._rate)

    def now_s(self) -> float:
        """Vehicle-time seconds on the companion axis (monotonic)."""
        w = self._wall() - self._w0
        newest = self._newest
        if self._resumed and newest is not None and w - self._resume_w >= self.resume_settle_s:
            # Telemetry is back after the clock ran on.  If we did not read, the socket held
            # the oldest datagrams of the gap (and dropped the rest once full), then fresh ones
            # come: those bring the vehicles' time up to where the clock is.  If it is still
            # far behind, the vehicles' time stood still meanwhile: re-anchor the axis there.
            self._resumed = self._stalled = False
            behind = self._last_now - newest[1]
            if behind > self.lead_s:
                self.resyncs += 1
                self.boot_offset_s -= behind
                newest[1] = self._last_now
                self._history.clear()
                self._history.append((newest[0], newest[1]))
        if newest is None:
            t = self._last_now + max(0.0, w - self._w_last) * self._rate
        else:
            gap = w - newest[0]
            t = newest[1] + min(gap * self._rate, self.lead_s)
            if gap > self.stall_timeout_s and not self._stalled:
                self._stalled = True
                self.stalls += 1
                self._stall_w, self._stall_v = newest[0], newest[1]
            if self._stalled:                   # running on (until the links settled)
                run_on = self._stall_v + self.lead_s + \
                    (w - self._stall_w - self.stall_timeout_s) * self._rate
                t = max(t, run_on)
        self._w_last = w
        t = max(t, self._last_now)
        self._last_now = t
        self._in_burst = False
        return t

    def sleep_until(self, t_s: float) -> None:
        """Wait (in wall time) until the vehicle time reaches ``t_s``.

        Sleeps down to the last ~0.15 ms (Linux oversleeps by ~0.05-0.1 ms) and spins only
        for that: at sim_bridge's --speed 10 a 10 ms period is 1 ms of wall time, and a loop
        that spun through it ran as a CPU hog, which the scheduler preempts for whole time
        slices (several periods) when the plant and other processes share the cores.  When the
        clock stands at its lead limit, it waits on the links (the attached pump) for newer
        vehicle time instead.
        """
        while True:
            now = self.now_s()
            dt = t_s - now
            if dt <= 0.0:
                return
            newest = self._newest
            waiting_for_news = newest is not None and not self._stalled and \
                now >= newest[1] + self.lead_s - 1e-9
            dw = dt / max(self._rate, 1e-3)
            if waiting_for_news and self._pump is not None:
                self._pump(min(max(dw, 0.0005), 0.005))
            elif dw > 0.002:
                self._sleep(min(dw - 0.001, 0.05))
            elif dw > 0.0003:
                self._sleep(dw - 0.00015)
            else:
                self._sleep(0)


class LockstepClock:
    """Vehicle time of a lockstep plant, one control period at a time.

    ``now_s()`` is the vehicle boot time [s] that *every* expected system has reported
    (``observe_boot_ms``), frozen between :meth:`sleep_until` calls so a tick sees one time.
    ``sleep_until(t)`` pumps the links (the flight loop attaches its receive step with
    :meth:`attach_pump`) until each system's telemetry reached ``t``; the plant sends all of a
    period's telemetry before it waits for the setpoints of that period, so when the clock
    reaches t_k the companion has everything stamped <= t_k and nothing later.
    :meth:`stamp_ms` is the ``time_boot_ms`` to put on a setpoint sent now: the period it
    answers (the lockstep contract of ``sim_bridge``).

    If the plant stops advancing for ``stall_timeout_s`` of wall time (it died, or waits for
    something else), the clock runs on at wall rate from there, so the companion's timeouts
    still fire; :attr:`stalls` counts those episodes.  All vehicles must share one time base
    (one plant process), as sim_bridge's do.
    """

    def __init__(self, sysids, period_s: float = 0.01, stall_timeout_s: float = 10.0,
                 wall: Callable[[], float] = time.monotonic) -> None:
        self._sysids = [int(s) for s in sysids]
        if not self._sysids:
            raise ValueError("LockstepClock needs at least one system id")
        self.period_s = float(period_s)
        self._latest_ms: dict[int, int] = {}
        self._t_ms = 0                      # synced vehicle time [ms]
        self._t_s = 0.0                     # now_s(): synced, or run on after a stall
        self._stall_timeout_s = float(stall_timeout_s)
        self._wall = wall
        self._pump: Callable[[float], None] | None = None
        self._stalled = False
        self.stalls = 0
        self.boot_offset_s = 0.0            # the axis is the vehicles' boot time

    rate = 1.0

    @property
    def synced(self) -> bool:
        """True once every expected system reported a time."""
        return len(self._latest_ms) == len(self._sysids)

    def attach_pump(self, pump: Callable[[float], None]) -> None:
        """Attach ``pump(timeout_s)``, which the clock calls while it waits.

        The pump waits up to ``timeout_s`` [wall s] for data on the links and dispatches
        everything that arrived (calling :meth:`observe_boot_ms`).
        """
        self._pump = pump

    def observe_boot_ms(self, sysid: int, time_boot_ms: int) -> None:
        """Feed one ``time_boot_ms`` [ms] of system ``sysid``."""
        if sysid in self._sysids and time_boot_ms > self._latest_ms.get(sysid, -1):
            self._latest_ms[sysid] = int(time_boot_ms)

    def observe_boot_s(self, sysid: int, t_boot_s: float) -> None:
        """TIMESYNC is not needed in lockstep (every period carries stamped telemetry)."""

    def _synced_ms(self) -> int | None:
        if not self.synced:
            return None
        return min(self._latest_ms[s] for s in self._sysids)

    def now_s(self) -> float:
        """Vehicle time [s] of the current tick."""
        return self._t_s

    def stamp_ms(self, t_s: float | None = None) -> int:
        """``time_boot_ms`` for a message sent in this tick (the period it answers)."""
        if t_s is not None and t_s > self._t_ms * 1e-3 + 1e-9:
            return int(t_s * 1000.0)        # ran on after a stall: own time
        return self._t_ms

    def sleep_until(self, t_s: float) -> None:
        """Pump the links until every vehicle reported ``t_s`` (or the plant stalls)."""
        if self._t_s >= t_s - 1e-9:
            return
        if self._pump is None:
            raise RuntimeError("LockstepClock.sleep_until before attach_pump")
        target_ms = int(round(t_s * 1000.0))
        w0 = self._wall()
        while True:
            synced = self._synced_ms()
            if synced is not None and synced >= target_ms:
                self._stalled = False
                self._t_ms = synced
                self._t_s = max(self._t_s, synced * 1e-3)
                return
            waited = self._wall() - w0
            if self._stalled:
                # plant stalled: this period lasts its length in wall time
                remaining = (t_s - self._t_s) - waited
                if remaining <= 0.0:
                    self._t_s = t_s
                    return
                self._pump(min(0.05, remaining))
                continue
            if waited >= self._stall_timeout_s:
                self.stalls += 1
                self._stalled = True
                self._t_s = t_s
                return
            self._pump(min(0.05, self._stall_timeout_s - waited))


class FakeClock:
    """Manual clock for tests.

    ``sleep_until`` jumps the time and calls ``on_advance(now_s)`` (e.g. a scripted vehicle that
    answers), so a loop driven by this clock runs as fast as the CPU allows and deterministically.
    """

    def __init__(self, t0_s: float = 0.0,
                 on_advance: Callable[[float], None] | None = None) -> None:
        self._t_s = float(t0_s)
        self.on_advance = on_advance

    def now_s(self) -> float:
        """Return the current fake time [s]."""
        return self._t_s

    def advance(self, dt_s: float) -> None:
        """Move time forward by ``dt_s`` >= 0."""
        if dt_s < 0.0:
            raise ValueError(f"FakeClock cannot go backwards (dt_s={dt_s})")
        self._t_s += dt_s
        if self.on_advance is not None:
            self.on_advance(self._t_s)

    def sleep_until(self, t_s: float) -> None:
        """Jump to ``t_s`` if it is in the future."""
        if t_s > self._t_s:
            self.advance(t_s - self._t_s)
