"""Adapters for the MARL libraries people already train with (docs/clients.md).

Each module imports its client library at import time and is imported only on demand,
so ``import auv_marl`` needs none of them: ``torchrl`` (TorchRL env factory and a
MAPPO-style example), ``benchmarl`` (a BenchMARL task) and ``rllib`` (RLlib on Ray).
"""

from __future__ import annotations

import dataclasses
from typing import Any

from auv_marl import scenarios
from auv_marl.config import EnvConfig, replace_fields

__all__ = ["scenario_config"]


def scenario_config(
    scenario: str, comm_mode: str | None = None, overrides: dict[str, Any] | None = None
) -> EnvConfig:
    """A registered scenario's config, in ``comm_mode`` (None: the scenario's), with
    ``overrides`` (``EnvConfig`` fields) replaced; validated like any config.

    Raises:
        auv_marl.scenarios.UnknownScenarioError: an unknown scenario (a KeyError).
        ValueError: an unknown field, comm mode or a bad value (the config's message).
    """
    config = scenarios.make(scenario)
    if comm_mode is not None:
        config = dataclasses.replace(
            config, comms=dataclasses.replace(config.comms, mode=comm_mode)
        )
    return replace_fields(config, dict(overrides or {}), "EnvConfig fields")
