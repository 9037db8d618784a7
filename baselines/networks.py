"""The structured actor of the shipped learned policies: a linear module beside gated MLPs.

A structured control net (Srouji, Zhang and Salakhutdinov, "Structured Control Nets for
Deep Reinforcement Learning", ICML 2018) adds a linear map of the observation to an
MLP's output. Here, with h = MLP(x) (the ``net_arch`` of the actor, tanh) and
g = sigmoid(w . h + c) a learned gate in (0, 1), the actor's mean action is

    mean = A [x, g h, h] + b        (SB3's ``action_net`` on the latent [x, g h, h])

so each row of A can read the observation linearly, the gated features and the plain
ones (``clamp_linear``: the acceleration rows' linear part clamped to the action box
first, :meth:`StructuredPolicy.mean`). With a :class:`TriggerHead` (``trigger_index``:
the observation's ``trigger_threshold`` entry), the latent ends in the head's log ratio
q(x) as well: the event trigger (28) is q > 0.

``training/imitate.py`` fits it in that split: the acceleration rows are the linear map
plus the gated part (the linear part solved by least squares where the teacher's action
is linear in the observation, and the gate trained to open only where the teacher's
CBF-QP changes its action); the broadcast row reads q alone where there is a head (the
head's maps solved by least squares, so that q is the teacher's trigger margin), else
the observation and the plain features (not the gated ones). PPO fine-tuning then
trains every weight. ``StructuredPolicy`` is an SB3 ``ActorCriticPolicy`` (the critic
is SB3's MLP), so ``PPO("...", policy=StructuredPolicy)``, ``PPO.load`` and
``model.predict`` work unchanged; a saved model names this class, so loading one needs
this module importable.
"""

from __future__ import annotations

from typing import Any

import torch
from gymnasium import spaces
from stable_baselines3.common.distributions import DiagGaussianDistribution, Distribution
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import MlpExtractor
from stable_baselines3.common.utils import get_device
from torch import nn

__all__ = [
    "StructuredExtractor",
    "StructuredPolicy",
    "TriggerHead",
    "latent_blocks",
    "trigger_column",
]

TRIGGER_FLOOR = 1e-12
"""Added to both quadratic forms of :class:`TriggerHead` (the units of ||e||^2, SI once
fitted), so that an error of exactly zero (just after a broadcast) gives a finite, very
negative q."""


class TriggerHead(nn.Module):
    """The event trigger (28) as a function of the observation x (feature_dim,):

        q(x) = log(||P x + p||^2 + eps) - log(||N x + n||^2 + w x_thr + eps)

    with P, N (rank, feature_dim) linear maps, w = exp(``log_threshold_weight``) > 0 and
    x_thr the observation's ``trigger_threshold`` entry (index ``threshold_index``). The
    trigger fires where ||e||^2 > beta_1 ||s||^2 + (beta_2 / divisor) exp(-sigma t): with
    P x + p = e, N x + n = sqrt(beta_1) s (both linear in an observation v4) and w the
    entry's scale, q is the trigger's margin log ||e||^2 - log(bound), positive exactly
    where it fires (``training/imitate.py`` solves P, N by least squares). Rotation
    invariant: a norm does not see the heading frame's turn.
    """

    def __init__(self, feature_dim: int, threshold_index: int, rank: int = 10) -> None:
        super().__init__()
        if not 0 <= threshold_index < feature_dim:
            raise ValueError(
                f"trigger_index = {threshold_index!r} is invalid: expected an index in "
                f"[0, {feature_dim})"
            )
        self.threshold_index = threshold_index
        self.error = nn.Linear(feature_dim, rank)
        self.consensus = nn.Linear(feature_dim, rank)
        self.log_threshold_weight = nn.Parameter(torch.zeros(()))

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        """(batch, feature_dim) -> (batch, 1) q."""
        error_sq = torch.sum(self.error(features) ** 2, dim=-1, keepdim=True)
        consensus_sq = torch.sum(self.consensus(features) ** 2, dim=-1, keepdim=True)
        index = self.threshold_index
        threshold = torch.exp(self.log_threshold_weight) * torch.clamp(
            features[:, index : index + 1], min=0.0
        )
        return torch.log(error_sq + TRIGGER_FLOOR) - torch.log(
            consensus_sq + threshold + TRIGGER_FLOOR
        )


class StructuredExtractor(MlpExtractor):
    """SB3's MLP extractor whose actor latent is [x, g h, h] (see the module docstring).

    ``last_gate_logit`` keeps the gate's logit (batch, 1) of the latest actor pass, for
    the gate's own loss in imitation. ``trigger_index`` not None: the latent ends in a
    :class:`TriggerHead`'s q (one more column).
    """

    feature_dim: int
    hidden_dim: int

    def __init__(
        self,
        feature_dim: int,
        net_arch: list[int] | dict[str, list[int]],
        activation_fn: type[nn.Module],
        device: torch.device | str = "auto",
        trigger_index: int | None = None,
    ) -> None:
        super().__init__(feature_dim, net_arch, activation_fn, device)
        self.feature_dim = feature_dim
        self.hidden_dim = self.latent_dim_pi
        self.gate = nn.Linear(self.hidden_dim, 1).to(get_device(device))
        self.trigger = (
            None
            if trigger_index is None
            else TriggerHead(feature_dim, trigger_index).to(get_device(device))
        )
        self.latent_dim_pi = feature_dim + 2 * self.hidden_dim + (self.trigger is not None)
        self.last_gate_logit: torch.Tensor | None = None

    def forward(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.forward_actor(features), self.forward_critic(features)

    def forward_actor(self, features: torch.Tensor) -> torch.Tensor:
        hidden = self.policy_net(features)
        logit = self.gate(hidden)
        self.last_gate_logit = logit
        latent = [features, torch.sigmoid(logit) * hidden, hidden]
        if self.trigger is not None:
            latent.append(self.trigger(features))
        return torch.cat(latent, dim=-1)


class StructuredPolicy(ActorCriticPolicy):
    """SB3's actor-critic policy with :class:`StructuredExtractor` as its extractor.

    Keywords of ``policy_kwargs`` (saved with the model):

    - ``trigger_index``: the observation's ``trigger_threshold`` index, for a
      :class:`TriggerHead`; None (default): none.
    - ``clamp_linear``: the acceleration rows' linear part A_x x + b is clamped to the
      action space's bounds before the gated and plain parts are added (:meth:`mean`):
      where the teacher's action is a box-limited or QP-filtered one and its consensus
      far outside the box, the gated MLP then corrects a bounded action (at most the
      box's width) instead of cancelling a linear part of many u_m. Inside the box the
      clamp changes nothing. False (default): A [x, g h, h] + b as is.
    """

    def __init__(
        self,
        *args: Any,
        trigger_index: int | None = None,
        clamp_linear: bool = False,
        **kwargs: Any,
    ) -> None:
        self.trigger_index = trigger_index  # read by _build_mlp_extractor, in super's init
        self.clamp_linear = bool(clamp_linear)
        super().__init__(*args, **kwargs)
        space = self.action_space
        assert isinstance(space, spaces.Box)
        self._low: torch.Tensor  # the accelerations' bounds (not saved: the space has them)
        self._high: torch.Tensor
        self.register_buffer("_low", torch.as_tensor(space.low[:5]), persistent=False)
        self.register_buffer("_high", torch.as_tensor(space.high[:5]), persistent=False)

    def mean(self, latent_pi: torch.Tensor) -> torch.Tensor:
        """The mean action (batch, action_dim) from the actor latent (see the class)."""
        mean: torch.Tensor = self.action_net(latent_pi)
        if not self.clamp_linear:
            return mean
        extractor = self.mlp_extractor
        assert isinstance(extractor, StructuredExtractor)
        net = self.action_net
        assert isinstance(net, nn.Linear)
        linear = nn.functional.linear(
            latent_pi[:, : extractor.feature_dim],
            net.weight[:5, : extractor.feature_dim],
            net.bias[:5],
        )
        clamped = torch.maximum(torch.minimum(linear, self._high), self._low)
        return torch.cat([mean[:, :5] - linear + clamped, mean[:, 5:]], dim=-1)

    def _get_action_dist_from_latent(self, latent_pi: torch.Tensor) -> Distribution:
        if not self.clamp_linear:  # SB3's own, every distribution it supports
            return super()._get_action_dist_from_latent(latent_pi)
        if not isinstance(self.action_dist, DiagGaussianDistribution):
            raise ValueError(
                "StructuredPolicy(clamp_linear=True) needs SB3's diagonal Gaussian "
                f"(use_sde=False), not {type(self.action_dist).__name__}"
            )
        return self.action_dist.proba_distribution(self.mean(latent_pi), self.log_std)

    def _build_mlp_extractor(self) -> None:
        self.mlp_extractor = StructuredExtractor(
            self.features_dim,
            net_arch=self.net_arch,
            activation_fn=self.activation_fn,
            device=self.device,
            trigger_index=self.trigger_index,
        )

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {
            **super()._get_constructor_parameters(),
            "trigger_index": self.trigger_index,
            "clamp_linear": self.clamp_linear,
        }


def latent_blocks(policy: StructuredPolicy) -> tuple[slice, slice, slice]:
    """The columns of ``policy.action_net.weight`` that read x, g h and h."""
    extractor = policy.mlp_extractor
    assert isinstance(extractor, StructuredExtractor)
    x, hidden = extractor.feature_dim, extractor.hidden_dim
    return slice(0, x), slice(x, x + hidden), slice(x + hidden, x + 2 * hidden)


def trigger_column(policy: StructuredPolicy) -> int | None:
    """The column of ``policy.action_net.weight`` that reads the trigger head's q (None
    without a head)."""
    extractor = policy.mlp_extractor
    assert isinstance(extractor, StructuredExtractor)
    return None if extractor.trigger is None else extractor.feature_dim + 2 * extractor.hidden_dim
