"""Clocks: the companion's notion of time, injected everywhere (never ``time.time()`` in logic).

* :class:`WallClock` -- real time (monotonic), for real vehicles.
* :class:`VehicleClock` -- follows the vehicles' own time (``time_boot_ms`` of their telemetry and
  TIMESYNC ``ts1``), so the same companion code runs at sim_bridge's ``--speed K``: one second
  of :meth:`now_s` is one second of *vehicle* time, whatever the wall rate.
* :class:`FakeClock` -- manual time for tests; ``sleep_until`` jumps and runs a hook.

All times are seconds [s] on the clock's own axis (arbitrary origin).
"""

from __future__ import annotations

import collections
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
    sliding window of samples (it is sim_bridge's speed factor, 1 on real PX4); ``offset`` is
    taken from the least-delayed sample (transport latency only ever makes telemetry look older).
    Before any sample, and between samples, the clock runs at the last rate.  :meth:`now_s` never
    goes backwards.  The axis is shifted so that ``now_s()`` starts near 0 like the other clocks
    (``vehicle_boot_s = now_s() + boot_offset_s``).
    """

    def __init__(self, window_s: float = 3.0, wall: Callable[[], float] = time.monotonic) -> None:
        self._wall = wall
        self._window_s = window_s
        self._samples: collections.deque[tuple[float, float]] = collections.deque()
        self._rate = 1.0
        self._offset: float | None = None       # vehicle boot s at wall 0, minus axis shift
        self._w0 = wall()
        self._ref_sysid: int | None = None
        self._last_now = 0.0
        self._w_last = 0.0
        self.boot_offset_s: float = 0.0

    @property
    def rate(self) -> float:
        """Vehicle seconds per wall second (1.0 until measured)."""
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
        if self._samples and v < self._samples[-1][1] - 1.0:
            # Vehicle rebooted: start over on the new boot time.
            self._samples.clear()
            self.boot_offset_s = t_boot_s - self._last_now
            v = t_boot_s - self.boot_offset_s
        self._samples.append((w, v))
        while self._samples and w - self._samples[0][0] > self._window_s:
            self._samples.popleft()
        if len(self._samples) >= 8:
            w_first, v_first = self._samples[0]
            if w - w_first > 0.3 and v - v_first > 0.0:
                n = len(self._samples)
                ws = [s[0] for s in self._samples]
                vs = [s[1] for s in self._samples]
                mw, mv = sum(ws) / n, sum(vs) / n
                sww = sum((a - mw) ** 2 for a in ws)
                if sww > 0.0:
                    rate = sum((a - mw) * (b - mv) for a, b in zip(ws, vs)) / sww
                    if rate > 0.0:
                        self._rate = rate
        # Least-delayed sample defines the offset (upper envelope of v - rate*w).
        self._offset = max(b - self._rate * a for a, b in self._samples)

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
        """Sleep (in wall time) until the vehicle time reaches ``t_s``."""
        while True:
            dt = t_s - self.now_s()
            if dt <= 0.0:
                return
            dw = dt / max(self._rate, 1e-3)
            if dw > 0.002:
                time.sleep(dw - 0.001)
            else:
                time.sleep(0)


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
