"""Per-agent reward terms, accumulated over the physics steps of one decision.

Weights come from :class:`~auv_marl.config.RewardConfig`. Per follower i, over a
decision of ``decision_interval`` physics steps of h seconds:

================  ======================================================================
tracking          -w * sum_k h (||p_i - delta_i - p_0|| + ||v_i - v_0|| + ||att_i - att_0||)
control_effort    -w * sum_k h ||u_applied / u_m||^2
broadcast         -w * (physics steps of the decision with a broadcast; those whose only
                  broadcasts were forced window-start samples only with
                  ``charge_forced_broadcasts``)
collision         -w if the follower was in collision at an instant of the decision
safety_margin     -w * sum_k h clip(1 - (min_o (d_io - D_s,o)) / margin, 0, 1)
shield_correction -w * sum_k h ||u_shielded - u|| / u_m (what the CBF shield changed of
                  the commanded input u; 0 without a shield)
neighbour_        w * mean over i's out-neighbours j (the followers receiving i's
tracking          broadcasts) of j's weighted tracking term (<= 0; 0 without out-neighbours)
================  ======================================================================

Running terms are time integrals, so their scale does not depend on the decision
interval. Arrays are (B, n), batched like the core; the PettingZoo face reads row 0.
"""

from __future__ import annotations

import math

import numpy as np

from auv_marl._jit import njit
from auv_marl.config import RewardConfig
from auv_marl.simulation import Simulation

__all__ = ["TERMS", "RewardAccumulator"]

TERMS = (
    "tracking",
    "control_effort",
    "broadcast",
    "collision",
    "safety_margin",
    "shield_correction",
    "neighbour_tracking",
)


TRACKING, EFFORT, BROADCAST, COLLISION, MARGIN, SHIELD, NEIGHBOURS = range(len(TERMS))


@njit
def _accumulate(
    errors: np.ndarray,
    applied_u: np.ndarray,
    distances: np.ndarray,
    safety_distances: np.ndarray,
    broadcast: np.ndarray,
    forced_broadcast: np.ndarray,
    charge_forced: bool,
    collided: np.ndarray,
    commanded: np.ndarray,
    shielded: np.ndarray,
    dt: float,
    effort_scale: float,
    correction_scale: float,
    margin: float,
    live: np.ndarray,
    raw: np.ndarray,
) -> None:
    """Add one physics step to the raw (unweighted) terms ``raw`` (len(TERMS), B, n).

    Args:
        errors: (3, B, n) tracking errors.  applied_u: (B, n, 5).
        distances: (B, n, m) to obstacle centres.  safety_distances: (B, m).
        broadcast, collided: (B, n) this step's broadcasts and collisions.
        forced_broadcast: (B, n) broadcasts that were forced samples only; charged if
            ``charge_forced``.
        commanded, shielded: (B, n, 5) the input commanded and what the shield made of it
            (the same array without a shield).
        live: (B,) the envs whose episode still runs in this decision (the others add nothing).
    """
    B, n = applied_u.shape[0], applied_u.shape[1]
    for b in range(B):
        if not live[b]:
            continue
        for i in range(n):
            raw[TRACKING, b, i] += (errors[0, b, i] + errors[1, b, i] + errors[2, b, i]) * dt
            square = 0.0
            for k in range(applied_u.shape[2]):
                square += applied_u[b, i, k] * applied_u[b, i, k]
            raw[EFFORT, b, i] += square * effort_scale
            charged = broadcast[b, i] and (charge_forced or not forced_broadcast[b, i])
            raw[BROADCAST, b, i] += 1.0 if charged else 0.0
            change = 0.0
            for k in range(commanded.shape[2]):
                change += (shielded[b, i, k] - commanded[b, i, k]) ** 2
            raw[SHIELD, b, i] += math.sqrt(change) * correction_scale
            if collided[b, i]:
                raw[COLLISION, b, i] = 1.0
            if distances.shape[2] == 0:
                continue
            gap = math.inf
            for o in range(distances.shape[2]):
                gap = min(gap, distances[b, i, o] - safety_distances[b, o])
            raw[MARGIN, b, i] += min(max(1.0 - gap / margin, 0.0), 1.0) * dt


@njit
def _weigh(
    raw: np.ndarray, negative_weights: np.ndarray, terms: np.ndarray, reward: np.ndarray
) -> None:
    """terms = raw * negative_weights (len(TERMS), B, n) and reward = their sum over the
    terms, added in TERMS order (B, n)."""
    for b in range(raw.shape[1]):
        for i in range(raw.shape[2]):
            total = 0.0
            for t in range(raw.shape[0]):
                value = raw[t, b, i] * negative_weights[t]
                terms[t, b, i] = value
                total = value if t == 0 else total + value
            reward[b, i] = total


class RewardAccumulator:
    """Accumulates the raw terms of a decision for a batch, then weights them.

    ``raw`` (len(TERMS), B, n) holds, in TERMS order, the integrated tracking error
    (m s + ...), the integrated effort, the number of physics steps with a charged
    broadcast (a step may hold two: a request at its start, the instant's at its end), whether a
    collision happened (0 or 1), the integrated near-miss ramp and the integrated
    shield correction (s).
    """

    def __init__(self, config: RewardConfig, sim: Simulation) -> None:
        self.config = config
        self.sim = sim
        self.raw = np.zeros((len(TERMS), sim.num_envs, sim.n_agents))
        self._every_env = np.ones(sim.num_envs, dtype=np.bool_)
        self._effort_scale = sim.dt / sim.config.dynamics.u_max**2
        self._correction_scale = sim.dt / sim.config.dynamics.u_max
        w = config
        weights = (
            w.tracking,
            w.control_effort,
            w.broadcast,
            w.collision,
            w.safety_margin,
            w.shield_correction,
            0.0,  # neighbour_tracking: no raw term of its own, formed from the others'
        )
        self._negative_weights = -np.array(weights, dtype=float)
        # mean over out-neighbours: row i averages the followers j with a_ji = 1
        receives = sim.graph.adjacency.T.astype(float)  # [i, j] = a_ji
        listeners = receives.sum(axis=1, keepdims=True)
        self._credit = config.neighbour_tracking * np.divide(
            receives, listeners, out=np.zeros_like(receives), where=listeners > 0
        )

    def start(self) -> None:
        """Zero the accumulators at the start of a decision."""
        self.raw.fill(0.0)

    def add_physics_step(
        self,
        live: np.ndarray | None = None,
        commanded: np.ndarray | None = None,
        shielded: np.ndarray | None = None,
    ) -> None:
        """Add the physics step the simulation just made (for the ``live`` (B,) envs);
        ``commanded`` and ``shielded`` (B, n, 5): the input commanded and the shield's
        (None: no shield, no correction)."""
        sim = self.sim
        if commanded is None or shielded is None:
            commanded = shielded = sim.applied_u
        _accumulate(
            sim.tracking_error_array(),
            sim.applied_u,
            sim.obstacle_distances,
            sim.obstacles.safety_distances,
            sim.broadcast,
            sim.forced_broadcast,
            self.config.charge_forced_broadcasts,
            sim.collided,
            commanded,
            shielded,
            sim.dt,
            self._effort_scale,
            self._correction_scale,
            self.config.margin,
            self._every_env if live is None else live,
            self.raw,
        )

    def weighted(self) -> tuple[np.ndarray, np.ndarray]:
        """The weighted terms of the decision, (len(TERMS), B, n) in TERMS order (all <= 0),
        and the reward, their sum (B, n)."""
        raw = self.raw
        terms, reward = np.empty_like(raw), np.empty(raw.shape[1:])
        _weigh(raw, self._negative_weights, terms, reward)
        if self.config.neighbour_tracking:  # (weight 0: the term is zero, nothing to add)
            terms[NEIGHBOURS] = terms[TRACKING] @ self._credit.T
            reward += terms[NEIGHBOURS]
        return terms, reward
