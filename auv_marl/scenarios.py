"""Named scenarios: small factories of frozen :class:`~auv_marl.config.EnvConfig` objects.

``make(name)`` returns the config; variants come from :func:`dataclasses.replace`.
Users may add their own with :func:`register`.

=================  ====  =====  ========  =========================================================
name               n     T_max  decision  what
=================  ====  =====  ========  =========================================================
paper              5     120 s  0.01 s    the paper's CBF experiment: helix (57), the five obstacles
paper_nominal      5     40 s   0.01 s    the paper's nominal experiment: helix, no obstacles
consensus_rl       5     20 s   0.1 s     RL: random starts around the leader, damped residual
obstacles_rl       5     30 s   0.1 s     RL: as consensus_rl plus a seeded random obstacle field
generalist_rl      5     40 s   0.1 s     RL: wider starts, paper's residual, 7 drifting obstacles
swarm_rl           12    40 s   0.1 s     RL: generalist_rl with 12 AUVs and 10 drifting obstacles
moving_obstacles   5     60 s   0.01 s    transect through drifting and oscillating obstacles
random_field       5     60 s   0.01 s    the paper's helix and starts, six seeded random obstacles
dense_swarm        12    60 s   0.01 s    12 AUVs through twelve random obstacles, some drifting
paper_acoustic     5     120 s  0.01 s    paper through an acoustic channel (MICROMODEM_TDMA)
acoustic_rl        5     30 s   0.1 s     RL: obstacles_rl through the same acoustic channel
currents           5     120 s  0.01 s    paper in a current: 0.36 m/s mean, 0.1 m/s Gauss-Markov
paper_full_dynamics 5    120 s  0.01 s    paper with the full 5-DOF REMUS-100 (7)-(22) linearised
consensus_rl_v1    5     20 s   0.1 s     RL task v1: consensus_rl with the bounded reward
obstacles_rl_v1    5     30 s   0.1 s     RL task v1: obstacles_rl with the bounded reward
=================  ====  =====  ========  =========================================================
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

from auv_marl.config import (
    ChannelConfig,
    CurrentConfig,
    DynamicsConfig,
    EnvConfig,
    InitialStateConfig,
    ObstacleConfig,
    ObstacleSpec,
    RandomObstacleFieldConfig,
    RewardConfig,
    TrajectoryConfig,
)
from auv_marl.obstacles import PAPER_OBSTACLES

__all__ = [
    "COASTAL_CURRENT",
    "MICROMODEM_TDMA",
    "TASK_V1_REWARD",
    "UnknownScenarioError",
    "describe",
    "make",
    "names",
    "register",
]


class UnknownScenarioError(KeyError):
    """No scenario of that name is registered."""

    def __str__(self) -> str:  # KeyError would quote the whole message
        return str(self.args[0])


_REGISTRY: dict[str, tuple[Callable[[], EnvConfig], str]] = {}


def register(name: str, factory: Callable[[], EnvConfig], description: str) -> None:
    """Register ``factory`` (no arguments, returns an EnvConfig) under ``name``."""
    if not name or not isinstance(name, str):
        raise ValueError(f"scenario name = {name!r} is invalid: expected a non-empty string")
    if name in _REGISTRY:
        raise ValueError(f"scenario {name!r} is already registered")
    _REGISTRY[name] = (factory, description)


def names() -> list[str]:
    """Registered scenario names, in registration order."""
    return list(_REGISTRY)


def make(name: str, **overrides: Any) -> EnvConfig:
    """The config of scenario ``name``; keyword overrides are applied with dataclasses.replace."""
    if name not in _REGISTRY:
        raise UnknownScenarioError(f"unknown scenario {name!r}: expected one of {names()}")
    config = _REGISTRY[name][0]()
    return dataclasses.replace(config, **overrides) if overrides else config


def describe() -> dict[str, str]:
    """name -> one-line description."""
    return {name: description for name, (_, description) in _REGISTRY.items()}


MICROMODEM_TDMA = ChannelConfig(
    kind="acoustic",
    sound_speed=1500.0,
    max_range=2000.0,
    loss_probability=0.05,
    loss_range=1500.0,
    loss_width=200.0,
    bit_rate=5400.0,
    message_bits=384,
    collisions=True,
    access="tdma",
    tdma_slot=0.1,
)
"""The acoustic channel of ``paper_acoustic`` and ``acoustic_rl`` (docs/communication.md):
sound at 1500 m/s; the WHOI Micromodem's PSK rate, 5400 bit/s, so a 384-bit state message
(10 float32 and an 8-byte header) takes 71 ms; a 5 % packet loss at any range, rising
logistically to half at 1.5 km (width 200 m), none beyond 2 km; collisions on, and TDMA
slots of 0.1 s (a frame of 0.5 s for 5 AUVs) so that the followers' window-start samples,
which the paper takes all at once, do not all collide."""


COASTAL_CURRENT = CurrentConfig(
    mean=(0.3, -0.2, 0.0), deviation=(0.1, 0.1, 0.02), correlation_time=120.0
)
"""The current of ``currents`` (docs/realism.md): a 0.36 m/s mean across the helix, with
Gauss-Markov variations of 0.1 m/s horizontally and 0.02 m/s vertically over about two
minutes (a coastal current's order of magnitude: 0.1-1 m/s)."""


def _acoustic(config: EnvConfig) -> EnvConfig:
    return dataclasses.replace(
        config, comms=dataclasses.replace(config.comms, channel=MICROMODEM_TDMA)
    )


def _paper() -> EnvConfig:
    return EnvConfig(max_time=120.0, obstacles=ObstacleConfig(obstacles=PAPER_OBSTACLES))


def _paper_nominal() -> EnvConfig:
    return EnvConfig(max_time=40.0)


# RL starts: within a few metres and m/s of the leader, attitude close to its own.
_RL_START = InitialStateConfig(
    low=(-6.0, -6.0, -3.0, -0.2, -math.pi / 4, -1.0, -1.0, -0.3, -0.1, -0.1),
    high=(6.0, 6.0, 3.0, 0.2, math.pi / 4, 1.0, 1.0, 0.3, 0.1, 0.1),
    relative_to_leader=True,
)


def _consensus_rl() -> EnvConfig:
    return EnvConfig(
        max_time=20.0,
        decision_interval=10,
        initial_state=_RL_START,
        dynamics=DynamicsConfig(residual="damping"),
    )


def _obstacles_rl() -> EnvConfig:
    return EnvConfig(
        max_time=30.0,
        decision_interval=10,
        initial_state=_RL_START,
        dynamics=DynamicsConfig(residual="damping"),
        obstacles=ObstacleConfig(
            random_field=RandomObstacleFieldConfig(count=4, time_range=(6.0, 26.0)),
        ),
    )


# The RL tasks of version 1 (docs/tasks.md): the same physics, starts and obstacles as
# version 0 (consensus_rl, obstacles_rl), with a reward PPO and MAPPO learn from scratch:
# per-decision means in [-1, 0] for the tracking term (the expert near -0.2, a team left
# behind near -0.7 to -0.9), velocity errors counted at 20 m/s (the expert's own chatter
# is 1.8 m/s), the near-miss margin at a tenth of its integral weight (at 1 per decision
# the expert, which skirts its barriers, would score below the zero action), the forced
# window-start samples uncharged (no policy can avoid them) and the shield's correction
# charged (a shielded policy pays for leaning on the shield).
TASK_V1_REWARD = RewardConfig(
    form="bounded",
    error_scales=(10.0, 20.0, 1.0),
    safety_margin=0.1,
    charge_forced_broadcasts=False,
    shield_correction=1.0,
)


def _task_v1(config: EnvConfig) -> EnvConfig:
    return dataclasses.replace(config, reward=TASK_V1_REWARD)


# Wider than _RL_START, towards the spread of Table 2 (speeds up to 5 m/s, any yaw): +/- 10 m,
# +/- 3 m/s and yaw offsets up to pi / 2 around the leader.
_GENERALIST_START = InitialStateConfig(
    low=(-10.0, -10.0, -4.0, -0.3, -math.pi / 2, -3.0, -3.0, -0.5, -0.2, -0.2),
    high=(10.0, 10.0, 4.0, 0.3, math.pi / 2, 3.0, 3.0, 0.5, 0.2, 0.2),
    relative_to_leader=True,
)


def _generalist_rl() -> EnvConfig:
    # What the benchmark suite holds, drawn at random: wider starts, the paper's
    # (undamped) residual, denser and drifting obstacles of all sizes, a longer episode.
    return EnvConfig(
        max_time=40.0,
        decision_interval=10,
        initial_state=_GENERALIST_START,
        obstacles=ObstacleConfig(
            random_field=RandomObstacleFieldConfig(
                count=7,
                time_range=(5.0, 36.0),
                safety_distance_range=(6.0, 15.0),
                max_speed=0.5,
            ),
        ),
    )


def _swarm_rl() -> EnvConfig:
    # generalist_rl's draws for a team of 12 (a deeper graph), ten obstacles, from the
    # paper's Table 2 starts (as the helix scenarios of the benchmark draw them): a team
    # of 12 then starts tens of metres from its slots, a transient the near starts of
    # generalist_rl never show.
    return dataclasses.replace(
        _generalist_rl(),
        n_agents=12,
        initial_state=InitialStateConfig(),
        obstacles=ObstacleConfig(
            random_field=RandomObstacleFieldConfig(
                count=10, time_range=(5.0, 36.0), safety_distance_range=(6.0, 12.0), max_speed=0.5
            ),
        ),
    )


def _moving_obstacles() -> EnvConfig:
    moving = (
        ObstacleSpec(centre=(60.0, 25.0, 10.0), safety_distance=10.0, velocity=(0.0, -0.5, 0.0)),
        ObstacleSpec(
            centre=(120.0, 0.0, 11.0),
            safety_distance=12.0,
            amplitude=(0.0, 15.0, 0.0),
            period=40.0,
        ),
        ObstacleSpec(centre=(180.0, -3.0, 20.0), safety_distance=10.0, velocity=(0.0, 0.0, -0.15)),
    )
    return EnvConfig(
        max_time=60.0,
        trajectory=TrajectoryConfig(kind="transect", speed=4.0, climb_rate=0.0, depth_offset=10.0),
        initial_state=_RL_START,
        obstacles=ObstacleConfig(obstacles=moving),
    )


def _random_field() -> EnvConfig:
    return EnvConfig(
        max_time=60.0,
        obstacles=ObstacleConfig(
            random_field=RandomObstacleFieldConfig(count=6, time_range=(10.0, 55.0)),
        ),
    )


def _dense_swarm() -> EnvConfig:
    # Harder on three counts: twice the obstacles per second of path, drifting ones
    # (up to 0.5 m/s), and 12 AUVs whose consensus runs over a deeper graph.
    return EnvConfig(
        n_agents=12,
        max_time=60.0,
        obstacles=ObstacleConfig(
            random_field=RandomObstacleFieldConfig(
                count=12,
                time_range=(8.0, 55.0),
                safety_distance_range=(6.0, 12.0),
                max_speed=0.5,
            ),
        ),
    )


register("paper", _paper, "the paper's CBF experiment: 5 AUVs, helix (57), five obstacles, 120 s")
register(
    "paper_nominal", _paper_nominal, "the paper's nominal experiment: helix, no obstacles, 40 s"
)
register(
    "consensus_rl",
    _consensus_rl,
    "RL: 20 s, decisions every 0.1 s, random starts around the leader, damped residual",
)
register(
    "obstacles_rl",
    _obstacles_rl,
    "RL: as consensus_rl, 30 s, with four seeded random obstacles on the path",
)
register(
    "generalist_rl",
    _generalist_rl,
    "RL: 40 s, wider starts, the paper's residual, seven random obstacles of 6-15 m, drifting",
)
register(
    "swarm_rl",
    _swarm_rl,
    "RL: generalist_rl with 12 AUVs, Table 2 starts and ten random obstacles of 6-12 m, drifting",
)
register(
    "moving_obstacles",
    _moving_obstacles,
    "straight transect through drifting and oscillating obstacles, 60 s",
)
register(
    "random_field",
    _random_field,
    "the paper's helix and starts, 60 s, six seeded random static obstacles on the path",
)
register(
    "dense_swarm",
    _dense_swarm,
    "12 AUVs, helix, 60 s, twelve seeded random obstacles on the path, some drifting",
)
register(
    "paper_acoustic",
    lambda: _acoustic(_paper()),
    "paper through an acoustic channel: 1500 m/s, 5400 bit/s, 5 % loss, collisions, TDMA",
)
register(
    "acoustic_rl",
    lambda: _acoustic(_obstacles_rl()),
    "RL: obstacles_rl through paper_acoustic's acoustic channel (delays, loss, TDMA)",
)
register(
    "currents",
    lambda: dataclasses.replace(_paper(), current=COASTAL_CURRENT),
    "paper in an ocean current: 0.36 m/s mean, 0.1 m/s Gauss-Markov variations over 2 min",
)
register(
    "paper_full_dynamics",
    lambda: dataclasses.replace(_paper(), dynamics=DynamicsConfig(model="full")),
    "paper with the full 5-DOF vehicle (a REMUS-100) under the delayed feedback linearisation",
)
register(
    "consensus_rl_v1",
    lambda: _task_v1(_consensus_rl()),
    "RL task v1: consensus_rl with the bounded reward (per decision in [-1, 0]; docs/tasks.md)",
)
register(
    "obstacles_rl_v1",
    lambda: _task_v1(_obstacles_rl()),
    "RL task v1: obstacles_rl with the bounded reward (per decision in [-1, 0]; docs/tasks.md)",
)
