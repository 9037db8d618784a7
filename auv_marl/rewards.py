"""Per-agent reward terms, accumulated over the physics steps of one decision.

Weights come from :class:`~auv_marl.config.RewardConfig`. Per follower i, over a
decision of ``decision_interval`` physics steps of h seconds:

================  ======================================================================
tracking          -w * sum_k h (||p_i - delta_i - p_0|| + ||v_i - v_0|| + ||att_i - att_0||)
control_effort    -w * sum_k h ||u_applied / u_m||^2
broadcast         -w * (broadcasts during the decision)
collision         -w if the follower was in collision at an instant of the decision
safety_margin     -w * sum_k h clip(1 - (min_o (d_io - D_s,o)) / margin, 0, 1)
================  ======================================================================

Running terms are time integrals, so their scale does not depend on the decision
interval. Arrays are (B, n), batched like the core; the PettingZoo face reads row 0.
"""

from __future__ import annotations

import numpy as np

from auv_marl.config import RewardConfig
from auv_marl.simulation import Simulation

__all__ = ["TERMS", "RewardAccumulator"]

TERMS = ("tracking", "control_effort", "broadcast", "collision", "safety_margin")


class RewardAccumulator:
    """Accumulates the raw terms of a decision for a batch, then weights them."""

    def __init__(self, config: RewardConfig, sim: Simulation) -> None:
        self.config = config
        self.sim = sim
        shape = (sim.num_envs, sim.n_agents)
        self.tracking = np.zeros(shape)
        self.effort = np.zeros(shape)
        self.margin = np.zeros(shape)
        self.broadcasts = np.zeros(shape, dtype=np.int64)
        self.collided = np.zeros(shape, dtype=bool)
        self._effort_scale = sim.dt / sim.config.dynamics.u_max**2

    def start(self) -> None:
        """Zero the accumulators at the start of a decision."""
        for array in (self.tracking, self.effort, self.margin, self.broadcasts, self.collided):
            array.fill(0)

    def add_physics_step(self) -> None:
        """Add the physics step the simulation just made."""
        sim, dt = self.sim, self.sim.dt
        pos_err, vel_err, att_err = sim.tracking_errors()
        self.tracking += (pos_err + vel_err + att_err) * dt
        self.effort += np.einsum("bnk,bnk->bn", sim.applied_u, sim.applied_u) * self._effort_scale
        if sim.obstacles.count:
            gap = (sim.obstacle_distances - sim.obstacles.safety_distances[:, None]).min(axis=2)
            self.margin += np.clip(1.0 - gap / self.config.margin, 0.0, 1.0) * dt
        self.broadcasts += sim.broadcast
        self.collided |= sim.collided

    def terms(self) -> dict[str, np.ndarray]:
        """The weighted terms of the decision, name -> (B, n) (all <= 0)."""
        w = self.config
        return {
            "tracking": -w.tracking * self.tracking,
            "control_effort": -w.control_effort * self.effort,
            "broadcast": -w.broadcast * self.broadcasts,
            "collision": -w.collision * self.collided,
            "safety_margin": -w.safety_margin * self.margin,
        }
