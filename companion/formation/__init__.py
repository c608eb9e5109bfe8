"""Distributed leader-follower formation control (the paper's AIFTSMC)."""

from companion.formation.agent import (
    AgentMessageError,
    AgentReference,
    AgentState,
    AttitudeThrustCommand,
    FormationAgent,
    MissingNeighbourMessageError,
    NeighbourMessage,
    NonNeighbourMessageError,
    StaleMessageError,
)
from companion.formation.graph import FormationGraph, GraphError, UnreachableFollowerError
from companion.formation.position import (
    ConsensusError,
    PositionSmcDiagnostics,
    PositionSmcMemory,
    PositionSmcParams,
    accel_from_thrust_attitude,
    consensus_error,
    position_control,
    saturate_accel,
    thrust_attitude_from_accel,
)

__all__ = [
    "AgentMessageError", "AgentReference", "AgentState", "AttitudeThrustCommand",
    "ConsensusError", "FormationAgent", "FormationGraph", "GraphError",
    "MissingNeighbourMessageError", "NeighbourMessage", "NonNeighbourMessageError",
    "PositionSmcDiagnostics", "PositionSmcMemory", "PositionSmcParams", "StaleMessageError",
    "UnreachableFollowerError", "accel_from_thrust_attitude", "consensus_error",
    "position_control", "saturate_accel", "thrust_attitude_from_accel",
]
