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

__all__ = ["BatchShield", "CBFShield", "rows_from_state"]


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


class BatchShield:
    """The shield's filter for every env of a simulation batch (one QPFilter per env).

    ``filter(sim, u)`` (the env's action-filter hook) filters the translational part of
    u (B, n, 5) and keeps, per env and agent, the most severe status and the largest
    correction of the current env step (``start_step`` zeroes them) and the episode's
    status counts and summed corrections (``reset_envs`` zeroes them).
    """

    def __init__(self, sim: Simulation, cbf: CBFConfig) -> None:
        config = sim.config
        B, n = sim.num_envs, config.n_agents
        self.cbf = cbf
        rows = config.obstacles.count + (n - 1 if config.agent_collision_distance > 0 else 0)
        self._qps = [QPFilter(n, max(rows, 1), config.dynamics.u_max, cbf) for _ in range(B)]
        self.step_status = np.zeros((B, n), dtype=np.int64)
        self.step_correction = np.zeros((B, n))
        self.episode_counts = np.zeros((B, n, len(STATUSES)), dtype=np.int64)
        self.episode_correction = np.zeros((B, n))
        self._agent_index = np.arange(n)

    def start_step(self) -> None:
        self.step_status[:] = 0
        self.step_correction[:] = 0.0

    def reset_envs(self, mask: np.ndarray | None = None) -> None:
        envs = slice(None) if mask is None else np.asarray(mask, dtype=bool)
        self.episode_counts[envs] = 0
        self.episode_correction[envs] = 0.0
        self.step_status[envs] = 0
        self.step_correction[envs] = 0.0

    def filter(self, sim: Simulation, u: np.ndarray) -> np.ndarray:
        filtered = u.copy()
        for env, qp in enumerate(self._qps):
            result = qp.filter(u[env, :, :3], rows_from_state(sim, self.cbf, env))
            np.maximum(self.step_status[env], result.status, out=self.step_status[env])
            np.maximum(self.step_correction[env], result.correction, out=self.step_correction[env])
            self.episode_counts[env, self._agent_index, result.status] += 1  # one per agent
            self.episode_correction[env] += result.correction
            filtered[env, :, :3] = result.u
        return filtered

    def statistics(self, env: int, agents: list[str]) -> dict[str, Any]:
        """Env ``env``'s episode figures (see :meth:`CBFShield.episode_statistics`)."""
        counts_per_agent = self.episode_counts[env]
        total = int(counts_per_agent.sum())
        counts = counts_per_agent.sum(axis=0)
        correction = float(self.episode_correction[env].sum())
        return {
            "filtered_steps": total,
            "intervention_rate": float(1.0 - counts[0] / total) if total else 0.0,
            "mean_correction": correction / total if total else 0.0,
            "status_counts": dict(zip(STATUSES, counts.tolist(), strict=True)),
            "per_agent": {
                agent: dict(zip(STATUSES, counts_per_agent[i].tolist(), strict=True))
                for i, agent in enumerate(agents)
            },
        }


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
        self._shield = BatchShield(base.simulation, self.cbf)
        self._filter = self._shield.filter
        base.add_action_filter(self._filter)

    def _annotate(self, infos: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
        index = {agent: i for i, agent in enumerate(self._base.possible_agents)}
        status = self._shield.step_status[0].tolist()
        correction = self._shield.step_correction[0].tolist()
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
        self._shield.reset_envs()
        return observations, self._annotate(infos)

    def step(self, actions: dict[str, Any]) -> StepResult:
        self._shield.start_step()
        observations, rewards, terminations, truncations, infos = self.env.step(actions)
        return observations, rewards, terminations, truncations, self._annotate(infos)

    def episode_statistics(self) -> dict[str, Any]:
        """This episode's shield figures, over every agent and physics step so far.

        ``filtered_steps`` (agent-steps filtered), ``intervention_rate`` (fraction not
        passed through), ``mean_correction`` (m/s^2 per agent-step), ``status_counts``,
        and ``per_agent`` counts of each status.
        """
        return self._shield.statistics(0, self._base.possible_agents)
