"""The expert's safety against the obstacle slots it observes: how many, in what order.

    python benchmarks/observed_slots.py [--seeds 20] [--slots 3 6] [--orders distance barrier]

The expert (IET consensus + CBF-QP) acts from its observation, which holds
``max_observed`` obstacles per AUV: the nearest (``slot_order="distance"``) or the
most critical by barrier value h (``"barrier"``). In dense random fields a fourth
obstacle can be the critical one; this prints, per scenario, slot count and order,
the seeds whose episode ended in a collision and the worst clearance d - D_s over
all seeds (docs/benchmarks.md, "Reading the results").
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools

import auv_marl
from auv_marl.config import SLOT_ORDERS
from auv_marl.policies import ExpertPolicy
from auv_marl.rollout import rollout


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20, help="seeds 0 .. N-1")
    parser.add_argument("--slots", type=int, nargs="+", default=[3, 6], help="max_observed")
    parser.add_argument(
        "--orders",
        nargs="+",
        default=["distance"],
        choices=SLOT_ORDERS,
        help="ObstacleConfig.slot_order values",
    )
    parser.add_argument(
        "--scenarios", nargs="+", default=["random_field", "dense_swarm"], help="scenarios"
    )
    args = parser.parse_args()
    for scenario, order, slots in itertools.product(args.scenarios, args.orders, args.slots):
        config = auv_marl.scenarios.make(scenario)
        obstacles = dataclasses.replace(config.obstacles, max_observed=slots, slot_order=order)
        config = dataclasses.replace(config, obstacles=obstacles)
        collided, worst = [], float("inf")
        for seed in range(args.seeds):
            env = auv_marl.parallel_env(config=config)
            run = rollout(env, ExpertPolicy(env), seed=seed)
            worst = min(worst, run.metrics["min_clearance"])
            if run.collided:
                collided.append(seed)
        print(
            f"{scenario:<14} {order:<8} max_observed {slots:>2}: collisions in seeds {collided} "
            f"({len(collided)} of {args.seeds}), worst clearance {worst:.4f} m",
            flush=True,
        )


if __name__ == "__main__":
    main()
