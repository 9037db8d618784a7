"""Communication graph of the followers and the leader's pinning (the paper's Section 2).

``adjacency[i, j] = 1`` when follower i receives follower j's broadcasts
(a directed edge j -> i); ``pinning[i] = 1`` when follower i receives the
leader. L = D - A with D the diagonal of in-degrees, and K_graph = L + C with
C = diag(pinning). Consensus needs the graph with the leader to contain a
directed spanning tree rooted at the leader: every follower reachable from 0.

Presets (followers are 0-based here, ``auv_{i+1}`` outside):
- ``all_pinned``: every follower hears the leader; no follower links.
- ``chain``: leader -> 1 -> 2 -> ... -> n.
- ``mixed_tree`` (the ``paper`` scenario's default; the paper's Figure 3 is
  missing): the leader pins AUV 1 and AUV 2, which also hear each other; every
  later AUV k hears AUV k-1 and AUV k-2 (AUV 3 hears 1 and 2, AUV 4 hears 2 and
  3, AUV 5 hears 3 and 4).
- ``ring_one_pin``: a directed ring 1 -> 2 -> ... -> n -> 1 with the leader
  pinning follower 1 only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from auv_marl.config import TopologyConfig

__all__ = ["Graph", "GraphError", "build_graph"]


class GraphError(ValueError):
    """The communication graph is unusable (bad values or no spanning tree from the leader)."""


@dataclass(frozen=True)
class Graph:
    """A validated communication graph.

    Attributes:
        adjacency: (n, n) a_ij in {0, 1}, zero diagonal.
        pinning: (n,) c_i in {0, 1}.
        neighbours: (n, max_in_degree) in-neighbour indices, padded with -1.
    """

    adjacency: np.ndarray
    pinning: np.ndarray
    neighbours: np.ndarray

    @property
    def n_agents(self) -> int:
        return self.adjacency.shape[0]

    @property
    def laplacian(self) -> np.ndarray:
        """L = D - A, (n, n)."""
        return np.diag(self.adjacency.sum(axis=1)) - self.adjacency

    @property
    def pinned_laplacian(self) -> np.ndarray:
        """K_graph = L + C, (n, n)."""
        return self.laplacian + np.diag(self.pinning)

    @property
    def max_in_degree(self) -> int:
        return self.neighbours.shape[1]

    @property
    def out_neighbours(self) -> list[list[int]]:
        """For each follower, the followers that receive its broadcasts."""
        return [np.flatnonzero(self.adjacency[:, j]).tolist() for j in range(self.n_agents)]


def _preset(preset: str, n: int) -> tuple[np.ndarray, np.ndarray]:
    adjacency = np.zeros((n, n))
    pinning = np.zeros(n)
    if preset == "all_pinned":
        pinning[:] = 1.0
    elif preset == "chain":
        pinning[0] = 1.0
        for i in range(1, n):
            adjacency[i, i - 1] = 1.0
    elif preset == "ring_one_pin":
        pinning[0] = 1.0
        if n > 1:
            for i in range(n):
                adjacency[i, (i - 1) % n] = 1.0
    elif preset == "mixed_tree":
        pinning[: min(2, n)] = 1.0
        if n >= 2:
            adjacency[0, 1] = adjacency[1, 0] = 1.0
        if n >= 3:
            adjacency[2, 0] = adjacency[2, 1] = 1.0
        for i in range(3, n):
            adjacency[i, i - 1] = 1.0
            adjacency[i, i - 2] = 1.0
    else:  # pragma: no cover - TopologyConfig validates the name
        raise GraphError(f"unknown topology preset {preset!r}")
    return adjacency, pinning


def unreachable_followers(adjacency: np.ndarray, pinning: np.ndarray) -> list[int]:
    """0-based followers with no directed path from the leader."""
    n = adjacency.shape[0]
    reached = pinning > 0
    frontier = [int(j) for j in np.flatnonzero(reached)]
    while frontier:
        j = frontier.pop()
        for i in np.flatnonzero(adjacency[:, j] > 0):
            if not reached[i]:
                reached[i] = True
                frontier.append(int(i))
    return [i for i in range(n) if not reached[i]]


def build_graph(config: TopologyConfig, n_agents: int) -> Graph:
    """Build and validate the graph for ``n_agents`` followers.

    Raises:
        GraphError: entries not in {0, 1}, a self-loop, or followers the leader cannot
            reach (named as ``auv_k`` in the message).
    """
    if config.preset == "custom":
        assert config.adjacency is not None and config.pinning is not None
        adjacency = np.asarray(config.adjacency, dtype=float)
        pinning = np.asarray(config.pinning, dtype=float)
        if adjacency.shape != (n_agents, n_agents):
            raise GraphError(
                f"TopologyConfig.adjacency has shape {adjacency.shape}: "
                f"expected ({n_agents}, {n_agents})"
            )
        if pinning.shape != (n_agents,):
            raise GraphError(
                f"TopologyConfig.pinning has shape {pinning.shape}: expected ({n_agents},)"
            )
    else:
        adjacency, pinning = _preset(config.preset, n_agents)
    if not np.all(np.isin(adjacency, (0.0, 1.0))):
        raise GraphError(f"TopologyConfig.adjacency = {adjacency.tolist()}: entries must be 0 or 1")
    if not np.all(np.isin(pinning, (0.0, 1.0))):
        raise GraphError(f"TopologyConfig.pinning = {pinning.tolist()}: entries must be 0 or 1")
    if np.any(np.diag(adjacency) != 0):
        loops = [f"auv_{i + 1}" for i in np.flatnonzero(np.diag(adjacency))]
        raise GraphError(f"TopologyConfig.adjacency has self-loops at {loops}: a_ii must be 0")
    missing = unreachable_followers(adjacency, pinning)
    if missing:
        names = ", ".join(f"auv_{i + 1}" for i in missing)
        raise GraphError(
            f"TopologyConfig.adjacency and TopologyConfig.pinning ({config.preset!r} "
            "topology): the leader does not root a spanning tree: "
            f"no directed path from the leader to {names}; pin one of them or add an edge "
            "from a reachable follower"
        )
    degree = int(adjacency.sum(axis=1).max()) if n_agents else 0
    neighbours = -np.ones((n_agents, max(degree, 1)), dtype=np.int64)
    for i in range(n_agents):
        js = np.flatnonzero(adjacency[i])
        neighbours[i, : len(js)] = js
    return Graph(adjacency, pinning, neighbours)
