"""The saturation question (docs/interpretation.md), measured on `paper`: the expert's QP takes
the unsaturated nominal control; a shield around the nominal policy sees it saturated.

    python benchmarks/expert_vs_shield.py [--seed 0]

Prints, for each, the collision flag, the minimum clearance d - D_s (m), the mean
and peak team position error, and the mean excess over an obstacle-free run.
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

import auv_marl
from auv_marl.config import ObstacleConfig
from auv_marl.policies import ExpertPolicy, NominalIETPolicy
from auv_marl.rollout import rollout


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0, help="episode seed")
    args = parser.parse_args()
    free_config = dataclasses.replace(auv_marl.scenarios.make("paper"), obstacles=ObstacleConfig())
    free_env = auv_marl.parallel_env(config=free_config)
    reference = rollout(free_env, NominalIETPolicy(free_env), seed=args.seed)
    reference_error = reference.position_errors.max(axis=1)
    expert_env = auv_marl.parallel_env("paper")
    shield_env = auv_marl.parallel_env("paper", shield=True)
    runs = {
        "expert (QP on the unsaturated u)": rollout(
            expert_env, ExpertPolicy(expert_env), seed=args.seed
        ),
        "shield around the nominal policy (saturated u)": rollout(
            shield_env, NominalIETPolicy(shield_env), seed=args.seed
        ),
    }
    for name, run in runs.items():
        error = run.position_errors.max(axis=1)
        print(
            f"{name}: collided {run.collided}, min clearance {run.metrics['min_clearance']:.3f} m, "
            f"mean error {error.mean():.2f} m (obstacle-free {reference_error.mean():.2f} m, "
            f"excess {np.mean(error - reference_error):.2f} m), peak {error.max():.1f} m"
        )


if __name__ == "__main__":
    main()
