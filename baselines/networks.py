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
q(x) as well: the event trigger (28) is q > 0. With a :class:`BarrierLayer`
(``barrier``), the translational part of that mean is last projected onto the observed
obstacles' CBF rows (77).

``training/imitate.py`` fits it in that split: the acceleration rows are the linear map
plus the gated part (the linear part solved by least squares where the teacher's action
is linear in the observation, and the gate trained to open only where the teacher's
CBF-QP changes its action); the broadcast row reads q alone where there is a head (the
head's maps solved by least squares, so that q is the teacher's trigger margin), else
the observation and the plain features (not the gated ones). PPO fine-tuning then
trains every weight, or (``train.py --hold-solved``) all but what was solved.
``StructuredPolicy`` is an SB3 ``ActorCriticPolicy`` (the critic
is SB3's MLP), so ``PPO("...", policy=StructuredPolicy)``, ``PPO.load`` and
``model.predict`` work unchanged; a saved model names this class, so loading one needs
this module importable.
"""

from __future__ import annotations

import math
from typing import Any

import torch
from gymnasium import spaces
from stable_baselines3.common.distributions import DiagGaussianDistribution, Distribution
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import FlattenExtractor, MlpExtractor
from stable_baselines3.common.utils import get_device
from torch import nn

__all__ = [
    "BarrierLayer",
    "StructuredExtractor",
    "StructuredPolicy",
    "TriggerHead",
    "barrier_settings",
    "check_barrier",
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


BARRIER_KEYS = (
    "obstacle_start",
    "slots",
    "mask_start",
    "drift_start",
    "position_scale",
    "velocity_scale",
    "u_max",
    "alpha",
)
"""The keys of :class:`BarrierLayer`'s settings (``StructuredPolicy(barrier=...)``)."""

OBSTACLE_WIDTH = 11
"""Entries of one obstacle slot of the observation (auv_marl.observations)."""

NEVER_BINDS = 1e6
"""|bound| of :class:`BarrierLayer`'s rows (units of u_m): a row left out has the bound
-1e6, which no action meets from below."""

BARRIER_PASSES = 3
"""Cyclic passes of :class:`BarrierLayer`'s projections over the slots."""


class BarrierLayer(nn.Module):
    """The CBF rows (77) of the observed obstacles, read from the observation, and the
    projection of the translational action onto them: a differentiable safety layer
    (as BarrierNet's: Xiao, Wang, Hasani, Chahine, Amini, Li and Rus, "BarrierNet:
    Differentiable Control Barrier Functions for Learning of Safe Robot Control",
    IEEE T-RO 2023), here the closed-form projection instead of a QP layer.

    For obstacle slot k of the observation (auv_marl.observations: centre minus own
    position, its velocity minus own, its acceleration u_o / u_m, D_s, u_mo / u_m) and
    the own drift f / u_m, with dp = p - p_o, dv = nu - nu_o, d = ||dp||, n = dp / d,
    r = n.dv and a = u_m + u_mo, the row (77) of auv_marl/barrier.py is
    n.u >= -g_k with

        g_k = [alpha h^3 d + ||dv||^2 - r^2 + a r d / sqrt(2 a (d - D_s))] / d + n.(f - u_o),
        h = sqrt(2 a (d - D_s)) + r                                              (75)

    (SI; divided by u_m for the action's units). The mean's translational part u (batch,
    3, units of u_m) is projected onto each row's half-space in turn,
    u <- u + max(0, -g_k / u_m - n.u) n, for :data:`BARRIER_PASSES` passes over the
    slots in their order (most critical first). Where at most one row binds this is the
    QP's answer (the nearest action that meets the row); where several bind, cyclic
    projections approach a point of the intersection, not the nearest one, and three
    passes may stop short of it: between two rows that form a narrow wedge (an AUV
    between two obstacles) the first row can be left violated by tenths of u_m. The
    projection comes before the clip to the action box, which can undo part of it.
    The shield downstream holds what the layer misses. Padding slots and slots at or
    inside D_s are left out, as the expert's filter leaves them to its push-out. The
    rows are functions of the observation alone (no parameter), so the gradient
    reaches the network through the projection. Rotation equivariant: every vector it
    reads turns with the heading frame. What it does not hold: the input box, the rows
    between AUVs and the sampled-data tightening of the expert's filter
    (docs/safety.md); the network's other parts and the shield keep those.

    Args:
        settings: :data:`BARRIER_KEYS`: the observation's obstacle, obstacle-mask and
            own-drift starts, the slot count, the position and velocity scales (m, m/s),
            u_m (m/s^2) and the ZCBF gain alpha.
    """

    def __init__(self, settings: dict[str, Any]) -> None:
        super().__init__()
        missing = sorted(set(BARRIER_KEYS) - set(settings))
        unknown = sorted(set(settings) - set(BARRIER_KEYS))
        if missing or unknown:
            raise ValueError(
                f"barrier = {settings!r} is invalid: expected the keys {list(BARRIER_KEYS)}"
                f" (missing {missing}, unknown {unknown})"
            )
        for key in ("position_scale", "velocity_scale", "u_max", "alpha"):
            value = settings[key]
            real = isinstance(value, (int, float)) and not isinstance(value, bool)
            if not real or not (math.isfinite(value) and value > 0):
                raise ValueError(
                    f"barrier[{key!r}] = {value!r} is invalid: expected a finite number > 0"
                )
        for key in ("obstacle_start", "slots", "mask_start", "drift_start"):
            value = settings[key]
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(
                    f"barrier[{key!r}] = {value!r} is invalid: expected an integer >= 0"
                )
        self.settings = {key: settings[key] for key in BARRIER_KEYS}
        self.obstacle_start = int(settings["obstacle_start"])
        self.slots = int(settings["slots"])
        self.mask_start = int(settings["mask_start"])
        self.drift_start = int(settings["drift_start"])
        p, s = float(settings["position_scale"]), float(settings["velocity_scale"])
        self.u_max, self.alpha = float(settings["u_max"]), float(settings["alpha"])
        scale = torch.tensor([p, p, p, s, s, s, self.u_max, self.u_max, self.u_max, p, self.u_max])
        self._scale: torch.Tensor
        self.register_buffer("_scale", scale, persistent=False)

    def check_width(self, feature_dim: int) -> None:
        """Raise a ValueError unless the slots it reads lie within ``feature_dim`` entries."""
        ends = {
            "obstacle_start": self.obstacle_start + OBSTACLE_WIDTH * self.slots,
            "mask_start": self.mask_start + self.slots,
            "drift_start": self.drift_start + 3,
        }
        for key, end in ends.items():
            if end > feature_dim:
                raise ValueError(
                    f"barrier[{key!r}] = {self.settings[key]!r} is invalid for observations "
                    f"of {feature_dim} entries: it reads up to entry {end - 1}"
                )

    def rows(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(batch, feature_dim) -> the unit normals n (batch, slots, 3; 0 for a slot left
        out) and the bounds
        -g_k / u_m (batch, slots): the rows n.u >= -g_k / u_m (-:data:`NEVER_BINDS`, that
        never binds, for a slot left out: padding, at or inside D_s, or values no env
        gives); finite for every finite observation."""
        batch, k = features.shape[0], self.slots
        start = self.obstacle_start
        slots = features[:, start : start + OBSTACLE_WIDTH * k].reshape(batch, k, OBSTACLE_WIDTH)
        slots = slots.to(self._scale.dtype) * self._scale
        real = features[:, self.mask_start : self.mask_start + k] > 0.5
        drift = features[:, self.drift_start : self.drift_start + 3].to(slots.dtype) * self.u_max
        dp, dv = -slots[..., 0:3], -slots[..., 3:6]
        obstacle_acceleration, safety = slots[..., 6:9], slots[..., 9]
        braking = self.u_max + slots[..., 10]
        d = torch.linalg.vector_norm(dp, dim=-1)
        gap = d - safety
        # any finite observation gives a finite row or none (an env's never has a
        # negative D_s or braking, but a policy is a function of every observation)
        usable = real & (gap > 1e-9) & (d > 0) & (safety >= 0) & (braking > 0)
        d = torch.where(usable, d, torch.ones_like(d))
        gap = torch.where(usable, gap, torch.ones_like(gap))
        braking = torch.where(usable, braking, torch.ones_like(braking))
        normal = torch.where(usable[..., None], dp / d[..., None], torch.zeros_like(dp))
        radial = torch.sum(normal * dv, dim=-1)
        root = torch.sqrt(2.0 * braking * gap)
        value = root + radial
        speed_sq = torch.sum(dv * dv, dim=-1)
        bound = self.alpha * value**3 + (speed_sq - radial**2) / d + braking * radial / root
        bound = bound + torch.sum(normal * (drift[:, None, :] - obstacle_acceleration), dim=-1)
        finite = usable & torch.isfinite(bound)
        normal = torch.where(finite[..., None], normal, torch.zeros_like(normal))
        lower = torch.where(finite, -bound / self.u_max, torch.full_like(bound, -NEVER_BINDS))
        # an approach too fast to brake asks for more than the box; the env clips it
        return normal, torch.clamp(lower, -NEVER_BINDS, NEVER_BINDS)

    def forward(self, features: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """(batch, feature_dim), (batch, 3) translational action (units of u_m) -> its
        projection (batch, 3)."""
        with torch.no_grad():
            normal, lower = self.rows(features)
            normal, lower = normal.to(action.dtype), lower.to(action.dtype)
        for _ in range(BARRIER_PASSES):
            for k in range(self.slots):
                n = normal[:, k]
                shortfall = torch.relu(lower[:, k] - torch.sum(n * action, dim=-1))
                action = action + shortfall[:, None] * n
        return action


def barrier_settings(layout: Any, config: Any) -> dict[str, Any]:
    """A :class:`BarrierLayer`'s settings for observations of ``layout``
    (:class:`auv_marl.observations.ObservationLayout`) from an env of ``config``
    (:class:`auv_marl.config.EnvConfig`): plain numbers, saved with a model."""
    obstacles = layout["obstacles"]
    return {
        "obstacle_start": int(obstacles.start),
        "slots": int(obstacles.shape[0]),
        "mask_start": int(layout["obstacle_mask"].start),
        "drift_start": int(layout["own_drift"].start),
        "position_scale": float(obstacles.scale[0]),
        "velocity_scale": float(obstacles.scale[3]),
        "u_max": float(config.dynamics.u_max),
        "alpha": float(config.cbf.alpha),
    }


def check_barrier(policy: Any, layout: Any, config: Any) -> None:
    """Raise a ValueError if ``policy`` ends in a :class:`BarrierLayer` whose settings
    are not :func:`barrier_settings` of the env it is to act in (``layout``, ``config``),
    naming the setting, the model's value and the env's: a model imitated where u_m or
    alpha differ would read its rows wrongly there."""
    barrier = getattr(policy, "barrier", None)
    if barrier is None:
        return
    for key, value in barrier_settings(layout, config).items():
        if barrier.settings[key] != value:
            raise ValueError(
                f"the policy's CBF layer has {key} = {barrier.settings[key]!r}, but this env "
                f"has {value!r}: it was built for another scenario's observations or filter"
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
    - ``barrier``: the settings of a :class:`BarrierLayer` (:data:`BARRIER_KEYS`): the
      mean's translational part is projected onto the observed obstacles' CBF rows (77)
      last. None (default): no layer.
    """

    def __init__(
        self,
        *args: Any,
        trigger_index: int | None = None,
        clamp_linear: bool = False,
        barrier: dict[str, Any] | None = None,
        **kwargs: Any,
    ) -> None:
        self.trigger_index = trigger_index  # read by _build_mlp_extractor, in super's init
        self.clamp_linear = bool(clamp_linear)
        super().__init__(*args, **kwargs)
        self.barrier = None if barrier is None else BarrierLayer(dict(barrier)).to(self.device)
        if self.barrier is not None:
            # the layer reads the raw observation at the start of the actor's latent
            if not isinstance(self.features_extractor, FlattenExtractor):
                raise ValueError(
                    "StructuredPolicy(barrier=...) reads the observation itself: expected "
                    f"SB3's FlattenExtractor, not {type(self.features_extractor).__name__}"
                )
            self.barrier.check_width(self.features_dim)
        if (self.barrier is not None or self.clamp_linear) and self.use_sde:
            which = "barrier=..." if self.barrier is not None else "clamp_linear=True"
            raise ValueError(
                f"StructuredPolicy({which}) needs SB3's diagonal Gaussian: expected "
                "use_sde=False, got use_sde=True"
            )
        space = self.action_space
        assert isinstance(space, spaces.Box)
        self._low: torch.Tensor  # the accelerations' bounds (not saved: the space has them)
        self._high: torch.Tensor
        self.register_buffer("_low", torch.as_tensor(space.low[:5]), persistent=False)
        self.register_buffer("_high", torch.as_tensor(space.high[:5]), persistent=False)

    def mean(self, latent_pi: torch.Tensor) -> torch.Tensor:
        """The mean action (batch, action_dim) from the actor latent (see the class)."""
        mean: torch.Tensor = self.action_net(latent_pi)
        extractor = self.mlp_extractor
        assert isinstance(extractor, StructuredExtractor)
        features = latent_pi[:, : extractor.feature_dim]  # the latent starts with x
        if self.clamp_linear:
            net = self.action_net
            assert isinstance(net, nn.Linear)
            linear = nn.functional.linear(
                features, net.weight[:5, : extractor.feature_dim], net.bias[:5]
            )
            clamped = torch.maximum(torch.minimum(linear, self._high), self._low)
            mean = torch.cat([mean[:, :5] - linear + clamped, mean[:, 5:]], dim=-1)
        if self.barrier is not None:
            mean = torch.cat([self.barrier(features, mean[:, :3]), mean[:, 3:]], dim=-1)
        return mean

    def _get_action_dist_from_latent(self, latent_pi: torch.Tensor) -> Distribution:
        if not self.clamp_linear and self.barrier is None:  # SB3's own, every distribution
            return super()._get_action_dist_from_latent(latent_pi)
        if not isinstance(self.action_dist, DiagGaussianDistribution):
            raise ValueError(
                "StructuredPolicy(clamp_linear=True or barrier=...) needs SB3's diagonal "
                f"Gaussian (use_sde=False), not {type(self.action_dist).__name__}"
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
            "barrier": None if self.barrier is None else dict(self.barrier.settings),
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
