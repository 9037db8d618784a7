"""The structured actor of the shipped learned policies: a linear module beside gated MLPs.

A structured control net (Srouji, Zhang and Salakhutdinov, "Structured Control Nets for
Deep Reinforcement Learning", ICML 2018) adds a linear map of the observation to an
MLP's output. Here, with h = MLP(x) (the ``net_arch`` of the actor, tanh) and
g = sigmoid(w . h + c) a learned gate in (0, 1), the actor's mean action is

    mean = A [x, g h, h] + b        (SB3's ``action_net`` on the latent [x, g h, h])

so each row of A can read the observation linearly, the gated features and the plain
ones. ``training/imitate.py`` fits it in that split: the acceleration rows are the
linear map plus the gated part (the linear part solved by least squares where the
teacher's action is linear in the observation, observation v3, and the gate trained
to open only where the teacher's CBF-QP changes its action), the broadcast row reads
the observation and the plain features (not the gated ones); PPO fine-tuning then
trains every weight. ``StructuredPolicy`` is
an SB3 ``ActorCriticPolicy`` (the critic is SB3's MLP), so ``PPO("...",
policy=StructuredPolicy)``, ``PPO.load`` and ``model.predict`` work unchanged; a saved
model names this class, so loading one needs this module importable.
"""

from __future__ import annotations

import torch
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import MlpExtractor
from stable_baselines3.common.utils import get_device
from torch import nn

__all__ = ["StructuredExtractor", "StructuredPolicy", "latent_blocks"]


class StructuredExtractor(MlpExtractor):
    """SB3's MLP extractor whose actor latent is [x, g h, h] (see the module docstring).

    ``last_gate_logit`` keeps the gate's logit (batch, 1) of the latest actor pass, for
    the gate's own loss in imitation.
    """

    feature_dim: int
    hidden_dim: int

    def __init__(
        self,
        feature_dim: int,
        net_arch: list[int] | dict[str, list[int]],
        activation_fn: type[nn.Module],
        device: torch.device | str = "auto",
    ) -> None:
        super().__init__(feature_dim, net_arch, activation_fn, device)
        self.feature_dim = feature_dim
        self.hidden_dim = self.latent_dim_pi
        self.gate = nn.Linear(self.hidden_dim, 1).to(get_device(device))
        self.latent_dim_pi = feature_dim + 2 * self.hidden_dim
        self.last_gate_logit: torch.Tensor | None = None

    def forward(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.forward_actor(features), self.forward_critic(features)

    def forward_actor(self, features: torch.Tensor) -> torch.Tensor:
        hidden = self.policy_net(features)
        logit = self.gate(hidden)
        self.last_gate_logit = logit
        return torch.cat([features, torch.sigmoid(logit) * hidden, hidden], dim=-1)


class StructuredPolicy(ActorCriticPolicy):
    """SB3's actor-critic policy with :class:`StructuredExtractor` as its extractor."""

    def _build_mlp_extractor(self) -> None:
        self.mlp_extractor = StructuredExtractor(
            self.features_dim,
            net_arch=self.net_arch,
            activation_fn=self.activation_fn,
            device=self.device,
        )


def latent_blocks(policy: StructuredPolicy) -> tuple[slice, slice, slice]:
    """The columns of ``policy.action_net.weight`` that read x, g h and h."""
    extractor = policy.mlp_extractor
    assert isinstance(extractor, StructuredExtractor)
    x, hidden = extractor.feature_dim, extractor.hidden_dim
    return slice(0, x), slice(x, x + hidden), slice(x + hidden, x + 2 * hidden)
