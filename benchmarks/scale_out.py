"""Training throughput of RLlib PPO with 0, 1, 2 ... env runners beside SB3 PPO (docs/scale-out.md).

    python benchmarks/scale_out.py [--scenario consensus_rl] [--runners 0,1,2] [--iterations 4]
        [--batch 4000] [--sb3-copies 1,4] [--shield]

Both sides train PPO with one policy shared by the five AUVs on the same scenario,
with the same batch: ``--batch`` team decisions (env steps) per update, minibatches of
500 env steps (2,500 agent-steps: the same number of gradient steps on both sides),
10 epochs, a 128x128 tanh MLP. Figures are agent-steps per
second (one action of one AUV), the median over ``--iterations`` timed iterations
after one warm-up iteration (kernels, torch):

- sampling: RLlib's runners each sampling ``--batch`` / runners env steps with the
  current policy, side by side, timed from the driver (RLlib's own sampling timer is a
  moving average over the iterations, so it is not used); SB3's time inside
  ``collect_rollouts`` (on_rollout_start to on_rollout_end); medians of the iterations;
- end to end: a whole iteration (sampling, the PPO update, weight sync).

SB3 runs ``AUVVecEnv`` (the batched core: ``--sb3-copies`` copies step in one numpy
call) in one process; RLlib runs one PettingZoo env per runner, one process each.
torch uses one thread per process on both sides.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback

import auv_marl
from auv_marl.training.sb3_env import AUVVecEnv

EPOCHS = 10
MINIBATCH_ENV_STEPS = 500
HIDDEN = (128, 128)


class _RolloutTimer(BaseCallback):
    """Seconds inside each ``collect_rollouts`` call (SB3's sampling phase)."""

    def __init__(self) -> None:
        super().__init__()
        self.seconds: list[float] = []
        self._start = 0.0

    def _on_rollout_start(self) -> None:
        self._start = time.perf_counter()

    def _on_rollout_end(self) -> None:
        self.seconds.append(time.perf_counter() - self._start)

    def _on_step(self) -> bool:
        return True


def sb3(
    scenario: str, copies: int, batch: int, iterations: int, shield: bool
) -> dict[str, list[float]]:
    config = auv_marl.scenarios.make(scenario)
    env = AUVVecEnv(config, copies=copies, shield=shield)
    n = config.n_agents
    if batch % copies:
        raise ValueError(f"--batch {batch} is invalid: expected a multiple of copies = {copies}")
    n_steps = batch // copies  # slots = copies x n agents, so a rollout is batch x n agent-steps
    model = PPO(
        "MlpPolicy",
        env,
        n_steps=n_steps,
        batch_size=MINIBATCH_ENV_STEPS * n,
        n_epochs=EPOCHS,
        policy_kwargs={"net_arch": list(HIDDEN), "activation_fn": torch.nn.Tanh},
        seed=0,
        device="cpu",
        verbose=0,
    )
    per_iteration = n_steps * env.num_envs
    timer = _RolloutTimer()
    model.learn(per_iteration, callback=timer)  # warm-up
    timer.seconds.clear()
    walls = []
    for _ in range(iterations):
        start = time.perf_counter()
        model.learn(per_iteration, callback=timer, reset_num_timesteps=False)
        walls.append(time.perf_counter() - start)
    env.close()
    return {
        "sampling": [per_iteration / t for t in timer.seconds],
        "end_to_end": [per_iteration / t for t in walls],
    }


def rllib(
    scenario: str, runners: int, batch: int, iterations: int, shield: bool
) -> dict[str, list[float]]:
    import ray

    from auv_marl.integrations import rllib as adapter

    n = auv_marl.scenarios.make(scenario).n_agents
    settings = adapter.env_config(scenario, shield=shield)
    config = adapter.ppo_config(
        settings,
        num_env_runners=runners,
        train_batch_size=batch,
        minibatch_size=MINIBATCH_ENV_STEPS,
        num_epochs=EPOCHS,
        hidden=HIDDEN,
    )
    ray.init(num_cpus=runners + 1, include_dashboard=False, log_to_driver=False)
    try:
        algo = config.build_algo()
        algo.train()  # warm-up
        group = algo.env_runner_group
        each = -(-batch // max(runners, 1))  # env steps per runner, rounded up
        sampling, walls = [], []
        for _ in range(iterations):
            start = time.perf_counter()
            algo.train()
            walls.append(time.perf_counter() - start)
            # sampling alone, timed here: RLlib's own timer is a moving average
            start = time.perf_counter()
            counts = group.foreach_env_runner(
                lambda runner: sum(len(e) for e in runner.sample(num_timesteps=each)),
                local_env_runner=runners == 0,
            )
            sampling.append(sum(counts) * n / (time.perf_counter() - start))
        algo.stop()
    finally:
        ray.shutdown()
    return {"sampling": sampling, "end_to_end": [batch * n / t for t in walls]}


def _median_range(values: list[float]) -> str:
    return f"{np.median(values):.0f} [{min(values):.0f}-{max(values):.0f}]"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="consensus_rl")
    parser.add_argument("--runners", default="0,1,2", help="RLlib env-runner counts")
    parser.add_argument("--sb3-copies", default="1,4", help="AUVVecEnv copies for SB3")
    parser.add_argument("--iterations", type=int, default=4, help="timed iterations per side")
    parser.add_argument("--batch", type=int, default=4000, help="env steps per update")
    parser.add_argument("--shield", action="store_true", help="every side shielded")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    import ray

    print(
        f"machine: {platform.machine()}, {os.cpu_count()} CPUs, Python "
        f"{platform.python_version()}, torch {torch.__version__}, ray {ray.__version__}; "
        f"{args.scenario}{' shielded' if args.shield else ''}, PPO batch {args.batch} env "
        f"steps, {EPOCHS} epochs, minibatch {MINIBATCH_ENV_STEPS}, MLP {HIDDEN}"
    )
    rows: list[tuple[str, dict[str, Any]]] = []
    for copies in (int(c) for c in args.sb3_copies.split(",") if c):
        rows.append(
            (
                f"SB3 PPO, AUVVecEnv x {copies}",
                sb3(args.scenario, copies, args.batch, args.iterations, args.shield),
            )
        )
        print(f"  {rows[-1][0]}: done", flush=True)
    for runners in (int(r) for r in args.runners.split(",") if r):
        label = f"RLlib PPO, {runners} env runner{'s' if runners != 1 else ''}"
        rows.append(
            (label, rllib(args.scenario, runners, args.batch, args.iterations, args.shield))
        )
        print(f"  {rows[-1][0]}: done", flush=True)
    print("| path | sampling (agent-steps/s) | end to end (agent-steps/s) |")
    print("| --- | --- | --- |")
    for label, rates in rows:
        sampling, end_to_end = _median_range(rates["sampling"]), _median_range(rates["end_to_end"])
        print(f"| {label} | {sampling} | {end_to_end} |")
    print("(median over the timed iterations, their range in brackets)")


if __name__ == "__main__":
    main()
