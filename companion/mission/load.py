"""Strict loader: mission YAML (or dict) -> :class:`~companion.mission.schema.Mission`.

Rules: unknown keys are rejected at every level, types are checked (a bool is
not a number; an int is accepted where a float is expected; NaN/inf are rejected), bounds
are checked, and every failure is a :class:`~companion.errors.MissionError` whose message
starts with the YAML key path: ``"vehicle_model.mass_kg: must be > 0 (got -1.6)"``.
Cross-checks (graph reachability, separations, obstacle placement, boundary simplicity)
run after each section has been read, so the first error reported is the most local one.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from companion.errors import MissionError
from companion.mission.config_sections import (
    read_autopilot,
    read_control,
    read_guidance,
    read_safety,
    read_sim,
    read_spray,
    read_timing,
    read_transport,
    read_wind,
)
from companion.mission.convert import Section, fail, integer, text
from companion.mission.cross_check import cross_check
from companion.mission.field_sections import merge_file_obstacles, read_field, read_obstacles
from companion.mission.schema import (
    SCHEMA_VERSION,
    Mission,
)
from companion.mission.vehicle_sections import (
    read_formation,
    read_vehicle_model,
    read_vehicles,
    vehicle_model_defaults,
)
from companion.mission.yaml_strict import parse_yaml

__all__ = ["load_mission", "mission_from_dict", "vehicle_model_defaults"]

_TOP_KEYS = ("schema_version", "name", "description", "field", "vehicle_model", "vehicles",
             "formation", "obstacles", "guidance", "control", "autopilot", "wind", "timing",
             "safety", "sim", "transport", "spray")


def mission_from_dict(data: Mapping[str, Any], *, source: str | None = None) -> Mission:
    """Validate a mission given as a (YAML-like) mapping; raises :class:`MissionError`."""
    s = Section(data, "", what="a mapping (the mission document)")
    version = s.get("schema_version", integer())
    if version != SCHEMA_VERSION:
        raise fail("schema_version", f"unsupported schema version; this companion reads "
                                      f"version {SCHEMA_VERSION}", version)
    name = s.get("name", text(ident=False))
    description = s.get("description", text(allow_empty=True), "")
    base_dir = Path(source).resolve().parent if source else Path.cwd()
    fld, file_obstacles = read_field(s.get("field", lambda v, _p: v), "field", base_dir)
    vehicle_model = read_vehicle_model(s.raw("vehicle_model", None), "vehicle_model")
    vehicles = read_vehicles(s.get("vehicles", lambda v, _p: v), "vehicles")
    formation = read_formation(s.get("formation", lambda v, _p: v), "formation", vehicles)
    obstacles = read_obstacles(s.raw("obstacles", None), "obstacles")
    obstacles = merge_file_obstacles(obstacles, file_obstacles)
    guidance = read_guidance(s.raw("guidance", None), "guidance")
    control = read_control(s.raw("control", None), "control")
    autopilot = read_autopilot(s.raw("autopilot", None), "autopilot")
    wind = read_wind(s.raw("wind", None), "wind")
    timing = read_timing(s.raw("timing", None), "timing")
    safety = read_safety(s.raw("safety", None), "safety")
    sim = read_sim(s.raw("sim", None), "sim")
    key_dir = Path(source).parent if source else None      # signing key paths: as written
    transport = read_transport(s.raw("transport", None), "transport", key_dir)
    spray = read_spray(s.raw("spray", None), "spray")
    s.close()
    m = Mission(schema_version=version, name=name, description=description, field=fld,
                vehicle_model=vehicle_model, vehicles=vehicles, formation=formation,
                obstacles=obstacles, guidance=guidance, control=control, autopilot=autopilot,
                wind=wind, timing=timing, safety=safety, sim=sim, transport=transport,
                source=source, spray=spray)
    cross_check(m)
    return m


def load_mission(src: str | Path | Mapping[str, Any]) -> Mission:
    """Load and validate a mission from a YAML file path or an already-parsed mapping.

    Raises
    ------
    MissionError
        On any problem, with the YAML key path first in the message; a YAML syntax error
        names the line and column; a missing file says so.
    """
    if isinstance(src, Mapping):
        return mission_from_dict(src)
    path = Path(src)
    try:
        text_ = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise MissionError("", f"{path}: cannot read mission file: {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:
        line = path.read_bytes()[:exc.start].count(b"\n") + 1
        raise MissionError("", f"{path}: line {line}: not UTF-8 text (byte "
                               f"0x{exc.object[exc.start]:02x} at offset {exc.start})") from exc
    data = parse_yaml(text_, str(path))
    if data is None:
        raise MissionError("", f"{path}: the mission file is empty")
    return mission_from_dict(data, source=str(path))
