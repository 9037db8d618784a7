"""The classical alternative to the CBF-QP: IET consensus (27) plus artificial potential fields.

Per agent, the translational input of the nominal controller gets Khatib's repulsive
force from every observed obstacle whose clearance c = d - D_s (d to the centre) is
below the influence distance rho_0 (the paper names APF methods as the usual
alternative to CBFs, refs. [17-21]):

    U_o = k / 2 (1 / c - 1 / rho_0)^2,    F_o = -grad U_o = k (1 / c - 1 / rho_0) / c^2 n_o,

n_o the unit vector from the obstacle's centre to the agent. Nothing bounds the
clearance from below (no guarantee, and local minima where the forces balance the
consensus pull): the environment's action bound saturates the sum. Inside a barrier
(c <= 0) the force is the largest admissible push straight out.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from auv_marl.observations import OBSTACLE_FEATURES
from auv_marl.policies.nominal import PAPER_GAIN, NominalIETPolicy

if TYPE_CHECKING:
    from auv_marl.env import MultiAUVEnv

__all__ = ["PotentialFieldPolicy", "repulsion"]


def repulsion(
    relative_centres: np.ndarray,
    safety_distances: np.ndarray,
    seen: np.ndarray,
    gain: float,
    influence: float,
    u_max: float,
) -> np.ndarray:
    """Summed repulsive forces (..., 3), m/s^2, from obstacles (..., k).

    Args:
        relative_centres: (..., k, 3) obstacle centre minus own position, m.
        safety_distances: (..., k) D_s, m.  seen: (..., k) real obstacle slots.
        gain: k, m^3/s^2.  influence: rho_0, m (> 0).  u_max: the push-out inside a barrier.
    """
    d = np.linalg.norm(relative_centres, axis=-1)
    away = -relative_centres / np.maximum(d, 1e-12)[..., None]
    clearance = d - safety_distances
    near = seen & (clearance < influence)
    safe_c = np.where(near & (clearance > 0), clearance, influence)
    magnitude = gain * (1.0 / safe_c - 1.0 / influence) / safe_c**2
    magnitude = np.where(near & (clearance <= 0), u_max * np.sqrt(3.0), magnitude)
    magnitude = np.where(near, magnitude, 0.0)
    return np.sum(magnitude[..., None] * away, axis=-2)


class PotentialFieldPolicy:
    """IET consensus (27) plus APF repulsion from the observed obstacles, from observations.

    Args:
        env: the environment.  gain: the diagonal of K in (27).
        repulsion_gain: k of the repulsive potential, m^3/s^2.
        influence: rho_0, the clearance beyond which an obstacle exerts no force, m.
            The defaults are the smallest of a few tried (k 2e3-2e4, rho_0 20-40 m) with
            which the team passes the paper's obstacles without collision (seed 0: 0.31 m
            of clearance at the closest; with k = 2000, rho_0 = 30 m it hits obstacle 4).
    """

    def __init__(
        self,
        env: MultiAUVEnv,
        gain: tuple[float, ...] = PAPER_GAIN,
        repulsion_gain: float = 20000.0,
        influence: float = 40.0,
    ) -> None:
        for name, value in (("repulsion_gain", repulsion_gain), ("influence", influence)):
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} = {value!r} is invalid: expected a finite value > 0")
        self.nominal = NominalIETPolicy(env, gain)
        self.layout = env.observation_layout
        self.agents = list(env.possible_agents)
        self.u_max = env.config.dynamics.u_max
        self.repulsion_gain = float(repulsion_gain)
        self.influence = float(influence)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Actions for stacked observations (n, size) -> (n, action_dim), float32."""
        values = self.layout.si(obs)
        u, fire = self.nominal.control_and_trigger_values(values)
        slots = self.layout["obstacle_mask"].size
        features = values[..., self.layout["obstacles"].slice].reshape(
            *values.shape[:-1], slots, OBSTACLE_FEATURES
        )
        seen = values[..., self.layout["obstacle_mask"].slice] > 0.5
        u[..., :3] += repulsion(
            features[..., 0:3],
            features[..., 9],
            seen,
            self.repulsion_gain,
            self.influence,
            self.u_max,
        )
        return self.nominal.to_action(u, fire)

    def __call__(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        actions = self.act(np.stack([observations[a] for a in self.agents]))
        return dict(zip(self.agents, actions, strict=True))
