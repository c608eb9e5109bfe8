"""Opt-in tier: the companion against real PX4 SITL (SIH).  See tests_px4/README.md.

``python -m pytest tests_px4 --px4-build PATH`` (or ``PX4_SITL_BUILD=PATH``), PATH being a
``.../PX4-Autopilot/build/px4_sitl_default`` directory.  Without a build every test of the
tier fails with that message: the tier never passes (or skips) silently.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

from px4sitl import Px4SitlError, check_build  # noqa: E402

NO_BUILD = ("no PX4 SITL build given: this opt-in tier flies the companion against real PX4 "
            "SIH and needs a px4_sitl_default build directory. Run "
            "`python -m pytest tests_px4 --px4-build /path/to/PX4-Autopilot/build/"
            "px4_sitl_default` or set PX4_SITL_BUILD (tests_px4/README.md says how to build it)")


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("px4", "real PX4 SITL tier (tests_px4)")
    group.addoption("--px4-build", action="store", default=None, metavar="PATH",
                    help="PX4 px4_sitl_default build directory (default: $PX4_SITL_BUILD)")
    group.addoption("--px4-results", action="store", default=None, metavar="DIR",
                    help="where the field160 run's summary.json, console and PX4 logs are "
                         "kept (default: runs/px4-sitl)")


@pytest.fixture(scope="session")
def px4_build(request: pytest.FixtureRequest) -> Path:
    """The PX4 build directory; fails every test of the tier when none is given."""
    raw = request.config.getoption("--px4-build") or os.environ.get("PX4_SITL_BUILD")
    if not raw:
        pytest.fail(NO_BUILD, pytrace=False)
    try:
        return check_build(raw)
    except Px4SitlError as exc:
        pytest.fail(f"--px4-build / PX4_SITL_BUILD: {exc}", pytrace=False)


@pytest.fixture(scope="session")
def px4_results(request: pytest.FixtureRequest) -> Path:
    raw = request.config.getoption("--px4-results")
    path = Path(raw) if raw else ROOT / "runs" / "px4-sitl"
    path.mkdir(parents=True, exist_ok=True)
    return path
