"""Golden trajectories: every registered scenario under three policies, recorded, so that
a refactor that must change no trajectory (issue 15's seams) is checked against them.

    python tests/golden.py --check    # bit for bit against tests/data/golden.npz
    python tests/golden.py --write    # record them anew (only on purpose)

``tests/test_golden.py`` compares the same runs to 1e-9 m (machines differ in the last
bits of numpy's sin and cos); ``--check`` compares every bit, for a refactor on the
machine the file was written on.

Each run is ``STEPS`` (120) env steps from ``reset(seed=3)``, 1.2 s of the 0.01 s
scenarios (past the first window's end) and 12 s of the RL ones: the zero action, seeded
random actions under the shield, and the expert (IET consensus + CBF-QP). Recorded
after every ``EVERY``-th (10th) env step, as a trajectory that differs anywhere differs
from then on: the followers' states and rates (n, 10) and the broadcast counts (n,).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

import auv_marl
from auv_marl.policies import ExpertPolicy

GOLDEN = Path(__file__).with_name("data") / "golden.npz"
STEPS = 120
EVERY = 10
SEED = 3
POLICIES = ("zero", "random_shielded", "expert")
SCENARIOS = (
    "paper",
    "paper_nominal",
    "consensus_rl",
    "obstacles_rl",
    "generalist_rl",
    "swarm_rl",
    "moving_obstacles",
    "random_field",
    "dense_swarm",
    "paper_acoustic",
    "acoustic_rl",
    "currents",
    "paper_full_dynamics",
    "consensus_rl_v1",
    "obstacles_rl_v1",
)
"""The built-in scenarios (the tests register their own, named test_...)."""


def run(scenario: str, policy: str) -> tuple[np.ndarray, np.ndarray]:
    """(states (STEPS / EVERY, n, 10), counts (STEPS / EVERY, n)) of ``policy`` on
    ``scenario`` (fewer if the episode ends first)."""
    env = auv_marl.parallel_env(scenario, shield=policy == "random_shielded")
    observations, _ = env.reset(seed=SEED)
    expert = ExpertPolicy(env) if policy == "expert" else None
    rng = np.random.default_rng(SEED)
    states, counts = [], []
    for step in range(1, STEPS + 1):
        if not env.agents:
            break
        if expert is not None:
            actions = expert(observations)
        elif policy == "zero":
            actions = {a: np.zeros(env.action_dim, dtype=np.float32) for a in env.agents}
        else:
            actions = {a: rng.uniform(-1, 1, env.action_dim).astype(np.float32) for a in env.agents}
        observations, *_ = env.step(actions)
        if step % EVERY:
            continue
        snapshot = env.unwrapped.snapshot()
        states.append(np.concatenate([snapshot.states, snapshot.rates], axis=1))
        counts.append(np.asarray(snapshot.trigger_counts))
    return np.array(states), np.array(counts)


def record() -> dict[str, np.ndarray]:
    """Every scenario and policy, as ``{"<scenario>/<policy>/states": ..., .../counts}``."""
    arrays = {}
    for scenario in SCENARIOS:
        for policy in POLICIES:
            states, counts = run(scenario, policy)
            arrays[f"{scenario}/{policy}/states"] = states
            arrays[f"{scenario}/{policy}/counts"] = counts
    return arrays


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    action = parser.add_mutually_exclusive_group(required=True)
    action.add_argument("--write", action="store_true", help=f"record into {GOLDEN}")
    action.add_argument("--check", action="store_true", help="compare every bit")
    args = parser.parse_args(argv)
    arrays = record()
    if args.write:
        GOLDEN.parent.mkdir(exist_ok=True)
        np.savez_compressed(GOLDEN, **arrays)
        print(f"wrote {len(arrays)} arrays to {GOLDEN}")
        return 0
    stored = np.load(GOLDEN)
    differ = [k for k in sorted(stored.files) if not np.array_equal(stored[k], arrays.get(k))]
    missing = sorted(set(arrays) - set(stored.files))
    for key in differ:
        print(f"differs: {key}")
    for key in missing:
        print(f"not recorded: {key}")
    same = len(stored.files) - len(differ)
    print(f"{same} of {len(stored.files)} arrays bit-identical")
    return 1 if differ or missing else 0


if __name__ == "__main__":
    sys.exit(main())
