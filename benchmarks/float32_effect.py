"""The float32 observations' effect on the paper's controller: the nominal IET policy on
`paper_nominal` (40 s) through the env's float32 observations and through float64 ones,
per seed: the broadcasts per AUV at 40 s and the team error at the end.

    python benchmarks/float32_effect.py [--seeds 5]

The float64 run swaps the observation builder's output type (a private attribute: the
spaces, and so every client, are float32; this is a measurement, not a mode).
"""

from __future__ import annotations

import argparse

import numpy as np

import auv_marl
from auv_marl.policies import NominalIETPolicy
from auv_marl.rollout import rollout


def run(seed: int, dtype: type) -> tuple[np.ndarray, float]:
    env = auv_marl.parallel_env(config=auv_marl.scenarios.make("paper_nominal"))
    env._observer.dtype = dtype  # (private: a measurement, not a mode)
    record = rollout(env, NominalIETPolicy(env), seed=seed)
    return record.trigger_counts[-1], float(record.position_errors[-1].max())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5, help="seeds 0 .. N-1")
    seeds = parser.parse_args().seeds
    print("| seed | broadcasts at 40 s, float32 | float64 | largest difference per AUV "
          "| team error at 40 s, float32 / float64 (m) |")  # fmt: skip
    print("| --- | --- | --- | --- | --- |")
    for seed in range(seeds):
        single, single_error = run(seed, np.float32)
        double, double_error = run(seed, np.float64)
        print(
            f"| {seed} | {' '.join(map(str, single))} | {' '.join(map(str, double))} "
            f"| {int(np.abs(single - double).max())} | {single_error:.3f} / {double_error:.3f} |"
        )


if __name__ == "__main__":
    main()
