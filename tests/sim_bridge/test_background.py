"""The shared thread lifecycle of the plant and the fault proxy (sim_bridge.background)."""

from __future__ import annotations

import threading

from sim_bridge.background import BackgroundLoop
from sim_bridge.bridge import SimBridge
from sim_bridge.faultproxy import FaultProxy


class _Loop(BackgroundLoop):
    thread_name = "test-loop"

    def __init__(self, fail: bool) -> None:
        self._init_background()
        self.fail = fail
        self.events: list[str] = []
        self.running = threading.Event()

    def open(self) -> None:
        self.events.append("open")

    def close(self) -> None:
        self.events.append("close")

    def _run_loop(self, stop: threading.Event) -> None:
        self.running.set()
        if self.fail:
            raise RuntimeError("socket gone")
        stop.wait(30.0)
        self.events.append("loop ended")


def test_that_the_loop_runs_in_its_thread_until_stopped_and_closes():
    with _Loop(fail=False) as loop:
        assert loop.running.wait(30.0)
        names = [t.name for t in threading.enumerate()]
        assert "test-loop" in names
    assert loop.events == ["open", "loop ended", "close"]
    assert loop.error is None and loop._thread is None


def test_that_a_loop_that_dies_keeps_its_error():
    loop = _Loop(fail=True).start()
    assert loop.running.wait(30.0)
    loop._thread.join(30.0)
    assert isinstance(loop.error, RuntimeError) and str(loop.error) == "socket gone"
    loop.stop()
    assert loop.events == ["open", "close"]


def test_that_the_plant_and_the_proxy_share_it():
    assert issubclass(SimBridge, BackgroundLoop) and issubclass(FaultProxy, BackgroundLoop)
    assert (SimBridge.thread_name, FaultProxy.thread_name) == ("sim_bridge", "faultproxy")
