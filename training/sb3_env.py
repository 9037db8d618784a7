"""The Stable-Baselines3 adapter: every agent of every env copy is one slot of a VecEnv.

Parameter sharing: one policy acts for all agents, so ``AUVVecEnv(config, copies=k)``
is an SB3 ``VecEnv`` of ``num_envs = k * n`` slots, slot ``c * n + i`` being agent
``auv_{i+1}`` of copy ``c`` (a stable order). The copies are the envs of one batched
core (:class:`~auv_marl.vector.VectorAUVEnv`), stepped together; copy c behaves
exactly as a :class:`~auv_marl.env.MultiAUVEnv` (optionally shielded) reset with its seed.

Why not SuperSuit: ``concat_vec_envs_v1`` crashes with current SB3 as soon as a seed
is given (``PPO(..., seed=0)``: ``'ConcatVecEnv' object has no attribute 'seed'``).

- Seeding: ``seed(s)`` (which SB3 calls for ``PPO(..., seed=s)``) makes copy c reset
  with seed s + c at the next ``reset()``; later episodes continue each copy's own
  generator, so a seed fixes the whole stream of episodes.
- Auto-reset: when a copy's episode ends, every one of its slots reports done, its
  info holds ``terminal_observation`` (the last observation) and
  ``TimeLimit.truncated`` (True for a time-limit end, as SB3 expects for
  bootstrapping), and the returned observation is the new episode's first one.
- Agents that terminate early: a collision (with ``terminate_on_collision``) ends
  the whole team's episode at that instant, before the time limit; every slot of
  the copy is done with ``TimeLimit.truncated = False`` and its terminal observation
  is the one at the collision instant (not after the rest of the decision).
- Frames: with ``frame="heading"`` the policy sees every observation in its agent's
  own heading frame and acts in it (:class:`~auv_marl.observations.HeadingFrame`): the
  actions' horizontal pair, within +/- sqrt 2 there, is turned back into the world's
  box before the core steps; terminal observations are in the frame too.
- Infos carry only what SB3 needs; the environment's own metrics are measured on the
  PettingZoo face (``training/common.py``), which the copies equal exactly.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnv,
    VecEnvIndices,
    VecEnvObs,
    VecEnvStepReturn,
)

from auv_marl.actions import ActionError, real_array
from auv_marl.config import EnvConfig
from auv_marl.observations import FRAMES, HeadingFrame
from auv_marl.vector import VectorAUVEnv

__all__ = ["AUVVecEnv"]


class AUVVecEnv(VecEnv):
    """``copies`` copies of a multi-AUV env, one VecEnv slot per agent (parameter sharing).

    The copies are the envs of one batched core (:class:`~auv_marl.vector.VectorAUVEnv`),
    stepped together; copy c behaves exactly as ``auv_marl.parallel_env(config=config)``
    reset with copy c's seed.

    Args:
        config: the environment's configuration (e.g. ``auv_marl.scenarios.make(name)``).
        copies: number of independent env copies (>= 1).
        shield: filter every action with the CBF shield.
        frame: ``"world"`` (the env's own observations and actions) or ``"heading"``
            (each agent's heading frame, :class:`~auv_marl.observations.HeadingFrame`).

    Raises:
        ValueError: ``copies`` is not an integer >= 1, or an unknown ``frame``.
    """

    def __init__(
        self, config: EnvConfig, copies: int = 1, shield: bool = False, frame: str = "world"
    ) -> None:
        if isinstance(copies, bool) or not isinstance(copies, int) or copies < 1:
            raise ValueError(f"copies = {copies!r} is invalid: expected an integer >= 1")
        if frame not in FRAMES:
            raise ValueError(f"frame = {frame!r} is invalid: expected one of {FRAMES}")
        self.config = config
        self.copies = copies
        self.shield = shield
        self.vector = VectorAUVEnv(config, copies, shield=shield)
        self.n_agents = config.n_agents
        self.agents = [f"auv_{i + 1}" for i in range(self.n_agents)]
        self.render_mode = None
        size = self.vector.layout.size
        self.frame = frame
        self._heading = HeadingFrame(self.vector.layout) if frame == "heading" else None
        bound = np.ones(self.vector.action_dim, dtype=np.float32)
        if self._heading is not None:
            bound[:2] = self._heading.action_bound
        super().__init__(
            copies * self.n_agents,
            spaces.Box(-np.inf, np.inf, (size,), np.float32),
            spaces.Box(-bound, bound, dtype=np.float32),
        )
        self._actions: np.ndarray | None = None
        self._world_obs: np.ndarray | None = None  # (B, n, size): what the frame turns with
        self._copy_seeds: list[int | None] = [None] * copies

    # ------------------------------------------------------------------ seeding
    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Copy c resets with seed + c at the next reset(); returns one seed per slot."""
        self._copy_seeds = [None if seed is None else seed + c for c in range(self.copies)]
        return [s for s in self._copy_seeds for _ in range(self.n_agents)]

    def reset(self) -> VecEnvObs:
        obs = self.vector.reset(self._copy_seeds)
        self._copy_seeds = [None] * self.copies  # later episodes continue each copy's generator
        self._reset_seeds()
        return self._policy_view(obs).reshape(self.num_envs, -1)

    def _policy_view(self, obs: np.ndarray) -> np.ndarray:
        """The core's observations (B, n, size) as the policy sees them (its frame); keeps
        them for the next actions' frame."""
        self._world_obs = obs
        return obs if self._heading is None else self._heading.observe(obs)

    # --------------------------------------------------------------------- step
    def step_async(self, actions: np.ndarray) -> None:
        actions = real_array(actions, "actions").astype(np.float32)
        expected = (self.num_envs, *(self.action_space.shape or ()))
        if actions.shape != expected:
            raise ActionError(f"actions have shape {actions.shape}: expected {expected}")
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        actions = self._actions.reshape(self.copies, self.n_agents, -1)
        self._actions = None
        if self._heading is not None:
            if self._world_obs is None:
                raise RuntimeError("step() called before reset()")
            actions = self._heading.to_world(actions, self._world_obs)
        obs, rewards, terminated, truncated = self.vector.step(actions)
        ended = terminated | truncated
        flat = self._policy_view(obs).reshape(self.num_envs, -1)
        dones = np.repeat(ended, self.n_agents)
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if ended.any():
            for slot in np.flatnonzero(dones).tolist():
                copy = slot // self.n_agents
                infos[slot]["terminal_observation"] = flat[slot].copy()
                infos[slot]["TimeLimit.truncated"] = bool(truncated[copy])
            flat = self._policy_view(self.vector.reset_envs(ended)).reshape(self.num_envs, -1)
        return flat, rewards.reshape(-1).astype(np.float32), dones, infos

    # ---------------------------------------------------------------- plumbing
    def close(self) -> None:
        pass

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        if attr_name == "render_mode":
            return [None for _ in self._get_indices(indices)]
        return [getattr(self.vector, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self.vector, attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **kwargs: Any
    ) -> list[Any]:
        method = getattr(self.vector, method_name)
        return [method(*method_args, **kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None
    ) -> list[bool]:
        return [False for _ in self._get_indices(indices)]  # no gymnasium wrappers inside
