"""Exit statuses come from the enums, never from a number typed into a command module."""

from __future__ import annotations

import ast
from pathlib import Path

from companion.exit_codes import EXIT_REQUIREMENTS_FAILED
from companion.offboard.runner import ExitStatus
from companion.sitl import SitlBridgeError

COMPANION = Path(__file__).resolve().parents[2] / "companion"
#: functions whose return value is a process exit status
STATUS_FUNCTIONS = ("main", "fly_mission")


def _literal_statuses(path: Path) -> list[str]:
    """``exit_code = <int>`` and ``return <non-zero int>`` in status functions of a file."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Assign) and isinstance(node.value, ast.Constant) \
                and isinstance(node.value.value, int) \
                and any(isinstance(t, ast.Name) and t.id == "exit_code" for t in node.targets):
            found.append(f"{path.name}:{node.lineno}: exit_code = {node.value.value}")
        if isinstance(node, ast.FunctionDef) and (node.name in STATUS_FUNCTIONS
                                                  or node.name.endswith("_command")):
            for ret in ast.walk(node):
                if isinstance(ret, ast.Return) and isinstance(ret.value, ast.Constant) \
                        and isinstance(ret.value.value, int) and ret.value.value != 0:
                    found.append(f"{path.name}:{ret.lineno}: {node.name} returns "
                                 f"{ret.value.value}")
    return found


def test_that_the_finder_sees_a_typed_exit_status(tmp_path):
    f = tmp_path / "m.py"
    f.write_text("class E(Exception):\n    exit_code = 11\n\n"
                 "def fly_mission():\n    return 1\n")
    assert len(_literal_statuses(f)) == 2


def test_that_no_companion_module_types_an_exit_status_as_a_number():
    found = [hit for f in sorted(COMPANION.rglob("*.py")) if f.name != "exit_codes.py"
             for hit in _literal_statuses(f)]
    assert found == []


def test_that_a_sitl_plant_failure_exits_as_preflight_failed():
    assert SitlBridgeError("x").exit_code == ExitStatus.PREFLIGHT_FAILED.exit_code
    assert EXIT_REQUIREMENTS_FAILED not in {s.exit_code for s in ExitStatus}
