"""Evaluate a saved policy beside the expert (IET + CBF-QP) on the same seeds.

    python training/evaluate.py runs/ppo/model.zip --episodes 10 [--shield] [--video ep.gif]
    python training/evaluate.py runs/rllib/checkpoint --episodes 10    # an RLlib checkpoint

The environment is rebuilt from config.json beside the model (scenario, communication
mode, decision interval). Prints a table of the environment's metrics (mean over
episodes; collisions as the fraction of episodes) for the learned policy and for the
expert, and optionally writes a GIF of the learned policy's first episode.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

import auv_marl
from auv_marl import jsonio
from auv_marl.cli import HelpFormatter
from auv_marl.policies import ExpertPolicy
from auv_marl.runs import atomic_path, atomic_write_text
from auv_marl.training.common import build_config, evaluate_episodes, framed, summarise_episodes
from auv_marl.training.train import EVAL_SEED, load_options
from auv_marl.wrappers import CBFShield

METRICS = (
    ("final_error", "final team error (m)"),
    ("mean_error", "mean team error (m)"),
    ("collided", "collision rate"),
    ("min_clearance", "min clearance d - D_s (m)"),
    ("broadcasts_per_agent_per_s", "broadcasts / agent / s"),
    ("optional_broadcasts_per_agent_per_s", "optional broadcasts / agent / s"),
    ("return", "episode return (mean over agents)"),
    ("shield_intervention_rate", "shield intervention rate"),
    ("shield_fallbacks", "shield fallbacks / episode"),
)


def write_video(act: Any, config: Any, seed: int, shield: bool, path: Path, every: int = 2) -> int:
    """A GIF of one episode (every ``every``-th env step); returns the number of frames."""
    from PIL import Image

    if path.suffix.lower() != ".gif":
        raise ValueError(f"--video {path}: only .gif is supported (written with Pillow)")
    env: Any = auv_marl.parallel_env(config=config, render_mode="rgb_array")
    if shield:
        env = CBFShield(env)
    agents = list(env.unwrapped.possible_agents)
    obs, _ = env.reset(seed=seed)
    frames = [Image.fromarray(env.render())]
    step = 0
    while env.agents:
        actions = act(np.stack([obs[a] for a in agents]))
        obs, *_ = env.step(dict(zip(agents, actions, strict=True)))
        step += 1
        if step % every == 0 or not env.agents:
            frames.append(Image.fromarray(env.render()))
    env.close()
    path.parent.mkdir(parents=True, exist_ok=True)
    duration = int(1000 * config.dynamics.dt * config.decision_interval * every)
    with atomic_path(path) as temporary:  # (the suffix is kept: PIL reads the format from it)
        frames[0].save(
            temporary, save_all=True, append_images=frames[1:], duration=duration, loop=0
        )
    return len(frames)


def evaluate(
    model_path: str,
    episodes: int,
    shield: bool | None,
    video: str | None,
    seed: int,
    quiet: bool = False,
) -> dict[str, dict[str, float]]:
    if not Path(model_path).exists():
        raise ValueError(
            f"MODEL {model_path!r}: no such file (train.py writes OUT/model.zip, "
            "rllib_train.py OUT/checkpoint)"
        )
    if episodes < 1:
        raise ValueError(f"--episodes {episodes} is invalid: expected an integer >= 1")
    from auv_marl.baselines.learned import Checkpoint

    # every check of the checkpoint and its config.json first (CheckpointError, a
    # ValueError naming the file): layout, version, scenario, modes, types
    checkpoint = Checkpoint(model_path)
    options = load_options(model_path)
    if options.get("scenario") is None:
        raise ValueError(
            f"{Path(model_path).parent / 'config.json'}: no options.scenario (evaluate.py "
            "rebuilds the training env from it)"
        )
    config = build_config(
        options["scenario"], options["comm_mode"], options["decision_interval"], options["reward"]
    )
    shielded = options["shield"] if shield is None else shield
    model = checkpoint.model  # SB3's or RLlib's (a CheckpointError, a ValueError, if neither)

    def predict(obs: np.ndarray) -> np.ndarray:
        return model.predict(obs, deterministic=True)[0]

    act = framed(predict, checkpoint.frame, config)

    title = f"learned{' + shield' if shielded else ''}"
    bar = None if quiet else title
    learned = summarise_episodes(
        evaluate_episodes(act, config, episodes, seed, shield=shielded, progress=bar)
    )
    expert = summarise_episodes(
        evaluate_episodes(
            act,
            config,
            episodes,
            seed,
            make_act=lambda env: ExpertPolicy(env).act,
            progress=None if quiet else "expert",
        )
    )
    print(
        f"{options['scenario']}, {options['comm_mode']} communication, {episodes} episodes, "
        f"seeds {seed}..{seed + episodes - 1}"
    )
    print(f"| metric | {title} | expert |")
    print("| --- | --- | --- |")
    for key, label in METRICS:
        print(f"| {label} | {learned[key]:.4g} | {expert[key]:.4g} |")
    if video is not None:
        frames = write_video(act, config, seed, shielded, Path(video))
        print(f"wrote {video} ({frames} frames)")
    return {"learned": learned, "expert": expert}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        formatter_class=HelpFormatter,
        prog="evaluate.py",
        description="Evaluate a saved policy beside the expert.",
    )
    parser.add_argument(
        "model", help="a model.zip written by train.py, or rllib_train.py's OUT/checkpoint"
    )
    parser.add_argument(
        "--episodes", type=int, default=10, help="episodes (seeds seed, seed+1, ...)"
    )
    parser.add_argument(
        "--shield",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="evaluate under the CBF shield (default: as trained)",
    )
    parser.add_argument("--video", default=None, help="write a GIF of the first episode here")
    parser.add_argument("--seed", type=int, default=EVAL_SEED, help="first evaluation seed")
    parser.add_argument("--json", default=None, help="also write the two summaries here")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    args = parser.parse_args(argv)
    try:
        result = evaluate(
            args.model, args.episodes, args.shield, args.video, args.seed, args.no_progress
        )
    except ValueError as err:
        print(f"evaluate.py: error: {err}", file=sys.stderr)
        return 2
    if args.json:
        atomic_write_text(args.json, jsonio.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
