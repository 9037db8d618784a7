"""Long episodes: the cost of a physics step with the leader and threshold tables filled
anew as the steps pass their end, beside one table over the whole episode, and the
memory of building an env whose episode is 10^6 s long.

    python benchmarks/long_episodes.py [--steps 5000] [--rounds 5]

The tables hold at most ``auv_marl.simulation.TABLE_STEPS`` (2^17) steps; here they are
made small (64 and 1024 rows) so that a short run refills them often, which is what an
episode past 1310 s does once every 2^17 steps.
"""

from __future__ import annotations

import argparse
import time
import tracemalloc

import numpy as np

from auv_marl import EnvConfig, simulation


def _microseconds_per_step(table_steps: int, steps: int, rounds: int) -> float:
    original = simulation.TABLE_STEPS
    simulation.TABLE_STEPS = table_steps
    try:
        sim = simulation.Simulation(EnvConfig(max_time=100.0))
    finally:
        simulation.TABLE_STEPS = original
    sim.reset([np.random.default_rng(0)])
    u = np.zeros((1, 5, 5))
    for _ in range(200):  # compiled, warm
        sim.step(u)
    best = np.inf
    for _ in range(rounds):
        start = time.perf_counter()
        for _ in range(steps):
            sim.step(u)
        best = min(best, time.perf_counter() - start)
    return best / steps * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=5000, help="physics steps per round")
    parser.add_argument("--rounds", type=int, default=5, help="timed rounds (best is shown)")
    args = parser.parse_args()
    print("| tables | us per physics step (5 AUVs, best of rounds) |")
    print("|---|---|")
    for rows in (simulation.TABLE_STEPS, 1024, 64):
        label = "one table (no refill)" if rows == simulation.TABLE_STEPS else f"{rows} rows"
        print(f"| {label} | {_microseconds_per_step(rows, args.steps, args.rounds):.1f} |")
    tracemalloc.start()
    start = time.perf_counter()
    simulation.Simulation(EnvConfig(max_time=1e6))
    seconds = time.perf_counter() - start
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    print(
        f"\nbuilding a Simulation with max_time = 1e6 s (1e8 steps): {seconds:.2f} s, "
        f"peak {peak / 2**20:.1f} MiB"
    )


if __name__ == "__main__":
    main()
