"""What a 12-AUV team loses when broadcasts are decided at the policy's rate.

    python benchmarks/decision_rates.py [--scenario dense_swarm] [--seeds 20]

The analytic experts on the full suite's episodes of a scenario (its length and
tolerance, seeds 0 .. N-1): success rate (no collision, final team error within the
tolerance), collisions and broadcasts per agent per second, for

- the predictive expert (``extrapolate=True``, margin ``PREDICTIVE_MARGIN``) in learned
  communication, deciding every 1, 5 and 10 physics steps: its broadcasts can only
  leave at its decisions; and at margin -20, asking to broadcast at every decision;
- the same consensus with the paper's trigger (28) evaluated by the environment at
  every physics step (event communication), deciding every 10 steps;
- the paper's expert (no extrapolation) in learned communication, every 10 steps.

It separates the two effects of a 0.1 s decision interval: the held acceleration and
the held broadcast decision (docs/training.md, "The 12-AUV swarm").
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from auv_marl.env import MultiAUVEnv
from auv_marl.metrics import success
from auv_marl.policies import PREDICTIVE_MARGIN, ExpertPolicy
from baselines import suites

ROWS = (
    # name, extrapolate, broadcast margin, communication mode, decision interval
    ("predictive, learned comm", True, PREDICTIVE_MARGIN, "learned", 1),
    ("predictive, learned comm", True, PREDICTIVE_MARGIN, "learned", 5),
    ("predictive, learned comm", True, PREDICTIVE_MARGIN, "learned", 10),
    ("predictive, broadcasting at every decision", True, -20.0, "learned", 10),
    ("predictive, trigger (28) every physics step", True, 0.0, "event", 10),
    ("paper's expert, learned comm", False, 0.0, "learned", 10),
)


def run(
    case: suites.Case, seed: int, extrapolate: bool, margin: float, mode: str, interval: int
) -> tuple[bool, bool, float]:
    """(success, collided, broadcasts per agent per second) of one episode."""
    config = case.config()
    config = dataclasses.replace(
        config,
        decision_interval=interval,
        comms=dataclasses.replace(config.comms, mode=mode),
    )
    env = MultiAUVEnv(config)
    policy = ExpertPolicy(env, extrapolate=extrapolate, broadcast_margin=margin)
    observations, _ = env.reset(seed=seed)
    collided, infos = False, {}
    while env.agents:
        observations, _, _, _, infos = env.step(policy(observations))
        collided = collided or any(info["collision"] for info in infos.values())
    final = max(float(info["position_error"]) for info in infos.values())
    duration = float(env.simulation.time[0])
    rate = float(np.mean([info["trigger_count"] for info in infos.values()])) / duration
    return success(collided, final, case.tolerance), collided, rate


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    parser.add_argument("--scenario", default="dense_swarm", help="a scenario of the full suite")
    parser.add_argument("--seeds", type=int, default=20, help="seeds 0 .. N-1")
    parser.add_argument(
        "--max-time", type=float, default=None, help="episode length, s (default: the suite's)"
    )
    args = parser.parse_args(argv)
    if args.seeds < 1:
        parser.error(f"--seeds {args.seeds} is invalid: expected an integer >= 1")
    cases = {case.scenario: case for case in suites.get("full").cases}
    if args.scenario not in cases:
        parser.error(f"--scenario {args.scenario!r} is invalid: expected one of {list(cases)}")
    case = cases[args.scenario]
    if args.max_time is not None:
        if not args.max_time > 0:
            parser.error(f"--max-time {args.max_time} is invalid: expected a value > 0 s")
        case = dataclasses.replace(case, max_time=args.max_time)
    print(f"{args.scenario}, the full suite's episodes, seeds 0..{args.seeds - 1}")
    print("| expert | decisions (s) | success | collisions | broadcasts / agent / s |")
    print("| --- | --- | --- | --- | --- |")
    for name, extrapolate, margin, mode, interval in ROWS:
        runs = [run(case, seed, extrapolate, margin, mode, interval) for seed in range(args.seeds)]
        wins, collisions, rates = zip(*runs, strict=True)
        decision = interval * case.config().dynamics.dt
        print(
            f"| {name} | {decision:.2g} | {np.mean(wins):.0%} | {sum(collisions)} | "
            f"{np.mean(rates):.3g} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
