"""Imitate the expert: behaviour cloning, then DAgger, into the policy network train.py uses.

    python training/imitate.py --scenario obstacles_rl --comm-mode learned --rounds 8 \\
        --episodes 12 --epochs 30 --net 128 128 --seed 0 --out runs/imitate

Round 0 rolls out the teacher (acting from each agent's own observation) and records
every agent's (observation, teacher action) at every decision. Each later round rolls
out the current learner under the CBF shield (so its early mistakes do not end the
episodes it learns from), labels every observation it visits with the teacher's
action, adds them to the data and fits again (DAgger: Ross, Gordon & Bagnell 2011, "A
reduction of imitation learning ... to no-regret online learning"). ``--scenario`` may
name several scenarios, comma-separated, of the same observation size and decision
interval: the episodes cycle through them (a scenario listed twice counts twice).

The teacher (``--teacher``): ``predictive`` (default), the expert acting on each held
broadcast's constant-velocity prediction and, in ``learned`` communication mode,
asking for a broadcast when the prediction its neighbours make of it is off by more
than e^(``--teacher-margin``) of the trigger's bound
(``ExpertPolicy(extrapolate=True, broadcast_margin=...)``; observation v2's broadcast
ages make the prediction possible), its own state in the consensus moved
``--teacher-own-share`` of the way to the prediction its neighbours make of it (0: the
true state; ``ExpertPolicy(own_share=...)``); ``paper``, the paper's IET consensus +
CBF-QP with its trigger (28).

The learner is the actor of a PPO model (the network ``train.py`` trains; ``--net`` sets
its hidden layers): by default (``--policy structured``) the structured actor of
:class:`baselines.networks.StructuredPolicy`, a linear module beside a gated MLP (for the
CBF-QP's corrections) and, in learned communication, a trigger head for the broadcast
decision (``--broadcast-head trigger``; ``mlp``: an MLP row); ``--policy mlp`` is SB3's
``MlpPolicy``. On observations v3 and v4 the teacher's consensus is an exact linear
function of the observation wherever its CBF-QP is inactive and its acceleration
unclipped (:func:`linear_regime`); each fit first solves the structured actor's linear
rows there by least squares (:func:`fit_linear`, to float precision) and holds them, and
on v4 its trigger head's two linear maps on every sample (:func:`fit_trigger`: the
teacher's trigger (28) compares their squared norms). The
structured actor ends in a CBF layer (:class:`baselines.networks.BarrierLayer`): its
translational action is projected onto the observed obstacles' rows (77), read from the
observation, so the linear part's consensus meets the obstacles as the teacher's QP
meets them and the gated MLP learns what the layer leaves (the input box, the rows
between AUVs, the sampled-data tightening); on by default for the structured actor
(``--no-barrier-layer``: off). Then Adam fits
the rest: a weighted squared error of the mean action, turned into the world frame, to
the teacher's (``--loss``, :data:`LOSSES`; ``relative`` by default), where a label at
the box's bound +-1 is met by any mean beyond it (:func:`box_error`: the env clips, so
the clipped consensus is a clipped linear function, not one to bend into the box); the
accelerations where the teacher's QP acted weigh ``--qp-weight`` times the others, and
the structured actor's gate is fitted to open there (``--gate-weight``). The policy
sees and acts in ``--frame`` (``heading``, the default: each agent's heading frame,
:class:`auv_marl.observations.HeadingFrame`, so it does not depend on the path's
heading). In ``learned`` communication mode the 6th component's
label is +1 where the teacher asks for a broadcast, else -1 (with
``--soft-broadcast-labels``, tanh of its margin, so that a decision on the edge gets a
label near 0, where PPO's exploration can flip it; measured worse on one seed, so off
by default). ``--labels nominal`` fits the teacher's consensus before its CBF-QP (safety
left entirely to the shield; measured worse under the shield on one seed).
Its log-std
is set to ``--log-std`` (default -2: exploration near the mean, as RL Zoo's
continuous-control settings start), so PPO fine-tuning (``train.py --init``) starts
from the imitated policy rather than from noise 10 times larger than useful actions;
the broadcast component's to ``--broadcast-log-std`` (default -0.5), so that PPO tries
the other choice of a binary decision often enough to learn the broadcast economy.

Writes OUT/model.zip (a PPO model: ``train.py --init``, ``training/evaluate.py`` and
``auv-marl benchmark --checkpoint`` take it), OUT/config.json (the env options, as
train.py writes them, and the imitation settings) and OUT/imitation.json (per round:
samples, training loss (the weighted one, its weights from that round's data: not
comparable across rounds or losses), held-out action error (plain RMS), the learner's
episode metrics under the shield on the evaluation seeds).
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple, cast

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
import torch
from stable_baselines3 import PPO
from torch.nn import functional

import auv_marl
from auv_marl import jsonio
from auv_marl.baselines.networks import (
    StructuredExtractor,
    StructuredPolicy,
    barrier_settings,
    latent_blocks,
    trigger_column,
)
from auv_marl.cli import HelpFormatter
from auv_marl.config import EnvConfig
from auv_marl.observations import OBSERVATION_VERSION, HeadingFrame, ObservationLayout
from auv_marl.policies import PREDICTIVE_MARGIN, ExpertPolicy
from auv_marl.runs import (
    OVERWRITE_HELP,
    RunFolder,
    RunFolderError,
    atomic_path,
    atomic_write_text,
    command_line,
    interrupt_on_signals,
)
from auv_marl.training.common import (
    add_env_arguments,
    build_config,
    check_env_options,
    check_integers,
    check_number,
    evaluate_episodes,
    framed,
    library_versions,
    summarise_episodes,
)
from auv_marl.training.sb3_env import AUVVecEnv
from auv_marl.training.train import EVAL_SEED, TrainOptions

__all__ = [
    "BROADCAST_HEADS",
    "LOSSES",
    "POLICIES",
    "TEACHERS",
    "ImitationOptions",
    "Samples",
    "action_error",
    "box_error",
    "collect",
    "fit",
    "fit_linear",
    "fit_trigger",
    "imitate",
    "linear_regime",
    "loss_weights",
]

LABELS = ("filtered", "nominal")
"""What the accelerations are fitted to: the teacher's action after its CBF-QP (the
learner is to be safe itself), or its consensus before it (safety left to the shield)."""
LOSSES = ("relative", "standardised", "mse")
"""The fit's loss. ``mse``: the plain mean squared error. ``standardised``: each action
component's squared error divided by the variance of its labels (the small accelerations
weigh as much as the broadcast decision's +-1). ``relative``: standardised, and each
sample's acceleration error also divided by ||label||^2 + floor^2 (units of u_m,
``--relative-floor``): the small corrections near consensus, which set the final error,
weigh more than under ``standardised``, the saturated ones of a large transient less."""
BROADCAST_HEADS = ("trigger", "mlp")
"""The structured actor's broadcast decision (learned mode): ``trigger``, a
:class:`baselines.networks.TriggerHead` whose two quadratic forms are solved by least
squares on the teacher's trigger terms (exact for the event trigger (28) on observation
v4), or ``mlp``, its plain features and the observation, fitted to the +-1 labels."""
POLICIES = ("structured", "mlp")
"""The learner's actor: ``structured`` (:class:`baselines.networks.StructuredPolicy`: a
linear module, solved by least squares, beside a gated MLP for the CBF-QP's corrections
and a broadcast head, :data:`BROADCAST_HEADS`) or ``mlp`` (SB3's ``MlpPolicy``)."""
BOX_TOLERANCE = 1e-6
"""A label within this of +-1 is taken as clipped by the box (:func:`box_error`)."""
VARIANCE_FLOOR = 1e-6
"""The variance (units of u_m^2) below which a label component is weighted as if it
varied by 0.1 % of u_m (``standardised`` and ``relative``)."""
TEACHERS = ("predictive", "paper")
"""``paper``: the paper's controller; ``predictive``: the same with every held broadcast
extrapolated and, in learned mode, a trigger on the neighbours' prediction error shifted
by ``--teacher-margin`` (``ExpertPolicy(extrapolate=True, broadcast_margin=...,
own_share=...)``)."""


@dataclass(frozen=True)
class ImitationOptions:
    """Every option of an imitation run (see ``--help``)."""

    scenario: str = "obstacles_rl"
    comm_mode: str = "event"
    decision_interval: int | None = None
    rounds: int = 3
    episodes: int = 8
    epochs: int = 30
    batch_size: int = 256
    learning_rate: float = 1e-3
    net: tuple[int, ...] = (64, 64)
    policy: str = "structured"
    broadcast_head: str = "trigger"
    clamp_linear: bool = False
    barrier_layer: bool | None = None
    log_std: float = -2.0
    broadcast_log_std: float = -0.5
    soft_broadcast_labels: bool = False
    frame: str = "heading"
    teacher: str = "predictive"
    teacher_margin: float = PREDICTIVE_MARGIN
    teacher_own_share: float = 0.0
    labels: str = "filtered"
    qp_weight: float = 1.0
    gate_weight: float = 0.1
    loss: str = "relative"
    relative_floor: float = 0.1
    absolute_share: float = 0.0
    seed: int = 0
    eval_episodes: int = 5
    out: str = "runs/imitate"
    overwrite: bool = False

    def __post_init__(self) -> None:
        for scenario in self.scenarios:
            check_env_options(scenario, self.comm_mode, self.decision_interval, self.frame)
        if len(self.scenarios) > 1:
            shapes = {}
            for name, config in zip(self.scenarios, self.configs, strict=True):
                env = auv_marl.parallel_env(config=config)
                shapes[name] = (env.observation_space(env.possible_agents[0]).shape,
                                config.decision_interval, config.position_scale,
                                config.velocity_scale)  # fmt: skip
            if len(set(shapes.values())) > 1:
                raise ValueError(
                    f"--scenario {self.scenario!r}: the scenarios differ in observation size, "
                    f"decision interval or observation scales ({shapes}); one policy needs "
                    "the same of each"
                )
        check_integers(
            self, {"rounds": 0, "episodes": 1, "epochs": 1, "batch_size": 1, "eval_episodes": 0}
        )
        if not (isinstance(self.learning_rate, float) and 0 < self.learning_rate < 1):
            raise ValueError(
                f"--learning-rate {self.learning_rate!r} is invalid: expected a value in (0, 1)"
            )
        if (self.rounds + 1) * self.episodes > 1000:
            raise ValueError(
                f"--rounds {self.rounds} --episodes {self.episodes}: at most 1000 episodes "
                "per run (its seeds are seed * 1000 + 0 .. 999)"
            )
        if (
            isinstance(self.seed, bool)
            or not isinstance(self.seed, int)
            or not (self.seed >= 0 and (self.seed + 1) * 1000 <= EVAL_SEED)
        ):
            raise ValueError(
                f"--seed {self.seed!r} is invalid: expected an integer in 0 .. "
                f"{EVAL_SEED // 1000 - 1} (training seeds stay below the evaluation seeds)"
            )
        if not self.net or any(isinstance(w, bool) or int(w) != w or w < 1 for w in self.net):
            raise ValueError(f"--net {list(self.net)} is invalid: expected widths >= 1")
        if self.policy not in POLICIES:
            raise ValueError(f"--policy {self.policy!r} is invalid: expected one of {POLICIES}")
        check_number("--qp-weight", self.qp_weight, 0, 100)
        check_number("--gate-weight", self.gate_weight, 0, 100)
        if self.policy != "structured" and self.gate_weight != ImitationOptions.gate_weight:
            raise ValueError(
                f"--gate-weight {self.gate_weight!r}: it weighs the structured actor's gate, "
                f"not --policy {self.policy!r}'s"
            )
        if self.broadcast_head not in BROADCAST_HEADS:
            raise ValueError(
                f"--broadcast-head {self.broadcast_head!r} is invalid: expected one of "
                f"{BROADCAST_HEADS}"
            )
        if self.policy != "structured" and self.broadcast_head != ImitationOptions.broadcast_head:
            raise ValueError(
                f"--broadcast-head {self.broadcast_head!r}: it is the structured actor's, "
                f"not --policy {self.policy!r}'s"
            )
        if self.clamp_linear and self.policy != "structured":
            raise ValueError(
                f"--clamp-linear: it clamps the structured actor's linear part, not --policy "
                f"{self.policy!r}'s"
            )
        if self.barrier_layer is not None and not isinstance(self.barrier_layer, bool):
            raise ValueError(
                f"--barrier-layer {self.barrier_layer!r} is invalid: expected True, False or "
                "None (the structured actor's default: on)"
            )
        if self.barrier_layer and self.policy != "structured":
            raise ValueError(
                "--barrier-layer: it ends the structured actor: expected --policy structured, "
                f"got --policy {self.policy!r}"
            )
        if self.uses_barrier_layer:
            cbfs = {(c.dynamics.u_max, c.cbf.alpha) for c in self.configs}
            if len(cbfs) > 1:
                raise ValueError(
                    f"--barrier-layer with --scenario {self.scenario!r}: the scenarios differ "
                    f"in (u_max, alpha) ({sorted(cbfs)}); one layer needs the same of each"
                )
        if (
            self.soft_broadcast_labels
            and self.policy == "structured"
            and (self.broadcast_head == "trigger")
        ):
            raise ValueError(
                "--soft-broadcast-labels: the trigger head is solved from the teacher's "
                "trigger terms, not fitted to labels; add --broadcast-head mlp"
            )
        if self.labels not in LABELS:
            raise ValueError(f"--labels {self.labels!r} is invalid: expected one of {LABELS}")
        if self.loss not in LOSSES:
            raise ValueError(f"--loss {self.loss!r} is invalid: expected one of {LOSSES}")
        check_number("--relative-floor", self.relative_floor, 0, 10, low_open=True)
        if self.loss != "relative" and (
            self.relative_floor != ImitationOptions.relative_floor
            or self.absolute_share != ImitationOptions.absolute_share
        ):
            raise ValueError(
                f"--relative-floor {self.relative_floor!r} / --absolute-share "
                f"{self.absolute_share!r}: these shape --loss relative only, not "
                f"--loss {self.loss!r}"
            )
        check_number("--absolute-share", self.absolute_share, 0, 1)
        if self.teacher not in TEACHERS:
            raise ValueError(f"--teacher {self.teacher!r} is invalid: expected one of {TEACHERS}")
        check_number("--teacher-margin", self.teacher_margin, -20, 20)
        own = self.teacher_own_share
        check_number("--teacher-own-share", own, 0, 1)
        if own and self.teacher != "predictive":
            raise ValueError(
                f"--teacher-own-share {own!r} is invalid with --teacher {self.teacher}: "
                "expected 0 (it moves the predictive teacher's own state)"
            )
        for name in ("log_std", "broadcast_log_std"):
            value = getattr(self, name)
            if not -10 <= value <= 2:
                flag = "--" + name.replace("_", "-")
                raise ValueError(f"{flag} {value!r} is invalid: expected a value in [-10, 2]")

    @property
    def uses_barrier_layer(self) -> bool:
        """Whether the learner ends in the CBF layer: ``--barrier-layer`` as given, else
        (None) for the structured actor."""
        if self.barrier_layer is None:
            return self.policy == "structured"
        return self.barrier_layer

    def training_seeds(self, round_: int) -> list[int]:
        """The episodes' seeds of round ``round_``: seed * 1000 + ..., so that runs of
        different ``--seed`` never share one and none reaches the evaluation seeds."""
        first = self.seed * 1000 + round_ * self.episodes
        return list(range(first, first + self.episodes))

    @property
    def scenarios(self) -> tuple[str, ...]:
        """``--scenario``'s names (comma-separated: the rounds' episodes cycle through them)."""
        return tuple(name.strip() for name in self.scenario.split(","))

    @property
    def env_config(self) -> EnvConfig:
        """The first scenario's config (the evaluations' and the model's spaces')."""
        return build_config(self.scenarios[0], self.comm_mode, self.decision_interval)

    @functools.cached_property
    def layout(self) -> ObservationLayout:
        """The first scenario's observation layout (the model's; every scenario shares its
        size and scales), built once."""
        return auv_marl.parallel_env(config=self.env_config).observation_layout

    @property
    def configs(self) -> list[EnvConfig]:
        return [
            build_config(name, self.comm_mode, self.decision_interval) for name in self.scenarios
        ]

    def make_teacher(self, env: Any) -> ExpertPolicy:
        """The expert that labels: the paper's controller, or the predictive one with
        its broadcast margin (:class:`~auv_marl.policies.ExpertPolicy`)."""
        if self.teacher == "paper":
            return ExpertPolicy(env)
        return ExpertPolicy(
            env,
            broadcast_margin=self.teacher_margin,
            extrapolate=True,
            own_share=self.teacher_own_share,
        )


def new_model(options: ImitationOptions) -> PPO:
    """The PPO model whose actor is imitated (its critic is left to train.py's PPO)."""
    env = AUVVecEnv(options.env_config, copies=1, frame=options.frame)
    policy_kwargs: dict[str, Any] = {"net_arch": list(options.net), "log_std_init": options.log_std}
    policy: type[StructuredPolicy] | str = (
        StructuredPolicy if options.policy == "structured" else "MlpPolicy"
    )
    if options.clamp_linear:
        policy_kwargs["clamp_linear"] = True
    if options.uses_barrier_layer:
        policy_kwargs["barrier"] = barrier_settings(options.layout, options.env_config)
    if uses_trigger_head(options, env.action_space.shape[0]):
        policy_kwargs["trigger_index"] = options.layout["trigger_threshold"].start
    model = PPO(policy, env, seed=options.seed, policy_kwargs=policy_kwargs, device="cpu")
    if env.action_space.shape[0] == 6:  # learned mode: explore the broadcast decision more
        with torch.no_grad():
            model.policy.log_std[5] = options.broadcast_log_std
    return model


def uses_trigger_head(options: ImitationOptions, action_dim: int) -> bool:
    """Whether the learner's broadcast row is a trigger head (structured, learned mode)."""
    return (
        options.policy == "structured" and options.broadcast_head == "trigger" and (action_dim == 6)
    )


def _mean_action(model: PPO, obs: torch.Tensor) -> torch.Tensor:
    """The policy's mean action (before the action space's clipping), differentiable."""
    policy = model.policy
    features = cast(torch.Tensor, policy.extract_features(obs, policy.pi_features_extractor))
    latent_pi = policy.mlp_extractor.forward_actor(features)
    if isinstance(policy, StructuredPolicy):
        return policy.mean(latent_pi)
    mean: torch.Tensor = policy.action_net(latent_pi)
    return mean


class Samples(NamedTuple):
    """Imitation data: what the learner saw and what the teacher did.

    Attributes:
        observations: (samples, size) float32, in the learner's frame (``--frame``).
        labels: (samples, action_dim) float32, the teacher's actions in the world frame
            (accelerations in units of u_m, clipped to the box [-1, 1] as the env clips).
        yaw: (samples,) float32, the heading psi_i (rad) that turns a frame action into
            the world's (0 in ``--frame world``).
        qp_active: (samples,) bool, where the label is not the teacher's consensus: its
            CBF-QP (or its input box) changed the translational acceleration (never with
            ``--labels nominal``, whose labels are the consensus).
        trigger_error, trigger_consensus: (samples, 10) float64, the teacher's trigger
            terms e_i and sqrt(beta_1) s_i in the world frame, SI
            (:attr:`~auv_marl.policies.ExpertPolicy.trigger_terms`): (28) fires where
            ||e_i||^2 > beta_1 ||s_i||^2 + the observation's ``trigger_threshold``.
    """

    observations: np.ndarray
    labels: np.ndarray
    yaw: np.ndarray
    qp_active: np.ndarray
    trigger_error: np.ndarray
    trigger_consensus: np.ndarray

    @staticmethod
    def join(parts: list[Samples]) -> Samples:
        return Samples(*(np.concatenate(column) for column in zip(*parts, strict=True)))


def collect(
    options: ImitationOptions, model: PPO | None, seeds: list[int], first_only: bool = False
) -> Samples:
    """Every agent's observation at every decision of one episode per seed, with the
    teacher's action for it (:class:`Samples`).

    ``model`` None: the expert acts (behaviour cloning data). Otherwise the learner acts
    (deterministically), under the CBF shield, and the expert labels what it visits.
    The episode of seed s runs scenario s mod (the number of scenarios), so consecutive
    seeds cycle through them (``first_only``: every episode the first scenario).
    """
    configs = options.configs
    observations, labels, yaws, active = [], [], [], []
    errors, consensus = [], []
    for seed in seeds:
        config = configs[0 if first_only else seed % len(configs)]
        env = auv_marl.parallel_env(config=config, shield=model is not None)
        expert = options.make_teacher(env)
        root_beta1 = math.sqrt(config.comms.beta1)
        heading = HeadingFrame(env.observation_layout) if options.frame == "heading" else None
        agents = env.possible_agents
        obs, _ = env.reset(seed=seed)
        while env.agents:
            stacked = np.stack([obs[a] for a in agents])
            expert_action = expert.act(stacked)
            seen = stacked if heading is None else heading.observe(stacked)
            observations.append(seen)
            nominal = expert.nominal_action
            label = expert_action.copy()
            if options.labels == "nominal":  # the label is the consensus itself
                label[:, :5] = nominal
                active.append(np.zeros(len(agents), dtype=bool))
            else:
                changed = np.linalg.norm(expert_action[:, :3] - nominal[:, :3], axis=1) > 1e-4
                active.append(changed)
            if label.shape[1] == 6 and options.soft_broadcast_labels:  # (its sign acts)
                label[:, 5] = np.tanh(expert.trigger_margin - expert.broadcast_margin)
            labels.append(label)
            error, total, _ = expert.trigger_terms
            errors.append(error)
            consensus.append(root_beta1 * total)
            yaws.append(np.zeros(len(agents)) if heading is None else heading.yaw(stacked))
            if model is None:
                action = expert_action
            else:
                action = model.policy.predict(seen, deterministic=True)[0]
                if heading is not None:
                    action = heading.to_world(action, stacked)
            obs, *_ = env.step(dict(zip(agents, action, strict=True)))
    return Samples(
        np.concatenate(observations),
        np.concatenate(labels).astype(np.float32),
        np.concatenate(yaws).astype(np.float32),
        np.concatenate(active),
        np.concatenate(errors),
        np.concatenate(consensus),
    )


def _to_world(mean: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """Frame actions (batch, dim) turned by psi into the world's (the horizontal pair)."""
    cos, sin = torch.cos(yaw), torch.sin(yaw)
    x, y = mean[:, 0], mean[:, 1]
    return torch.cat([(cos * x - sin * y)[:, None], (sin * x + cos * y)[:, None], mean[:, 2:]], 1)


def box_error(mean: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """World-frame mean minus label, with no error beyond a label at the box's bound: the
    env clips an action to [-1, 1], so a label of +1 is met by any mean >= 1. The
    teacher's clipped consensus is then the clip of a linear function, and the fit can
    find that function instead of bending it into the box (docs/training.md, "The
    structured policy")."""
    error = mean - labels
    error = torch.where(labels >= 1.0 - BOX_TOLERANCE, torch.clamp(error, max=0.0), error)
    return torch.where(labels <= -1.0 + BOX_TOLERANCE, torch.clamp(error, min=0.0), error)


def action_error(model: PPO, samples: Samples) -> float:
    """Root-mean-square difference of the learner's world action (its mean, turned into
    the world frame and clipped to the box) and the labels."""
    with torch.no_grad():
        mean = _mean_action(model, torch.as_tensor(samples.observations))
        world = torch.clamp(_to_world(mean, torch.as_tensor(samples.yaw)), -1.0, 1.0)
    return float(torch.sqrt(torch.mean((world - torch.as_tensor(samples.labels)) ** 2)))


def linear_regime(samples: Samples) -> np.ndarray:
    """(samples,) bool: where the teacher's accelerations are its consensus, unclipped
    (its CBF-QP inactive, every component strictly inside the box): there they are a
    linear function of the v3 observation (:mod:`auv_marl.observations`)."""
    inside = (np.abs(samples.labels[:, :5]) < 1.0 - BOX_TOLERANCE).all(axis=1)
    return inside & ~samples.qp_active


def fit_linear(model: PPO, samples: Samples) -> dict[str, float]:
    """Solve the structured actor's linear acceleration rows by least squares on the
    :func:`linear_regime` samples (in the learner's frame), zero the blocks that the
    split leaves out (the accelerations do not read the ungated features, the broadcast
    does not read the gated ones; :mod:`baselines.networks`), and return the fit's
    sample count, RMS residual (units of u_m), rank and column count."""
    policy = model.policy
    assert isinstance(policy, StructuredPolicy)
    x_block, gated, plain = latent_blocks(policy)
    keep = linear_regime(samples)
    frame = HeadingFrame.rotate(samples.labels[keep, :5], -samples.yaw[keep])  # world -> frame
    design = np.c_[samples.observations[keep].astype(float), np.ones(keep.sum())]
    if len(design) == 0:
        return {"linear_samples": 0, "linear_rms": float("nan"), "linear_rank": 0,
                "linear_columns": int(design.shape[1])}  # fmt: skip
    coefficients, _, rank, _ = np.linalg.lstsq(design, frame, rcond=None)
    residual = design @ coefficients - frame
    net = policy.action_net
    with torch.no_grad():
        net.weight[:5, x_block] = torch.as_tensor(coefficients[:-1].T, dtype=net.weight.dtype)
        net.bias[:5] = torch.as_tensor(coefficients[-1], dtype=net.bias.dtype)
        net.weight[:5, plain] = 0.0
        net.weight[5:, gated] = 0.0
    # rank < columns: some slots are exact combinations of others in these data (the
    # min-norm solution splits their weight), e.g. a constant slot or a graph whose every
    # follower enters the consensus as often; the figure is recorded in imitation.json
    return {
        "linear_samples": int(keep.sum()),
        "linear_rms": float(np.sqrt(np.mean(residual**2))),
        "linear_rank": int(rank),
        "linear_columns": int(design.shape[1]),
    }


def fit_trigger(model: PPO, samples: Samples, options: ImitationOptions) -> dict[str, float]:
    """Solve the trigger head (:class:`baselines.networks.TriggerHead`) by least squares:
    P x + p to the teacher's error e_i and N x + n to sqrt(beta_1) s_i (both turned into
    the learner's frame; a norm does not see the turn), the threshold weight to the
    ``trigger_threshold`` entry's scale; the broadcast row reads q alone, with the bias
    minus the teacher's margin, so that it asks where the teacher does (and the
    acceleration rows do not read q). Returns the
    fits' RMS residuals (SI) and the fraction of the samples whose decision the head
    reproduces."""
    policy = model.policy
    extractor = policy.mlp_extractor
    assert isinstance(extractor, StructuredExtractor) and extractor.trigger is not None
    head = extractor.trigger
    design = np.c_[samples.observations.astype(float), np.ones(len(samples.observations))]
    figures: dict[str, float] = {}
    for name, target, linear in (
        ("trigger_error", samples.trigger_error, head.error),
        ("trigger_consensus", samples.trigger_consensus, head.consensus),
    ):
        frame = np.concatenate(
            [HeadingFrame.rotate(part, -samples.yaw) for part in (target[:, :5], target[:, 5:])],
            axis=1,
        )
        coefficients, *_ = np.linalg.lstsq(design, frame, rcond=None)
        figures[f"{name}_rms"] = float(np.sqrt(np.mean((design @ coefficients - frame) ** 2)))
        with torch.no_grad():
            linear.weight[:] = torch.as_tensor(coefficients[:-1].T, dtype=linear.weight.dtype)
            linear.bias[:] = torch.as_tensor(coefficients[-1], dtype=linear.bias.dtype)
    scale = float(options.layout["trigger_threshold"].scale[0])
    net, column = cast(torch.nn.Linear, policy.action_net), trigger_column(policy)
    with torch.no_grad():
        head.log_threshold_weight.fill_(math.log(scale))
        net.weight[5:] = 0.0
        net.weight[:5, column] = 0.0  # the accelerations do not read q
        net.weight[5, column] = 1.0
        net.bias[5] = 0.0 if options.teacher == "paper" else -options.teacher_margin
        mean = _mean_action(model, torch.as_tensor(samples.observations))[:, 5].numpy()
    figures["trigger_agreement"] = float(np.mean((mean > 0) == (samples.labels[:, 5] > 0)))
    return figures


def _freeze_split(model: PPO) -> None:
    """Zero the gradients of what :func:`fit_linear` solved or left out (Adam then leaves
    those weights where they are)."""
    net = cast(torch.nn.Linear, model.policy.action_net)
    x_block, gated, plain = latent_blocks(model.policy)
    if net.weight.grad is not None:
        net.weight.grad[:5, x_block] = 0.0
        net.weight.grad[:5, plain] = 0.0
        net.weight.grad[5:, gated] = 0.0
    if net.bias.grad is not None:
        net.bias.grad[:5] = 0.0
    column = trigger_column(model.policy)
    if column is not None:  # the broadcast row reads q alone, the accelerations never: held
        if net.weight.grad is not None:
            net.weight.grad[5:] = 0.0
            net.weight.grad[:5, column] = 0.0
        if net.bias.grad is not None:
            net.bias.grad[5:] = 0.0


def loss_weights(
    labels: torch.Tensor, loss: str, floor: float, absolute_share: float = 0.0
) -> torch.Tensor:
    """Per sample and component, the weight of its squared error in the fit (see
    :data:`LOSSES`): (samples, action_dim) from the labels (samples, action_dim), the
    first five columns accelerations in units of u_m. ``relative``'s sample factors are
    scaled to mean 1, so its mean weight per component is ``standardised``'s."""
    weights = torch.ones_like(labels)
    if loss == "mse":
        return weights
    # Each component's own spread: the attitude accelerations (variance about 1e-4 on
    # consensus_rl) get weights near 1e4, their errors being as small. The floor keeps a
    # constant component's weight finite (a spread of 0.1 % of u_m).
    weights = weights / torch.clamp(labels.var(dim=0, keepdim=True), min=VARIANCE_FLOOR)
    if loss == "relative":
        factor = 1.0 / (torch.sum(labels[:, :5] ** 2, dim=1, keepdim=True) + floor**2)
        factor = (1.0 - absolute_share) * factor / factor.mean() + absolute_share
        weights[:, :5] *= factor
    return weights


def fit(model: PPO, samples: Samples, options: ImitationOptions) -> dict[str, float]:
    """Fit the actor's mean to the labels: minibatch weighted squared :func:`box_error`
    in the world frame (Adam), the weights of :func:`loss_weights` for ``--loss``, the
    accelerations where the teacher's CBF-QP acted times ``--qp-weight``. The structured
    policy's linear rows are solved first (:func:`fit_linear`) and held; its gate is
    also fitted (logistic loss times ``--gate-weight``) to open where the QP acted.
    Returns the final epoch's loss (the weighted one) and, structured, the linear fit's
    figures."""
    generator = torch.Generator().manual_seed(options.seed)
    policy = model.policy
    structured = isinstance(policy, StructuredPolicy)
    figures: dict[str, float] = fit_linear(model, samples) if structured else {}
    if structured and trigger_column(policy) is not None:
        figures.update(fit_trigger(model, samples, options))
    actor = [
        *policy.pi_features_extractor.parameters(),
        *policy.mlp_extractor.policy_net.parameters(),
        *policy.action_net.parameters(),
    ]
    if structured:
        actor += list(cast(torch.nn.Module, policy.mlp_extractor.gate).parameters())
    optimiser = torch.optim.Adam(actor, lr=options.learning_rate)
    x, y = torch.as_tensor(samples.observations), torch.as_tensor(samples.labels)
    yaw = torch.as_tensor(samples.yaw)
    qp_active = torch.as_tensor(samples.qp_active)
    weights = loss_weights(y, options.loss, options.relative_floor, options.absolute_share)
    weights[qp_active, :5] *= options.qp_weight
    gate_target = qp_active.to(torch.float32)
    loss_value = float("nan")
    for _ in range(options.epochs):
        order = torch.randperm(len(x), generator=generator)
        total = 0.0
        for start in range(0, len(x), options.batch_size):
            batch = order[start : start + options.batch_size]
            world = _to_world(_mean_action(model, x[batch]), yaw[batch])
            loss = torch.mean(weights[batch] * box_error(world, y[batch]) ** 2)
            if structured:
                logit = cast(torch.Tensor, policy.mlp_extractor.last_gate_logit)[:, 0]
                loss = loss + options.gate_weight * functional.binary_cross_entropy_with_logits(
                    logit, gate_target[batch]
                )
            optimiser.zero_grad()
            loss.backward()
            if structured:
                _freeze_split(model)
            optimiser.step()
            total += float(loss.detach()) * len(batch)
        loss_value = total / len(x)
    return {"loss": loss_value, **figures}


def imitate(options: ImitationOptions, command: str | None = None) -> Path:
    """Run behaviour cloning and the DAgger rounds; save and return OUT/model.zip.

    OUT is a run folder (refused if not empty, unless ``options.overwrite``;
    auv_marl.runs); OUT/model.zip and OUT/config.json are written together at the end,
    OUT/imitation.json (the rounds so far) after each round, each atomically.
    """
    out = Path(options.out)
    folder = RunFolder(
        out,
        command or command_line("python training/imitate.py", None),
        overwrite=options.overwrite,
        seeds=[options.seed],
        settings={"scenarios": list(options.scenarios), "teacher": options.teacher},
    ).start()
    with folder:
        return _imitate(options, out)


def _imitate(options: ImitationOptions, out: Path) -> Path:
    torch.manual_seed(options.seed)
    model = new_model(options)
    # an expert episode never trained on, of the first scenario
    held_out = collect(options, None, [EVAL_SEED + 500], first_only=True)
    history: list[dict[str, Any]] = []
    data: Samples | None = None
    for round_ in range(options.rounds + 1):
        start = time.perf_counter()
        seeds = options.training_seeds(round_)
        new = collect(options, None if round_ == 0 else model, seeds)
        data = new if data is None else Samples.join([data, new])
        figures = fit(model, data, options)
        row: dict[str, Any] = {
            "round": round_,
            "samples": len(data.observations),
            **figures,
            "held_out_action_error": action_error(model, held_out),
            "seconds": 0.0,
        }
        if options.eval_episodes:

            def predict(obs: np.ndarray) -> np.ndarray:
                return model.policy.predict(obs, deterministic=True)[0]

            act = framed(predict, options.frame, options.env_config)
            episodes = evaluate_episodes(
                act, options.env_config, options.eval_episodes, EVAL_SEED, shield=True
            )
            row.update({f"eval_{k}": v for k, v in summarise_episodes(episodes).items()})
        row["seconds"] = time.perf_counter() - start
        history.append(row)
        print(
            f"round {round_}: {row['samples']} samples, loss {row['loss']:.4f}, held-out action "
            f"error {row['held_out_action_error']:.4f}"
            + (
                f", shielded final error {row['eval_final_error']:.2f} m"
                if options.eval_episodes
                else ""
            ),
            flush=True,
        )
        atomic_write_text(out / "imitation.json", jsonio.dumps(history))
    path = out / "model.zip"
    with atomic_path(path) as temporary:
        model.save(temporary)
    env_options = TrainOptions(
        algo="ppo",
        scenario=options.scenarios[0],
        comm_mode=options.comm_mode,
        decision_interval=options.decision_interval,
        shield=True,
        seed=options.seed,
        out=options.out,
        frame=options.frame,
    )
    atomic_write_text(
        out / "config.json",
        jsonio.dumps(
            {
                "options": dataclasses.asdict(env_options),
                "imitation": dataclasses.asdict(options),
                "observation_version": OBSERVATION_VERSION,
                "observation_slot_order": options.env_config.obstacles.slot_order,
                "env_config": repr(options.env_config),
                "versions": library_versions(),
            }
        ),
    )
    return path


def parse(argv: list[str] | None = None) -> ImitationOptions:
    defaults = ImitationOptions()
    parser = argparse.ArgumentParser(
        prog="imitate.py",
        description="Behaviour cloning and DAgger from the expert into SB3's PPO policy.",
        formatter_class=HelpFormatter,
    )
    parser.add_argument(
        "--scenario",
        default=defaults.scenario,
        help="an auv-marl scenario, or several, comma-separated (the episodes cycle through "
        "them; the first is evaluated on)",
    )
    add_env_arguments(parser, defaults)
    parser.add_argument(
        "--rounds", type=int, default=defaults.rounds, help="DAgger rounds after cloning"
    )
    parser.add_argument(
        "--episodes", type=int, default=defaults.episodes, help="episodes collected per round"
    )
    parser.add_argument("--epochs", type=int, default=defaults.epochs, help="epochs per fit")
    parser.add_argument("--batch-size", type=int, default=defaults.batch_size, help="minibatch")
    parser.add_argument(
        "--learning-rate", type=float, default=defaults.learning_rate, help="Adam's step size"
    )
    parser.add_argument(
        "--net", type=int, nargs="+", default=list(defaults.net), help="hidden layer widths"
    )
    parser.add_argument(
        "--policy",
        default=defaults.policy,
        help=f"the actor, one of {POLICIES}: structured is a linear module (solved by least "
        "squares) beside gated MLPs (baselines/networks.py), mlp SB3's MlpPolicy",
    )
    parser.add_argument(
        "--clamp-linear",
        action="store_true",
        help="structured actor: clamp its acceleration rows' linear part to the action box "
        "before the gated MLP's correction (StructuredPolicy(clamp_linear=True); measured "
        "worse, docs/training.md)",
    )
    parser.add_argument(
        "--barrier-layer",
        action=argparse.BooleanOptionalAction,
        default=defaults.barrier_layer,
        help="structured actor: end it in a CBF layer that projects its translational "
        "action onto the observed obstacles' rows (77) (baselines.networks.BarrierLayer; "
        "default: on for --policy structured)",
    )
    parser.add_argument(
        "--broadcast-head",
        default=defaults.broadcast_head,
        help=f"structured actor, learned mode: its broadcast decision, one of "
        f"{BROADCAST_HEADS}: trigger is the event trigger's ratio of quadratic forms, "
        "solved by least squares; mlp reads the plain features",
    )
    parser.add_argument(
        "--log-std", type=float, default=defaults.log_std, help="the policy's initial log-std"
    )
    parser.add_argument(
        "--broadcast-log-std",
        type=float,
        default=defaults.broadcast_log_std,
        help="learned mode: the log-std of the broadcast component (a binary decision, "
        "explored more than the accelerations)",
    )
    parser.add_argument(
        "--soft-broadcast-labels",
        action=argparse.BooleanOptionalAction,
        default=defaults.soft_broadcast_labels,
        help="learned mode: label the broadcast decision with tanh(ExpertPolicy.trigger_margin) "
        "instead of +-1",
    )
    parser.add_argument(
        "--teacher", default=defaults.teacher, help=f"the expert that labels: one of {TEACHERS}"
    )
    parser.add_argument(
        "--teacher-margin",
        type=float,
        default=defaults.teacher_margin,
        help="predictive teacher, learned mode: ask for a broadcast where the trigger margin "
        "log ||e||^2 - log(bound) exceeds this, in [-20, 20] (below 0: more often than (28) "
        "alone)",
    )
    parser.add_argument(
        "--teacher-own-share",
        type=float,
        default=defaults.teacher_own_share,
        help="predictive teacher: the own state its consensus compares with the neighbours' "
        "predictions, moved this share of the way from the true state to the prediction the "
        "neighbours make of it (0: the true state; 1: symmetric), in [0, 1]",
    )
    parser.add_argument(
        "--labels",
        default=defaults.labels,
        help=f"one of {LABELS}: fit the teacher's accelerations after its CBF-QP, or its "
        "consensus before it (then the shield is what keeps the learner safe)",
    )
    parser.add_argument(
        "--qp-weight",
        type=float,
        default=defaults.qp_weight,
        help="the weight, in [0, 100], of the accelerations where the teacher's CBF-QP "
        "changed its action (relative to the others)",
    )
    parser.add_argument(
        "--gate-weight",
        type=float,
        default=defaults.gate_weight,
        help="--policy structured: the weight, in [0, 100], of the gate's logistic loss (it "
        "learns to open where the teacher's CBF-QP acts)",
    )
    parser.add_argument(
        "--loss",
        default=defaults.loss,
        help=f"one of {LOSSES}: standardised divides each action component's squared error "
        "by its labels' variance (the accelerations, 0.04-0.2 of u_m, weigh as much as the "
        "broadcast's +-1); relative also divides each sample's acceleration error by "
        "||a*||^2 + floor^2 (the small corrections near consensus weigh more); mse does "
        "neither",
    )
    parser.add_argument(
        "--relative-floor",
        type=float,
        default=defaults.relative_floor,
        help="--loss relative: a sample's acceleration error is divided by ||label||^2 + "
        "floor^2 (label in units of u_m), in (0, 10]",
    )
    parser.add_argument(
        "--absolute-share",
        type=float,
        default=defaults.absolute_share,
        help="--loss relative: the share in [0, 1] of each acceleration weight that is "
        "standardised's (absolute) rather than relative",
    )
    parser.add_argument("--seed", type=int, default=defaults.seed, help="seed of data and fit")
    parser.add_argument(
        "--eval-episodes",
        type=int,
        default=defaults.eval_episodes,
        help="shielded evaluation episodes after each round (0: none)",
    )
    parser.add_argument("--out", default=defaults.out, help="output folder")
    parser.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    args = vars(parser.parse_args(argv))
    args["net"] = tuple(args["net"])
    return ImitationOptions(**args)


def main(argv: list[str] | None = None) -> int:
    interrupt_on_signals()  # SIGTERM too: the manifest says interrupted
    try:
        options = parse(argv)
    except ValueError as err:
        print(f"imitate.py: error: {err}", file=sys.stderr)
        return 2
    try:
        path = imitate(options, command_line("python training/imitate.py", argv))
    except RunFolderError as err:  # a non-empty --out
        print(f"imitate.py: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"imitate.py: interrupted; {options.out}/manifest.json says so", file=sys.stderr)
        return 130
    print(f"saved {path} and {path.parent / 'config.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
