"""The batched face: B multi-AUV envs stepped together on one simulation core.

``VectorAUVEnv(config, num_envs)`` holds one :class:`~auv_marl.simulation.Simulation`
of B envs and steps them all at once (arrays, no dicts): observations (B, n, size),
actions (B, n, action_dim), rewards (B, n). It is what the SB3 adapter stands on;
env b behaves exactly as a :class:`~auv_marl.env.MultiAUVEnv` reset with env b's
seed (a test checks it), so learned policies can be evaluated on either face.

Per env step (one decision of ``decision_interval`` physics steps, the action held;
the shield, when on, filters at every physics step):

- an env whose episode ends inside the decision (a collision, with
  ``terminate_on_collision``, or ``max_time``) stops accumulating rewards at that
  instant, like the PettingZoo face; the core steps the batch together, so its
  remaining substeps are discarded by the reset;
- ``step`` returns the observations after the decision and which envs ended
  (terminated, truncated); :meth:`reset_envs` starts new episodes for them, with
  each env's own generator (so a seed fixes every later episode).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from auv_marl.actions import ActionError, real_array
from auv_marl.config import CBFConfig, EnvConfig
from auv_marl.observations import ObservationBuilder, ObservationLayout
from auv_marl.rewards import RewardAccumulator
from auv_marl.shield import Shield
from auv_marl.simulation import Simulation

__all__ = ["VectorAUVEnv"]


class VectorAUVEnv:
    """B envs of one configuration on one batched core.

    Args:
        config: the configuration of every env.
        num_envs: B >= 1.
        shield: filter every action with the CBF shield (:class:`~auv_marl.shield.Shield`,
            one batched QP for all envs and agents): True (``config.cbf``) or a CBFConfig.

    It pickles and deep-copies (a copy continues exactly as the original).
    """

    def __init__(self, config: EnvConfig, num_envs: int, shield: bool | CBFConfig = False) -> None:
        self.config = config
        self.sim = Simulation(config, num_envs)
        self.num_envs = num_envs
        self.n_agents = config.n_agents
        self.layout = ObservationLayout(config, self.sim.graph.max_in_degree)
        self._observer = ObservationBuilder(self.sim, self.layout)
        self._rewards = RewardAccumulator(config.reward, self.sim)
        self.action_dim = 6 if config.comms.mode == "learned" else 5
        if isinstance(shield, np.bool_):
            shield = bool(shield)
        if not isinstance(shield, (bool, CBFConfig)):
            raise TypeError(f"shield must be a bool or a CBFConfig, got {type(shield).__name__}")
        self.shield: Shield | None = None
        if shield is not False:
            cbf = shield if isinstance(shield, CBFConfig) else config.cbf
            self.shield = Shield(config, num_envs, cbf)
        self._rngs = [np.random.default_rng() for _ in range(num_envs)]

    def reset(self, seeds: Sequence[int | None] | None = None) -> np.ndarray:
        """New episodes for every env (env b with ``seeds[b]``); observations (B, n, size)."""
        seeds = [None] * self.num_envs if seeds is None else list(seeds)
        if len(seeds) != self.num_envs:
            raise ValueError(f"seeds has {len(seeds)} entries: expected {self.num_envs}")
        self._rngs = [np.random.default_rng(seed) for seed in seeds]
        self.sim.reset(self._rngs)
        if self.shield is not None:
            self.shield.reset_envs(sim=self.sim)
        return self._observe()

    def reset_envs(self, mask: np.ndarray) -> np.ndarray:
        """New episodes for the envs in ``mask`` (B,), each from its own generator."""
        mask = np.asarray(mask, dtype=bool)
        self.sim.reset(self._rngs, env_mask=mask)
        if self.shield is not None:
            self.shield.reset_envs(mask, self.sim)
        return self._observe()

    def _observe(self) -> np.ndarray:
        shield = self.shield
        return self._observer.build(None if shield is None else shield.last_correction)

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """One decision of every env.

        Args:
            actions: (B, n, action_dim) in [-1, 1] (clipped; NaN or infinite values raise).

        Returns:
            observations (B, n, size) float32, rewards (B, n), terminated (B,), truncated (B,).
        """
        actions = real_array(actions, "actions")
        expected = (self.num_envs, self.n_agents, self.action_dim)
        if actions.shape != expected:
            raise ActionError(f"actions have shape {actions.shape}: expected {expected}")
        if not np.isfinite(actions).all():
            raise ActionError("actions contain NaN or infinite values: expected values in [-1, 1]")
        actions = np.clip(actions, -1.0, 1.0)
        cfg, sim = self.config, self.sim
        u = actions[..., :5] * cfg.dynamics.u_max
        request = actions[..., 5] > 0 if self.action_dim == 6 else None
        accumulator = self._rewards
        accumulator.start()
        if self.shield is not None:
            self.shield.start_step()
        live = np.ones(self.num_envs, dtype=bool)
        terminated = np.zeros(self.num_envs, dtype=bool)
        # observations of envs whose episode ended inside the decision, at that instant
        final: dict[int, np.ndarray] = {}

        def end(envs: np.ndarray) -> None:
            if envs.any():
                rows = self._observe()
                for env in np.flatnonzero(envs).tolist():
                    final[env] = rows[env]
                live[envs] = False

        for substep in range(cfg.decision_interval):
            end(live & (sim.step_index >= cfg.steps_per_episode))
            if not live.any():
                break
            applied = u if self.shield is None else self.shield(sim, u)
            sim.step(applied, request if substep == 0 else None)
            accumulator.add_physics_step(live, u, applied)
            hit = live & sim.lost_control.any(axis=1)  # (a full-model vehicle lost control)
            if cfg.terminate_on_collision:
                hit |= live & sim.collided.any(axis=1)
            if hit.any():
                terminated |= hit
                if substep + 1 < cfg.decision_interval:
                    end(hit)
                else:
                    live &= ~hit
        _, reward = accumulator.weighted(terminated)
        truncated = ~terminated & (sim.step_index >= cfg.steps_per_episode)
        observations = self._observe()
        for env, row in final.items():
            observations[env] = row
        return observations, reward, terminated, truncated
