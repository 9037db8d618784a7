"""auv-marl as a TorchRL environment (docs/clients.md).

    from auv_marl.integrations.torchrl import make_env
    env = make_env("obstacles_rl", shield=True, comm_mode="learned", seed=0)

TorchRL's own ``PettingZooWrapper`` over the PettingZoo face, with the global state
(``env.state()``) for a centralised critic. Every AUV is in one group, :data:`GROUP`,
so specs are stacked ``(n_agents, ...)`` and one policy can act for the team.

    from auv_marl.integrations.torchrl import make_vector_env
    env = make_vector_env("consensus_rl_v1", num_envs=16, seed=0)

:class:`VectorEnv`: B copies on the batched core as one env of batch size (B,), the
same keys without per-env dicts (the fast path ``training/torchrl_mappo.py`` trains on).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase
from torchrl.envs.libs.pettingzoo import PettingZooWrapper

import auv_marl
from auv_marl.config import EnvConfig
from auv_marl.integrations import scenario_config
from auv_marl.observations import FRAMES, HeadingFrame, build_state, state_size
from auv_marl.vector import VectorAUVEnv

__all__ = ["GROUP", "VectorEnv", "make_env", "make_vector_env"]

GROUP = "auv"
"""The TorchRL group every AUV is in (the agents' names without their ``_<i>`` suffix)."""


def make_env(
    scenario: str = "consensus_rl",
    *,
    shield: bool = False,
    comm_mode: str | None = None,
    seed: int | None = None,
    device: str = "cpu",
    **overrides: Any,
) -> PettingZooWrapper:
    """A TorchRL env of ``scenario``.

    Args:
        scenario: a registered scenario name (``auv_marl.scenarios.names()``).
        shield: filter every action with the CBF shield (docs/safety.md).
        comm_mode: ``"event"`` or ``"learned"`` (the 6th action component asks for a
            broadcast); None keeps the scenario's.
        seed: the first reset's seed (None: TorchRL's default).
        device: the torch device of the tensors.
        overrides: ``EnvConfig`` fields to replace (``dataclasses.replace``), e.g.
            ``max_time=60.0``.

    Raises:
        auv_marl.scenarios.UnknownScenarioError: an unknown scenario (a KeyError).
        ValueError: an unknown comm mode or config field, a bad value (the config's message).
    """
    config = scenario_config(scenario, comm_mode, overrides)
    env = auv_marl.parallel_env(config=config, shield=shield)
    return PettingZooWrapper(env=env, return_state=True, seed=seed, device=device)


class VectorEnv(EnvBase):
    """B auv-marl envs on one batched core (:class:`~auv_marl.vector.VectorAUVEnv`) as one
    TorchRL env of batch size (B,): no dicts and no per-env Python per step, which makes it
    the fast path for on-policy training (``training/torchrl_mappo.py``).

    Keys (every AUV in :data:`GROUP`, n of them):

    - ``(GROUP, "observation")`` (B, n, size) float32: each agent's observation (in its
      heading frame with ``frame="heading"``, :class:`~auv_marl.observations.HeadingFrame`);
    - ``"state"`` (B, state_size) float32: the global state for a centralised critic
      (:func:`~auv_marl.observations.build_state`, what ``env.state()`` gives);
    - ``(GROUP, "action")`` (B, n, action_dim) in [-1, 1] (the heading frame's horizontal
      pair in [-sqrt 2, sqrt 2]);
    - ``(GROUP, "reward")`` (B, n, 1); ``"done"``, ``"terminated"``, ``"truncated"`` (B, 1):
      the team's episode ends together, as on the PettingZoo face.

    Env b equals a PettingZoo env reset with env b's seed, step for step (the core's
    promise; but the state of an env whose episode ended inside a decision, by a
    collision, is the decision's end, not the collision instant its observation is: no
    critic bootstraps from a terminal state). ``set_seed(s)`` makes env b's first episode
    use seed s + b, and later ones continue env b's generator. A partial reset (the
    collector's ``"_reset"`` mask) starts new episodes for the masked envs only.
    ``pad_state_obstacles``: that many absent obstacles' blocks (zeros, before the clock's
    two entries) in the state, so that a scenario with fewer obstacles has the state size
    of one with more (a curriculum's stages then share one centralised critic).
    """

    def __init__(
        self,
        config: EnvConfig,
        num_envs: int,
        *,
        shield: bool = False,
        frame: str = "world",
        seed: int | None = None,
        device: str = "cpu",
        pad_state_obstacles: int = 0,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs = {num_envs!r} is invalid: expected an integer >= 1")
        if frame not in FRAMES:
            raise ValueError(f"frame = {frame!r} is invalid: expected one of {FRAMES}")
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.config = config
        self.vector = VectorAUVEnv(config, num_envs, shield=shield)
        self.n_agents = config.n_agents
        self.frame = frame
        self._heading = HeadingFrame(self.vector.layout) if frame == "heading" else None
        self._world_obs: np.ndarray | None = None
        self._seeds: list[int | None] = [None] * num_envs
        if isinstance(pad_state_obstacles, bool) or not isinstance(pad_state_obstacles, int):
            raise ValueError(f"pad_state_obstacles = {pad_state_obstacles!r}: expected an int >= 0")
        if pad_state_obstacles < 0:
            raise ValueError(f"pad_state_obstacles = {pad_state_obstacles}: expected an int >= 0")
        # absent obstacles' blocks of the state (zeros), so that a scenario with fewer
        # obstacles has another's state size: a curriculum's stages share one critic
        self._padding = np.zeros((num_envs, 7 * pad_state_obstacles), dtype=np.float32)
        B, n = num_envs, self.n_agents
        size, dim = self.vector.layout.size, self.vector.action_dim
        bound = torch.ones(dim)
        if self._heading is not None:
            bound[:2] = self._heading.action_bound
        self.observation_spec = Composite(
            {
                GROUP: Composite(
                    {"observation": Unbounded((B, n, size), dtype=torch.float32)}, shape=(B, n)
                ),
                "state": Unbounded(
                    (B, state_size(config) + self._padding.shape[1]), dtype=torch.float32
                ),
            },
            shape=(B,),
        )
        self.action_spec = Composite(
            {
                GROUP: Composite(
                    {"action": Bounded(-bound.expand(B, n, dim), bound.expand(B, n, dim))},
                    shape=(B, n),
                )
            },
            shape=(B,),
        )
        self.reward_spec = Composite(
            {GROUP: Composite({"reward": Unbounded((B, n, 1))}, shape=(B, n))}, shape=(B,)
        )
        self.done_spec = Composite(
            {
                key: Categorical(2, (B, 1), dtype=torch.bool)
                for key in ("done", "terminated", "truncated")
            },
            shape=(B,),
        )
        if seed is not None:
            self.set_seed(seed)

    @property
    def group_map(self) -> dict[str, list[str]]:
        """{GROUP: the agents' names}, as TorchRL's PettingZooWrapper gives it."""
        return {GROUP: [f"auv_{i + 1}" for i in range(self.n_agents)]}

    def _set_seed(self, seed: int | None) -> None:
        self._seeds = [None if seed is None else seed + b for b in range(self.batch_size[0])]

    def _observation(self, obs: np.ndarray, rewards: np.ndarray | None = None) -> dict[str, Any]:
        self._world_obs = obs
        seen = obs if self._heading is None else self._heading.observe(obs)
        group = {"observation": torch.as_tensor(seen, dtype=torch.float32)}
        if rewards is not None:
            group["reward"] = torch.as_tensor(rewards[..., None], dtype=torch.float32)
        state = build_state(self.vector.sim, self.vector.layout)
        if self._padding.size:  # (the clock's two entries stay last)
            state = np.concatenate([state[:, :-2], self._padding, state[:, -2:]], axis=1)
        return {
            GROUP: TensorDict(group, batch_size=(self.batch_size[0], self.n_agents)),
            "state": torch.as_tensor(state, dtype=torch.float32),
        }

    def _reset(self, tensordict: TensorDictBase | None, **kwargs: Any) -> TensorDictBase:
        mask = None if tensordict is None else tensordict.get("_reset", None)
        if mask is None or self._world_obs is None:
            obs = self.vector.reset(self._seeds)
            self._seeds = [None] * self.batch_size[0]  # later episodes continue each generator
        else:
            obs = self.vector.reset_envs(mask.reshape(-1).cpu().numpy())
        B = self.batch_size[0]
        flags = torch.zeros((B, 1), dtype=torch.bool)
        return TensorDict(
            {**self._observation(obs), "done": flags, "terminated": flags.clone(),
             "truncated": flags.clone()},
            batch_size=self.batch_size,
            device=self.device,
        )  # fmt: skip

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        actions = tensordict.get((GROUP, "action")).detach().cpu().numpy().astype(float)
        if self._heading is not None:
            if self._world_obs is None:
                raise RuntimeError("step() called before reset()")
            actions = self._heading.to_world(actions, self._world_obs)
        obs, rewards, terminated, truncated = self.vector.step(actions)
        ended = terminated | truncated
        return TensorDict(
            {
                **self._observation(obs, rewards),
                "done": torch.as_tensor(ended[:, None]),
                "terminated": torch.as_tensor(terminated[:, None]),
                "truncated": torch.as_tensor(truncated[:, None]),
            },
            batch_size=self.batch_size,
            device=self.device,
        )


def make_vector_env(
    scenario: str = "consensus_rl_v1",
    num_envs: int = 16,
    *,
    shield: bool = False,
    comm_mode: str | None = None,
    frame: str = "world",
    seed: int | None = None,
    device: str = "cpu",
    **overrides: Any,
) -> VectorEnv:
    """A batched TorchRL env of ``num_envs`` copies of ``scenario`` (:class:`VectorEnv`);
    the arguments as :func:`make_env`'s, plus ``frame`` (``"world"`` or ``"heading"``).

    Raises:
        auv_marl.scenarios.UnknownScenarioError: an unknown scenario (a KeyError).
        ValueError: a bad ``num_envs`` or ``frame``, an unknown comm mode or config field.
    """
    config = scenario_config(scenario, comm_mode, overrides)
    return VectorEnv(config, num_envs, shield=shield, frame=frame, seed=seed, device=device)
