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
        """Current time [s]."""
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
    """Time that follows a vehicle's boot time, at the vehicle's rate.

    ``observe_boot_ms`` is fed with the ``time_boot_ms`` of incoming telemetry (any vehicle; the
    first system id seen becomes the reference, so boot-time offsets between vehicles do not
    mix).  The map wall -> vehicle time is ``v = offset + rate * w``: ``rate`` is fitted over a
    sliding window of samples (it is sim_bridge's speed factor, 1 on real PX4) and never exceeds
    ``max_rate``, the speed the plant declared; ``offset`` is taken from the least-delayed
    sample (transport latency only ever makes telemetry look older).  :meth:`now_s` never goes
    backwards.  The axis is shifted so that ``now_s()`` starts near 0 like the other clocks
    (``vehicle_boot_s = now_s() + boot_offset_s``).

    Bursts and stalls.  Once a rate is fitted, a sample more than ``late_tolerance_s`` (vehicle
    s, times the rate when that is above 1) behind the map is *late*: buffered telemetry
    delivered at once after a read stall.  Late samples are counted (:attr:`late_samples`) and
    kept out of the fit, so a burst can neither speed the clock up nor slow it down.  If every
    sample stays late for ``resync_after_s`` of wall time, it is the vehicle whose time stopped
    (a paused or overloaded plant), not the delivery: the axis is re-anchored on the newest
    sample (:attr:`resyncs`, :attr:`resync_total_s`) so the clock follows the vehicle again
    without going backwards.  Between samples the clock runs on at the fitted rate; how long it
    has done so since the newest vehicle time arrived is :meth:`staleness_s`, which the flight
    loop uses to hold the mission while the vehicles' time does not move.
    """

    def __init__(self, window_s: float = 3.0, wall: Callable[[], float] = time.monotonic,
                 refit_s: float = 0.1, *, max_rate: float = math.inf,
                 late_tolerance_s: float = 0.05, resync_after_s: float = 0.25) -> None:
        if not max_rate > 0.0:
            raise ValueError(f"max_rate: must be > 0 (got {max_rate})")
        self._wall = wall
        self._window_s = window_s
        self._refit_s = refit_s
        self.max_rate = float(max_rate)
        self._late_tol_s = float(late_tolerance_s)
        self._resync_after_s = float(resync_after_s)
        self._next_fit_w = -float("inf")
        self._samples: collections.deque[tuple[float, float]] = collections.deque()
        self._rate = self.max_rate if math.isfinite(self.max_rate) else 1.0
        self._fitted = False
        self._offset: float | None = None       # vehicle boot s at wall 0, minus axis shift
        self._w0 = wall()
        self._ref_sysid: int | None = None
        self._last_now = 0.0
        self._w_last = 0.0
        self._v_newest: float | None = None     # newest vehicle time seen [s, axis]
        self._w_newest = 0.0                    # ... and when it arrived [wall s]
        self._late_since_w: float | None = None
        self.boot_offset_s: float = 0.0
        self.late_samples = 0
        self.resyncs = 0
        self.resync_total_s = 0.0

    @property
    def rate(self) -> float:
        """Vehicle seconds per wall second (the declared speed until measured)."""
        return self._rate

    @property
    def synced(self) -> bool:
        """True once a vehicle time sample arrived."""
        return self._offset is not None

    def observe_boot_ms(self, sysid: int, time_boot_ms: int) -> None:
        """Feed one ``time_boot_ms`` [ms] from system ``sysid``."""
        self.observe_boot_s(sysid, time_boot_ms * 1e-3)

    def observe_boot_s(self, sysid: int, t_boot_s: float) -> None:
        """Feed one vehicle boot time [s] (e.g. TIMESYNC ts1 * 1e-9)."""
        if self._ref_sysid is None:
            self._ref_sysid = sysid
        elif sysid != self._ref_sysid:
            return
        w = self._wall() - self._w0
        if self._offset is None:
            # Start the axis at the current companion time so now_s() stays continuous.
            self.boot_offset_s = t_boot_s - self._last_now
        v = t_boot_s - self.boot_offset_s
        if self._v_newest is not None and v < self._v_newest - 1.0:
            self._reanchor(w, t_boot_s)         # vehicle rebooted: follow the new boot time
            return
        if self._v_newest is None or v > self._v_newest:
            self._v_newest = v
            self._w_newest = w
        if self._fitted and self._offset is not None:
            tol = self._late_tol_s * max(1.0, self._rate)
            if v < self._offset + self._rate * w - tol:
                self.late_samples += 1
                if self._late_since_w is None:
                    self._late_since_w = w
                elif w - self._late_since_w > self._resync_after_s:
                    self.resyncs += 1
                    self.resync_total_s += max(0.0, self._offset + self._rate * w - v)
                    self._reanchor(w, t_boot_s)
                return
        self._late_since_w = None
        self._add_sample(w, v)

    def _reanchor(self, w: float, t_boot_s: float) -> None:
        """Map this boot time to the current companion time and fit afresh from here."""
        self._last_now = max(self._last_now, self.now_s())
        self.boot_offset_s = t_boot_s - self._last_now
        self._samples.clear()
        self._fitted = False
        self._next_fit_w = -float("inf")
        self._late_since_w = None
        self._v_newest = self._last_now
        self._w_newest = w
        self._offset = None
        self._add_sample(w, self._last_now)

    def _add_sample(self, w: float, v: float) -> None:
        self._samples.append((w, v))
        while self._samples and w - self._samples[0][0] > self._window_s:
            self._samples.popleft()
        if self._offset is None or len(self._samples) < 8 or w >= self._next_fit_w:
            # Refit over the window at most every ``refit_s`` of wall time: at sim_bridge's
            # --speed 10 thousands of stamped messages arrive per second.
            self._next_fit_w = w + self._refit_s
            self._fit(w, v)
            # Least-delayed sample defines the offset (upper envelope of v - rate*w).
            self._offset = max(b - self._rate * a for a, b in self._samples)
        else:
            self._offset = max(self._offset, v - self._rate * w)

    def _fit(self, w: float, v: float) -> None:
        if len(self._samples) < 8:
            return
        w_first, v_first = self._samples[0]
        if w - w_first > 0.3 and v - v_first > 0.0:
            n = len(self._samples)
            mw = sum(s[0] for s in self._samples) / n
            mv = sum(s[1] for s in self._samples) / n
            sww = sum((s[0] - mw) ** 2 for s in self._samples)
            if sww > 0.0:
                rate = sum((s[0] - mw) * (s[1] - mv) for s in self._samples) / sww
                if rate > 0.0:
                    self._rate = min(rate, self.max_rate)
                    self._fitted = True

    def staleness_s(self) -> float:
        """How long [vehicle s, at the fitted rate] no newer vehicle time has arrived: the
        time the clock has run on by itself."""
        if self._v_newest is None:
            return 0.0
        return max(0.0, (self._wall() - self._w0 - self._w_newest) * self._rate)

    def now_s(self) -> float:
        """Vehicle-time seconds on the companion axis (monotonic)."""
        w = self._wall() - self._w0
        if self._offset is None:
            t = self._last_now + (w - self._w_last) * self._rate
        else:
            t = self._offset + self._rate * w
        self._w_last = w
        t = max(t, self._last_now)
        self._last_now = t
        return t

    def sleep_until(self, t_s: float) -> None:
        """Sleep (in wall time) until the vehicle time reaches ``t_s``.

        Sleeps down to the last ~0.15 ms (Linux oversleeps by ~0.05-0.1 ms) and spins only
        for that: at sim_bridge's --speed 10 a 10 ms period is 1 ms of wall time, and a loop
        that spun through it ran as a CPU hog, which the scheduler preempts for whole time
        slices (several periods) when the plant and other processes share the cores."""
        while True:
            dt = t_s - self.now_s()
            if dt <= 0.0:
                return
            dw = dt / max(self._rate, 1e-3)
            if dw > 0.002:
                time.sleep(dw - 0.001)
            elif dw > 0.0003:
                time.sleep(dw - 0.00015)
            else:
                time.sleep(0)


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
        """``pump(timeout_s)``: wait up to ``timeout_s`` [wall s] for data on the links and
        dispatch everything that arrived (calling :meth:`observe_boot_ms`)."""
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

    def __init__(self, t0_s: float = 0.0, on_advance: Callable[[float], None] | None = None) -> None:
        self._t_s = float(t0_s)
        self.on_advance = on_advance

    def now_s(self) -> float:
        """Current fake time."""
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
