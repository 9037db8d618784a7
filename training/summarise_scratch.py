"""Mean and spread over training seeds of the from-scratch recipes (training/scratch.sh).

    python training/summarise_scratch.py runs/scratch/ppo_consensus_s{0,1,2} \
        --curve docs/training/scratch/ppo_consensus_curve.png

Per metric of ``eval.json`` (seeds 10000-10009, the learned policy beside the expert):
the mean over the runs, their sample standard deviation, each run's figure, the expert's
and the ratio of the means. Then the learning curves' end: the slope of the final and of
the mean team error over the last three evaluations (m per million agent-steps, least
squares; a negative slope is still falling), and each run's training wall time.
``--curve PATH`` draws the runs' evaluations (mean and range over the seeds).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from auv_marl import jsonio
from auv_marl.runs import RunFolderError, read_manifest

METRICS = (
    ("final_error", "final team error (m)"),
    ("mean_error", "mean team error (m)"),
    ("collided", "collision rate"),
    ("optional_broadcasts_per_agent_per_s", "optional broadcasts / agent / s"),
    ("shield_intervention_rate", "shield intervention rate"),
)


def end_slope(history: list[dict[str, float]], key: str, points: int = 3) -> float:
    """d key / d agent-steps over the last ``points`` evaluations, per million agent-steps."""
    rows = history[-points:]
    if len(rows) < 2:
        return float("nan")
    steps = np.array([r["timesteps"] for r in rows]) / 1e6
    values = np.array([r[key] for r in rows], dtype=float)
    return float(np.polyfit(steps, values, 1)[0])


def _curve(
    histories: list[list[dict[str, float]]],
    path: Path,
    title: str,
    expert: dict[str, float],
) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(10, 4))
    axes = figure.subplots(1, 2)
    length = min(len(h) for h in histories)
    steps = np.array([r["timesteps"] for r in histories[0][:length]]) / 1e6
    for ax, key, label in zip(
        axes, ("final_error", "mean_error"), ("final team error (m)", "mean team error (m)"),
        strict=True,
    ):  # fmt: skip
        values = np.array([[r[key] for r in h[:length]] for h in histories], dtype=float)
        ax.plot(steps, values.mean(axis=0), "o-", label=f"mean of {len(histories)} seeds")
        ax.fill_between(steps, values.min(axis=0), values.max(axis=0), alpha=0.25, label="range")
        ax.axhline(expert[key], color="k", ls="--", lw=1, label="expert (seeds 10000-10009)")
        ax.set_yscale("log")
        ax.set_xlabel("agent-steps (millions)")
        ax.set_title(label)
        ax.grid(alpha=0.3, which="both")
        ax.legend()
    figure.suptitle(f"{title}: evaluation seeds 10000-10004 during training")
    figure.tight_layout()
    FigureCanvasAgg(figure)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=100)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, help="run folders of scratch.sh")
    parser.add_argument("--curve", type=Path, default=None, help="draw the learning curves here")
    args = parser.parse_args(argv)
    results, histories, walls = [], [], []
    for run in args.runs:
        try:
            read_manifest(run)  # a run that did not complete is not summarised
        except RunFolderError as err:
            print(f"summarise_scratch.py: error: {err}", file=sys.stderr)
            return 2
        for name in ("eval.json", "evaluations.json", "wall_time.txt"):
            if not (run / name).is_file():
                print(f"summarise_scratch.py: error: {run / name} is missing", file=sys.stderr)
                return 2
        results.append(jsonio.loads((run / "eval.json").read_text(), allow_constants=True))
        histories.append(jsonio.loads((run / "evaluations.json").read_text()))
        walls.append(float((run / "wall_time.txt").read_text().split(":")[1].split()[0]))
    names = ", ".join(run.name for run in args.runs)
    print(f"\n{len(args.runs)} runs ({names}), seeds 10000-10009\n")
    print("| metric | mean | std | per run | expert | mean / expert |")
    print("| --- | --- | --- | --- | --- | --- |")
    for key, label in METRICS:
        values = np.array([r["learned"][key] for r in results], dtype=float)
        expert = float(np.mean([r["expert"][key] for r in results]))
        spread = float(np.std(values, ddof=1)) if len(values) > 1 else 0.0
        ratio = f"{values.mean() / expert:.2f}" if expert > 0 else "n/a"
        per_run = ", ".join(f"{v:.3g}" for v in values)
        print(f"| {label} | {values.mean():.3g} | {spread:.2g} | {per_run} | {expert:.3g} | "
              f"{ratio} |")  # fmt: skip
    for key in ("final_error", "mean_error"):
        slopes = ", ".join(f"{end_slope(h, key):+.3g}" for h in histories)
        print(f"| end slope of {key} (m per M agent-steps) | | | {slopes} | | |")
    wall_spread = float(np.std(walls, ddof=1)) if len(walls) > 1 else 0.0
    per_wall = ", ".join(f"{w:.0f}" for w in walls)
    print(f"| training wall time (s) | {np.mean(walls):.0f} | {wall_spread:.0f} | {per_wall} | | |")
    if args.curve is not None:
        title = args.runs[0].name.rsplit("_s", 1)[0]
        expert_errors = {
            key: float(np.mean([r["expert"][key] for r in results]))
            for key in ("final_error", "mean_error")
        }
        _curve(histories, args.curve, title, expert_errors)
    return 0


if __name__ == "__main__":
    sys.exit(main())
