"""SET_POSITION_TARGET_LOCAL_NED in sim_bridge's Offboard, on real UDP with pymavlink encoding:
a position stream flies the vehicle there through PX4's position controller; what PX4 drops
(unsupported frame, force, nothing valid) is dropped with PX4's STATUSTEXT and is no proof of
life; an x-without-y setpoint is proof of life but PX4's controller stops and waits."""

from __future__ import annotations

import math
import threading
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from _sb_client import running_bridge

pytestmark = pytest.mark.timeout(90)

OFFBOARD = 0x00060000
ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
YAW_RATE_IGNORE = 2048
FORCE_SET = 512
ALL_IGNORED = 0b111111111 | 1024 | 2048
X_ONLY = 2 | 4 | 8 | 16 | 32 | 64 | 128 | 256 | 1024 | 2048    # x position, nothing else


class PositionStream:
    """SET_POSITION_TARGET_LOCAL_NED at ``rate_hz`` (wall) in a thread; ``set`` changes it."""

    def __init__(self, client, rate_hz: float = 50.0, **fields) -> None:
        self.c = client
        self.period = 1.0 / rate_hz
        self.fields = dict(frame=mavlink.MAV_FRAME_LOCAL_NED, mask=YAW_RATE_IGNORE,
                           p=(0.0, 0.0, 0.0), v=(0.0, 0.0, 0.0), a=(0.0, 0.0, 0.0), yaw=0.0)
        self.set(**fields)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def set(self, **fields) -> None:
        self.fields = {**self.fields, **fields}

    def send_once(self) -> None:
        f = self.fields
        with self.c._send_lock:
            self.c.mav.set_position_target_local_ned_send(
                0, self.c.sysid, 1, f["frame"], f["mask"], *f["p"], *f["v"], *f["a"], f["yaw"],
                0.0)

    def _run(self) -> None:
        nxt = time.monotonic()
        while not self._stop.is_set():
            self.send_once()
            nxt += self.period
            time.sleep(max(0.0, nxt - time.monotonic()))

    def __enter__(self) -> PositionStream:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(2.0)


def _sim_s(m) -> float:
    return m.time_boot_ms / 1000.0


def test_that_a_position_stream_flies_the_vehicle_to_the_target_through_px4_position_control():
    with running_bridge(speed=10.0) as (bridge, (c,)):
        c.wait_ready()
        # NED: 2 m North, 1 m East, 3 m up
        with PositionStream(c, p=(2.0, 1.0, -3.0), yaw=0.5) as s:
            c.collect(0.3)
            assert c.set_mode(6) == 0
            hb = c.wait_heartbeat(cond=lambda m: m.custom_mode == OFFBOARD)
            assert hb.base_mode == 0x11             # offboard_control_mode.position: attitude on
            assert c.command_result(ARM, 1) == 0
            assert c.wait_heartbeat(cond=lambda m: m.base_mode & 128).base_mode == 0x91
            t0 = c.sim_time_s()
            lpn = c.recv("LOCAL_POSITION_NED", 60, lambda m: _sim_s(m) >= t0 + 10.0)
            assert math.dist((lpn.x, lpn.y, lpn.z), (2.0, 1.0, -3.0)) < 0.15
            assert math.hypot(lpn.vx, lpn.vy) < 0.1 and abs(lpn.vz) < 0.1
            att = c.recv("ATTITUDE")
            assert abs(att.yaw - 0.5) < 0.02                  # the setpoint's yaw (NED)
            echo = c.recv("POSITION_TARGET_LOCAL_NED")
            assert echo.coordinate_frame == mavlink.MAV_FRAME_LOCAL_NED
            assert echo.type_mask == YAW_RATE_IGNORE          # everything else controlled
            assert (echo.x, echo.y, echo.z) == pytest.approx((2.0, 1.0, -3.0), abs=1e-5)
            assert abs(echo.yaw - 0.5) < 1e-5
            # the echoed velocity setpoint is the position P (MPC_XY_P 0.95) of the error
            assert abs(echo.vx - 0.95 * (2.0 - lpn.x)) < 0.1
            # a velocity feed-forward with the position ignored: it flies North at 1 m/s
            s.set(mask=1 | 2 | YAW_RATE_IGNORE, v=(1.0, 0.0, 0.0))
            t1 = c.sim_time_s()
            lpn2 = c.recv("LOCAL_POSITION_NED", 60, lambda m: _sim_s(m) >= t1 + 5.0)
            assert abs(lpn2.vx - 1.0) < 0.05 and abs(lpn2.vy) < 0.05
            assert abs(lpn2.z + 3.0) < 0.15                   # z still position-controlled
            echo2 = c.recv("POSITION_TARGET_LOCAL_NED", cond=lambda m: _sim_s(m) >= t1 + 5.0)
            assert echo2.type_mask & 3 == 3 and math.isnan(echo2.x)
        st = bridge.stats()["sysid1"]
        assert st["position_targets_accepted"] > 100
        assert bridge.vehicles[0].commander.invalid_position_setpoints == 0


@pytest.mark.parametrize("fields, reason, text", [
    (dict(frame=mavlink.MAV_FRAME_GLOBAL), "unsupported_frame",
     "SET_POSITION_TARGET_LOCAL_NED coordinate frame 0 unsupported\t"),
    (dict(frame=mavlink.MAV_FRAME_LOCAL_OFFSET_NED), "unsupported_frame",
     "SET_POSITION_TARGET_LOCAL_NED coordinate frame 7 unsupported\t"),
    (dict(mask=FORCE_SET), "force_not_supported",
     "SET_POSITION_TARGET_LOCAL_NED force not supported\t"),
    (dict(mask=ALL_IGNORED), "invalid", "SET_POSITION_TARGET_LOCAL_NED invalid\t"),
])
def test_that_what_px4_drops_is_dropped_with_its_statustext_and_is_no_proof_of_life(
        fields, reason, text):
    with running_bridge() as (bridge, (c,)):
        c.wait_ready()
        assert c.set_mode(6) == 0
        with PositionStream(c, rate_hz=20.0, **fields):
            # PX4 sends texts over 50 characters in chunks (id, chunk_seq): the first one
            c.recv("STATUSTEXT", cond=lambda m: m.text == text[:50] and m.chunk_seq == 0)
            assert c.command_result(ARM, 1) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        assert any(t.text.startswith("Arming denied") for t in c.window_texts())
        st = bridge.stats()["sysid1"]
        assert st["position_target_dropped_" + reason] > 0
        assert st.get("setpoints_accepted", 0) == 0


def test_that_an_x_without_y_setpoint_feeds_the_stream_but_px4_control_stops_and_waits():
    """PX4's ``_inputValid``: x and y come in pairs.  The message is proof of life (arming
    works, Offboard stays), but mc_pos_control flies its failsafe: zero velocity."""
    with running_bridge(speed=10.0) as (bridge, (c,)):
        c.wait_ready()
        with PositionStream(c, p=(0.0, 0.0, -2.0)) as s:
            c.collect(0.3)
            assert c.set_mode(6) == 0
            assert c.command_result(ARM, 1) == 0
            t0 = c.sim_time_s()
            c.recv("LOCAL_POSITION_NED", 60, lambda m: _sim_s(m) >= t0 + 6.0 and m.z < -1.8)
            s.set(mask=X_ONLY, p=(30.0, 0.0, 0.0))
            t1 = c.sim_time_s()
            lpn = c.recv("LOCAL_POSITION_NED", 60, lambda m: _sim_s(m) >= t1 + 5.0)
            assert abs(lpn.x) < 0.3 and math.hypot(lpn.vx, lpn.vy) < 0.05 and abs(lpn.vz) < 0.05
            hb = c.wait_heartbeat()
            assert hb.custom_mode == OFFBOARD and hb.base_mode & 128
        assert bridge.vehicles[0].commander.invalid_position_setpoints > 0
