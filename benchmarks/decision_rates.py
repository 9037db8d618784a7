"""What a 12-AUV team loses when broadcasts are decided at the policy's rate.

    python benchmarks/decision_rates.py [--scenario dense_swarm] [--seeds 20] [--first-seed 0]
        [--max-time S] [--shield]

The analytic experts on the episodes of a scenario (a full-suite scenario with the
suite's length and tolerance, any other as registered), seeds from ``--first-seed``:
success rate (no collision, final team error within the tolerance), collisions, mean
final team error and broadcasts per agent per second (the forced window-start samples
included), for

- the predictive expert (``extrapolate=True``, margin ``PREDICTIVE_MARGIN``) in learned
  communication, deciding every 1, 5 and 10 physics steps: its broadcasts can only
  leave at its decisions; and at margin -20, asking to broadcast at every decision;
- the same consensus with the paper's trigger (28) evaluated by the environment at
  every physics step (event communication), deciding every 10 steps;
- the paper's expert (no extrapolation) in learned communication, every 10 steps;
- the predictive expert with the own state in the consensus moved half or all the way
  from the true state to the own prediction, the one the neighbours make of it
  (``ExpertPolicy(extrapolate=True, own_share=...)``; all the way: symmetric), every 10
  steps, at the trigger (28) on the prediction error (margin 0) and at margin -2.5; and
  3/4 of the way, at margins 0 and 0.5.

``--shield`` runs every row under the CBF shield, as the benchmark's ``learned_shield``
row runs a learned policy.

It separates the two effects of a 0.1 s decision interval: the held acceleration and
the held broadcast decision (docs/training.md, "The 12-AUV swarm").
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

import auv_marl
from auv_marl.baselines import suites
from auv_marl.env import MultiAUVEnv
from auv_marl.metrics import success
from auv_marl.policies import PREDICTIVE_MARGIN, ExpertPolicy
from auv_marl.wrappers import CBFShield

ROWS = (
    # name, extrapolate (True: the predictive expert; a number: the same with that
    # own_share), broadcast margin, mode, interval
    ("predictive, learned comm", True, PREDICTIVE_MARGIN, "learned", 1),
    ("predictive, learned comm", True, PREDICTIVE_MARGIN, "learned", 5),
    ("predictive, learned comm", True, PREDICTIVE_MARGIN, "learned", 10),
    ("predictive, broadcasting at every decision", True, -20.0, "learned", 10),
    ("predictive, trigger (28) every physics step", True, 0.0, "event", 10),
    ("paper's expert, learned comm", False, 0.0, "learned", 10),
    ("own state halfway to its prediction, learned comm", 0.5, 0.0, "learned", 10),
    ("own state halfway to its prediction, learned comm", 0.5, PREDICTIVE_MARGIN, "learned", 10),
    ("symmetric predictions, learned comm", 1.0, 0.0, "learned", 10),
    ("symmetric predictions, learned comm", 1.0, PREDICTIVE_MARGIN, "learned", 10),
    ("own state 3/4 of the way to its prediction, learned comm", 0.75, 0.0, "learned", 10),
    ("own state 3/4 of the way to its prediction, learned comm", 0.75, 0.5, "learned", 10),
)


def run(
    case: suites.Case,
    seed: int,
    extrapolate: bool | float,
    margin: float,
    mode: str,
    interval: int,
    shield: bool = False,
) -> tuple[bool, bool, float, float]:
    """(success, collided, broadcasts per agent per second, final team error m) of one
    episode (``shield``: under the CBF shield, as a learned policy runs)."""
    config = case.config()
    config = dataclasses.replace(
        config,
        decision_interval=interval,
        comms=dataclasses.replace(config.comms, mode=mode),
    )
    base = MultiAUVEnv(config)
    env: Any = CBFShield(base) if shield else base
    share = 0.0 if isinstance(extrapolate, bool) else float(extrapolate)
    policy = ExpertPolicy(
        base, extrapolate=extrapolate is not False, broadcast_margin=margin, own_share=share
    )
    agents = base.possible_agents
    observations, _ = env.reset(seed=seed)
    collided, infos = False, {}
    while env.agents:
        stacked = np.stack([observations[a] for a in agents])
        actions = dict(zip(agents, policy.act(stacked), strict=True))
        observations, _, _, _, infos = env.step(actions)
        collided = collided or any(info["collision"] for info in infos.values())
    final = max(float(info["position_error"]) for info in infos.values())
    duration = float(base.simulation.time[0])
    rate = float(np.mean([info["trigger_count"] for info in infos.values()])) / duration
    return success(collided, final, case.tolerance), collided, rate, final


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    parser.add_argument("--scenario", default="dense_swarm", help="a scenario of the full suite")
    parser.add_argument("--seeds", type=int, default=20, help="N seeds from --first-seed")
    parser.add_argument("--first-seed", type=int, default=0, help="the first seed")
    parser.add_argument(
        "--max-time", type=float, default=None, help="episode length, s (default: the suite's)"
    )
    parser.add_argument(
        "--shield",
        action="store_true",
        help="run every expert under the CBF shield (as the learned_shield row runs)",
    )
    args = parser.parse_args(argv)
    if args.seeds < 1:
        parser.error(f"--seeds {args.seeds} is invalid: expected an integer >= 1")
    cases = {case.scenario: case for case in suites.get("full").cases}
    if args.scenario not in cases and args.scenario not in auv_marl.scenarios.names():
        parser.error(
            f"--scenario {args.scenario!r} is invalid: expected one of {auv_marl.scenarios.names()}"
        )
    # the full suite's case (its length and tolerance), else the scenario as registered
    case = cases.get(args.scenario, suites.Case(args.scenario))
    if args.max_time is not None:
        if not args.max_time > 0:
            parser.error(f"--max-time {args.max_time} is invalid: expected a value > 0 s")
        case = dataclasses.replace(case, max_time=args.max_time)
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    shielded = ", under the shield" if args.shield else ""
    print(f"{args.scenario}, {case.config().max_time:g} s, seeds {seeds[0]}..{seeds[-1]}{shielded}")
    print("| expert | margin | decisions (s) | success | collisions | final error (m) | "
          "broadcasts / agent / s |")  # fmt: skip
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for name, extrapolate, margin, mode, interval in ROWS:
        runs = [run(case, seed, extrapolate, margin, mode, interval, args.shield) for seed in seeds]
        wins, collisions, rates, finals = zip(*runs, strict=True)
        decision = interval * case.config().dynamics.dt
        print(
            f"| {name} | {margin:.3g} | {decision:.2g} | {np.mean(wins):.0%} | "
            f"{sum(collisions)} | {np.mean(finals):.3g} | {np.mean(rates):.3g} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
