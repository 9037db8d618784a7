"""The expert baseline: the nominal IET controller (27) filtered by the CBF-QP (75)-(78).

Per agent, the QP takes the nominal control as the controller computes it,
unsaturated (the paper's u_bar), and changes only its translational part; the
attitude part is passed on and saturated by the action bound. Obstacles come
from the agent's own observation (the nearest ``max_observed`` within sensing
range, their velocity, acceleration and bounds) and the drift f from its own
delayed state, so the expert competes on the information a learned policy has.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from auv_marl.cbf import STATUSES, BarrierRows, FilterResult, QPFilter, obstacle_rows
from auv_marl.config import CBFConfig
from auv_marl.policies.nominal import PAPER_GAIN, NominalIETPolicy

if TYPE_CHECKING:
    from auv_marl.env import MultiAUVEnv
    from auv_marl.observations import ObservationLayout

__all__ = ["ExpertPolicy", "rows_from_observations"]


def rows_from_observations(
    layout: ObservationLayout, obs: np.ndarray, u_max: float, alpha: float
) -> BarrierRows:
    """The barrier rows (77) of each agent from its observation (n, size).

    Positions are relative, so the agent sits at the origin and each obstacle at
    its observed relative centre; velocities are made absolute with the own velocity.
    """
    return rows_from_decoded(layout.decode(obs), u_max, alpha)


def rows_from_decoded(decoded: dict[str, np.ndarray], u_max: float, alpha: float) -> BarrierRows:
    """:func:`rows_from_observations` from observations already decoded by the layout."""
    features = decoded["obstacles"]  # (n, k, 11)
    own_velocity = decoded["own_velocity"][..., :3]
    n = features.shape[0]
    return obstacle_rows(
        np.zeros((n, 3)),
        own_velocity,
        decoded["own_drift"][..., :3],
        features[..., 0:3],
        features[..., 3:6] + own_velocity[:, None, :],
        features[..., 6:9],
        features[..., 9],
        features[..., 10],
        u_max,
        alpha,
        valid=decoded["obstacle_mask"] > 0.5,
    )


class ExpertPolicy:
    """IET consensus + CBF-QP, acting from each agent's observation alone.

    ``policy(obs)`` maps the observation dict to the action dict.
    ``policy.last_result`` holds the filter's result of the latest call
    (statuses, corrections), and ``policy.status_counts`` the counts of each
    status since construction.

    Args:
        env: the environment (layout, bounds, gains are read from it).
        gain: the diagonal of K in (27).
        cbf: the filter's settings (default: ``env.config.cbf``).
    """

    def __init__(
        self, env: MultiAUVEnv, gain: tuple[float, ...] = PAPER_GAIN, cbf: CBFConfig | None = None
    ) -> None:
        self.nominal = NominalIETPolicy(env, gain)
        self.layout = env.observation_layout
        self.agents = list(env.possible_agents)
        self.cbf = cbf if cbf is not None else env.config.cbf
        self.u_max = env.config.dynamics.u_max
        rows = max(env.config.obstacles.max_observed, 1)
        self.qp = QPFilter(env.config.n_agents, rows, self.u_max, self.cbf)
        self.last_result: FilterResult | None = None
        self.status_counts = dict.fromkeys(STATUSES, 0)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Actions for the stacked observations of all agents (n, size) -> (n, action_dim)."""
        decoded = self.layout.decode(obs)
        u, fire = self.nominal.control_and_trigger_decoded(decoded)
        rows = rows_from_decoded(decoded, self.u_max, self.cbf.alpha)
        result = self.qp.filter(u[:, :3], rows)
        self.last_result = result
        for code in result.status.tolist():
            self.status_counts[STATUSES[code]] += 1
        u = u.copy()
        u[:, :3] = result.u
        return self.nominal.to_action(u, fire)

    def __call__(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        agents = [a for a in self.agents if a in observations]
        if len(agents) != len(self.agents):
            missing = [a for a in self.agents if a not in observations]
            raise ValueError(f"ExpertPolicy needs every agent's observation; missing {missing}")
        actions = self.act(np.stack([observations[a] for a in agents]))
        return dict(zip(agents, actions, strict=True))
