"""Mission files: versioned YAML schema validated into frozen dataclasses.

>>> from companion.mission import load_mission
>>> m = load_mission("missions/field160.yaml")
>>> m.leader.id, m.field.area_m2
('uav1', 160.0)

See ``docs/mission-schema.md`` for every key (unit, range, default).
"""

from companion.errors import MissionError
from companion.mission.load import load_mission, mission_from_dict, vehicle_model_defaults
from companion.mission.schema import (
    SCHEMA_VERSION,
    AutopilotConfig,
    ControlConfig,
    Field,
    FieldSource,
    Formation,
    FormationOffset,
    GeodeticOrigin,
    GraphEdge,
    GuidanceConfig,
    MavlinkEndpoint,
    Mission,
    Obstacle,
    SafetyConfig,
    SimConfig,
    SlidingModeGains,
    SprayConfig,
    TimingConfig,
    TransportConfig,
    VehicleModel,
    VehicleSpec,
    WindConfig,
)

__all__ = [
    "SCHEMA_VERSION", "MissionError", "load_mission", "mission_from_dict",
    "vehicle_model_defaults", "Mission", "Field", "FieldSource", "GeodeticOrigin", "VehicleModel",
    "VehicleSpec", "MavlinkEndpoint", "Formation", "FormationOffset", "GraphEdge", "Obstacle",
    "GuidanceConfig", "SlidingModeGains", "ControlConfig", "AutopilotConfig", "WindConfig",
    "TimingConfig", "SafetyConfig", "SimConfig", "TransportConfig", "SprayConfig",
]
