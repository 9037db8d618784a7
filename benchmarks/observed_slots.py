"""The expert's safety against the number of obstacle slots it observes.

    python benchmarks/observed_slots.py [--seeds 20] [--slots 3 6]

The expert (IET consensus + CBF-QP) acts from its observation, which holds the
``max_observed`` obstacles nearest to each AUV. In dense random fields a fourth
obstacle can be the critical one; this prints, per scenario and slot count, the
seeds whose episode ended in a collision and the worst clearance d - D_s over
all seeds (docs/benchmarks.md, "Reading the results").
"""

from __future__ import annotations

import argparse
import dataclasses

import auv_marl
from auv_marl.policies import ExpertPolicy
from auv_marl.rollout import rollout


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20, help="seeds 0 .. N-1")
    parser.add_argument("--slots", type=int, nargs="+", default=[3, 6], help="max_observed")
    parser.add_argument(
        "--scenarios", nargs="+", default=["random_field", "dense_swarm"], help="scenarios"
    )
    args = parser.parse_args()
    for scenario in args.scenarios:
        for slots in args.slots:
            config = auv_marl.scenarios.make(scenario)
            obstacles = dataclasses.replace(config.obstacles, max_observed=slots)
            config = dataclasses.replace(config, obstacles=obstacles)
            collided, worst = [], float("inf")
            for seed in range(args.seeds):
                env = auv_marl.parallel_env(config=config)
                run = rollout(env, ExpertPolicy(env), seed=seed)
                worst = min(worst, run.metrics["min_clearance"])
                if run.collided:
                    collided.append(seed)
            print(
                f"{scenario:<14} max_observed {slots:>2}: collisions in seeds {collided} "
                f"({len(collided)} of {args.seeds}), worst clearance {worst:.4f} m",
                flush=True,
            )


if __name__ == "__main__":
    main()
