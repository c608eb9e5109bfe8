"""Each optional mission key has its default in one place, the schema dataclass: a mission that
leaves a section out gets exactly that dataclass's defaults, and a loader that wrote its own
(different) default would fail here."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest
import yaml

from companion.mission import mission_from_dict
from companion.mission.convert import field_defaults
from companion.mission.schema import (
    AutopilotConfig,
    GuidanceConfig,
    SafetyConfig,
    SimConfig,
    SprayConfig,
    TimingConfig,
    TransportConfig,
    WindConfig,
)

FIELD160 = Path(__file__).resolve().parents[2] / "missions" / "field160.yaml"


@pytest.fixture(scope="module")
def base() -> dict:
    return yaml.safe_load(FIELD160.read_text())


@pytest.mark.parametrize("section, cls", [
    ("guidance", GuidanceConfig), ("autopilot", AutopilotConfig), ("timing", TimingConfig),
    ("safety", SafetyConfig), ("sim", SimConfig), ("transport", TransportConfig),
])
def test_that_a_section_left_out_takes_the_dataclass_defaults(base, section, cls):
    data = copy.deepcopy(base)
    del data[section]
    got = getattr(mission_from_dict(data), section)
    assert got == cls(), f"{section}: loader defaults differ from {cls.__name__}()"


def test_that_the_control_defaults_are_the_dataclass_defaults(base):
    data = copy.deepcopy(base)
    data["control"] = {k: v for k, v in data["control"].items()
                       if k in ("position", "attitude")}
    c = mission_from_dict(data).control
    for name, value in field_defaults(type(c)).items():
        assert getattr(c, name) == value, name


def test_that_a_gust_wind_without_keys_takes_the_dataclass_defaults(base):
    data = copy.deepcopy(base)
    data["wind"] = {"model": "gusts"}
    assert mission_from_dict(data).wind == WindConfig(model="gusts")


@pytest.mark.parametrize("command", ["do_set_actuator", "do_set_servo"])
def test_that_a_spray_section_with_only_its_command_takes_the_dataclass_defaults(base, command):
    data = copy.deepcopy(base)
    data["spray"] = {"command": command}
    assert mission_from_dict(data).spray == SprayConfig(command=command)


def test_that_every_section_default_is_a_value_not_a_missing_marker():
    for cls in (GuidanceConfig, AutopilotConfig, TimingConfig, SafetyConfig, SimConfig,
                TransportConfig, SprayConfig):
        defaults = field_defaults(cls)
        assert set(defaults) == set(cls.__dataclass_fields__), cls.__name__
