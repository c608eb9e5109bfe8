"""Tier 1: the formation graph reproduces eq. (35) and rejects invalid topologies."""

import math

import numpy as np
import pytest

from companion.formation.graph import (
    FormationGraph,
    GraphError,
    InvalidWeightError,
    LeaderHasNeighboursError,
    SelfLoopError,
    UnknownVehicleError,
    UnreachableFollowerError,
)

FIELD160 = {"uav2": {"uav1": 1.0}, "uav3": {"uav2": 1.0}}


def test_that_field160_graph_gives_the_matrices_of_eq_35():
    g = FormationGraph.from_receive_map("uav1", FIELD160)
    assert g.vehicle_ids == ("uav1", "uav2", "uav3")
    np.testing.assert_array_equal(g.adjacency, [[0, 0], [1, 0]])
    np.testing.assert_array_equal(g.degree, [[0, 0], [0, 1]])
    np.testing.assert_array_equal(g.laplacian, [[0, 0], [-1, 1]])
    np.testing.assert_array_equal(g.leader_matrix, [[1, 0], [0, 0]])


def test_that_neighbours_are_the_own_row_and_the_leader_has_none():
    g = FormationGraph.from_receive_map("uav1", FIELD160)
    assert dict(g.neighbours("uav1")) == {}
    assert dict(g.neighbours("uav2")) == {"uav1": 1.0}
    assert dict(g.neighbours("uav3")) == {"uav2": 1.0}
    assert g.leader_access("uav1") == 1.0 and g.leader_access("uav2") == 1.0
    assert g.leader_access("uav3") == 0.0
    assert g.weight_sum("uav3") == 1.0
    with pytest.raises(UnknownVehicleError):
        g.neighbours("uav9")


def test_that_l_plus_b_is_nonsingular_for_a_valid_graph():
    g = FormationGraph.from_receive_map(
        "L", {"a": {"L": 0.5, "b": 1.0}, "b": {"a": 2.0}, "c": {"b": 1.0, "a": 1.0}})
    eig = np.linalg.eigvals(g.laplacian + g.leader_matrix)
    assert np.all(eig.real > 0)


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf, "x"])
def test_that_a_non_positive_or_non_finite_weight_is_rejected(bad):
    with pytest.raises(InvalidWeightError, match=r"uav3: weight of the edge from 'uav2'"):
        FormationGraph.from_receive_map("uav1", {"uav2": {"uav1": 1}, "uav3": {"uav2": bad}})


def test_that_a_self_loop_is_rejected():
    with pytest.raises(SelfLoopError, match="uav2: a vehicle cannot receive from itself"):
        FormationGraph.from_receive_map("uav1", {"uav2": {"uav1": 1, "uav2": 1}})


def test_that_an_unknown_source_is_rejected():
    with pytest.raises(UnknownVehicleError, match=r"uav3: receives from 'uav9'") as ei:
        FormationGraph.from_receive_map("uav1", {"uav2": {"uav1": 1}, "uav3": {"uav9": 1}})
    assert ei.value.vehicle_id == "uav3"


def test_that_a_leader_with_sources_is_rejected():
    with pytest.raises(LeaderHasNeighboursError, match="uav1: the leader"):
        FormationGraph.from_receive_map("uav1", {"uav1": {"uav2": 1}, "uav2": {"uav1": 1}})


def test_that_a_follower_cycle_without_leader_access_is_rejected_naming_the_followers():
    with pytest.raises(UnreachableFollowerError, match=r"uav3, uav4: no directed path") as ei:
        FormationGraph.from_receive_map(
            "uav1", {"uav2": {"uav1": 1}, "uav3": {"uav4": 1}, "uav4": {"uav3": 1}})
    assert ei.value.follower_ids == ("uav3", "uav4")
    assert isinstance(ei.value, GraphError) and isinstance(ei.value, ValueError)


def test_that_a_follower_without_sources_is_unreachable():
    with pytest.raises(UnreachableFollowerError, match="uav3"):
        FormationGraph.from_receive_map("uav1", {"uav2": {"uav1": 1}, "uav3": {}})


def test_that_reaching_the_leader_only_through_a_follower_is_enough():
    g = FormationGraph.from_receive_map("uav1", {"uav3": {"uav2": 1}, "uav2": {"uav1": 1}})
    assert g.follower_ids == ("uav3", "uav2")
    np.testing.assert_array_equal(g.adjacency, [[0, 1], [0, 0]])
