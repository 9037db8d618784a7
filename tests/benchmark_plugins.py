"""Hand-made scenarios and a policy for tests/test_baselines.py, registered on import.

A module, so that the benchmark's spawned workers can import it too (``--import
tests.benchmark_plugins``), as a user's own policies would be.
"""

import dataclasses

import numpy as np

import auv_marl
from auv_marl.baselines import policies
from auv_marl.config import CBFConfig, EnvConfig, ObstacleConfig, ObstacleSpec, TrajectoryConfig


def _straight(**changes) -> EnvConfig:
    """A straight transect at 2 m/s from a start on the leader, no residual."""
    base = EnvConfig(
        max_time=2.0,
        trajectory=TrajectoryConfig(kind="transect", speed=2.0, climb_rate=0.0, depth_offset=10.0),
        initial_state=auv_marl.scenarios.make("consensus_rl").initial_state,
    )
    return dataclasses.replace(base, **changes)


def _register_test_scenarios() -> None:
    if "test_open_water" in auv_marl.scenarios.names():
        return
    auv_marl.scenarios.register("test_open_water", _straight, "2 s straight, no obstacles")
    blocker = ObstacleSpec(centre=(12.0, 0.0, 10.0), safety_distance=5.0)
    auv_marl.scenarios.register(
        "test_blocked",
        lambda: _straight(max_time=8.0, obstacles=ObstacleConfig(obstacles=(blocker,))),
        "8 s straight into an obstacle on the path",
    )
    auv_marl.scenarios.register(
        "test_blocked_osqp",
        lambda: _straight(
            max_time=8.0,
            obstacles=ObstacleConfig(obstacles=(blocker,)),
            cbf=CBFConfig(closed_form=False, solver="osqp"),
        ),
        "test_blocked, every QP through OSQP",
    )
    policies.register(
        "test_half",
        lambda env, _: lambda obs: {a: np.full(env.action_dim, 0.5, np.float32) for a in obs},
        "every input at half its bound",
    )
    policies.register(
        "test_nan",
        lambda env, _: lambda obs: {a: np.full(env.action_dim, np.nan, np.float32) for a in obs},
        "NaN actions: a broken policy",
    )


_register_test_scenarios()
