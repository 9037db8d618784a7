"""auv-marl: a PettingZoo environment of cooperative AUVs under poor communication.

import auv_marl
env = auv_marl.parallel_env("paper")          # or parallel_env(config=auv_marl.scenarios.make(...))
safe = auv_marl.parallel_env("obstacles_rl", shield=True)   # every action CBF-filtered
obs, infos = env.reset(seed=0)
"""

from __future__ import annotations

from pathlib import Path

from pettingzoo import AECEnv

from auv_marl import infos, scenarios
from auv_marl.config import CBFConfig, ConfigError, EnvConfig
from auv_marl.env import ActionError, MultiAUVEnv
from auv_marl.topology import GraphError

__all__ = [
    "ActionError",
    "ConfigError",
    "EnvConfig",
    "GraphError",
    "MultiAUVEnv",
    "env",
    "infos",
    "parallel_env",
    "scenarios",
]
__version__ = "0.2.0"

# Installed, auv_marl.baselines and auv_marl.training are folders of this package
# (pyproject's package-dir). In a checkout they are the top-level baselines/ and
# training/ beside it: the checkout's root is searched for this package's subpackages
# too, so scripts and `python -m auv_marl.cli` run from a checkout, installed or not.
_CHECKOUT = Path(__file__).resolve().parent.parent
if not (Path(__file__).parent / "baselines").is_dir() and all(
    (_CHECKOUT / part).is_file()
    for part in ("pyproject.toml", "baselines/__init__.py", "training/__init__.py")
):
    __path__.append(str(_CHECKOUT))


def parallel_env(
    scenario: str | None = None,
    *,
    config: EnvConfig | None = None,
    render_mode: str | None = None,
    shield: bool | CBFConfig = False,
) -> MultiAUVEnv:
    """A :class:`MultiAUVEnv` for a registered scenario name or an explicit config (not both).

    With neither, the ``paper`` scenario. ``shield=True`` (or a CBFConfig) filters every
    action with the CBF shield at every physics step (:mod:`auv_marl.shield`).
    """
    if scenario is not None and config is not None:
        raise ValueError("pass a scenario name or a config, not both")
    if config is None:
        config = scenarios.make(scenario if scenario is not None else "paper")
    return MultiAUVEnv(config, render_mode=render_mode, shield=shield)


def env(
    scenario: str | None = None,
    *,
    config: EnvConfig | None = None,
    render_mode: str | None = None,
    shield: bool | CBFConfig = False,
) -> AECEnv:
    """The same environment as an AEC (turn-based) PettingZoo env, for AEC-only tools.

    Agents act one after another and the physics advances once all have acted.
    """
    from pettingzoo.utils.conversions import parallel_to_aec

    return parallel_to_aec(
        parallel_env(scenario, config=config, render_mode=render_mode, shield=shield)
    )
