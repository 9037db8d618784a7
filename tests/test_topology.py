"""Topology presets, the Laplacian, and the spanning-tree check."""

import numpy as np
import pytest

from auv_marl.config import TopologyConfig
from auv_marl.topology import GraphError, build_graph


@pytest.mark.parametrize("preset", ["all_pinned", "chain", "mixed_tree", "ring_one_pin"])
@pytest.mark.parametrize("n", [1, 2, 5, 8])
def test_presets_are_rooted_at_the_leader(preset, n):
    graph = build_graph(TopologyConfig(preset=preset), n)
    L = graph.laplacian
    np.testing.assert_allclose(L.sum(axis=1), 0.0)
    assert np.all(np.diag(graph.adjacency) == 0)
    # L + C is nonsingular exactly when the leader roots a spanning tree
    assert np.linalg.matrix_rank(graph.pinned_laplacian) == n
    # all eigenvalues of L + C have positive real part
    assert np.all(np.linalg.eigvals(graph.pinned_laplacian).real > 0)


def test_chain_structure():
    graph = build_graph(TopologyConfig(preset="chain"), 4)
    assert graph.pinning.tolist() == [1, 0, 0, 0]
    assert graph.neighbours[:, 0].tolist() == [-1, 0, 1, 2]
    assert graph.out_neighbours == [[1], [2], [3], []]


def test_unreachable_followers_are_named():
    topo = TopologyConfig(
        preset="custom",
        adjacency=((0, 0, 0, 0), (1, 0, 0, 0), (0, 0, 0, 1), (0, 0, 1, 0)),
        pinning=(1, 0, 0, 0),
    )
    with pytest.raises(GraphError, match=r"auv_3, auv_4"):
        build_graph(topo, 4)


def test_bad_entries_and_self_loops():
    with pytest.raises(GraphError, match="0 or 1"):
        build_graph(TopologyConfig(preset="custom", adjacency=((0, 2), (1, 0)), pinning=(1, 0)), 2)
    with pytest.raises(GraphError, match="self-loops"):
        build_graph(TopologyConfig(preset="custom", adjacency=((1, 0), (1, 0)), pinning=(1, 0)), 2)
    with pytest.raises(GraphError, match="pinning"):
        build_graph(
            TopologyConfig(preset="custom", adjacency=((0, 0), (1, 0)), pinning=(0.5, 0)), 2
        )


def test_environment_rejects_a_bad_graph():
    import auv_marl
    from auv_marl.config import EnvConfig

    topo = TopologyConfig(preset="custom", adjacency=((0, 1), (1, 0)), pinning=(0, 0))
    with pytest.raises(GraphError, match="auv_1, auv_2"):
        auv_marl.parallel_env(config=EnvConfig(n_agents=2, topology=topo))


def test_mixed_tree_is_as_documented():
    graph = build_graph(TopologyConfig(preset="mixed_tree"), 5)
    assert graph.pinning.tolist() == [1, 1, 0, 0, 0]
    heard = [sorted(np.flatnonzero(row).tolist()) for row in graph.adjacency]
    assert heard == [[1], [0], [0, 1], [1, 2], [2, 3]]
