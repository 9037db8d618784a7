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


def _microseconds_per_step(table_steps: int, steps: int, rounds: int, gap: int = -1) -> float:
    """Best time per physics step of a Simulation whose tables hold ``table_steps``;
    with ``gap`` >= 0, of a batch of two envs ``gap`` steps apart in their episodes."""
    original = simulation.TABLE_STEPS
    simulation.TABLE_STEPS = table_steps
    envs = 1 if gap < 0 else 2
    try:
        sim = simulation.Simulation(EnvConfig(max_time=200.0), num_envs=envs)
    finally:
        simulation.TABLE_STEPS = original
    rngs = [np.random.default_rng(env) for env in range(envs)]
    sim.reset(rngs)
    u = np.zeros((envs, 5, 5))
    for _ in range(max(gap, 0)):  # the first env runs ahead
        sim.step(u)
    if gap >= 0:
        sim.reset(rngs, env_mask=np.array([False, True]))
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
    print("\n| two envs, tables of 1024 rows, steps apart | us per physics step |")
    print("|---|---|")
    for gap in (10, 500, 600, 2000):  # refills up to 512 apart, computed instants beyond
        print(f"| {gap} | {_microseconds_per_step(1024, args.steps, args.rounds, gap):.1f} |")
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
