"""Agent-steps per second of SB3 PPO training (updates included), auv-marl beside mpe2.

    python benchmarks/training_throughput.py [--timesteps 81920] [--copies 16] [--rounds 3]
        [--shield]

Both sides train SB3 PPO ("MlpPolicy", n_steps 512, batch 256, 10 epochs: SB3's
defaults but for a shorter rollout) with parameter sharing over ``--copies`` env
copies of 5 agents (16 by default: 80 slots; ``--copies 4`` gives 20):

- auv-marl: ``auv_marl.training.sb3_env.AUVVecEnv`` on ``consensus_rl`` and on ``obstacles_rl``
  (one decision = 10 physics steps of 0.01 s), ``PPO(..., seed=0)``; with ``--shield``
  also shielded (the CBF shield filtering every physics step), beside the unshielded rate;
- the peer: mpe2's ``simple_spread`` (``_v4`` since mpe2 1.2, ``_v3`` before; N = 5,
  continuous actions) through SuperSuit
  (``pettingzoo_env_to_vec_env_v1`` + ``concat_vec_envs_v1``), ``PPO(..., seed=None)``:
  the one way it runs (with a seed SB3 calls ``ConcatVecEnv.seed``, which is missing).

A zero-cost VecEnv of the same shapes gives PPO's own speed: no environment can
train faster than that, so it bounds the ratio. One agent-step is one action of one
agent. A first short ``learn`` warms each side up (torch, numba caches); the timed
``learn`` runs ``--timesteps`` agent-steps. torch uses one thread on every side.
The sides run in interleaved rounds and the medians are compared, because this
shared machine's speed drifts from minute to minute.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import _peers  # benchmarks/_peers.py, beside this script
import numpy as np
import torch
from _spread_vec import PlainVecEnv
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

import auv_marl
from auv_marl.training.sb3_env import AUVVecEnv

SETTINGS = {"n_steps": 512, "batch_size": 256, "n_epochs": 10, "device": "cpu"}


def _rate(make_env: Callable[[], Any], timesteps: int, seed: int | None) -> float:
    env = make_env()
    model = PPO("MlpPolicy", env, seed=seed, verbose=0, **SETTINGS)
    model.learn(SETTINGS["n_steps"] * env.num_envs)  # warm-up: one rollout and update
    start = time.perf_counter()
    model.learn(timesteps, reset_num_timesteps=False)
    elapsed = time.perf_counter() - start
    env.close()
    return timesteps / elapsed


class NullVecEnv(PlainVecEnv):
    """A VecEnv that costs (almost) nothing: PPO's own cost, the ceiling of any ratio."""

    def __init__(self, like: VecEnv) -> None:
        super().__init__(like.num_envs, like.observation_space, like.action_space)
        self._obs = np.zeros((like.num_envs, *like.observation_space.shape), np.float32)
        self._rewards = np.zeros(like.num_envs, np.float32)
        self._dones = np.zeros(like.num_envs, bool)
        self._infos: list[dict[str, Any]] = [{} for _ in range(like.num_envs)]

    def reset(self) -> np.ndarray:
        return self._obs

    def step_async(self, actions: np.ndarray) -> None:
        pass

    def step_wait(self) -> Any:
        return self._obs, self._rewards, self._dones, self._infos

    def close(self) -> None:
        pass


def _mpe2(copies: int) -> Any:
    import supersuit as ss

    env = _peers.simple_spread().parallel_env(N=5, continuous_actions=True, max_cycles=25)
    env = ss.pettingzoo_env_to_vec_env_v1(env)
    return ss.concat_vec_envs_v1(env, copies, num_cpus=0, base_class="stable_baselines3")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=81920, help="timed agent-steps per side")
    parser.add_argument("--copies", type=int, default=16, help="env copies (5 agents each)")
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds (median kept)")
    parser.add_argument(
        "--shield", action="store_true", help="also train on shielded envs, beside the plain ones"
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(
        f"machine: {platform.machine()}, Python {platform.python_version()}, "
        f"torch {torch.__version__}; PPO {SETTINGS}, {args.copies} copies x 5 agents"
    )
    like = AUVVecEnv(auv_marl.scenarios.make("consensus_rl"), copies=args.copies)
    peer_name = f"mpe2 {_peers.name(_peers.simple_spread())} via SuperSuit"
    sides: dict[str, Callable[[], Any]] = {
        peer_name: lambda: _mpe2(args.copies),
        "PPO alone (a zero-cost VecEnv)": lambda: NullVecEnv(like),
    }
    for scenario in ("consensus_rl", "obstacles_rl"):
        config = auv_marl.scenarios.make(scenario)
        sides[f"auv-marl {scenario} (AUVVecEnv)"] = lambda c=config: AUVVecEnv(
            c, copies=args.copies
        )
        if args.shield:
            sides[f"auv-marl {scenario}, shielded"] = lambda c=config: AUVVecEnv(
                c, copies=args.copies, shield=True
            )
    rates: dict[str, list[float]] = {name: [] for name in sides}
    for round_ in range(args.rounds):  # interleaved: a shared machine's speed drifts
        for name, make in sides.items():
            seed = None if name.startswith("mpe2") else 0
            rates[name].append(_rate(make, args.timesteps, seed))
        print(f"round {round_ + 1}: " + ", ".join(f"{v[-1]:.0f}" for v in rates.values()))
    peer = float(np.median(rates[peer_name]))
    for name, values in rates.items():
        ratios = " ".join(f"{v / p:.2f}x" for v, p in zip(values, rates[peer_name], strict=True))
        print(
            f"{name:<37}: median {np.median(values):7.0f} agent-steps/s, "
            f"ratio {np.median(values) / peer:.2f}x (per round: {ratios})"
        )


if __name__ == "__main__":
    main()
