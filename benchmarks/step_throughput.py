"""Env-steps per second of parallel_env("paper_nominal") with random actions, beside mpe2.

Also the same scenario through the acoustic channel and in a current (issue 15's budget:
at most 1.5x the ideal step): with delays only, with ``paper_acoustic``'s channel
(:data:`auv_marl.scenarios.MICROMODEM_TDMA`: delays, loss, a bit rate, collisions, TDMA),
with ``currents``'s current (:data:`auv_marl.scenarios.COASTAL_CURRENT`), and both.

The peer is mpe2's simple_spread parallel env (``_v4`` since mpe2 1.2, ``_v3`` before)
with N = 5 and continuous actions, a multi-agent env users know. Both get the same
treatment: random actions drawn from their action spaces beforehand (so sampling is
not timed), episodes reset when they end (reset time included), best of ``--repeats``
timed runs (the auv_marl variants take turns, run by run).

    python benchmarks/step_throughput.py [--steps 5000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import time
from collections.abc import Callable
from typing import Any

import _peers  # benchmarks/_peers.py, beside this script
import numpy as np

import auv_marl
from auv_marl.config import ChannelConfig


def _prepared(make_env: Callable[[], Any], seed: int) -> tuple[Any, list[dict[str, Any]]]:
    env = make_env()
    env.reset(seed=seed)
    agents = list(env.possible_agents)
    for agent in agents:
        env.action_space(agent).seed(seed)
    return env, [{a: env.action_space(a).sample() for a in agents} for _ in range(256)]


def _timed(env: Any, pool: list[dict[str, Any]], steps: int, seed: int) -> float:
    env.reset(seed=seed)
    start = time.perf_counter()
    for k in range(steps):
        if not env.agents:
            env.reset()
        env.step(pool[k % len(pool)])
    return steps / (time.perf_counter() - start)


def _throughputs(
    makers: dict[str, Callable[[], Any]], steps: int, repeats: int, seed: int = 0
) -> dict[str, float]:
    """The best env-steps per second of each env over ``repeats`` timed runs, the envs
    taking turns run by run (so that a busy spell of the machine falls on all of them)."""
    prepared = {name: _prepared(make, seed) for name, make in makers.items()}
    best = dict.fromkeys(makers, 0.0)
    for _ in range(repeats):
        for name, (env, pool) in prepared.items():
            best[name] = max(best[name], _timed(env, pool, steps, seed))
    for env, _ in prepared.values():
        env.close()
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000, help="env steps per timed run")
    parser.add_argument("--repeats", type=int, default=3, help="timed runs; the best is kept")
    args = parser.parse_args()
    base = auv_marl.scenarios.make("paper_nominal")
    acoustic = auv_marl.scenarios.MICROMODEM_TDMA
    variants = {
        "acoustic, delays only": {"channel": ChannelConfig(kind="acoustic")},
        "acoustic, MICROMODEM_TDMA": {"channel": acoustic},
        "current, COASTAL_CURRENT": {"current": auv_marl.scenarios.COASTAL_CURRENT},
        "both": {"channel": acoustic, "current": auv_marl.scenarios.COASTAL_CURRENT},
    }
    makers: dict[str, Callable[[], Any]] = {"ideal": lambda: auv_marl.parallel_env(config=base)}
    for label, changes in variants.items():
        config = base
        if "channel" in changes:
            comms = dataclasses.replace(base.comms, channel=changes["channel"])
            config = dataclasses.replace(config, comms=comms)
        if "current" in changes:
            config = dataclasses.replace(config, current=changes["current"])
        makers[label] = lambda config=config: auv_marl.parallel_env(config=config)
    realism = _throughputs(makers, args.steps, args.repeats)
    ours = realism.pop("ideal")
    try:
        simple_spread = _peers.simple_spread()
    except ImportError:
        print(
            f"auv_marl paper_nominal: {ours:9.0f} env-steps/s "
            "(mpe2 not installed: pip install mpe2)"
        )
        for label, rate in realism.items():
            print(f"  {label}: {rate:9.0f} env-steps/s, a step {ours / rate:.2f}x the ideal's")
        return

    def make_peer() -> Any:
        return simple_spread.parallel_env(N=5, continuous_actions=True, max_cycles=10**9)

    peer = _throughputs({"peer": make_peer}, args.steps, args.repeats)["peer"]
    print(
        f"machine: {platform.processor() or platform.machine()}, "
        f"Python {platform.python_version()}, "
        f"numpy {np.__version__}"
    )
    print(f"auv_marl paper_nominal (5 AUVs): {ours:9.0f} env-steps/s")
    for label, rate in realism.items():
        print(f"  {label:<29}: {rate:9.0f} env-steps/s, a step {ours / rate:.2f}x the ideal's")
    print(f"{'mpe2 ' + _peers.name(simple_spread) + ' (N=5)':<31}: {peer:9.0f} env-steps/s")
    print(f"ratio                          : {ours / peer:9.2f}x")


if __name__ == "__main__":
    main()
