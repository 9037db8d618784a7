"""Each follower's error at the end of its episodes, for a shipped learned model.

    python benchmarks/per_follower_errors.py docs/training/scratch/mappo_obstacles/policy.pt

The model runs on its training scenario as it was trained (mode, interval, frame,
shield), seeds 10000-10009; per episode, the final team error and each follower's
position error at the end (m), and the team's largest error at 20 s and 25 s.
"""

from __future__ import annotations

import sys

import numpy as np

import auv_marl
from auv_marl.baselines.learned import Checkpoint
from auv_marl.episodes import run_episode
from auv_marl.training.train import load_options
from auv_marl.wrappers import CBFShield


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print("usage: per_follower_errors.py MODEL", file=sys.stderr)
        return 2
    import torch

    torch.set_num_threads(1)
    checkpoint = Checkpoint(argv[0])
    scenario = load_options(argv[0])["scenario"]
    config = checkpoint.configure(auv_marl.scenarios.make(scenario))
    steps_per_second = round(1.0 / config.decision_time)
    for seed in range(10_000, 10_010):
        base = auv_marl.parallel_env(config=config)
        env = CBFShield(base) if checkpoint.shield else base
        errors: list[list[float]] = []

        def record(_: object, __: object, infos: dict | None, errors: list = errors) -> None:
            if infos:
                errors.append([infos[a]["position_error"] for a in infos])

        figures = run_episode(env, checkpoint.policy(base), seed=seed, on_step=record)
        table = np.array(errors)
        late = [table[min(t * steps_per_second, len(table)) - 1].max() for t in (20, 25)]
        print(
            f"seed {seed}: final {figures['final_error_m']:.2f} m, per follower "
            f"{np.round(table[-1], 1).tolist()}, largest at 20 s {late[0]:.1f} m, "
            f"at 25 s {late[1]:.1f} m"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
