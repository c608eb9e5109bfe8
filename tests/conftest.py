"""Test tiers: the ``slow`` and ``sitl`` markers by module, so the fast tier can run first.

``python -m pytest -m "not slow"`` is the fast tier (unit tests and short loopback tests);
``python -m pytest`` (the README and CI command) still runs everything.  A module is ``slow``
when it flies whole missions (in-process or through MAVLink), starts interpreters or runs
the fuzz profiles; ``sitl`` marks the ones that fly or talk to the sim_bridge plant over real
loopback UDP (every ``sitl`` module is also ``slow``).  ``python -m tools.check`` runs the
gates and then the fast tier.  Paths are relative to this directory;
``tests/test_tiers.py`` fails if one of them no longer exists.
"""

from __future__ import annotations

from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent

SITL = (
    "integration",
    "companion/test_fly_bridge_process.py",
    "companion/test_plant_mapping.py",
    "sim_bridge/test_mavsdk_client.py",
    "sim_bridge/test_protocol_cli.py",
    "sim_bridge/test_protocol_lockstep.py",
    "sim_bridge/test_protocol_position_target.py",
)
SLOW = SITL + (
    "fuzz",
    "test_package_layout.py",
    "companion/test_baselines.py",
    "companion/test_campaign.py",
    "companion/test_distributed_loopback.py",
    "companion/test_field160_sim.py",
    "companion/test_sim_digest.py",
    "companion/test_field_flights.py",
    "companion/test_formation_join.py",
    "companion/test_pilot_fast_path.py",
    "companion/test_vehicle_pilot_matches_fleet_pilot.py",
    "sim_bridge/test_px4_calibration.py",
)


def _under(path: Path, entries: tuple[str, ...]) -> bool:
    return any(path == HERE / e or (HERE / e) in path.parents for e in entries)


def pytest_collection_modifyitems(config, items) -> None:
    for item in items:
        path = Path(str(item.path)).resolve()
        if _under(path, SITL):
            item.add_marker(pytest.mark.sitl)
        if _under(path, SLOW):
            item.add_marker(pytest.mark.slow)
