"""auv-marl on RLlib (Ray), the scale-out path (docs/scale-out.md).

- :class:`AUVMultiAgentEnv`: the PettingZoo face as an RLlib ``MultiAgentEnv`` (RLlib's
  own ``ParallelPettingZooEnv``), registered as :data:`ENV_NAME`; it keeps the figures
  of the episode it just finished (:attr:`AUVMultiAgentEnv.episode_metrics`).
- :class:`EnvMetricsCallback`: logs those figures as custom metrics, under
  ``env_runners/auv_marl/<name>`` of every training result.
- :func:`ppo_config`: multi-agent PPO with one policy, :data:`POLICY_ID`, shared by every
  AUV (parameter sharing), on RLlib's new API stack.
- :class:`RLlibModel`: a saved checkpoint's shared module for inference, with no Ray
  cluster: ``auv-marl benchmark --checkpoint`` and ``training/evaluate.py`` run it as a
  ``learned`` policy (via :class:`auv_marl.baselines.learned.Checkpoint`).
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any, cast

import numpy as np
from ray.rllib.callbacks.callbacks import RLlibCallback
from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

import auv_marl
from auv_marl.integrations import scenario_config

__all__ = [
    "ENV_NAME",
    "POLICY_ID",
    "AUVMultiAgentEnv",
    "EnvMetricsCallback",
    "RLlibModel",
    "build_config",
    "env_config",
    "module_path",
    "ppo_config",
    "register",
]

ENV_NAME = "auv_marl"
"""The name :func:`register` gives the env in Ray's registry."""
POLICY_ID = "shared"
"""The one policy (RLModule) every AUV maps to."""
ENV_CONFIG_KEYS = ("scenario", "shield", "comm_mode", "overrides")
"""The keys of an RLlib ``env_config`` for this env (:func:`env_config` builds one)."""


def env_config(
    scenario: str,
    *,
    shield: bool = False,
    comm_mode: str | None = None,
    overrides: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """An RLlib ``env_config`` (plain data, so Ray ships it to every env runner)."""
    return {
        "scenario": scenario,
        "shield": shield,
        "comm_mode": comm_mode,
        "overrides": dict(overrides or {}),
    }


def build_config(settings: dict[str, Any]) -> Any:
    """The ``EnvConfig`` of an :func:`env_config` dict (unknown keys and fields refused)."""
    unknown = sorted(set(settings) - set(ENV_CONFIG_KEYS))
    if unknown:
        raise ValueError(
            f"env_config keys {unknown} are unknown: expected some of {list(ENV_CONFIG_KEYS)}"
        )
    return scenario_config(
        settings.get("scenario", "consensus_rl"),
        settings.get("comm_mode"),
        settings.get("overrides"),
    )


class AUVMultiAgentEnv(ParallelPettingZooEnv):
    """An auv-marl scenario as an RLlib multi-agent env.

    Args:
        config: an :func:`env_config` dict (RLlib passes its ``EnvContext``, a dict).

    After the step that ends an episode, :attr:`episode_metrics` holds its figures:
    ``final_error`` and ``mean_error`` (team max of ||p_i - p_0||, m, at the end and
    over the decisions), ``collided`` (0/1), ``broadcasts_per_agent_per_s``,
    ``optional_broadcasts_per_agent_per_s`` (not forced window-start samples), and,
    shielded, ``shield_intervention_rate`` and ``shield_fallbacks``.
    """

    def __init__(self, config: dict[str, Any] | None = None) -> None:
        settings = dict(config or {})
        self.shielded = bool(settings.get("shield", False))
        self.auv_env = auv_marl.parallel_env(config=build_config(settings), shield=self.shielded)
        super().__init__(self.auv_env)
        # RLlib reads the agent lists in the env's order; ParallelPettingZooEnv keeps a set
        self.agents = list(self.auv_env.possible_agents)
        self.possible_agents = list(self.auv_env.possible_agents)
        self.episode_metrics: dict[str, float] | None = None
        self._errors: list[float] = []
        self._collided = False

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> Any:
        self._errors, self._collided = [], False
        return super().reset(seed=seed, options=options)

    def step(self, action_dict: dict[Any, Any]) -> Any:
        observations, rewards, terminated, truncated, infos = super().step(action_dict)
        rows = [infos[a] for a in self.possible_agents if a in infos]
        self._errors.append(max(row["position_error"] for row in rows))
        self._collided = self._collided or any(row["collision"] for row in rows)
        if terminated["__all__"] or truncated["__all__"]:
            self.episode_metrics = self._finish()
        return observations, rewards, terminated, truncated, infos

    def _finish(self) -> dict[str, float]:
        sim = self.auv_env.simulation
        n, duration = len(self.possible_agents), max(float(sim.time[0]), 1e-12)
        optional = float((sim.trigger_counts[0] - sim.forced_counts[0]).sum())
        metrics = {
            "final_error": self._errors[-1],
            "mean_error": float(np.mean(self._errors)),
            "collided": float(self._collided),
            "broadcasts_per_agent_per_s": float(sim.trigger_counts[0].sum()) / n / duration,
            "optional_broadcasts_per_agent_per_s": optional / n / duration,
        }
        if self.shielded:
            stats = self.auv_env.episode_statistics()
            metrics["shield_intervention_rate"] = float(stats["intervention_rate"])
            metrics["shield_fallbacks"] = float(stats["status_counts"].get("fallback", 0))
        return metrics


def register() -> None:
    """Register :class:`AUVMultiAgentEnv` in Ray's registry as :data:`ENV_NAME`."""
    from ray.tune.registry import register_env

    register_env(ENV_NAME, AUVMultiAgentEnv)


class EnvMetricsCallback(RLlibCallback):
    """Logs each finished episode's :attr:`AUVMultiAgentEnv.episode_metrics` (mean over
    the episodes of an iteration) as ``auv_marl/<name>``."""

    def on_episode_end(
        self, *, env: Any = None, env_index: int = 0, metrics_logger: Any = None, **kwargs: Any
    ) -> None:
        if env is None or metrics_logger is None:
            return
        sub = env.envs[env_index].unwrapped if hasattr(env, "envs") else env.unwrapped
        metrics = getattr(sub, "episode_metrics", None)
        if metrics is None:
            return
        for key, value in metrics.items():
            metrics_logger.log_value(("auv_marl", key), value, reduce="mean")
        sub.episode_metrics = None  # each episode counted once


def ppo_config(
    settings: dict[str, Any],
    *,
    num_env_runners: int = 1,
    seed: int = 0,
    train_batch_size: int = 4000,
    minibatch_size: int = 500,
    num_epochs: int = 10,
    learning_rate: float = 3e-4,
    gamma: float = 0.99,
    hidden: tuple[int, ...] = (128, 128),
) -> Any:
    """Multi-agent PPO with one shared policy on the env of ``settings`` (:func:`env_config`).

    ``num_env_runners`` = 0 samples in the driver process; N > 0 starts N env-runner actors
    (one CPU each), on whichever nodes of the Ray cluster have CPUs free.
    ``train_batch_size`` and ``minibatch_size`` count env steps (decisions of the team).
    RLlib counts a minibatch in the shared module's samples, n_agents per env step, so it
    is given ``minibatch_size * n_agents``; and it requires that number to be at most
    ``train_batch_size`` (its check compares the two counts as they are).
    """
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    config = build_config(settings)  # a bad scenario or field fails here, not in an actor
    if num_env_runners < 0:
        raise ValueError(f"num_env_runners = {num_env_runners} is invalid: expected >= 0")
    n = config.n_agents
    if not 1 <= minibatch_size * n <= train_batch_size:
        raise ValueError(
            f"minibatch_size = {minibatch_size} is invalid: expected in [1, "
            f"train_batch_size / n_agents = {train_batch_size // n}] env steps (RLlib takes "
            f"the minibatch in agent-steps, {n} per env step, and wants it <= the train batch)"
        )
    register()
    return (
        PPOConfig()
        .environment(ENV_NAME, env_config=dict(settings))
        .framework("torch")
        .env_runners(
            num_env_runners=num_env_runners,
            num_envs_per_env_runner=1,
            num_cpus_per_env_runner=1,
            rollout_fragment_length="auto",
        )
        .multi_agent(
            policies={POLICY_ID},
            policy_mapping_fn=lambda agent_id, *args, **kwargs: POLICY_ID,
        )
        .rl_module(
            rl_module_spec=MultiRLModuleSpec(
                rl_module_specs={
                    POLICY_ID: RLModuleSpec(
                        model_config=DefaultModelConfig(
                            fcnet_hiddens=list(hidden), fcnet_activation="tanh"
                        )
                    )
                }
            )
        )
        .training(
            train_batch_size_per_learner=train_batch_size,
            minibatch_size=minibatch_size * n,  # the shared module's samples
            num_epochs=num_epochs,
            lr=learning_rate,
            gamma=gamma,
        )
        .learners(num_learners=0)  # the learner runs in the driver (CPU)
        .callbacks(EnvMetricsCallback)
        .debugging(seed=seed)
    )


def module_path(checkpoint: str | Path) -> Path:
    """The shared RLModule's folder inside an ``Algorithm.save_to_path`` checkpoint."""
    return Path(checkpoint) / "learner_group" / "learner" / "rl_module" / POLICY_ID


class RLlibModel:
    """A checkpoint's shared policy, deterministic, for inference in this process.

    The interface the benchmark's learned policies use of an SB3 model:
    ``observation_space``, ``action_space``, ``policy`` (None: no CBF layer) and
    ``predict(observations (n, size)) -> (actions (n, width), None)``, actions the
    Gaussian's mean clipped to the action space.

    Raises:
        FileNotFoundError: the checkpoint has no module :data:`POLICY_ID`.
    """

    def __init__(self, checkpoint: str | Path) -> None:
        import torch
        from ray.rllib.core.rl_module.rl_module import RLModule

        path = module_path(checkpoint)
        if not path.is_dir():
            raise FileNotFoundError(
                f"{checkpoint}: no module {POLICY_ID!r} at {path} (rllib_train.py saves "
                "OUT/checkpoint with one shared policy)"
            )
        self._torch = torch
        with warnings.catch_warnings():  # RLlib's own deprecation of RLModule(config=...)
            warnings.simplefilter("ignore", DeprecationWarning)
            self.module: Any = cast(Any, RLModule.from_checkpoint(path))  # a TorchRLModule
        self.module.eval()
        self.observation_space: Any = self.module.observation_space
        self.action_space: Any = self.module.action_space
        self.policy = None
        self._dist: Any = self.module.get_inference_action_dist_cls()

    def predict(self, observations: np.ndarray, deterministic: bool = True) -> tuple[Any, None]:
        torch = self._torch
        with torch.no_grad():
            batch = {"obs": torch.as_tensor(np.asarray(observations, dtype=np.float32))}
            logits = self.module.forward_inference(batch)["action_dist_inputs"]
            dist = self._dist.from_logits(logits)
            actions = (dist.to_deterministic() if deterministic else dist).sample().numpy()
        low, high = self.action_space.low, self.action_space.high
        return np.clip(actions, low, high).astype(np.float32), None
