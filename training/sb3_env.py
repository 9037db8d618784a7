"""The Stable-Baselines3 adapter: every agent of every env copy is one slot of a VecEnv.

Parameter sharing: one policy acts for all agents, so ``AUVVecEnv(config, copies=k)``
is an SB3 ``VecEnv`` of ``num_envs = k * n`` slots, slot ``c * n + i`` being agent
``auv_{i+1}`` of copy ``c`` (a stable order). Each copy is a
:class:`~auv_marl.env.MultiAUVEnv`, optionally inside :class:`~auv_marl.wrappers.CBFShield`.

Why not SuperSuit: ``concat_vec_envs_v1`` crashes with current SB3 as soon as a seed
is given (``PPO(..., seed=0)``: ``'ConcatVecEnv' object has no attribute 'seed'``).

- Seeding: ``seed(s)`` (which SB3 calls for ``PPO(..., seed=s)``) makes copy c reset
  with seed s + c at the next ``reset()``; later episodes continue each copy's own
  generator, so a seed fixes the whole stream of episodes.
- Auto-reset: when a copy's episode ends, every one of its slots reports done, its
  info holds ``terminal_observation`` (the last observation) and
  ``TimeLimit.truncated`` (True for a time-limit end, as SB3 expects for
  bootstrapping), and the returned observation is the new episode's first one.
- Agents that leave before their copy ends (a PettingZoo env may drop agents): the
  slot reports done once with its terminal observation, then zero observations,
  zero rewards and ``info["inactive"] = True`` until the copy resets; its actions are
  ignored. ``MultiAUVEnv`` itself ends all agents together.
- Infos of the env (trigger counts, errors, shield statistics ...) are passed through
  per slot.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnv,
    VecEnvIndices,
    VecEnvObs,
    VecEnvStepReturn,
)

import auv_marl
from auv_marl.config import EnvConfig
from auv_marl.wrappers import CBFShield

__all__ = ["AUVVecEnv"]


class AUVVecEnv(VecEnv):
    """``copies`` copies of a multi-AUV env, one VecEnv slot per agent (parameter sharing).

    Args:
        config: the environment's configuration (e.g. ``auv_marl.scenarios.make(name)``).
        copies: number of independent env copies (>= 1).
        shield: wrap every copy in :class:`~auv_marl.wrappers.CBFShield`.

    Raises:
        ValueError: ``copies`` is not an integer >= 1.
    """

    def __init__(self, config: EnvConfig, copies: int = 1, shield: bool = False) -> None:
        if isinstance(copies, bool) or not isinstance(copies, int) or copies < 1:
            raise ValueError(f"copies = {copies!r} is invalid: expected an integer >= 1")
        self.config = config
        self.copies = copies
        self.shield = shield
        self.envs: list[Any] = []
        for _ in range(copies):
            env = auv_marl.parallel_env(config=config)
            self.envs.append(CBFShield(env) if shield else env)
        base = self.envs[0].unwrapped
        self.agents = list(base.possible_agents)
        self.n_agents = len(self.agents)
        self._index = {agent: i for i, agent in enumerate(self.agents)}
        self.render_mode = None
        super().__init__(
            copies * self.n_agents,
            base.observation_space(self.agents[0]),
            base.action_space(self.agents[0]),
        )
        shape = (self.num_envs, *self.observation_space.shape)
        self._obs = np.zeros(shape, dtype=np.float32)
        self._active = np.ones((copies, self.n_agents), dtype=bool)
        self._actions: np.ndarray | None = None
        self._copy_seeds: list[int | None] = [None] * copies

    # ------------------------------------------------------------------ seeding
    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Copy c resets with seed + c at the next reset(); returns one seed per slot."""
        self._copy_seeds = [None if seed is None else seed + c for c in range(self.copies)]
        return [s for s in self._copy_seeds for _ in range(self.n_agents)]

    def _slots(self, copy: int) -> slice:
        return slice(copy * self.n_agents, (copy + 1) * self.n_agents)

    def _write(self, copy: int, observations: dict[str, np.ndarray]) -> None:
        block = self._obs[self._slots(copy)]
        for i, agent in enumerate(self.agents):
            block[i] = observations.get(agent, 0.0)  # zero for an agent that has left

    def _reset_copy(self, copy: int) -> dict[str, dict[str, Any]]:
        seed = self._copy_seeds[copy]
        self._copy_seeds[copy] = None  # later episodes continue the copy's generator
        observations, infos = self.envs[copy].reset(seed=seed)
        self._active[copy] = True
        self._write(copy, observations)
        return infos

    def reset(self) -> VecEnvObs:
        for copy in range(self.copies):
            infos = self._reset_copy(copy)
            for i, agent in enumerate(self.agents):
                self.reset_infos[copy * self.n_agents + i] = infos.get(agent, {})
        self._reset_seeds()
        return self._obs.copy()

    # --------------------------------------------------------------------- step
    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions, dtype=np.float32)
        expected = (self.num_envs, *self.action_space.shape)
        if actions.shape != expected:
            raise ValueError(f"actions have shape {actions.shape}: expected {expected}")
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        actions, self._actions = self._actions, None
        rewards = np.zeros(self.num_envs, dtype=np.float32)
        dones = np.zeros(self.num_envs, dtype=bool)
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for copy, env in enumerate(self.envs):
            slots = self._slots(copy)
            block = actions[slots]
            step_actions = {agent: block[self._index[agent]] for agent in env.agents}
            observations, reward, terminated, truncated, info = env.step(step_actions)
            ended = not env.agents
            for i, agent in enumerate(self.agents):
                slot = copy * self.n_agents + i
                if not self._active[copy, i]:
                    infos[slot] = {"inactive": True}
                    continue
                infos[slot] = dict(info.get(agent, {}))
                rewards[slot] = reward.get(agent, 0.0)
                done = bool(terminated.get(agent, False) or truncated.get(agent, False))
                if done or ended:
                    dones[slot] = True
                    self._active[copy, i] = False
                    infos[slot]["terminal_observation"] = observations.get(
                        agent, self._obs[slot]
                    ).copy()
                    infos[slot]["TimeLimit.truncated"] = bool(
                        truncated.get(agent, False) and not terminated.get(agent, False)
                    )
            if ended:
                self._reset_copy(copy)
            else:
                self._write(copy, observations)
        return self._obs.copy(), rewards, dones, infos

    # ---------------------------------------------------------------- plumbing
    def close(self) -> None:
        for env in self.envs:
            env.close()

    def _copy_indices(self, indices: VecEnvIndices) -> list[int]:
        return [slot // self.n_agents for slot in self._get_indices(indices)]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        if attr_name == "render_mode":
            return [None for _ in self._get_indices(indices)]
        return [getattr(self.envs[c].unwrapped, attr_name) for c in self._copy_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        for c in set(self._copy_indices(indices)):
            setattr(self.envs[c].unwrapped, attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **kwargs: Any
    ) -> list[Any]:
        return [
            getattr(self.envs[c], method_name)(*method_args, **kwargs)
            for c in self._copy_indices(indices)
        ]

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None
    ) -> list[bool]:
        return [False for _ in self._get_indices(indices)]  # the copies are PettingZoo envs
