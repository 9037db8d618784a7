"""The CBF shield: a PettingZoo parallel wrapper that makes any policy's actions safe.

``CBFShield(env)`` filters the translational part of every action with the
CBF-QP (75)-(78) at every physics step (also inside a decision interval, where
the action is held), using the privileged state of the wrapped environment: all
obstacles (their true velocity and acceleration), the agent's true drift, and,
when ``agent_collision_distance > 0``, the other AUVs (responsibility split). A
learned broadcast component passes through unchanged; so do the attitude inputs.

It adds to ``infos[agent]`` every step:
- ``shield_active``: the filter changed the action at some physics step of this step;
- ``shield_correction``: the largest ||u_filtered - u|| of this step, m/s^2;
- ``shield_status``: the most severe status of this step,
  ``"passthrough" < "solved" < "relaxed" < "fallback"``;
and keeps per-episode statistics (:meth:`CBFShield.episode_statistics`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pettingzoo import ParallelEnv
from pettingzoo.utils.wrappers import BaseParallelWrapper

from auv_marl.cbf import STATUSES, BarrierRows, QPFilter, agent_rows, obstacle_rows, stack_rows
from auv_marl.config import CBFConfig
from auv_marl.env import MultiAUVEnv, StepResult
from auv_marl.simulation import Simulation

__all__ = ["CBFShield", "rows_from_state"]


def rows_from_state(sim: Simulation, cbf: CBFConfig, env: int = 0) -> BarrierRows:
    """Every barrier row of env ``env``'s agents from the privileged state: all obstacles,
    and the other AUVs when ``agent_collision_distance > 0``."""
    u_max = sim.config.dynamics.u_max
    n = sim.n_agents
    position = sim.x[env, :, :3]
    velocity = sim.v[env, :, :3]
    drift = sim.delayed_drift()[env, :, :3]
    parts = []
    if sim.obstacles.count:
        # obstacle_rows broadcasts (K, ...) obstacle arrays to every agent
        parts.append(
            obstacle_rows(
                position,
                velocity,
                drift,
                sim.obstacle_positions[env],
                sim.obstacle_velocities[env],
                sim.obstacle_accelerations[env],
                sim.obstacles.safety_distances[env],
                sim.obstacles.acceleration_bounds[env],
                u_max,
                cbf.alpha,
            )
        )
    distance = sim.config.agent_collision_distance
    if distance > 0 and n > 1:
        parts.append(
            agent_rows(position, velocity, drift, distance, u_max, cbf.alpha, cbf.agent_share)
        )
    if not parts:
        empty = np.zeros((n, 0))
        return BarrierRows(
            np.zeros((n, 0, 3)),
            empty,
            empty,
            empty,
            empty.astype(bool),
            empty.astype(bool),
            np.zeros((n, 0, 3)),
        )
    return parts[0] if len(parts) == 1 else stack_rows(*parts)


class CBFShield(BaseParallelWrapper):
    """Filters every action of any policy with the CBF-QP; reports what it did.

    Args:
        env: a :class:`~auv_marl.env.MultiAUVEnv`, possibly inside other PettingZoo
            parallel wrappers.
        cbf: the filter's settings (default: the environment's ``config.cbf``).

    Raises:
        TypeError: if the innermost environment is not a MultiAUVEnv.
        ValueError: if that environment is already shielded.
    """

    def __init__(self, env: ParallelEnv, cbf: CBFConfig | None = None) -> None:
        super().__init__(env)
        base = env.unwrapped
        if not isinstance(base, MultiAUVEnv):
            raise TypeError(f"CBFShield wraps auv_marl environments; got {type(base).__name__}")
        if base._shielded:
            raise ValueError(
                "this environment already has a CBFShield: wrap a new environment "
                "(the shield filters inside the environment's physics steps)"
            )
        base._shielded = True
        self._base = base
        self.cbf = cbf if cbf is not None else base.config.cbf
        config = base.config
        n = config.n_agents
        rows = config.obstacles.count + (n - 1 if config.agent_collision_distance > 0 else 0)
        self._qp = QPFilter(n, max(rows, 1), config.dynamics.u_max, self.cbf)
        self._step_status = np.zeros(n, dtype=np.int64)
        self._step_correction = np.zeros(n)
        self._episode_counts = np.zeros((n, len(STATUSES)), dtype=np.int64)
        self._agent_index = np.arange(n)
        self._episode_correction = np.zeros(n)
        base.add_action_filter(self._filter)

    def _filter(self, sim: Simulation, u: np.ndarray) -> np.ndarray:
        rows = rows_from_state(sim, self.cbf)
        result = self._qp.filter(u[0, :, :3], rows)
        np.maximum(self._step_status, result.status, out=self._step_status)
        np.maximum(self._step_correction, result.correction, out=self._step_correction)
        self._episode_counts[self._agent_index, result.status] += 1  # one entry per agent
        self._episode_correction += result.correction
        filtered = u.copy()
        filtered[0, :, :3] = result.u
        return filtered

    def _annotate(self, infos: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
        index = {agent: i for i, agent in enumerate(self._base.possible_agents)}
        status = self._step_status.tolist()
        correction = self._step_correction.tolist()
        for agent, info in infos.items():
            i = index[agent]
            info["shield_active"] = status[i] != 0
            info["shield_correction"] = correction[i]
            info["shield_status"] = STATUSES[status[i]]
        return infos

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        observations, infos = self.env.reset(seed=seed, options=options)
        self._episode_counts[:] = 0
        self._episode_correction[:] = 0.0
        self._step_status[:] = 0
        self._step_correction[:] = 0.0
        return observations, self._annotate(infos)

    def step(self, actions: dict[str, Any]) -> StepResult:
        self._step_status[:] = 0
        self._step_correction[:] = 0.0
        observations, rewards, terminations, truncations, infos = self.env.step(actions)
        return observations, rewards, terminations, truncations, self._annotate(infos)

    def episode_statistics(self) -> dict[str, Any]:
        """This episode's shield figures, over every agent and physics step so far.

        ``filtered_steps`` (agent-steps filtered), ``intervention_rate`` (fraction not
        passed through), ``mean_correction`` (m/s^2 per agent-step), ``status_counts``,
        and ``per_agent`` counts of each status.
        """
        total = int(self._episode_counts.sum())
        counts = self._episode_counts.sum(axis=0)
        return {
            "filtered_steps": total,
            "intervention_rate": float(1.0 - counts[0] / total) if total else 0.0,
            "mean_correction": float(self._episode_correction.sum() / total) if total else 0.0,
            "status_counts": dict(zip(STATUSES, counts.tolist(), strict=True)),
            "per_agent": {
                agent: dict(zip(STATUSES, self._episode_counts[i].tolist(), strict=True))
                for i, agent in enumerate(self._base.possible_agents)
            },
        }
