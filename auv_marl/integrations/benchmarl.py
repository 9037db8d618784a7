"""auv-marl as a BenchMARL task (docs/clients.md).

    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig
    from auv_marl.integrations.benchmarl import AUVTask

    Experiment(
        task=AUVTask.OBSTACLES_RL.get_task(),  # or .get_task({"shield": True, ...})
        algorithm_config=MappoConfig.get_from_yaml(),
        model_config=MlpConfig.get_from_yaml(),
        critic_model_config=MlpConfig.get_from_yaml(),
        seed=0,
        config=ExperimentConfig.get_from_yaml(),
    ).run()

One member of :class:`AUVTask` per built-in scenario; :func:`task` gives the task of
any registered scenario (your own too: ``auv_marl.scenarios.register``). A task's config (all keys
optional) is :data:`DEFAULT_CONFIG`'s: ``shield`` (the CBF shield on every action),
``comm_mode`` (``"event"``/``"learned"``; None keeps the scenario's), ``overrides``
(``EnvConfig`` fields to replace, e.g. ``{"max_time": 60.0}``), ``batched`` and
``frame``. The env is :func:`auv_marl.integrations.torchrl.make_env` (one PettingZoo env,
which BenchMARL copies into a ``SerialEnv``), or with ``batched`` the fast
:func:`~auv_marl.integrations.torchrl.make_vector_env` (BenchMARL's ``num_envs`` copies on
one batched core, as VMAS gives them; ``frame``: ``"world"`` or ``"heading"``): one
group ``auv`` of every AUV, the global state for centralised critics (MAPPO, MASAC,
QMIX-style mixers), continuous actions only.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from typing import Any

from benchmarl.environments.common import Task, TaskClass
from torchrl.data import Composite
from torchrl.envs import EnvBase

from auv_marl.integrations import scenario_config
from auv_marl.integrations.torchrl import GROUP, make_env, make_vector_env
from auv_marl.observations import FRAMES

__all__ = ["DEFAULT_CONFIG", "AUVTask", "AUVTaskClass", "task"]

DEFAULT_CONFIG: dict[str, Any] = {
    "shield": False,
    "comm_mode": None,
    "overrides": {},
    "batched": False,
    "frame": "world",
}
"""A task's settings when none are given (and the keys a config may hold)."""


def _only(env: EnvBase, group_key: str) -> Composite:
    """The observation spec with only ``group_key`` left in each group (and no state),
    unbatched (BenchMARL's convention: a batched env's copies are not in it)."""
    spec = env.full_observation_spec_unbatched.clone()
    for group in env.group_map:
        for key in list(spec[group].keys()):
            if key != group_key:
                del spec[group][key]
    if "state" in spec:
        del spec["state"]
    return spec


class AUVTaskClass(TaskClass):
    """The BenchMARL task of one auv-marl scenario.

    Args:
        name: the task's name (BenchMARL's convention: the scenario's, upper case).
        config: the settings (:data:`DEFAULT_CONFIG`'s keys).
        scenario: the registered scenario's exact name; None: ``name.lower()``.
    """

    def __init__(
        self, name: str, config: dict[str, Any] | None, scenario: str | None = None
    ) -> None:
        settings = copy.deepcopy(DEFAULT_CONFIG)
        unknown = sorted(set(config or {}) - set(settings))
        if unknown:
            raise ValueError(
                f"task config keys {unknown} are unknown: expected some of {sorted(settings)}"
            )
        settings.update(copy.deepcopy(config or {}))
        super().__init__(name=name, config=settings)
        self.scenario = name.lower() if scenario is None else scenario
        # every setting checked here (an unknown scenario or field, a bad value), not
        # when BenchMARL first builds the env
        self.env_config = scenario_config(
            self.scenario, settings["comm_mode"], settings["overrides"]
        )
        if not isinstance(settings["batched"], bool):
            raise ValueError(f"batched = {settings['batched']!r} is invalid: expected a bool")
        if settings["frame"] not in FRAMES:
            raise ValueError(f"frame = {settings['frame']!r} is invalid: expected one of {FRAMES}")
        if settings["frame"] != "world" and not settings["batched"]:
            raise ValueError(
                f"frame = {settings['frame']!r} needs batched = True (the PettingZoo env "
                "is in the world frame)"
            )

    def get_env_fun(
        self, num_envs: int, continuous_actions: bool, seed: int | None, device: Any
    ) -> Callable[[], EnvBase]:
        if not continuous_actions:
            raise ValueError(
                f"continuous_actions = {continuous_actions!r}: auv-marl's actions are continuous"
                " (accelerations; use an algorithm config with continuous actions)"
            )
        settings = copy.deepcopy(self.config)
        if settings["batched"]:
            return lambda: make_vector_env(
                self.scenario,
                num_envs,
                shield=settings["shield"],
                comm_mode=settings["comm_mode"],
                frame=settings["frame"],
                seed=seed,
                device=str(device),
                **settings["overrides"],
            )
        return lambda: make_env(
            self.scenario,
            shield=settings["shield"],
            comm_mode=settings["comm_mode"],
            seed=seed,
            device=str(device),
            **settings["overrides"],
        )

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def has_render(self, env: EnvBase) -> bool:
        return False  # render_mode="rgb_array" exists, but BenchMARL's video is not wired

    def max_steps(self, env: EnvBase) -> int:
        config = self.env_config  # with the overrides (max_time, decision_interval, ...)
        return math.ceil(config.steps_per_episode / config.decision_interval)

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        return env.group_map

    def state_spec(self, env: EnvBase) -> Composite | None:
        spec = env.full_observation_spec_unbatched
        if "state" in spec:
            return Composite({"state": spec["state"].clone()})
        return None

    def action_mask_spec(self, env: EnvBase) -> Composite | None:
        return None

    def observation_spec(self, env: EnvBase) -> Composite:
        return _only(env, "observation")

    def info_spec(self, env: EnvBase) -> Composite | None:
        if "info" not in env.observation_spec[GROUP]:
            return None  # the batched env carries no per-agent infos
        return _only(env, "info")

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec_unbatched

    @staticmethod
    def env_name() -> str:
        return "auv_marl"


def task(scenario: str, config: dict[str, Any] | None = None) -> AUVTaskClass:
    """The BenchMARL task of any registered scenario, with ``config`` (:data:`DEFAULT_CONFIG`'s
    keys; None: the defaults)."""
    return AUVTaskClass(name=scenario.upper(), config=config, scenario=scenario)


class AUVTask(Task):
    """One BenchMARL task per built-in auv-marl scenario."""

    PAPER = None
    PAPER_NOMINAL = None
    CONSENSUS_RL = None
    OBSTACLES_RL = None
    GENERALIST_RL = None
    SWARM_RL = None
    MOVING_OBSTACLES = None
    RANDOM_FIELD = None
    DENSE_SWARM = None
    PAPER_ACOUSTIC = None
    ACOUSTIC_RL = None
    CURRENTS = None
    PAPER_FULL_DYNAMICS = None
    CONSENSUS_RL_V1 = None
    OBSTACLES_RL_V1 = None

    @staticmethod
    def associated_class() -> type[AUVTaskClass]:
        return AUVTaskClass

    def get_from_yaml(self, path: str | None = None) -> TaskClass:
        """The task with :data:`DEFAULT_CONFIG`, or with the settings of a YAML file."""
        if path is None:
            return self.get_task(config=dict(DEFAULT_CONFIG))
        from benchmarl.utils import _read_yaml_config

        return self.get_task(config=_read_yaml_config(path))
