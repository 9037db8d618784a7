"""The broadcast economy of the analytic experts: error against optional broadcasts.

    python benchmarks/broadcast_economy.py [--scenario obstacles_rl] [--episodes 10]

In learned communication (the expert asks for each broadcast itself), the paper's
expert with its trigger threshold raised (``broadcast_margin`` > 0) and the predictive
expert (``extrapolate=True``: consensus on each held broadcast's constant-velocity
prediction, a trigger on the neighbours' prediction error) at several margins, on the
evaluation seeds 10000, ...: mean final and mean team error (m) and optional (not
forced) broadcasts per agent per second (docs/training.md, "The teacher").
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from auv_marl.policies import PREDICTIVE_MARGIN, ExpertPolicy
from auv_marl.training.common import build_config, evaluate_episodes, summarise_episodes

ROWS = (
    ("paper's expert", False, 0.0),
    ("paper's expert", False, math.log(2.0)),
    ("paper's expert", False, math.log(4.0)),
    ("predictive", True, -math.log(100.0)),
    ("predictive", True, -3.0),
    ("predictive", True, PREDICTIVE_MARGIN),
    ("predictive", True, -2.0),
    ("predictive", True, 0.0),
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="obstacles_rl", help="a scenario")
    parser.add_argument("--episodes", type=int, default=10, help="seeds 10000 .. 10000 + N-1")
    args = parser.parse_args()
    if args.episodes < 1:
        parser.error(f"--episodes {args.episodes} is invalid: expected an integer >= 1")
    config = build_config(args.scenario, "learned", None)
    print(f"{args.scenario}, learned communication, seeds 10000..{10000 + args.episodes - 1}")
    header = ("expert", "margin", "final error (m)", "mean error (m)", "optional / agent / s")
    print("| " + " | ".join(header) + " |")
    print("| --- | --- | --- | --- | --- |")
    for name, extrapolate, margin in ROWS:

        def make(env, extrapolate=extrapolate, margin=margin):
            return ExpertPolicy(env, extrapolate=extrapolate, broadcast_margin=margin).act

        rows = evaluate_episodes(None, config, args.episodes, 10000, make_act=make)
        r = summarise_episodes(rows)
        print(
            f"| {name} | {margin:.3g} | {r['final_error']:.3g} | {r['mean_error']:.3g} | "
            f"{r['optional_broadcasts_per_agent_per_s']:.3g} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
