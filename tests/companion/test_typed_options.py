"""The command line becomes typed options (companion.options) with every flag carried over, and
the lifecycle dispatches every phase through its handler table."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from companion import cli
from companion.offboard.lifecycle import PHASE_HANDLERS, Phase
from companion.options import BenchOptions, FlyOptions, MissionOverrides


def test_that_every_fly_flag_reaches_the_fly_options():
    args = cli.build_parser().parse_args([
        "fly", "m.yaml", "--sitl", "--connect", "udpin:0.0.0.0:1", "--connect", "udpin:0.0.0.0:2",
        "--speed", "3", "--lockstep", "--sitl-thread", "--setpoint-rate-hz", "50",
        "--boot-heading", "90", "--signing-key-file", "k.key", "--provision-signing",
        "--link-faults", "loss=5", "--gcs-port", "14550", "--quiet", "--no-plots",
        "--vehicle", "uav2", "--peers", "udpout:127.0.0.1:3", "--fleet-clock", "vehicle",
        "--distributed", "--mission-duration-s", "20", "--land-after-s", "2",
        "--kill-companion", "uav2@8", "--peer-drop", "uav3@8-10", "--die-at-mission-s", "9"])
    opts = cli._fly_options(args)
    assert opts == FlyOptions(
        sitl=True, connect=("udpin:0.0.0.0:1", "udpin:0.0.0.0:2"), speed=3.0, lockstep=True,
        sitl_thread=True, setpoint_rate_hz=50.0, boot_heading="90",
        signing_key_file=Path("k.key"), provision_signing=True, link_faults="loss=5",
        gcs_port=14550, quiet=True, no_plots=True, vehicle="uav2", peers="udpout:127.0.0.1:3",
        fleet_clock="vehicle", distributed=True, mission_duration_s=20.0, land_after_s=2.0,
        kill_companion="uav2@8", peer_drop="uav3@8-10", die_at_mission_s=9.0)
    # every field was set away from its default: a flag that is not carried over shows here
    defaults = FlyOptions()
    assert all(getattr(opts, f.name) != getattr(defaults, f.name)
               for f in dataclasses.fields(FlyOptions))


def test_that_the_fly_defaults_of_the_parser_are_the_option_defaults():
    args = cli.build_parser().parse_args(["fly", "m.yaml"])
    assert cli._fly_options(args) == FlyOptions()


def test_that_the_options_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        FlyOptions().sitl = True  # type: ignore[misc]  # the point of the test


def test_that_bench_options_refuse_an_unknown_part():
    with pytest.raises(ValueError, match="nope"):
        BenchOptions(only=("sim", "nope"))


def test_that_overrides_change_only_what_they_name():
    from companion.mission import load_mission

    mission = load_mission(Path(__file__).resolve().parents[2] / "missions" / "field160.yaml")
    assert MissionOverrides().apply(mission) is mission
    m = MissionOverrides(inner_loop="aiftsmc").apply(mission)
    assert m.autopilot.inner_loop == "aiftsmc"
    assert dataclasses.replace(m.autopilot, inner_loop=mission.autopilot.inner_loop) \
        == mission.autopilot


def test_that_every_phase_has_its_own_handler():
    assert set(PHASE_HANDLERS) == set(Phase)
    handlers = [PHASE_HANDLERS[p] for p in Phase if p not in (Phase.LANDED, Phase.ABORTED)]
    assert len(set(handlers)) == len(handlers)
