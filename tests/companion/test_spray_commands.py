"""Tier 1/2: the spray boom over MAVLink (DO_SET_ACTUATOR / DO_SET_SERVO) from the lifecycle,
against the scripted PX4 (FakeClock, in-memory link), and the spray section of the mission."""

from __future__ import annotations

import math

import pytest
from _field_files import mission_dict
from test_lifecycle import Rig

from companion.errors import MissionError
from companion.mission import mission_from_dict
from companion.offboard.lifecycle import Phase
from companion.transport.mavlink_codec import MavCmd

from _px4_fake import Px4Script

SPRAY_ON = dict(command="do_set_actuator", actuator=2, actuator_set=0, on_value=0.8,
                off_value=-1.0, servo_instance=9, on_pwm_us=1900.0, off_pwm_us=1100.0,
                min_ground_speed_m_s=0.3, detour_off_m=0.5)


def _spray(**kw):
    from companion.mission.schema import SprayConfig

    return SprayConfig(**{**SPRAY_ON, **kw})


def _flying_rig(script=None, **spray_kw):
    rig = Rig(script, spray=_spray(**spray_kw))
    rig.run_until(lambda lc: lc.phase is Phase.FLYING)
    rig.run_until(lambda lc: rig.px4.z_up_m > 2.0)
    return rig


def _spray_cmds(rig, command=MavCmd.DO_SET_ACTUATOR):
    return rig.sent("command_long", int(command))


def test_that_the_boom_is_switched_with_do_set_actuator_on_changes_only():
    rig = _flying_rig()
    for _ in range(5):
        rig.lc.set_spray(True)
        rig.tick()
    (t_on, f_on), = _spray_cmds(rig)
    assert f_on["param2"] == 0.8 and f_on["param7"] == 0.0       # Actuator Set 2, set index 0
    assert all(math.isnan(f_on[f"param{k}"]) for k in (1, 3, 4, 5, 6))   # others unchanged
    for _ in range(5):
        rig.lc.set_spray(False)
        rig.tick()
    cmds = _spray_cmds(rig)
    assert len(cmds) == 2 and cmds[1][1]["param2"] == -1.0
    # PX4 saw both and acknowledged both
    assert [p[1] for _t, p in rig.px4.actuator_commands] == pytest.approx([0.8, -1.0])  # float32
    assert [e.result for e in rig.lc.spray.events] == ["ACCEPTED", "ACCEPTED"]
    assert rig.lc.spray.summary()["accepted"] == 2


def test_that_landing_turns_the_spray_off_before_the_land_command():
    rig = _flying_rig()
    rig.lc.set_spray(True)
    rig.tick()
    rig.lc.request_land("test")
    rig.tick()
    sent = [(n, f.get("command"), f.get("param2")) for _t, (n, f) in rig.link.sent
            if n == "command_long" and f.get("command") in (21, 187)]
    assert [c for _n, c, _p in sent] == [187, 187, 21]         # on, off, then Land
    assert sent[1][2] == -1.0
    off = rig.lc.spray.events[-1]
    assert not off.on and off.reason.startswith("leaving formation flight: landing")
    # a gate asking for spray after that is ignored (not flying)
    rig.lc.set_spray(True)
    rig.tick()
    assert len(_spray_cmds(rig)) == 2


def test_that_a_px4_failsafe_turns_the_spray_off_first():
    rig = Rig(Px4Script(failsafe_at_s=9.0), spray=_spray())
    rig.run_until(lambda lc: lc.phase is Phase.FLYING)
    while rig.lc.phase is Phase.FLYING:
        rig.lc.set_spray(True)
        rig.tick()
    rig.run_until(lambda lc: lc.terminal, max_s=80)
    order = [f.get("command") for _t, (n, f) in rig.link.sent if n == "command_long"
             and f.get("command") in (21, 187)]
    assert order[:3] == [187, 187, 21], order        # on, off (first), then Land
    assert rig.lc.spray.events[-1].reason == "leaving formation flight: failsafe"


def test_that_an_unacknowledged_spray_command_is_retried_then_reported():
    rig = _flying_rig(Px4Script(answer_spray=False))
    rig.lc.set_spray(True)
    rig.run_until(lambda lc: rig.lc.spray.events[-1].result is not None, max_s=40)
    ev = rig.lc.spray.events[-1]
    assert ev.result == "NO_ACK" and ev.attempts == 4        # 1 + command_retries (3)
    assert len(rig.px4.actuator_commands) == 4


def test_that_do_set_servo_is_sent_and_px4s_refusal_is_recorded():
    rig = _flying_rig(command="do_set_servo", servo_instance=10, on_pwm_us=1850.0)
    rig.lc.set_spray(True)
    for _ in range(30):
        rig.tick()
    (_, f), = _spray_cmds(rig, MavCmd.DO_SET_SERVO)
    assert (f["param1"], f["param2"]) == (10.0, 1850.0)
    assert rig.lc.spray.events[-1].result == "UNSUPPORTED"      # the fake answers like PX4
    assert rig.lc.spray.summary()["refused"] == 1


# ------------------------------------------------------------------------- mission section
def test_that_the_spray_section_is_validated(tmp_path):
    d = mission_dict(None)
    del d["field"]["boundary"]
    d["field"]["boundary_enu_m"] = [[0, 0], [30, 0], [30, 20], [0, 20]]
    d["spray"] = {"command": "do_set_servo", "servo_instance": 11}
    m = mission_from_dict(d)
    assert m.spray.command == "do_set_servo" and m.spray.servo_instance == 11
    assert m.spray.on_pwm_us == 1900.0 and m.spray.min_ground_speed_m_s == 0.3
    d["spray"] = {"command": "do_set_servo", "actuator": 1}
    with pytest.raises(MissionError, match=r"spray.actuator: unknown key for spray command "
                                           r"'do_set_servo'"):
        mission_from_dict(d)
    d["spray"] = {"actuator": 7}
    with pytest.raises(MissionError, match=r"spray.actuator: must be <= 6"):
        mission_from_dict(d)
    d["spray"] = {"on_value": 0.5, "off_value": 0.5}
    with pytest.raises(MissionError, match=r"spray.off_value: must differ from the on value"):
        mission_from_dict(d)
    del d["spray"]
    assert mission_from_dict(d).spray is None
