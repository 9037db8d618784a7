"""What training and evaluation share: the env's configuration from the options, and the
per-episode metrics of any policy (a learned model or the expert) on given seeds."""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

import auv_marl
from auv_marl.config import EnvConfig, replace_fields
from auv_marl.observations import FRAMES, HeadingFrame
from auv_marl.wrappers import CBFShield

__all__ = [
    "COMM_MODES",
    "add_client_arguments",
    "add_env_arguments",
    "build_config",
    "check_env_options",
    "check_integers",
    "evaluate_episodes",
    "framed",
    "library_versions",
    "parse_curriculum",
    "plot_learning_curve",
    "stage_config",
    "summarise_episodes",
]

COMM_MODES = ("event", "learned")

Act = Callable[[np.ndarray], np.ndarray]
"""Stacked observations of all agents (n, size) -> their actions (n, action_dim)."""


def library_versions() -> dict[str, str]:
    """The versions a model is trained with, for its config.json (``versions``): the
    benchmark's loader refuses a model of another Stable-Baselines3 major version."""
    import stable_baselines3
    import torch

    return {
        "auv_marl": auv_marl.__version__,
        "stable_baselines3": stable_baselines3.__version__,
        "torch": torch.__version__,
    }


def add_env_arguments(parser: argparse.ArgumentParser, defaults: Any) -> None:
    """The options train.py and imitate.py share: ``--comm-mode``, ``--decision-interval``
    and ``--frame`` (defaults from ``defaults``' fields of those names)."""
    parser.add_argument(
        "--comm-mode",
        default=defaults.comm_mode,
        help="event: the paper's trigger decides broadcasts; learned: the policy's 6th "
        "action component (> 0 = broadcast now) does",
    )
    parser.add_argument(
        "--decision-interval",
        type=int,
        default=defaults.decision_interval,
        help="physics steps per decision (default: the scenario's)",
    )
    parser.add_argument(
        "--frame",
        default=defaults.frame,
        help=f"one of {FRAMES}: the policy sees and acts in the world frame or in each "
        "agent's own heading frame (auv_marl.observations.HeadingFrame: invariant to the "
        "path's heading)",
    )


def add_client_arguments(parser: argparse.ArgumentParser, scenario: str) -> None:
    """The options rllib_train.py and torchrl_mappo.py share: ``--scenario`` (default
    ``scenario``), ``--shield`` and ``--comm-mode`` (the two modes the benchmark's loader
    runs; default the scenario's)."""
    parser.add_argument("--scenario", default=scenario, help="auv-marl scenario")
    parser.add_argument("--shield", action="store_true", help="train under the CBF shield")
    parser.add_argument(
        "--comm-mode",
        choices=("event", "learned"),
        default=None,
        help="communication mode (default: the scenario's)",
    )


def check_env_options(
    scenario: str, comm_mode: str, decision_interval: int | None, frame: str = "world"
) -> None:
    """The environment's options of a script (train.py, imitate.py), checked by flag name.

    Raises:
        ValueError: an unknown scenario, a bad mode, interval or frame.
    """
    if frame not in FRAMES:
        raise ValueError(f"--frame {frame!r} is invalid: expected one of {FRAMES}")
    if scenario not in auv_marl.scenarios.names():
        raise ValueError(
            f"--scenario {scenario!r} is unknown: expected one of {auv_marl.scenarios.names()}"
        )
    if comm_mode not in COMM_MODES:
        raise ValueError(f"--comm-mode {comm_mode!r} is invalid: expected {COMM_MODES}")
    if decision_interval is not None and (
        isinstance(decision_interval, bool)
        or not isinstance(decision_interval, int)
        or decision_interval < 1
    ):
        raise ValueError(
            f"--decision-interval {decision_interval!r} is invalid: expected an integer >= 1"
        )


def framed(predict: Act, frame: str, config: EnvConfig) -> Act:
    """A policy that sees observations in ``frame`` and acts in it (``predict``), as an
    :data:`Act` on the env's own world-frame observations and actions.

    Raises:
        ValueError: an unknown frame.
    """
    if frame not in FRAMES:
        raise ValueError(f"frame = {frame!r} is invalid: expected one of {FRAMES}")
    if frame == "world":
        return predict
    heading = HeadingFrame(auv_marl.parallel_env(config=config).observation_layout)

    def act(obs: np.ndarray) -> np.ndarray:
        return heading.to_world(predict(heading.observe(obs)), obs)

    return act


def check_integers(options: Any, minimums: dict[str, int]) -> None:
    """Each named field of ``options`` an integer >= its minimum (None is skipped: a
    default resolved later), else a ValueError naming the flag."""
    for name, minimum in minimums.items():
        value = getattr(options, name)
        if value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
            flag = "--" + name.replace("_", "-")
            raise ValueError(f"{flag} {value!r} is invalid: expected an integer >= {minimum}")


def check_number(flag: str, value: Any, low: float, high: float, low_open: bool = False) -> None:
    """``value`` a real number (not a bool) in [low, high] (``low_open``: (low, high]),
    else a ValueError naming the flag and the range."""
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if not number or not (low < value if low_open else low <= value) or not value <= high:
        interval = f"{'(' if low_open else '['}{low:g}, {high:g}]"
        raise ValueError(f"{flag} {value!r} is invalid: expected a value in {interval}")


def build_config(
    scenario: str,
    comm_mode: str,
    decision_interval: int | None,
    reward: dict[str, Any] | None = None,
) -> EnvConfig:
    """The scenario's config with the communication mode, decision interval and reward
    settings (``RewardConfig`` fields, e.g. a training config file's ``[reward]``) applied.

    Raises:
        auv_marl.scenarios.UnknownScenarioError: unknown scenario.
        ValueError: a bad mode, interval or reward setting (naming it).
    """
    config = auv_marl.scenarios.make(scenario)
    if comm_mode not in COMM_MODES:
        raise ValueError(f"comm_mode = {comm_mode!r} is invalid: expected one of {COMM_MODES}")
    changes: dict[str, Any] = {"comms": dataclasses.replace(config.comms, mode=comm_mode)}
    if reward:
        changes["reward"] = replace_fields(config.reward, reward, "reward settings")
    if decision_interval is not None:
        changes["decision_interval"] = decision_interval
    return dataclasses.replace(config, **changes)


def stacked_policy(act: Act, agents: list[str]) -> Callable[[dict[str, Any]], dict[str, Any]]:
    """An :data:`Act` (stacked observations to stacked actions) as a policy on dicts."""

    def policy(obs: dict[str, Any]) -> dict[str, Any]:
        actions = act(np.stack([obs[a] for a in agents]))
        return dict(zip(agents, actions, strict=True))

    return policy


EVALUATION_KEYS = {
    "final_error": "final_error_m",
    "mean_error": "mean_error_m",
    "collided": "collided",
    "broadcasts_per_agent_per_s": "broadcasts_per_agent_per_s",
    "optional_broadcasts_per_agent_per_s": "optional_broadcasts_per_agent_per_s",
    "min_clearance": "min_clearance_m",
    "return": "return",
}
"""Training's evaluation keys (its logs and TensorBoard tags) -> the runner's metrics
(:data:`auv_marl.episodes.METRICS`): the same definitions under the names training has
always logged."""


def evaluate_episodes(
    act: Act,
    config: EnvConfig,
    episodes: int,
    seed: int,
    shield: bool = False,
    make_act: Callable[[Any], Act] | None = None,
    progress: str | None = None,
) -> list[dict[str, float]]:
    """Run ``episodes`` episodes (seeds seed, seed + 1, ...) through
    :func:`auv_marl.episodes.run_episode` and return their metrics.

    ``make_act(env)``, if given, builds the policy from the env (as the expert needs);
    otherwise ``act`` is used. Per episode, the runner's figures under
    :data:`EVALUATION_KEYS` (``final_error`` and ``mean_error``: the team's consensus
    error at the end and averaged over the physics instants, m; ``min_clearance``: over
    the physics instants, m; ...), with ``shield_intervention_rate`` and
    ``shield_fallbacks`` (0 without the shield).
    ``progress``: a label to show a progress bar (one tick per episode) under; None, none.
    """
    from tqdm import tqdm

    from auv_marl.episodes import run_episode

    rows = []
    for episode in tqdm(range(episodes), desc=progress, disable=progress is None, unit="ep"):
        env: Any = auv_marl.parallel_env(config=config)
        if shield:
            env = CBFShield(env)
        policy = make_act(env.unwrapped) if make_act is not None else act
        agents = list(env.unwrapped.possible_agents)

        figures = run_episode(env, stacked_policy(policy, agents), seed=seed + episode)
        row = {key: float(figures[source]) for key, source in EVALUATION_KEYS.items()}
        row["shield_intervention_rate"] = figures["intervention_rate"] if shield else 0.0
        row["shield_fallbacks"] = figures["fallbacks"] if shield else 0.0
        rows.append(row)
    return rows


def summarise_episodes(rows: list[dict[str, float]]) -> dict[str, float]:
    """Mean of each metric over episodes (collisions: the fraction that collided)."""
    return {key: float(np.mean([row[key] for row in rows])) for key in rows[0]}


def plot_learning_curve(
    history: list[dict[str, float]], path: Path, title: str | None = None
) -> None:
    """The evaluations of a run (rows with ``timesteps`` and :data:`EVALUATION_KEYS`'
    keys, as ``evaluations.json`` holds them) in four panels, titled ``title``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(10, 6))
    axes = figure.subplots(2, 2).ravel()
    steps = [row["timesteps"] for row in history]
    for ax, key, label in zip(
        axes,
        ("return", "mean_error", "broadcasts_per_agent_per_s", "shield_intervention_rate"),
        ("episode return", "mean team error (m)", "broadcasts / agent / s", "shield interventions"),
        strict=True,
    ):
        ax.plot(steps, [row[key] for row in history], "o-")
        ax.set_title(label)
        ax.set_xlabel("agent-steps")
        ax.grid(alpha=0.3)
    if title:
        figure.suptitle(f"{title} (evaluation seeds 10000-)")
    figure.tight_layout()
    FigureCanvasAgg(figure)
    figure.savefig(path, dpi=100)


def parse_curriculum(text: str, total_timesteps: int) -> tuple[str, int]:
    """``SCENARIO:STEPS`` (``--curriculum``) as (scenario, agent-steps of the first stage).

    Raises:
        ValueError: not ``SCENARIO:STEPS``, or STEPS not in [1, total_timesteps).
        auv_marl.scenarios.UnknownScenarioError: an unknown scenario (a KeyError).
    """
    scenario, colon, steps = text.rpartition(":")
    if not colon or not scenario or not (steps.isascii() and steps.isdecimal()):
        raise ValueError(
            f"--curriculum {text!r} is invalid: expected SCENARIO:STEPS, e.g. "
            "consensus_rl_v1:1000000"
        )
    if not 1 <= int(steps) < total_timesteps:
        raise ValueError(
            f"--curriculum {text!r}: STEPS = {int(steps)} is invalid: expected 1 <= STEPS < "
            f"the run's total agent-steps ({total_timesteps})"
        )
    auv_marl.scenarios.make(scenario)  # an unknown name fails here, listing the known ones
    return scenario, int(steps)


def stage_config(
    curriculum: str,
    stage: str,
    task: EnvConfig,
    reward: dict[str, Any] | None = None,
    shares_state: bool = False,
) -> EnvConfig:
    """The first stage's config of ``--curriculum`` (``curriculum``, its scenario
    ``stage``): that scenario at the task's communication mode and decision interval,
    with ``reward`` (``RewardConfig`` fields).

    Raises:
        ValueError: its observations or its team differ from the task's, or (with
            ``shares_state``: one critic reads both stages' global state, the missing
            obstacles padded) it has more obstacles than the task.
    """
    first = build_config(stage, task.comms.mode, task.decision_interval, reward)
    sizes = [
        auv_marl.parallel_env(config=c).observation_space("auv_1").shape for c in (first, task)
    ]
    more = shares_state and first.obstacles.count > task.obstacles.count
    if sizes[0] != sizes[1] or first.n_agents != task.n_agents or more:
        raise ValueError(
            f"--curriculum {curriculum!r}: {stage} has observations {sizes[0]} for "
            f"{first.n_agents} agents and {first.obstacles.count} obstacles, the task "
            f"{sizes[1]} for {task.n_agents} and {task.obstacles.count}: a curriculum's "
            "stages need the same spaces"
            + (" (the first at most the task's obstacles)" if shares_state else "")
        )
    return first
