"""mpe2's simple_spread for SB3: the learnability study's sanity anchor
(benchmarks/learnability.py), trained with the same PPO as auv-marl."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import _peers  # benchmarks/_peers.py, beside this module
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

SPREAD_AGENTS = 3
SPREAD_CYCLES = 25


def _spread_env() -> Any:
    return _peers.simple_spread().parallel_env(
        N=SPREAD_AGENTS, continuous_actions=True, max_cycles=SPREAD_CYCLES
    )


class PlainVecEnv(VecEnv):
    """A VecEnv with no attributes, methods or gymnasium wrappers to reach through: SB3's
    plumbing answered once for the benchmarks' own VecEnvs."""

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return [None for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        pass

    def env_method(self, method_name: str, *args: Any, indices: Any = None, **kwargs: Any) -> list:
        return []

    def env_is_wrapped(self, wrapper_class: Any, indices: Any = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]


class SpreadVecEnv(PlainVecEnv):
    """mpe2's simple_spread as an SB3 VecEnv with one slot per agent of each copy (one
    shared policy, as :class:`auv_marl.training.sb3_env.AUVVecEnv` gives auv-marl), seeded:
    copy c's episodes are reset with seeds drawn from ``seed + c``. SuperSuit's
    ``concat_vec_envs_v1`` would do the same but fails once SB3 seeds it."""

    def __init__(self, copies: int, seed: int | None = None) -> None:
        self.envs = [_spread_env() for _ in range(copies)]
        first = self.envs[0]
        self.agents = list(first.possible_agents)
        agent = self.agents[0]
        super().__init__(
            copies * len(self.agents), first.observation_space(agent), first.action_space(agent)
        )
        self._rngs = [
            np.random.default_rng(None if seed is None else seed + c) for c in range(copies)
        ]
        self._actions: np.ndarray | None = None

    def seed(self, seed: int | None = None) -> list[int | None]:
        self._rngs = [
            np.random.default_rng(None if seed is None else seed + c) for c in range(len(self.envs))
        ]
        return [seed] * self.num_envs

    def _reset_copy(self, c: int) -> np.ndarray:
        obs, _ = self.envs[c].reset(seed=int(self._rngs[c].integers(2**31)))
        return np.stack([obs[a] for a in self.agents])

    def reset(self) -> np.ndarray:
        return np.concatenate([self._reset_copy(c) for c in range(len(self.envs))])

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=np.float32)

    def step_wait(self) -> Any:
        assert self._actions is not None
        n = len(self.agents)
        observations, rewards, dones, infos = [], [], [], []
        for c, env in enumerate(self.envs):
            chunk = np.clip(self._actions[c * n : (c + 1) * n], 0.0, 1.0)
            obs, reward, terminated, truncated, _ = env.step(
                dict(zip(self.agents, chunk, strict=True))
            )
            stacked = np.stack([obs[a] for a in self.agents])
            done = not env.agents
            slot_infos: list[dict[str, Any]] = [{} for _ in self.agents]
            if done:
                for k, a in enumerate(self.agents):
                    slot_infos[k]["terminal_observation"] = stacked[k]
                    slot_infos[k]["TimeLimit.truncated"] = bool(truncated[a] and not terminated[a])
                stacked = self._reset_copy(c)
            observations.append(stacked)
            rewards.extend(float(reward[a]) for a in self.agents)
            dones.extend([done] * n)
            infos.extend(slot_infos)
        return (
            np.concatenate(observations),
            np.array(rewards, dtype=np.float32),
            np.array(dones),
            infos,
        )

    def close(self) -> None:
        for env in self.envs:
            env.close()


def spread_return(act: Callable[[np.ndarray], np.ndarray], episodes: int) -> float:
    """The mean episode return (summed over cycles, mean over agents) of ``act`` (stacked
    observations (N, 18) -> actions (N, 5)) on simple_spread, seeds 10000, 10001, ..."""
    totals = []
    for episode in range(episodes):
        env = _spread_env()
        obs, _ = env.reset(seed=10000 + episode)
        agents = list(env.possible_agents)
        total = 0.0
        while env.agents:
            actions = np.clip(act(np.stack([obs[a] for a in agents])), 0.0, 1.0)
            obs, reward, *_ = env.step(dict(zip(agents, actions.astype(np.float32), strict=True)))
            total += float(np.mean([reward[a] for a in agents]))
        totals.append(total)
    return float(np.mean(totals))
