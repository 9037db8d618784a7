"""The shield on the full vehicle from one hand-placed approach: how close does the AUV get?

    python benchmarks/full_vehicle_approach.py

One AUV (``EnvConfig(n_agents=1)``, the REMUS-100 of ``DynamicsConfig(model="full")``)
5 m outside the D_s = 8 m of an obstacle, moving at it at 8 m/s (brakeable at u_max 10),
commanding full surge thrust towards it for 4 s under the shield; its heading along the
motion, 0.5 rad off it, or across it (sliding sideways), under the continuous and the
delayed linearisation. Prints the least clearance d - D_s up to a loss of control, the
same up to the first unguarded step, and the unguarded agent-steps (docs/safety.md,
"The full vehicle"; ``tests/test_lookahead.py`` holds the same runs).
"""

from __future__ import annotations

import math
import warnings
from typing import NamedTuple

import numpy as np

from auv_marl.config import (
    DynamicsConfig,
    EnvConfig,
    ObstacleConfig,
    ObstacleSpec,
    TrajectoryConfig,
    VehicleConfig,
)
from auv_marl.shield import Shield
from auv_marl.simulation import Simulation


class Approach(NamedTuple):
    """What one run gave."""

    worst: float
    """The least clearance d - D_s up to a loss of control, m."""
    guarded: float
    """The same up to the first unguarded step, m."""
    unguarded: int
    """Unguarded agent-steps."""
    unbrakeable: int
    """Pairs the start could not brake (0: the guarantee's premise holds at the start)."""
    flags_agree: bool
    """Whether ``shield_unguarded`` in the infos said what the shield counted, every step."""


def approach(linearisation: str, heading: float, speed: float = 8.0) -> Approach:
    """One run (see the module docstring)."""
    obstacle = ObstacleSpec(centre=(30.0, 0.0, 10.0), safety_distance=8.0)
    config = EnvConfig(
        n_agents=1,
        max_time=4.0,
        dynamics=DynamicsConfig(model="full", vehicle=VehicleConfig(linearisation=linearisation)),
        obstacles=ObstacleConfig(obstacles=(obstacle,)),
        trajectory=TrajectoryConfig(kind="transect", speed=1.0, climb_rate=0.0, depth_offset=10.0),
        terminate_on_collision=False,
    )
    sim = Simulation(config, 1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # (the delayed linearisation's residual-bound note)
        shield = Shield(config, 1)
    start = np.zeros((1, 1, 10))
    start[0, 0, :5] = (17.0, 0.0, 10.0, 0.0, heading)
    start[0, 0, 5] = speed
    sim.reset([np.random.default_rng(0)], initial_state=start)
    shield.reset_envs(sim=sim)
    worst = guarded = math.inf
    agree = True
    thrust = np.zeros((1, 1, 5))
    thrust[..., 0] = config.dynamics.u_max
    for _ in range(config.steps_per_episode):
        shield.start_step()
        covered = shield.episode_unguarded.sum() == 0
        before = int(shield.episode_unguarded.sum())
        sim.step(shield(sim, thrust))
        flag = shield.info()[0].get("shield_unguarded")  # (None: a package before the key)
        agree &= flag is None or flag == (shield.episode_unguarded.sum() > before)
        if sim.lost_control.any():
            break
        clearance = float(sim.obstacle_distances[0, 0, 0] - obstacle.safety_distance)
        worst = min(worst, clearance)
        guarded = min(guarded, clearance) if covered else guarded
    unguarded = int(shield.episode_unguarded.sum())
    return Approach(worst, guarded, unguarded, int(shield.unbrakeable_start[0]), agree)


def main() -> None:
    print("| linearisation, heading | least clearance | before the first unguarded step "
          "| unguarded agent-steps |")  # fmt: skip
    print("| --- | --- | --- | --- |")
    for linearisation in ("continuous", "delayed"):
        for heading, name in ((0.0, "ahead"), (0.5, "0.5 rad off"), (math.pi / 2, "sideways")):
            run = approach(linearisation, heading)
            print(f"| {linearisation}, {name} | {run.worst:.4f} m | {run.guarded:.4f} m "
                  f"| {run.unguarded} |")  # fmt: skip


if __name__ == "__main__":
    main()
