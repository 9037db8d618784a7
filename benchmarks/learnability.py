"""The learnability study: what a from-scratch learner meets on each RL task.

    python benchmarks/learnability.py --timesteps 1000000  # everything, 20-40 min
    python benchmarks/learnability.py --part policies      # the policy table alone, 1 min
    python benchmarks/learnability.py --part ppo --timesteps 600000 --out study.json

Two parts (docs/tasks.md, "The learnability study", shows their output):

- ``policies``: per task, the zero action, seeded uniform random actions, the nominal
  IET consensus and the expert on evaluation seeds 10000-10009: the return, the reward per
  decision, the final and mean team errors (the runner's definitions,
  :mod:`auv_marl.episodes`), every reward term per decision, and how much of its action
  bound the expert uses (the share of its translational action components at +/- 1, and
  their median magnitude).
- ``ppo``: SB3 PPO with ``training/configs/ppo_scratch.toml``'s settings on each task
  and, as the sanity anchor, on mpe2's ``simple_spread`` (N = 3, continuous, 25 cycles)
  with one shared policy over the agents as on auv-marl: PPO's explained variance,
  entropy, approximate KL and clip fraction at four points of training, and the
  deterministic policy's score before and after (the final team error on auv-marl; the
  mean episode return on simple_spread, beside zero and random actions).
"""

from __future__ import annotations

import argparse
import math
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

import auv_marl
from auv_marl import jsonio
from auv_marl.episodes import run_episode
from auv_marl.policies import ExpertPolicy, NominalIETPolicy
from auv_marl.rewards import TERMS

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _peers  # the benchmarks' shared peer env, beside this script
import _spread_vec

TASKS = ("consensus_rl", "consensus_rl_v1", "obstacles_rl", "obstacles_rl_v1")
POLICIES = ("zero", "random", "nominal", "expert")
EVAL_SEEDS = tuple(range(10000, 10010))
SETTINGS = Path(__file__).resolve().parents[1] / "training" / "configs" / "ppo_scratch.toml"
DIAGNOSTICS = (
    "train/explained_variance",
    "train/entropy_loss",
    "train/approx_kl",
    "train/clip_fraction",
)


def _policy(name: str, env: Any, seed: int) -> Any:
    agents = list(env.possible_agents)
    if name == "zero":
        return lambda obs: {a: np.zeros(env.action_dim, np.float32) for a in agents}
    if name == "random":
        rng = np.random.default_rng(seed)
        return lambda obs: {
            a: rng.uniform(-1, 1, env.action_dim).astype(np.float32) for a in agents
        }
    if name == "nominal":
        return NominalIETPolicy(env)
    return ExpertPolicy(env)


def policy_row(task: str, policy: str, seeds: tuple[int, ...]) -> dict[str, float]:
    """One row of the policy table: means over ``seeds`` (see the module's docstring)."""
    config = auv_marl.scenarios.make(task)
    figures: list[dict[str, float]] = []
    terms = np.zeros(len(TERMS))
    decisions = 0
    actions: list[np.ndarray] = []
    for seed in seeds:
        env = auv_marl.parallel_env(config=config)
        act = _policy(policy, env, seed)

        def record(base: Any, rewards: Any, infos: Any, act: Any = act) -> None:
            nonlocal decisions
            if infos is None:
                return
            decisions += 1
            for k, term in enumerate(TERMS):
                terms[k] += np.mean([infos[a][f"reward_{term}"] for a in infos])

        def acting(obs: Any, act: Any = act) -> Any:
            chosen = act(obs)
            actions.append(np.stack([chosen[a][:3] for a in chosen]))
            return chosen

        figures.append(run_episode(env, acting, seed=seed, on_step=record))
    row = {
        key: float(np.mean([f[key] for f in figures]))
        for key in ("return", "final_error_m", "mean_error_m", "collided", "env_steps")
    }
    row["reward_per_decision"] = row["return"] / row["env_steps"]
    for k, term in enumerate(TERMS):
        row[f"{term}_per_decision"] = float(terms[k] / decisions)
    magnitude = np.abs(np.concatenate(actions).ravel())
    row["share_at_bound"] = float(np.mean(magnitude >= 1.0 - 1e-6))
    row["median_magnitude"] = float(np.median(magnitude))
    return row


def policy_table(tasks: tuple[str, ...], seeds: tuple[int, ...]) -> dict[str, Any]:
    return {
        task: {policy: policy_row(task, policy, seeds) for policy in POLICIES} for task in tasks
    }


# ------------------------------------------------------------------------- PPO
def _recorder() -> Any:
    """An SB3 logger output that keeps every dump (rows of timesteps, key -> value)."""
    from stable_baselines3.common.logger import KVWriter

    class Recorder(_Rows, KVWriter):  # SB3's Logger writes only to KVWriter instances
        pass

    return Recorder()


class _Rows:
    """What :func:`_recorder` keeps."""

    def __init__(self) -> None:
        self.rows: list[dict[str, float]] = []

    def write(self, key_values: dict[str, Any], key_excluded: Any, step: int = 0) -> None:
        row = {"timesteps": float(step)}
        for key, value in key_values.items():
            if np.ndim(value) == 0 and not isinstance(value, str):
                row[key] = float(value)  # (SB3 records numpy scalars: float32 too)
        self.rows.append(row)

    def close(self) -> None:
        pass


def _ppo_settings(path: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    from auv_marl.training.train import load_settings  # train.py's reader of these files

    settings = load_settings(str(path))
    return dict(settings.get("algo", {})), dict(settings.get("policy", {}))


def _diagnostics(rows: list[dict[str, float]]) -> list[dict[str, float]]:
    """The PPO diagnostics at 25, 50, 75 and 100 % of training (the last dump at or
    before each point)."""
    rows = [r for r in rows if "train/explained_variance" in r]
    if not rows:
        return []
    end = rows[-1]["timesteps"]
    points = []
    for fraction in (0.25, 0.5, 0.75, 1.0):
        before = [r for r in rows if r["timesteps"] <= fraction * end + 1e-9] or rows[:1]
        row = before[-1]
        points.append({"timesteps": row["timesteps"], **{k: row[k] for k in DIAGNOSTICS}})
    return points


def _learn(env: Any, timesteps: int, seed: int | None, settings: Path) -> tuple[Any, list]:
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import Logger
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    algo, policy = _ppo_settings(settings)
    wrapped = VecNormalize(VecMonitor(env), norm_obs=False, norm_reward=True)
    model = PPO("MlpPolicy", wrapped, seed=seed, policy_kwargs=policy, device="cpu", **algo)
    recorder = _recorder()
    model.set_logger(Logger(folder=None, output_formats=[recorder]))
    model.learn(timesteps)
    return model, recorder.rows


def ppo_auv(task: str, timesteps: int, seed: int, copies: int, settings: Path) -> dict[str, Any]:
    """PPO from scratch on ``task``: diagnostics and the final team error before and after."""
    from auv_marl.training.common import evaluate_episodes, summarise_episodes
    from auv_marl.training.sb3_env import AUVVecEnv

    config = auv_marl.scenarios.make(task)
    shield = config.obstacles.count > 0  # the obstacle tasks are trained and judged shielded
    env = AUVVecEnv(config, copies=copies, shield=shield, frame="world")

    def score(model: Any) -> dict[str, float]:
        def act(obs: np.ndarray) -> np.ndarray:
            return model.predict(obs, deterministic=True)[0]

        rows = evaluate_episodes(act, config, 5, EVAL_SEEDS[0], shield=shield)
        summary = summarise_episodes(rows)
        return {k: summary[k] for k in ("final_error", "mean_error", "return", "collided")}

    from stable_baselines3 import PPO

    algo, policy = _ppo_settings(settings)
    untrained = PPO("MlpPolicy", env, seed=seed, policy_kwargs=policy, device="cpu", **algo)
    before = score(untrained)
    start = time.perf_counter()
    model, rows = _learn(env, timesteps, seed, settings)
    wall = time.perf_counter() - start
    return {
        "before": before,
        "after": score(model),
        "diagnostics": _diagnostics(rows),
        "wall_s": wall,
        "timesteps": timesteps,
    }


def ppo_spread(timesteps: int, seed: int, copies: int, settings: Path) -> dict[str, Any]:
    """The same PPO on mpe2's simple_spread: diagnostics and the mean episode return of the
    deterministic policy before and after, beside zero and random actions."""
    from stable_baselines3 import PPO

    env = _spread_vec.SpreadVecEnv(copies, seed)
    algo, policy = _ppo_settings(settings)
    untrained = PPO("MlpPolicy", env, seed=seed, policy_kwargs=policy, device="cpu", **algo)
    before = _spread_vec.spread_return(lambda o: untrained.predict(o, deterministic=True)[0], 20)
    start = time.perf_counter()
    model, rows = _learn(env, timesteps, seed, settings)
    wall = time.perf_counter() - start
    rng = np.random.default_rng(seed)
    return {
        "before": {"return": before},
        "after": {
            "return": _spread_vec.spread_return(
                lambda o: model.predict(o, deterministic=True)[0], 20
            )
        },
        "zero": {"return": _spread_vec.spread_return(lambda o: np.zeros((len(o), 5)), 20)},
        "random": {
            "return": _spread_vec.spread_return(lambda o: rng.uniform(0, 1, (len(o), 5)), 20)
        },
        "diagnostics": _diagnostics(rows),
        "wall_s": wall,
        "timesteps": timesteps,
    }


# ---------------------------------------------------------------------- report
def _format(value: float) -> str:
    if isinstance(value, float) and math.isnan(value):
        return "n/a"
    return f"{value:.3g}" if abs(value) < 100 else f"{value:.0f}"


def print_policies(table: dict[str, Any]) -> None:
    print("\n## Policies on evaluation seeds 10000-10009\n")
    shown = ("tracking", "control_effort", "broadcast", "safety_margin", "shield_correction")
    head = ["task", "policy", "return", "per decision", "final m", "mean m", "collided"]
    head += [f"{t} /dec" for t in shown] + ["share at the bound", "median abs(a)"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for task, rows in table.items():
        for policy, row in rows.items():
            cells = [task, policy] + [
                _format(row[k])
                for k in ("return", "reward_per_decision", "final_error_m", "mean_error_m")
            ]
            cells.append(_format(row["collided"]))
            cells += [_format(row[f"{t}_per_decision"]) for t in shown]
            cells += [_format(row["share_at_bound"]), _format(row["median_magnitude"])]
            print("| " + " | ".join(cells) + " |")


def print_ppo(results: dict[str, Any]) -> None:
    print("\n## PPO from scratch (diagnostics at 25/50/75/100 % of training)\n")
    head = ["env", "agent-steps", "wall s", "score before", "score after"]
    head += ["explained variance", "entropy loss", "approx KL", "clip fraction"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for name, result in results.items():
        key = "return" if name.startswith("mpe2") else "final_error"
        unit = "" if key == "return" else " m"
        points = result["diagnostics"]
        cells = [
            name,
            str(result["timesteps"]),
            f"{result['wall_s']:.0f}",
            f"{_format(result['before'][key])}{unit}",
            f"{_format(result['after'][key])}{unit}",
        ]
        for metric in DIAGNOSTICS:
            cells.append(" / ".join(_format(p[metric]) for p in points))
        print("| " + " | ".join(cells) + " |")
        if name.startswith("mpe2"):
            print(
                f"|  (simple_spread: zero action {_format(result['zero']['return'])}, "
                f"random {_format(result['random']['return'])}) |"
            )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--part", choices=("all", "policies", "ppo"), default="all")
    parser.add_argument(
        "--tasks", default=",".join(TASKS), help="the policy table's scenarios, comma-separated"
    )
    parser.add_argument(
        "--ppo-tasks",
        default="consensus_rl,consensus_rl_v1",
        help="the scenarios PPO trains on (beside simple_spread), comma-separated",
    )
    parser.add_argument("--timesteps", type=int, default=600_000, help="PPO agent-steps per env")
    parser.add_argument("--copies", type=int, default=8, help="env copies per PPO run")
    parser.add_argument("--seed", type=int, default=0, help="PPO's training seed")
    parser.add_argument("--settings", type=Path, default=SETTINGS, help="PPO's TOML settings")
    parser.add_argument("--out", type=Path, default=None, help="also write the figures as JSON")
    args = parser.parse_args(argv)
    tasks = tuple(t for t in args.tasks.split(",") if t)
    ppo_tasks = tuple(t for t in args.ppo_tasks.split(",") if t)
    for task in tasks + ppo_tasks:
        auv_marl.scenarios.make(task)  # an unknown name fails before any work
    if args.timesteps < 1 or args.copies < 1:
        parser.error("--timesteps and --copies must be >= 1")
    import torch

    torch.set_num_threads(1)
    print(
        f"machine: {platform.machine()}, Python {platform.python_version()}, "
        f"auv-marl {auv_marl.__version__}; PPO settings {args.settings.name}, seed {args.seed}"
    )
    figures: dict[str, Any] = {}
    if args.part in ("all", "policies"):
        figures["policies"] = policy_table(tasks, EVAL_SEEDS)
        print_policies(figures["policies"])
    if args.part in ("all", "ppo"):
        results: dict[str, Any] = {}
        for task in ppo_tasks:
            results[task] = ppo_auv(task, args.timesteps, args.seed, args.copies, args.settings)
            print(f"  {task}: {results[task]['after']}", flush=True)
        name = f"mpe2 {_peers.name(_peers.simple_spread())}"
        results[name] = ppo_spread(args.timesteps, args.seed, args.copies, args.settings)
        figures["ppo"] = results
        print_ppo(results)
    if args.out is not None:
        args.out.write_text(jsonio.dumps(figures))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
