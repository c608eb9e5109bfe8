"""``python -m tools.check``: what CI runs, for a contributor's machine, fast tier first.

1. the lint gate ``ruff check companion sim_bridge flightcore tests``,
2. the type gate ``mypy flightcore sim_bridge companion``,
3. the fast test tier ``python -m pytest -q -m "not slow"``,
4. with ``--all``: the slow tier ``python -m pytest -q -m slow`` (the whole-mission flights,
   MAVLink SITL runs, fuzz profiles).

Stops at the first step that fails and exits with its status.  Extra arguments after ``--``
go to pytest (e.g. ``python -m tools.check -- -x tests/companion``).  CI itself (``.ci/run``)
runs the two gates and then the README's ``python -m pytest -q`` (everything).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GATES = (
    ("ruff", [sys.executable, "-m", "ruff", "check", "companion", "sim_bridge", "flightcore",
              "tests"]),
    ("mypy", [sys.executable, "-m", "mypy", "flightcore", "sim_bridge", "companion"]),
)


def _run(name: str, cmd: list[str]) -> int:
    print(f"== {name}: {' '.join(cmd[2:] if cmd[0] == sys.executable else cmd)}", flush=True)
    t0 = time.monotonic()
    rc = subprocess.call(cmd, cwd=ROOT, env=os.environ.copy())
    print(f"== {name}: {'ok' if rc == 0 else f'FAILED (exit {rc})'} in "
          f"{time.monotonic() - t0:.0f} s", flush=True)
    return rc


def main(argv: list[str] | None = None) -> int:
    """Run the gates, the fast tier and with ``--all`` the slow tier; return the first failure."""
    p = argparse.ArgumentParser(prog="python -m tools.check", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--all", action="store_true", help="also run the slow tier afterwards")
    p.add_argument("--no-gates", action="store_true", help="skip ruff and mypy")
    p.add_argument("pytest_args", nargs="*", help="passed to pytest (after --)")
    args = p.parse_args(argv)
    steps = [] if args.no_gates else list(GATES)
    pytest = [sys.executable, "-m", "pytest", "-q"]
    steps.append(("fast tier", pytest + ["-m", "not slow", *args.pytest_args]))
    if args.all:
        steps.append(("slow tier", pytest + ["-m", "slow", *args.pytest_args]))
    for name, cmd in steps:
        rc = _run(name, cmd)
        if rc != 0:
            return rc
    return 0


if __name__ == "__main__":
    sys.exit(main())
