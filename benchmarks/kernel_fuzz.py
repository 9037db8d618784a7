"""Bounds-checked fuzz of the shielded core: does any compiled kernel index past an array?

    python benchmarks/kernel_fuzz.py [--seconds 2400] [--seed 1]

Runs the simulation core with the shield stage (the loop of ``hostile_shield.py``) on
random configurations until ``--seconds`` have passed: one of five scenarios (paper,
obstacles_rl, swarm_rl, dense_swarm, paper_full_dynamics), 80 % of them with the full
vehicle, dt in 0.001-0.1 s (the delay three steps), u_max in 10-1000 m/s^2, v_max in
0.5-60 m/s, AUV-AUV rows of 1, 3 or 5 m, a hostile policy, four seeds a batch, episodes
of up to 5 s stepped to their end (also after a vehicle has lost control). A
configuration the shield refuses is skipped.

The kernels run with ``NUMBA_BOUNDSCHECK=1`` (the script starts itself again with it,
and with a numba cache of its own, under the system's temporary folder: numba's cache
key does not hold the setting), so an out-of-bounds access raises IndexError, which is
printed with its configuration; the count of batches and of such errors ends the run.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import tempfile
import time
import traceback
import warnings
from pathlib import Path

import numpy as np

USER = os.getuid() if hasattr(os, "getuid") else "user"
CACHE = Path(tempfile.gettempdir()) / f"auv_marl-numba-boundscheck-{USER}"
"""numba's cache of the bounds-checked kernels: this user's alone (its index is pickled)."""
NAMES = ("paper_full_dynamics", "obstacles_rl", "dense_swarm", "swarm_rl", "paper")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2400.0, help="how long to fuzz, s")
    parser.add_argument("--seed", type=int, default=1, help="the configurations' seed")
    args = parser.parse_args()
    if os.environ.get("NUMBA_BOUNDSCHECK") != "1":  # numba reads it when it is imported
        CACHE.mkdir(mode=0o700, exist_ok=True)
        env = dict(os.environ, NUMBA_BOUNDSCHECK="1", NUMBA_CACHE_DIR=str(CACHE))
        os.execve(sys.executable, [sys.executable, *sys.argv], env)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import hostile_shield

    import auv_marl
    from auv_marl.config import ConfigError
    from auv_marl.shield import Shield
    from auv_marl.simulation import Simulation

    warnings.simplefilter("ignore")  # (the full vehicle's and the norm bound's notes)
    rng = np.random.default_rng(args.seed)
    started, batches, errors = time.monotonic(), 0, 0
    while time.monotonic() - started < args.seconds:
        name = NAMES[rng.integers(len(NAMES))]
        base = auv_marl.scenarios.make(name)
        dt = float(rng.choice([0.001, 0.005, 0.01, 0.02, 0.05, 0.1]))
        try:
            dynamics = dataclasses.replace(
                base.dynamics,
                model="full" if rng.random() < 0.8 else "linearised",
                residual="zero",
                u_max=float(rng.choice([10, 50, 200, 1000])),
                v_max=float(rng.choice([0.5, 2, 20, 60])),
                dt=dt,
                delay=3 * dt,
            )
            config = dataclasses.replace(
                base,
                max_time=min(base.max_time, 5.0),
                dynamics=dynamics,
                agent_collision_distance=float(rng.choice([1.0, 3.0, 5.0])),
                terminate_on_collision=False,
            )
            sim, shield = Simulation(config, 4), Shield(config, 4)
        except (ConfigError, ValueError):
            continue
        seeds = rng.integers(0, 10**6, 4).tolist()
        sim.reset([np.random.default_rng(seed) for seed in seeds])
        kind = hostile_shield.POLICIES[rng.integers(len(hostile_shield.POLICIES))]
        act = hostile_shield._policy(kind, np.random.default_rng(seeds[0]))
        try:
            for step in range(config.steps_per_episode):
                shield.start_step()
                sim.step(shield(sim, act(sim, step)))
        except IndexError:
            errors += 1
            print(f"IndexError: {name} {dynamics.model} dt={dt} u_max={dynamics.u_max} "
                  f"v_max={dynamics.v_max} agents={config.agent_collision_distance} {kind} "
                  f"seeds {seeds}", flush=True)  # fmt: skip
            traceback.print_exc()
        batches += 1
    print(f"{batches} batches ({4 * batches} episodes), {errors} out-of-bounds accesses")
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
