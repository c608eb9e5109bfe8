"""Leader-follower communication graph of the formation (paper section II.A and eq. 35).

The leader (agent 0 in the paper) tracks the mission reference itself; its formation error is
``e_0 = xi_0 - r_0``, i.e. it has "leader access" b = 1 to the reference and no neighbours.
The followers form a directed graph: ``a_ij > 0`` means follower *i* receives follower *j*'s
state, ``b_i > 0`` means follower *i* receives the leader's state.  The matrices ``A``, ``D``,
``L = D - A`` and ``B`` are over the followers only, in the order the followers were given,
exactly like eq. (35) (field160: uav2 receives from the leader uav1, uav3 from uav2)::

    A = [[0, 0], [1, 0]],  D = diag(0, 1),  L = [[0, 0], [-1, 1]],  B = diag(1, 0)

Validation (all errors are :class:`GraphError`, a ``ValueError``; the messages do not carry a
YAML path, the mission loader prefixes it): positive finite weights, no self loops, no unknown
ids, the leader receives from nobody, and every follower reaches the leader by a directed path
(otherwise ``L + B`` is singular and the consensus errors (11) do not determine the formation).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np


class GraphError(ValueError):
    """Invalid formation graph.  ``vehicle_id`` names the offending vehicle (or ``None``)."""

    def __init__(self, message: str, vehicle_id: str | None = None):
        super().__init__(message)
        self.vehicle_id = vehicle_id


class UnknownVehicleError(GraphError):
    """An edge names a vehicle that is neither the leader nor a follower."""


class SelfLoopError(GraphError):
    """A vehicle lists itself as a source."""


class InvalidWeightError(GraphError):
    """An edge weight is not a finite number > 0."""


class LeaderHasNeighboursError(GraphError):
    """The leader was given sources; it only tracks the mission reference."""


class UnreachableFollowerError(GraphError):
    """Some followers have no directed path from the leader.  ``follower_ids`` lists them."""

    def __init__(self, message: str, follower_ids: tuple[str, ...]):
        super().__init__(message, follower_ids[0] if follower_ids else None)
        self.follower_ids = follower_ids


@dataclass(frozen=True)
class FormationGraph:
    """Validated directed leader-follower graph; build it with :meth:`from_receive_map`.

    Attributes
    ----------
    leader_id : str
        The leader vehicle (tracks the reference, b = 1, no neighbours).
    follower_ids : tuple[str, ...]
        Followers in matrix order (the order of the receive map).
    receive : Mapping[str, Mapping[str, float]]
        ``receive[i][j]`` = weight with which vehicle *i* uses vehicle *j*'s state
        (``b_i`` if *j* is the leader, ``a_ij`` otherwise); the leader maps to ``{}``.
    """

    leader_id: str
    follower_ids: tuple[str, ...]
    receive: Mapping[str, Mapping[str, float]] = field(repr=False)

    @classmethod
    def from_receive_map(cls, leader_id: str,
                         receive_map: Mapping[str, Mapping[str, float]]) -> FormationGraph:
        """Validate ``{follower_id: {source_id: weight}}`` and build the graph.

        An edge to ``leader_id`` is the follower's leader access ``b_i``; an edge to another
        follower *j* is ``a_ij``.  Raises a :class:`GraphError` subclass naming the vehicle.
        """
        if not isinstance(leader_id, str) or not leader_id:
            raise GraphError(f"leader id must be a non-empty string, got {leader_id!r}")
        if leader_id in receive_map:
            sources = dict(receive_map[leader_id])
            if sources:
                raise LeaderHasNeighboursError(
                    f"{leader_id}: the leader tracks the mission reference and must not "
                    f"receive from other vehicles (got sources {sorted(sources)})", leader_id)
        followers = tuple(str(f) for f in receive_map if f != leader_id)
        if not followers:
            raise GraphError("the formation has no followers")
        known = set(followers) | {leader_id}
        receive: dict[str, Mapping[str, float]] = {leader_id: MappingProxyType({})}
        for fid in followers:
            row: dict[str, float] = {}
            for src, w in dict(receive_map[fid]).items():
                if src == fid:
                    raise SelfLoopError(f"{fid}: a vehicle cannot receive from itself", fid)
                if src not in known:
                    raise UnknownVehicleError(
                        f"{fid}: receives from {src!r}, which is neither the leader "
                        f"{leader_id!r} nor a follower {list(followers)}", fid)
                try:
                    wf = float(w)
                except (TypeError, ValueError):
                    raise InvalidWeightError(
                        f"{fid}: weight of the edge from {src!r} must be a number, got {w!r}",
                        fid) from None
                if not (math.isfinite(wf) and wf > 0.0):
                    raise InvalidWeightError(
                        f"{fid}: weight of the edge from {src!r} must be finite and > 0 "
                        f"(leave the edge out for 0), got {w!r}", fid)
                row[src] = wf
            receive[fid] = MappingProxyType(row)
        unreachable = _unreachable_followers(leader_id, followers, receive)
        if unreachable:
            raise UnreachableFollowerError(
                f"{', '.join(unreachable)}: no directed path from the leader {leader_id!r} "
                f"(follower {unreachable[0]!r} receives neither from the leader nor from a "
                f"follower that does, directly or indirectly)", unreachable)
        return cls(leader_id, followers, MappingProxyType(receive))

    # --- queries -----------------------------------------------------------------------
    @property
    def vehicle_ids(self) -> tuple[str, ...]:
        """Leader first, then the followers in matrix order."""
        return (self.leader_id, *self.follower_ids)

    def neighbours(self, vehicle_id: str) -> Mapping[str, float]:
        """Return the sources of *vehicle_id* with weights (leader as ``b_i``); ``{}`` for it."""
        try:
            return self.receive[vehicle_id]
        except KeyError:
            raise UnknownVehicleError(f"{vehicle_id!r} is not in the formation graph",
                                      vehicle_id) from None

    def leader_access(self, vehicle_id: str) -> float:
        """``b_i``: 1 for the leader (it tracks the reference), the edge weight for followers."""
        if vehicle_id == self.leader_id:
            return 1.0
        return self.neighbours(vehicle_id).get(self.leader_id, 0.0)

    def weight_sum(self, vehicle_id: str) -> float:
        """``d_i + b_i``: the factor that divides (15)/(16) (1 for the leader)."""
        if vehicle_id == self.leader_id:
            return 1.0
        return float(sum(self.neighbours(vehicle_id).values()))

    # --- matrices of eq. (35), over the followers ----------------------------------------
    @property
    def adjacency(self) -> np.ndarray:
        """``A`` (n_f x n_f): ``A[i, j] = a_ij``, follower order of :attr:`follower_ids`."""
        idx = {f: k for k, f in enumerate(self.follower_ids)}
        a = np.zeros((len(idx), len(idx)))
        for f, k in idx.items():
            for src, w in self.receive[f].items():
                if src != self.leader_id:
                    a[k, idx[src]] = w
        return a

    @property
    def degree(self) -> np.ndarray:
        """``D = diag(sum_j a_ij)``."""
        return np.diag(self.adjacency.sum(axis=1))

    @property
    def laplacian(self) -> np.ndarray:
        """``L = D - A``."""
        a = self.adjacency
        return np.diag(a.sum(axis=1)) - a

    @property
    def leader_matrix(self) -> np.ndarray:
        """``B = diag(b_i)``."""
        return np.diag([self.leader_access(f) for f in self.follower_ids])


def _unreachable_followers(leader_id: str, followers: tuple[str, ...],
                           receive: Mapping[str, Mapping[str, float]]) -> tuple[str, ...]:
    """Followers not reached from the leader along source -> receiver edges (BFS)."""
    children: dict[str, list[str]] = {v: [] for v in (leader_id, *followers)}
    for f in followers:
        for src in receive[f]:
            children[src].append(f)
    seen = {leader_id}
    stack = [leader_id]
    while stack:
        for c in children[stack.pop()]:
            if c not in seen:
                seen.add(c)
                stack.append(c)
    return tuple(f for f in followers if f not in seen)
