"""The benchmark's policy registry: every row of the tables is a registered policy.

An entry says how to build the policy for an environment, which communication mode
the environment must run in for it, and whether the environment is wrapped in the
CBF shield. The built-in entries:

================  ===============================================================  ==========
name              what                                                             comms
================  ===============================================================  ==========
expert            the paper's IET consensus (27) + CBF-QP (78), from observations  scenario's
nominal           the IET consensus controller (27) alone, no obstacle avoidance   scenario's
continuous_cbf    consensus (27) + CBF-QP, broadcasting at every physics step      continuous
periodic_cbf      consensus (27) + CBF-QP, time-triggered broadcasts in windows    periodic
predictive_cbf    consensus on extrapolated broadcasts + CBF-QP, a trigger on the  learned
                  neighbours' prediction error (the reference pipeline's teacher)
apf               consensus (27) + artificial potential fields (Khatib)            scenario's
random            uniform random actions in the action box                         scenario's
learned           an SB3 checkpoint (``--checkpoint``), no shield                  as trained
learned_shield    the same checkpoint under the CBF shield                         as trained
ppo_scratch       SB3 PPO from scratch on obstacles_rl_v1 (shipped), shielded      learned
mappo_scratch     TorchRL MAPPO from scratch on obstacles_rl_v1 (shipped), shielded learned
================  ===============================================================  ==========

(Every benchmark scenario uses the event trigger (28).)

Users add their own with :func:`register`::

    from auv_marl.baselines import policies
    policies.register("slow", lambda env, ctx: MyPolicy(env), "my controller")

A learned entry runs every scenario with the communication mode and decision
interval its checkpoint was trained with (its action space depends on the mode,
and it acts at the rate it learned at); the analytic entries keep the scenario's.
``NAME@K`` is entry NAME deciding every K physics steps instead (``expert@5``: the
expert at 0.05 s, the shipped learned policy's rate), so a table can compare like with
like.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from auv_marl.config import COMM_MODES, EnvConfig
from auv_marl.env import MultiAUVEnv
from auv_marl.policies import (
    PREDICTIVE_MARGIN,
    ExpertPolicy,
    NominalIETPolicy,
    PotentialFieldPolicy,
)
from auv_marl.rollout import Policy

__all__ = [
    "PolicyContext",
    "PolicyEntry",
    "RandomPolicy",
    "UnknownPolicyError",
    "describe",
    "get",
    "names",
    "register",
]


REPOSITORY = Path(__file__).resolve().parents[1]
"""The checkout's root (baselines/ installs as auv_marl.baselines, editable, from it): the
shipped models of the scratch entries live in its docs/training/scratch/."""


class UnknownPolicyError(KeyError):
    """No policy of that name is registered."""

    def __str__(self) -> str:  # KeyError would quote the whole message
        return str(self.args[0])


@dataclass(frozen=True)
class PolicyContext:
    """What a policy factory may use besides the environment.

    Attributes:
        seed: the episode's seed (a stochastic policy draws from it, so a cell is
            reproducible on its own).
        checkpoint: the loaded learned checkpoint (:class:`baselines.learned.Checkpoint`),
            or None when no learned entry runs.
    """

    seed: int
    checkpoint: Any = None


@dataclass(frozen=True)
class PolicyEntry:
    """One registered policy.

    Attributes:
        name: the registry key (a table row).
        make: ``make(env, context)`` -> a policy: observation dict -> action dict.
        description: one line for ``--help`` and the docs.
        comm_mode: the communication mode the env must use (None: the scenario's).
        shield: wrap the env in :class:`~auv_marl.wrappers.CBFShield`.
        learned: acts from a checkpoint (``--checkpoint``, or its own ``checkpoint``);
            mode and decision interval come from it.
        decision_interval: physics steps per decision (None: the scenario's); set by a
            ``NAME@K`` name.
        checkpoint: a learned entry's own checkpoint (a path; a relative one is taken
            from the repository's root), e.g. a model shipped in docs/training/; None:
            the ``--checkpoint`` given.
    """

    name: str
    make: Callable[[MultiAUVEnv, PolicyContext], Policy]
    description: str
    comm_mode: str | None = None
    shield: bool = False
    learned: bool = False
    decision_interval: int | None = None
    checkpoint: str | None = None

    def checkpoint_path(self, given: str | None) -> str | None:
        """The checkpoint this entry acts from: its own (resolved), else ``given``."""
        if self.checkpoint is None:
            return given
        path = Path(self.checkpoint)
        resolved = path if path.is_absolute() else REPOSITORY / path
        if not resolved.exists():
            raise ValueError(
                f"policy {self.name!r} acts from its shipped model {self.checkpoint}, which is "
                f"not at {resolved}: the scratch models ship in the repository's "
                "docs/training/scratch/ (a checkout, not a wheel)"
            )
        return str(resolved)

    def configure(self, config: EnvConfig, checkpoint: Any = None) -> EnvConfig:
        """The scenario's config as this policy runs it."""
        if self.learned:
            if checkpoint is None:
                raise ValueError(f"policy {self.name!r} needs a checkpoint (--checkpoint PATH)")
            return checkpoint.configure(config)
        if self.comm_mode is not None and self.comm_mode != config.comms.mode:
            comms = dataclasses.replace(config.comms, mode=self.comm_mode)
            config = dataclasses.replace(config, comms=comms)
        if self.decision_interval is not None:
            config = dataclasses.replace(config, decision_interval=self.decision_interval)
        return config


class RandomPolicy:
    """Uniform random actions in ``[-1, 1]^action_dim`` from a seeded generator.

    Args:
        env: the environment (its agents and action size are read).
        seed: the generator's seed.
    """

    def __init__(self, env: MultiAUVEnv, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        self.agents = list(env.possible_agents)
        self.action_dim = env.action_dim

    def __call__(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        actions = self.rng.uniform(-1.0, 1.0, (len(self.agents), self.action_dim))
        return dict(zip(self.agents, actions.astype(np.float32), strict=True))


_REGISTRY: dict[str, PolicyEntry] = {}


def register(
    name: str,
    make: Callable[[MultiAUVEnv, PolicyContext], Policy],
    description: str,
    comm_mode: str | None = None,
    shield: bool = False,
    learned: bool = False,
    checkpoint: str | None = None,
) -> PolicyEntry:
    """Register a policy under ``name`` (see :class:`PolicyEntry`) and return its entry."""
    if not name or not isinstance(name, str) or "," in name or "@" in name:
        raise ValueError(
            f"policy name = {name!r} is invalid: expected a non-empty string, no ',' or '@'"
        )
    if name in _REGISTRY:
        raise ValueError(f"policy {name!r} is already registered")
    if comm_mode is not None and comm_mode not in COMM_MODES:
        raise ValueError(f"comm_mode = {comm_mode!r} is invalid: expected one of {COMM_MODES}")
    if checkpoint is not None and not learned:
        raise ValueError(f"policy {name!r}: a checkpoint is for a learned entry (learned=True)")
    entry = PolicyEntry(
        name, make, description, comm_mode, bool(shield), bool(learned), checkpoint=checkpoint
    )
    _REGISTRY[name] = entry
    return entry


def names() -> list[str]:
    """Registered policy names, in registration order."""
    return list(_REGISTRY)


def get(name: str) -> PolicyEntry:
    """The entry of ``name``.

    ``NAME@K`` is NAME's entry deciding every K physics steps.

    Raises:
        UnknownPolicyError: no such policy; the message lists the registered ones.
        ValueError: a bad ``@K`` (not an integer >= 1, or on a learned entry).
    """
    base, at, interval = name.partition("@")
    if base not in _REGISTRY:
        raise UnknownPolicyError(f"unknown policy {name!r}: expected one of {names()}")
    entry = _REGISTRY[base]
    if not at:
        return entry
    if not (interval.isascii() and interval.isdecimal()) or int(interval) < 1:
        raise ValueError(
            f"policy {name!r}: the decision interval after '@' must be an integer >= 1 "
            "(physics steps)"
        )
    if entry.learned:
        raise ValueError(
            f"policy {name!r}: a learned policy acts at its checkpoint's decision interval"
        )
    canonical = f"{base}@{int(interval)}"  # expert@05 is expert@5
    return dataclasses.replace(entry, name=canonical, decision_interval=int(interval))


def describe() -> dict[str, str]:
    """name -> one-line description."""
    return {name: entry.description for name, entry in _REGISTRY.items()}


def _learned(env: MultiAUVEnv, context: PolicyContext) -> Policy:
    if context.checkpoint is None:
        raise ValueError("a learned policy needs a checkpoint (--checkpoint PATH)")
    policy: Policy = context.checkpoint.policy(env)
    return policy


register("expert", lambda env, _: ExpertPolicy(env), "IET consensus + CBF-QP (the paper)")
register("nominal", lambda env, _: NominalIETPolicy(env), "IET consensus alone, no avoidance")
register(
    "continuous_cbf",
    lambda env, _: ExpertPolicy(env),
    "consensus + CBF-QP, broadcasting at every physics step",
    comm_mode="continuous",
)
register(
    "periodic_cbf",
    lambda env, _: ExpertPolicy(env),
    "consensus + CBF-QP, time-triggered broadcasts every periodic_interval steps in windows",
    comm_mode="periodic",
)
register(
    "apf",
    lambda env, _: PotentialFieldPolicy(env),
    "IET consensus + artificial potential fields, no guarantee",
)
register(
    "predictive_cbf",
    lambda env, _: ExpertPolicy(env, extrapolate=True, broadcast_margin=PREDICTIVE_MARGIN),
    "consensus on extrapolated broadcasts + CBF-QP, broadcasting when the neighbours' "
    "prediction fails (the reference pipeline's teacher)",
    comm_mode="learned",
)
register("random", lambda env, context: RandomPolicy(env, context.seed), "uniform random actions")
register("learned", _learned, "an SB3 or RLlib checkpoint, unshielded", learned=True)
register(
    "learned_shield", _learned, "the checkpoint under the CBF shield", shield=True, learned=True
)
register(
    "ppo_scratch",
    _learned,
    "SB3 PPO from scratch on obstacles_rl_v1, shielded, learned communication (shipped)",
    shield=True,
    learned=True,
    checkpoint="docs/training/scratch/ppo_obstacles/model.zip",
)
register(
    "mappo_scratch",
    _learned,
    "TorchRL MAPPO from scratch on obstacles_rl_v1, shielded, learned communication (shipped)",
    shield=True,
    learned=True,
    checkpoint="docs/training/scratch/mappo_obstacles/policy.pt",
)
