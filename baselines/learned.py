"""Learned policies from Stable-Baselines3 or RLlib checkpoints (SB3 and Ray are imported
only here, lazily).

A checkpoint is a ``model.zip`` written by ``training/train.py``, or the ``checkpoint/``
folder ``training/rllib_train.py`` writes (``options.library = "rllib"``), with its
``config.json`` beside it (the options it was trained with: algorithm,
communication mode, decision interval). A model trained some other way can be
benchmarked by writing that file by hand::

    {"options": {"algo": "ppo", "comm_mode": "event", "decision_interval": 10,
                 "frame": "heading"},
     "observation_version": 4, "observation_slot_order": "barrier"}

(``observation_version``: :data:`auv_marl.observations.OBSERVATION_VERSION` of the
layout it was trained on; 1 if absent. A checkpoint of another version is refused.
``frame``: ``"heading"`` if the model sees and acts in each agent's heading frame
(:class:`auv_marl.observations.HeadingFrame`), ``"world"`` (the default) if not.)

One policy acts for every AUV (parameter sharing, as train.py trains it): the
stacked observations (n, size) go through ``model.predict`` deterministically.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np

from auv_marl import jsonio
from auv_marl.config import EnvConfig, config_from_repr
from auv_marl.env import MultiAUVEnv
from auv_marl.observations import FRAMES, OBSERVATION_VERSION, HeadingFrame
from auv_marl.runs import RunFolderError, read_manifest

__all__ = ["Checkpoint", "CheckpointError", "LearnedPolicy", "load_sb3"]

ALGORITHMS = ("ppo", "sac", "a2c", "td3", "ddpg", "mappo")
"""The SB3 algorithms a checkpoint may name (SB3's class of the same name, upper case)."""
LIBRARIES = ("sb3", "rllib", "torchrl")
"""What trained a checkpoint (config.json's ``options.library``; ``sb3`` if absent)."""
COMM_MODES = ("event", "learned")
"""The communication modes train.py trains in."""


# Modules renamed since a model was saved: SB3 pickles its policy class by module and name.
_RENAMED_MODULES = {"baselines.networks": "auv_marl.baselines.networks"}


def load_sb3(algorithm: Any, path: str | Path, **kwargs: Any) -> Any:
    """``algorithm.load(path, **kwargs)``, also for a model saved before a module was renamed.

    Models trained before 0.2.0 pickled their policy class as ``baselines.networks.X``;
    that module is ``auv_marl.baselines.networks`` now, so the class is passed to SB3 as
    a custom object instead of being unpickled from the old name.
    """
    import importlib
    import zipfile

    custom = dict(kwargs.pop("custom_objects", None) or {})
    try:
        with zipfile.ZipFile(path) as archive:
            data = json.loads(archive.read("data"))
        saved = data["policy_class"]
        module = _RENAMED_MODULES.get(saved.get("__module__", ""))
        # SB3 keeps the class attributes as text: "<function StructuredPolicy.__init__ at ..."
        name = saved.get("__init__", "").removeprefix("<function ").split(".")[0]
    except (OSError, KeyError, ValueError, AttributeError, zipfile.BadZipFile):
        module = None  # not a readable SB3 zip: let SB3 say why
    if module is not None and name.isidentifier() and "policy_class" not in custom:
        custom["policy_class"] = getattr(importlib.import_module(module), name)
    return algorithm.load(path, custom_objects=custom or None, **kwargs)


def _release(version: Any) -> tuple[int, ...] | None:
    """A version string's leading release numbers ("2.9.2" -> (2, 9, 2)), or None."""
    import re

    match = (
        re.match(r"^(\d+)(?:\.(\d+))?(?:\.(\d+))?", str(version))
        if isinstance(version, str)
        else None
    )
    if match is None:
        return None
    return tuple(int(part) for part in match.groups() if part is not None)


def _scenario_names() -> list[str]:
    import auv_marl

    return auv_marl.scenarios.names()


class CheckpointError(ValueError):
    """The checkpoint cannot be used: missing, unreadable, or not for this environment."""


class Checkpoint:
    """A learned checkpoint: its training options, read eagerly; the model, loaded on first use.

    Args:
        path: a model.zip with config.json beside it.

    Raises:
        CheckpointError: no such file, no or a bad config.json.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise CheckpointError(
                f"checkpoint = {str(path)!r}: no such file (training/train.py writes "
                "OUT/model.zip, training/rllib_train.py OUT/checkpoint)"
            )
        try:  # a run folder's manifest (none: a folder from before manifests, or by hand)
            read_manifest(self.path.parent)
        except RunFolderError as err:
            raise CheckpointError(f"checkpoint = {str(path)!r}: {err}") from None
        config = self.path.parent / "config.json"
        if not config.is_file():
            raise CheckpointError(
                f"checkpoint = {str(path)!r}: no config.json beside it (train.py writes one; "
                'for another model write {"options": {"algo": ..., "comm_mode": ..., '
                '"decision_interval": ...}})'
            )
        try:
            data = jsonio.loads(config.read_text(), allow_constants=True)
            if not isinstance(data, dict) or not isinstance(data.get("options"), dict):
                raise TypeError("expected an object with an object 'options'")
            options = data["options"]
            # files of the first layout carry no version
            self.observation_version = data.get("observation_version", 1)
            # the obstacle slots' order (the same sizes, other meanings); distance if absent
            self.slot_order = str(data.get("observation_slot_order", "distance"))
            self.library = str(options.get("library", "sb3"))
            self.algo = str(options["algo"])
            self.comm_mode = str(options["comm_mode"])
            self.frame = str(options.get("frame", "world"))
            interval = options.get("decision_interval")
        except (json.JSONDecodeError, KeyError, TypeError) as err:
            raise CheckpointError(f"{config}: unreadable training options ({err!r})") from err
        version = self.observation_version
        if isinstance(version, bool) or not isinstance(version, int):
            raise CheckpointError(
                f"{config}: observation_version = {version!r}, expected an integer"
            )
        scenario = options.get("scenario")
        if scenario is not None and scenario not in _scenario_names():
            raise CheckpointError(
                f"{config}: scenario = {scenario!r} is not a registered scenario "
                f"(expected one of {_scenario_names()})"
            )
        shield = options.get("shield", False)
        if not isinstance(shield, bool):
            raise CheckpointError(f"{config}: shield = {shield!r}, expected true or false")
        self.shield = shield  # whether it was trained under the CBF shield
        if self.observation_version != OBSERVATION_VERSION:
            raise CheckpointError(
                f"{config}: trained on observation layout v{self.observation_version}, but "
                f"this auv-marl builds v{OBSERVATION_VERSION} (the same sizes may mean other "
                "things): train it again (training/train.py) or use the release it was "
                "trained with"
            )
        if self.library not in LIBRARIES:
            raise CheckpointError(
                f"{config}: library = {self.library!r}, expected one of {LIBRARIES}"
            )
        if self.library == "rllib" and (self.algo != "ppo" or not self.path.is_dir()):
            raise CheckpointError(
                f"checkpoint = {str(path)!r}: an RLlib checkpoint is the folder "
                "Algorithm.save_to_path writes (rllib_train.py: OUT/checkpoint) of PPO, "
                f"here algo = {self.algo!r}"
            )
        if self.library == "torchrl" and (self.algo != "mappo" or not self.path.is_file()):
            raise CheckpointError(
                f"checkpoint = {str(path)!r}: a TorchRL checkpoint is the actor's state dict "
                f"torchrl_mappo.py writes (OUT/policy.pt) of MAPPO, here algo = {self.algo!r}"
            )
        if self.library == "torchrl":
            needed = ("hidden", "observation_size", "action_bound")
            missing = [key for key in needed if key not in options]
            if missing:
                raise CheckpointError(f"{config}: options lack {missing} (torchrl_mappo.py's)")
        self._options = options
        if self.library == "sb3" and not self.path.is_file():
            raise CheckpointError(
                f"checkpoint = {str(path)!r}: an SB3 checkpoint is a file (train.py writes "
                "OUT/model.zip); a folder needs options.library = 'rllib' in config.json"
            )
        if self.algo not in ALGORITHMS:
            raise CheckpointError(f"{config}: algo = {self.algo!r}, expected one of {ALGORITHMS}")
        if self.frame not in FRAMES:
            raise CheckpointError(f"{config}: frame = {self.frame!r}, expected one of {FRAMES}")
        if self.comm_mode not in COMM_MODES:
            raise CheckpointError(
                f"{config}: comm_mode = {self.comm_mode!r}, expected one of {COMM_MODES}"
            )
        if interval is not None and (
            isinstance(interval, bool) or not isinstance(interval, int) or interval < 1
        ):
            raise CheckpointError(
                f"{config}: decision_interval = {interval!r}, expected an integer >= 1"
            )
        self.decision_interval: int | None = interval
        if interval is None:  # train.py's default: the training scenario's own interval
            scenario = options.get("scenario")
            if scenario is not None:
                import auv_marl

                self.decision_interval = auv_marl.scenarios.make(scenario).decision_interval
        if scenario is not None and data.get("env_config") is not None:
            self._check_scenario(config, str(scenario), data["env_config"])
        if self.library == "sb3":
            self._check_sb3_version(config, data.get("versions"))
        self._model: Any = None

    def _check_scenario(self, config: Path, scenario: str, stored: Any) -> None:
        """The stored env config (what the model was trained on) must be ``scenario``'s at
        the checkpoint's mode and decision rate (its reward settings may differ: they do
        not change what the model sees or does)."""
        import auv_marl

        try:
            trained = config_from_repr(str(stored))
        except ValueError as err:
            raise CheckpointError(f"{config}: env_config is unreadable ({err})") from None
        if not isinstance(trained, EnvConfig):
            raise CheckpointError(f"{config}: env_config is a {type(trained).__name__}")
        expected = self.configure(auv_marl.scenarios.make(scenario))
        differs = [
            f.name
            for f in dataclasses.fields(EnvConfig)
            if f.name != "reward" and getattr(trained, f.name) != getattr(expected, f.name)
        ]
        if differs:
            raise CheckpointError(
                f"{config}: options.scenario = {scenario!r} does not match env_config, the "
                f"config the model was trained on (they differ in {', '.join(differs)}): "
                "expected the scenario it was trained on"
            )

    def _check_sb3_version(self, config: Path, versions: Any) -> None:
        """The Stable-Baselines3 that saved the model (the zip's own record, and
        config.json's ``versions`` where train.py wrote them) must agree, and be of the
        installed SB3's major version and not newer than it."""
        import zipfile

        recorded: dict[str, str] = {}
        if versions is not None:
            if not isinstance(versions, dict):
                raise CheckpointError(f"{config}: versions = {versions!r}, expected an object")
            if "stable_baselines3" in versions:
                recorded[f"{config}: versions.stable_baselines3"] = versions["stable_baselines3"]
        try:
            with zipfile.ZipFile(self.path) as archive:
                saved = archive.read("_stable_baselines3_version").decode().strip()
            recorded[f"checkpoint = {str(self.path)!r}: saved by stable-baselines3"] = saved
        except (OSError, KeyError, UnicodeDecodeError, zipfile.BadZipFile):
            pass  # (not a readable SB3 zip: loading it says why)
        try:
            from stable_baselines3 import __version__ as installed
        except ImportError:  # pragma: no cover - the train extra is missing (model says so)
            return
        current = _release(installed) or (0,)
        for where, version in recorded.items():
            parts = _release(version)
            if parts is None or parts[0] != current[0] or parts > current:
                raise CheckpointError(
                    f"{where} = {version!r}, expected a release of stable-baselines3 "
                    f"{current[0]}.x up to the installed {installed}"
                )
        if len(set(recorded.values())) > 1:
            raise CheckpointError(
                f"{config}: versions.stable_baselines3 = {versions['stable_baselines3']!r}, "
                f"but the model was saved by stable-baselines3 {saved}: not this model's config"
            )

    def configure(self, config: EnvConfig) -> EnvConfig:
        """A scenario's config run at this checkpoint's communication mode and decision rate."""
        changes: dict[str, Any] = {"comms": dataclasses.replace(config.comms, mode=self.comm_mode)}
        if self.decision_interval is not None:
            changes["decision_interval"] = self.decision_interval
        return dataclasses.replace(config, **changes)

    @property
    def model(self) -> Any:
        """The SB3 model, an RLlib checkpoint's shared policy as an
        :class:`auv_marl.integrations.rllib.RLlibModel`, or a TorchRL MAPPO actor as an
        :class:`auv_marl.training.mappo_model.MappoModel` (loaded once, on CPU)."""
        if self._model is None and self.library == "rllib":
            try:
                from auv_marl.integrations.rllib import RLlibModel
            except ImportError as err:  # pragma: no cover - the rllib extra is missing
                raise CheckpointError(
                    "an RLlib checkpoint needs ray[rllib]: pip install 'auv-marl[rllib]'"
                ) from err
            try:
                self._model = RLlibModel(self.path)
            except Exception as err:  # RLlib raises many kinds for a bad folder
                raise CheckpointError(
                    f"checkpoint = {str(self.path)!r}: RLlib cannot load it ({err})"
                ) from err
        if self._model is None and self.library == "torchrl":
            from auv_marl.training.mappo_model import MappoModel

            try:
                self._model = MappoModel(self.path, self._options)
            except Exception as err:  # torch raises many kinds for a bad file
                raise CheckpointError(
                    f"checkpoint = {str(self.path)!r}: not the actor torchrl_mappo.py saves "
                    f"({type(err).__name__}: {err})"
                ) from err
        if self._model is None:
            try:
                import stable_baselines3
            except ImportError as err:  # pragma: no cover - the train extra is missing
                raise CheckpointError(
                    "a learned policy needs stable-baselines3: pip install 'auv-marl[train]'"
                ) from err
            algorithm = getattr(stable_baselines3, self.algo.upper())
            try:
                self._model = load_sb3(algorithm, self.path, device="cpu")
            except Exception as err:  # SB3 raises many kinds for a bad zip
                first = (str(err).strip().splitlines() or [type(err).__name__])[0]
                raise CheckpointError(
                    f"checkpoint = {str(self.path)!r}: SB3 cannot load it as {self.algo} "
                    f"({type(err).__name__}: {first})"
                ) from err
        return self._model

    def policy(self, env: MultiAUVEnv) -> LearnedPolicy:
        """The checkpoint acting in ``env`` (its spaces are checked against the model's)."""
        return LearnedPolicy(self, env)


class LearnedPolicy:
    """A checkpoint acting for every agent of ``env`` (deterministic actions).

    Raises:
        CheckpointError: the model's observation or action size is not the env's, its
            obstacle slots were ordered otherwise, or its CBF layer was built for another
            env's observations or filter (u_m, alpha).
    """

    def __init__(self, checkpoint: Checkpoint, env: MultiAUVEnv) -> None:
        self.model = checkpoint.model
        self.agents = list(env.possible_agents)
        want_obs = env.observation_space(self.agents[0]).shape
        want_act = env.action_space(self.agents[0]).shape
        have_obs = self.model.observation_space.shape
        have_act = self.model.action_space.shape
        if env.config.obstacles.slot_order != checkpoint.slot_order:
            raise CheckpointError(
                f"checkpoint = {str(checkpoint.path)!r} was trained with the obstacle slots "
                f"ordered by {checkpoint.slot_order}; this environment orders them by "
                f"{env.config.obstacles.slot_order} (ObstacleConfig.slot_order)"
            )
        if have_obs != want_obs or have_act != want_act:
            raise CheckpointError(
                f"checkpoint = {str(checkpoint.path)!r} takes observations {have_obs} and gives "
                f"actions {have_act}; this environment has {want_obs} and {want_act} "
                "(the observation size depends on max_observed and the graph's in-degree)"
            )
        from auv_marl.baselines.networks import check_barrier

        try:
            check_barrier(self.model.policy, env.observation_layout, env.config)
        except ValueError as err:
            raise CheckpointError(f"checkpoint = {str(checkpoint.path)!r}: {err}") from None
        self.frame = HeadingFrame(env.observation_layout) if checkpoint.frame == "heading" else None

    def __call__(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        stacked = np.stack([observations[a] for a in self.agents])
        frame = self.frame
        seen = stacked if frame is None else frame.observe(stacked)
        actions = self.model.predict(seen, deterministic=True)[0]
        if frame is not None:
            actions = frame.to_world(actions, stacked)
        return dict(zip(self.agents, np.asarray(actions, dtype=np.float32), strict=True))
