"""auv-marl as a TorchRL environment (docs/clients.md).

    from auv_marl.integrations.torchrl import make_env
    env = make_env("obstacles_rl", shield=True, comm_mode="learned", seed=0)

TorchRL's own ``PettingZooWrapper`` over the PettingZoo face, with the global state
(``env.state()``) for a centralised critic. Every AUV is in one group, :data:`GROUP`,
so specs are stacked ``(n_agents, ...)`` and one policy can act for the team.
"""

from __future__ import annotations

from typing import Any

from torchrl.envs.libs.pettingzoo import PettingZooWrapper

import auv_marl
from auv_marl.integrations import scenario_config

__all__ = ["GROUP", "make_env"]

GROUP = "auv"
"""The TorchRL group every AUV is in (the agents' names without their ``_<i>`` suffix)."""


def make_env(
    scenario: str = "consensus_rl",
    *,
    shield: bool = False,
    comm_mode: str | None = None,
    seed: int | None = None,
    device: str = "cpu",
    **overrides: Any,
) -> PettingZooWrapper:
    """A TorchRL env of ``scenario``.

    Args:
        scenario: a registered scenario name (``auv_marl.scenarios.names()``).
        shield: filter every action with the CBF shield (docs/safety.md).
        comm_mode: ``"event"`` or ``"learned"`` (the 6th action component asks for a
            broadcast); None keeps the scenario's.
        seed: the first reset's seed (None: TorchRL's default).
        device: the torch device of the tensors.
        overrides: ``EnvConfig`` fields to replace (``dataclasses.replace``), e.g.
            ``max_time=60.0``.

    Raises:
        auv_marl.scenarios.UnknownScenarioError: an unknown scenario (a KeyError).
        ValueError: an unknown comm mode or config field, a bad value (the config's message).
    """
    config = scenario_config(scenario, comm_mode, overrides)
    env = auv_marl.parallel_env(config=config, shield=shield)
    return PettingZooWrapper(env=env, return_state=True, seed=seed, device=device)
