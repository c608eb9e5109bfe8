"""The package layout holds: flightcore imports neither side, sim_bridge imports nothing from
companion, the companion core (mission, planning, control, transport, report) does not import
the plant, and no two companion modules import each other (no import circle).

Two kinds of check: static (every ``import`` statement of every module, function-level ones
included, read with ``ast``) and dynamic (importing in a fresh interpreter and looking at
``sys.modules``), so that neither a lazy import nor a re-export can hide a dependency.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("flightcore", "companion", "sim_bridge")


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for f in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(f.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = f
    return out


MODULES = _modules()


def _imports(path: Path) -> set[str]:
    """Every first-party module a file imports (``from pkg import submodule`` names the
    submodule; ``from pkg.mod import name`` the module)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            subs = [f"{node.module}.{a.name}" for a in node.names]
            names = [m for m in subs if m in MODULES] or [node.module]
        for name in names:
            while name and name not in MODULES:
                name = name.rpartition(".")[0]
            if name:
                found.add(name)
    return found


GRAPH = {m: _imports(f) - {m} for m, f in MODULES.items()}


def _offenders(importer_prefix: str, imported_prefix: str) -> list[str]:
    return sorted(f"{m} imports {t}" for m, ts in GRAPH.items()
                  if m.split(".")[0] == importer_prefix
                  for t in ts if t.split(".")[0] == imported_prefix)


def test_that_the_import_graph_sees_the_known_edges():
    # guards the checks below against a parser that finds nothing
    assert "flightcore.frames" in GRAPH["companion.frames"]
    assert "flightcore.sliding" in GRAPH["sim_bridge.autopilot.inner_loop"]
    assert "sim_bridge.bridge" in GRAPH["companion.fly"]        # a function-level import


@pytest.mark.parametrize("importer, imported", [("sim_bridge", "companion"),
                                                ("flightcore", "companion"),
                                                ("flightcore", "sim_bridge")])
def test_that_no_module_imports_the_other_side(importer, imported):
    assert _offenders(importer, imported) == []


#: companion modules that drive the plant (`companion sim` and its PX4 position-control path,
#: the campaign's perturbed plants, `--sitl`, `--sitl --distributed`'s launcher, the
#: benchmarks); no other companion module may import sim_bridge.
PLANT_DRIVERS = {"companion.plant", "companion.sitl", "companion.fly", "companion.cli",
                 "companion.bench", "companion.sim.setpoint_paths", "companion.campaign.flight",
                 "companion.campaign.conditions", "companion.distributed.launcher",
                 "companion.sim.tick_loop"}


def test_that_only_the_plant_drivers_of_the_companion_import_sim_bridge():
    importers = {line.split(" imports ")[0] for line in _offenders("companion", "sim_bridge")}
    assert importers - PLANT_DRIVERS == set()


def _fresh_import(code: str) -> dict:
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.splitlines()[-1])


def test_that_importing_all_of_sim_bridge_loads_no_companion_module():
    loaded = _fresh_import(
        "import importlib, json, pkgutil, sys, sim_bridge\n"
        "for m in pkgutil.walk_packages(sim_bridge.__path__, 'sim_bridge.'):\n"
        "    importlib.import_module(m.name)\n"
        "print(json.dumps(sorted(sys.modules)))")
    assert "sim_bridge.bridge" in loaded and "sim_bridge.__main__" in loaded
    assert [m for m in loaded if m.split(".")[0] == "companion"] == []


def test_that_loading_and_planning_a_mission_loads_no_plant_module():
    loaded = _fresh_import(
        "import json, sys\n"
        "from companion.mission import load_mission\n"
        "from companion.plan import build_flight_plan\n"
        "from companion.pilot import FormationPilot\n"
        "m = load_mission('missions/field160.yaml')\n"
        "FormationPilot(m, build_flight_plan(m)); m.vehicle_params()\n"
        "print(json.dumps(sorted(sys.modules)))")
    assert "companion.pilot" in loaded and "flightcore.vehicle" in loaded
    assert [m for m in loaded if m.split(".")[0] == "sim_bridge"] == []
def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_that_the_cycle_finder_finds_a_circle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_that_no_modules_import_each_other_in_a_circle():
    # a package __init__ importing its own submodules is not a circle
    graph = {m: {t for t in ts if not m.startswith(t + ".")} for m, ts in GRAPH.items()}
    assert _cycles(graph) == []


@pytest.mark.parametrize("module", ["companion.bench", "companion.fly_bench",
                                    "companion.commands", "companion.fly", "companion.cli",
                                    "sim_bridge.bridge", "flightcore.frames"])
def test_that_each_entry_module_imports_alone_in_a_fresh_interpreter(module):
    loaded = _fresh_import(f"import importlib, json, sys\nimportlib.import_module({module!r})\n"
                           "print(json.dumps(sorted(sys.modules)))")
    assert module in loaded
