"""Every shipped learned model beside the expert, on its task and on three variants.

    python benchmarks/generalisation.py                 # about 10 min on 2 cores
    python benchmarks/generalisation.py --episodes 3 --json out.json

Variants of the training task a model never saw: 7 AUVs instead of 5 (a deeper graph),
a straight transect leader instead of the helix, and twice the random obstacles (the
obstacle task only). Each model runs as it was trained (its communication mode, decision
interval, frame and shield; docs/training.md); the expert is the paper's controller
(IET consensus + its own CBF-QP) at the task's 0.1 s decisions. Seeds 10000, 10001, ...
(no training episode starts from them). Success: no collision and a final team error
under 2 m (the benchmark's definition, docs/benchmarks.md).
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

import auv_marl
from auv_marl import jsonio
from auv_marl.config import EnvConfig, TrajectoryConfig
from auv_marl.episodes import run_episode
from auv_marl.policies import ExpertPolicy
from auv_marl.wrappers import CBFShield

ROOT = Path(__file__).resolve().parents[1]
TOLERANCE = 2.0
MODELS = {
    "learned_shield (imitation)": ("obstacles_rl_v1", "docs/training/reference/model.zip"),
    "ppo_scratch": ("obstacles_rl_v1", "docs/training/scratch/ppo_obstacles/model.zip"),
    "mappo_scratch": ("obstacles_rl_v1", "docs/training/scratch/mappo_obstacles/policy.pt"),
    "ppo_scratch (consensus)": (
        "consensus_rl_v1",
        "docs/training/scratch/ppo_consensus/model.zip",
    ),
    "mappo_scratch (consensus)": (
        "consensus_rl_v1",
        "docs/training/scratch/mappo_consensus/policy.pt",
    ),
}
"""Row name -> (the base task, the shipped model)."""


def _transect(config: EnvConfig) -> EnvConfig:
    path = TrajectoryConfig(kind="transect", speed=4.0, climb_rate=0.0, depth_offset=10.0)
    return dataclasses.replace(config, trajectory=path)


def _twice_the_obstacles(config: EnvConfig) -> EnvConfig:
    field = config.obstacles.random_field
    assert field is not None
    more = dataclasses.replace(field, count=2 * field.count)
    return dataclasses.replace(
        config, obstacles=dataclasses.replace(config.obstacles, random_field=more)
    )


VARIANTS: dict[str, Callable[[EnvConfig], EnvConfig]] = {
    "as trained": lambda config: config,
    "7 AUVs": lambda config: dataclasses.replace(config, n_agents=7),
    "transect": _transect,
    "2x obstacles": _twice_the_obstacles,
}


def _variants(task: str) -> list[str]:
    has_obstacles = auv_marl.scenarios.make(task).obstacles.count > 0
    return [name for name in VARIANTS if has_obstacles or name != "2x obstacles"]


def _row(episodes: list[dict[str, float]]) -> dict[str, float]:
    success = [not e["collided"] and e["final_error_m"] < TOLERANCE for e in episodes]
    return {
        "success": float(np.mean(success)),
        "final_error_m": float(np.mean([e["final_error_m"] for e in episodes])),
        "mean_error_m": float(np.mean([e["mean_error_m"] for e in episodes])),
        "collided": float(np.mean([e["collided"] for e in episodes])),
        "optional_broadcasts_per_agent_per_s": float(
            np.mean([e["optional_broadcasts_per_agent_per_s"] for e in episodes])
        ),
        "episodes": float(len(episodes)),
    }


def evaluate_model(path: Path, config: EnvConfig, seeds: list[int]) -> dict[str, float]:
    """The shipped model at ``path`` on ``config`` (as it was trained), over ``seeds``."""
    from auv_marl.baselines.learned import Checkpoint

    checkpoint = Checkpoint(path)
    configured = checkpoint.configure(config)
    rows = []
    for seed in seeds:
        base = auv_marl.parallel_env(config=configured)
        env: Any = CBFShield(base) if checkpoint.shield else base
        rows.append(run_episode(env, checkpoint.policy(base), seed=seed))
    return _row(rows)


def evaluate_expert(config: EnvConfig, seeds: list[int]) -> dict[str, float]:
    rows = []
    for seed in seeds:
        env = auv_marl.parallel_env(config=config)
        rows.append(run_episode(env, ExpertPolicy(env), seed=seed))
    return _row(rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=10, help="seeds 10000, 10001, ...")
    parser.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes = {args.episodes} is invalid: expected >= 1")
    seeds = list(range(10_000, 10_000 + args.episodes))
    import torch

    torch.set_num_threads(1)
    print(f"machine: {platform.machine()}, Python {platform.python_version()}; seeds {seeds}")
    table: dict[str, dict[str, dict[str, float]]] = {}
    for task in ("obstacles_rl_v1", "consensus_rl_v1"):
        base = auv_marl.scenarios.make(task)
        rows = {"expert": {v: evaluate_expert(VARIANTS[v](base), seeds) for v in _variants(task)}}
        for name, (model_task, model) in MODELS.items():
            if model_task != task:
                continue
            path = ROOT / model
            if not path.exists():
                print(f"  (skipped {name}: {model} is missing)")
                continue
            rows[name] = {
                v: evaluate_model(path, VARIANTS[v](base), seeds) for v in _variants(task)
            }
        table[task] = rows
        print(f"\n## {task}: success / final error m / mean error m / collided\n")
        variants = _variants(task)
        print("| policy | " + " | ".join(variants) + " |")
        print("|---|" + "---|" * len(variants))
        for name, by_variant in rows.items():
            cells = [
                f"{r['success']:.0%} / {r['final_error_m']:.3g} / {r['mean_error_m']:.3g} / "
                f"{r['collided']:.0%}"
                for r in (by_variant[v] for v in variants)
            ]
            print(f"| {name} | " + " | ".join(cells) + " |")
    if args.json is not None:
        args.json.write_text(jsonio.dumps(table))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
