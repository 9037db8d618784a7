"""Export a trained model for shipping: its policy and config.json, without optimiser state.

    python training/export.py runs/reference_s0/finetune/model.zip docs/training/reference
    python training/export.py runs/s0/imitate/model.zip runs/s0/finetune/model.zip runs/s0/final

Given several models, it exports the one with the lowest mean final team error on
validation episodes (seeds ``--validation-seed`` (20000) onwards: neither training
seeds, which stay below 10000, nor the evaluation seeds 10000-10009), each run as it was
trained (its communication mode, shield) on its training scenario, or on each of
``--validate-on``'s scenarios (then the mean over all their episodes); the figures are
written to OUT/selection.json and the choice is recorded in OUT/config.json.

A PPO model.zip holds Adam's moments beside the weights (two thirds of the file); a
policy that is only run, or used as ``train.py --init`` (which loads the weights and
starts a new optimiser), does not need them. The export is the same policy: its
actions are checked against the original's on a batch of observations before it is
written. OUT/config.json is the original's, with ``exported_from`` added.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

import auv_marl
from auv_marl import jsonio
from auv_marl.baselines.learned import Checkpoint
from auv_marl.cli import HelpFormatter
from auv_marl.config import EnvConfig
from auv_marl.runs import atomic_path, atomic_write_text
from auv_marl.training.common import build_config, evaluate_episodes, framed, summarise_episodes
from auv_marl.training.train import EVAL_SEED, load_options

__all__ = ["export", "select", "validate", "validation_config"]

VALIDATION_SEED = 2 * EVAL_SEED
"""The first validation seed (20000): above the evaluation seeds 10000, 10001, ..."""


def validation_config(checkpoint: Checkpoint, options: dict[str, Any], scenario: str) -> EnvConfig:
    """``scenario``'s config with the checkpoint's reward, communication mode and decision
    interval, whatever the scenario's own (a validation scenario may decide every 0.01 s
    by default)."""
    config = build_config(scenario, options["comm_mode"], None, options["reward"])
    return checkpoint.configure(config)


def validate(
    model_path: str | Path, episodes: int, seed: int, scenarios: Sequence[str] = ()
) -> dict[str, float]:
    """The model's episode metrics (means) on ``episodes`` seeds from ``seed`` of each
    of ``scenarios`` (default: the one it was trained on), as trained otherwise."""
    options = load_options(model_path)
    checkpoint = Checkpoint(model_path)
    model = checkpoint.model

    def predict(obs: np.ndarray) -> np.ndarray:
        return model.predict(obs, deterministic=True)[0]

    rows = []
    for scenario in scenarios or [options["scenario"]]:
        config = validation_config(checkpoint, options, scenario)
        size = auv_marl.parallel_env(config=config).observation_space("auv_1").shape
        if size != model.observation_space.shape:
            raise ValueError(
                f"--validate-on {scenario!r}: observations of shape {size}, but the model "
                f"{model_path} takes {model.observation_space.shape}"
            )
        act = framed(predict, checkpoint.frame, config)
        rows += evaluate_episodes(act, config, episodes, seed, shield=options["shield"])
    return summarise_episodes(rows)


def select(
    model_paths: list[str],
    episodes: int = 10,
    seed: int = VALIDATION_SEED,
    scenarios: Sequence[str] = (),
) -> tuple[str, list[dict[str, float]]]:
    """The model of lowest mean final team error on the validation seeds (the first of
    equals) and every model's validation metrics."""
    figures = [validate(path, episodes, seed, scenarios) for path in model_paths]
    best = min(range(len(model_paths)), key=lambda k: figures[k]["final_error"])
    return model_paths[best], figures


def export(
    model_path: str | Path, out: str | Path, selection: list[dict[str, Any]] | None = None
) -> Path:
    """Write OUT/model.zip and OUT/config.json from ``model_path``; returns OUT/model.zip.

    Raises:
        baselines.learned.CheckpointError: not a usable checkpoint (no config.json, ...).
        ValueError: the exported policy acts differently (it never should).
    """
    checkpoint = Checkpoint(model_path)
    model = checkpoint.model
    policy = model.policy
    probe = np.random.default_rng(0).normal(size=(64, *model.observation_space.shape))
    before = model.predict(probe.astype(np.float32), deterministic=True)[0]
    # a fresh optimiser of the same kind: no moments to store
    policy.optimizer = policy.optimizer_class(
        policy.parameters(), lr=model.lr_schedule(1.0), **policy.optimizer_kwargs
    )
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "model.zip"
    with atomic_path(path) as temporary:
        model.save(temporary)
    config = jsonio.loads(
        (Path(model_path).parent / "config.json").read_text(), allow_constants=True
    )
    config["exported_from"] = str(model_path)
    if selection is not None:
        config["selected_by"] = "lowest mean final team error on the validation seeds"
    atomic_write_text(out / "config.json", jsonio.dumps(config))
    shipped = Checkpoint(path)
    after = shipped.model.predict(probe.astype(np.float32), deterministic=True)[0]
    if not np.array_equal(before, after):
        raise ValueError(f"the export of {model_path} acts differently: not written correctly")
    if selection is not None:
        atomic_write_text(out / "selection.json", jsonio.dumps(selection))
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        formatter_class=HelpFormatter,
        prog="export.py",
        description="Export a trained model without its optimiser state.",
    )
    parser.add_argument(
        "models", nargs="+", help="model.zip files with config.json beside them, then OUT"
    )
    parser.add_argument(
        "--validation-seed", type=int, default=VALIDATION_SEED, help="first validation seed"
    )
    parser.add_argument(
        "--episodes",
        type=int,
        default=10,
        help="validation episodes per model and scenario (several models)",
    )
    parser.add_argument(
        "--validate-on",
        default="",
        help="comma-separated scenarios to validate on (default: each model's training one)",
    )
    args = parser.parse_args(argv)
    if len(args.models) < 2:
        parser.error("expected MODEL [MODEL ...] OUT")
    *models, out = args.models
    try:
        if args.episodes < 1:
            raise ValueError(f"--episodes {args.episodes} is invalid: expected an integer >= 1")
        if args.validation_seed < VALIDATION_SEED:
            raise ValueError(
                f"--validation-seed {args.validation_seed} is invalid: expected >= "
                f"{VALIDATION_SEED} (below are the training and evaluation seeds)"
            )
        scenarios = [name.strip() for name in args.validate_on.split(",") if name.strip()]
        if scenarios and len(models) < 2:
            raise ValueError(
                f"--validate-on {args.validate_on!r}: needs two or more models to choose "
                "between (one is exported as it is)"
            )
        for scenario in scenarios:
            auv_marl.scenarios.make(scenario)  # an unknown name fails here, named
        selection = None
        chosen = models[0]
        if len(models) > 1:
            chosen, figures = select(models, args.episodes, args.validation_seed, scenarios)
            validation = {  # how it was chosen, so that it can be repeated
                "validation_scenarios": scenarios or "the model's training scenario",
                "validation_episodes": args.episodes,
                "validation_first_seed": args.validation_seed,
            }
            selection = [
                {"model": m, "chosen": m == chosen, **validation, **f}
                for m, f in zip(models, figures, strict=True)
            ]
            for row in selection:
                print(
                    f"{row['model']}: validation final error {row['final_error']:.3f} m, mean "
                    f"{row['mean_error']:.3f} m{'  <- chosen' if row['chosen'] else ''}"
                )
        path = export(chosen, out, selection)
    except (ValueError, auv_marl.scenarios.UnknownScenarioError) as err:
        # CheckpointError is a ValueError
        print(f"export.py: error: {err}", file=sys.stderr)
        return 2
    print(f"wrote {path} ({path.stat().st_size} bytes) and {path.parent / 'config.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
