"""The paper's nominal intermittent event-triggered (IET) consensus controller, eq. (27).

    u_i(t) = -K sum_j a_ij [(tx_i - tx_j) + (hat v_i - hat v_j)]
             -K c_i [(tx_i - x_0(t)) + (hat v_i - v_0(t))],      tx = hat x - delta

with K = diag(2, 2, 2, 1, 1) (the paper's K = K_c). Every term is a broadcast
sample (held between events) except the leader's current state, which pinned
followers receive continuously (Remark 2). The controller is unsaturated; the
environment clips the action to +/- u_m (docs/interpretation.md, "Model and scenario").

:class:`NominalIETPolicy` acts from each agent's observation alone;
:func:`iet_consensus_control` computes the same from the privileged stacked
state with the Laplacian, and a test checks the two agree (through the ideal channel:
through the acoustic one each receiver holds its own view of the broadcasts).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from auv_marl._jit import njit
from auv_marl.comms import consensus_disagreement
from auv_marl.dynamics import COORDINATES, DOF, RATES, STATE_WIDTH

if TYPE_CHECKING:
    from auv_marl.env import MultiAUVEnv
    from auv_marl.observations import ObservationLayout

__all__ = [
    "PAPER_GAIN",
    "NominalIETPolicy",
    "extrapolate_rows",
    "extrapolation_offsets",
    "iet_consensus_control",
]

PAPER_GAIN = (2.0, 2.0, 2.0, 1.0, 1.0)
"""K = diag(2, 2, 2, 1, 1), the paper's Table 3."""


def iet_consensus_control(
    laplacian: np.ndarray,
    pinning: np.ndarray,
    tx: np.ndarray,
    hat_v: np.ndarray,
    leader_x: np.ndarray,
    leader_v: np.ndarray,
    gain: np.ndarray | tuple[float, ...] = PAPER_GAIN,
) -> np.ndarray:
    """(27) for all followers from the stacked broadcast buffer (each sender's latest
    broadcast, as every receiver holds it through the ideal channel; through the acoustic
    channel each receiver holds its own view, ``Simulation.heard_z``, which the
    observations and so :class:`NominalIETPolicy` use).

    Args:
        laplacian: (n, n) L.  pinning: (n,) c_i.
        tx: (B, n, 5) broadcast positions minus formation offsets.
        hat_v: (B, n, 5) broadcast velocities.
        leader_x, leader_v: (B, 5) the leader's current state.
        gain: the diagonal of K, (5,).

    Returns:
        (B, n, 5) unsaturated control u, m/s^2 and rad/s^2.
    """
    tz = np.concatenate([tx, hat_v], axis=-1)
    leader_z = np.concatenate([leader_x, leader_v], axis=-1)
    s = consensus_disagreement(laplacian, pinning, tz, leader_z)
    return -np.asarray(gain) * (s[..., COORDINATES] + s[..., RATES])


@njit
def nominal_rows(
    values: np.ndarray,
    gain: np.ndarray,
    neighbour_start: int,
    degree: int,
    leader_start: int,
    error_start: int,
    decay_index: int,
    beta1: float,
    threshold_scale: float,
    threshold_floor: float,
    u: np.ndarray,
    fire: np.ndarray,
    margin: np.ndarray,
) -> None:
    """(27) and g_i > 0 of (28) per observation row, from observations in SI units.

    The consensus sum s_i = sum over in-neighbour slots of [tx_i - tx_j, hat v_i - hat v_j]
    (padding slots are zero) + c_i [tx_i - x_0, hat v_i - v_0] (zero when unpinned).

    Args:
        values: (R, size) observations times their scales.
        gain: (5,) diag K.  *_start, decay_index: offsets of the layout's slices (the
            last: ``trigger_decay``, exp(-sigma t)).
        threshold_scale: beta_2 / divisor.  threshold_floor: epsilon
            (``CommsConfig.threshold_floor``).
        u: (R, 5) written, unsaturated control.  fire: (R,) written.
        margin: (R,) written, how far the trigger is from firing, scale-free:
            log ||e||^2 - log(beta_1 Theta + threshold) (> 0 where it fires; -inf without
            error), a soft label of the broadcast decision for imitation.
    """
    s = np.empty(STATE_WIDTH)
    for r in range(values.shape[0]):
        row = values[r]
        error_sq = 0.0
        theta = 0.0
        for k in range(STATE_WIDTH):
            total = 0.0
            for slot in range(degree):
                total += row[neighbour_start + STATE_WIDTH * slot + k]
            s[k] = total + row[leader_start + k]
            theta += s[k] * s[k]
            error_sq += row[error_start + k] * row[error_start + k]
        for k in range(DOF):
            u[r, k] = -gain[k] * (s[k] + s[DOF + k])
        # beta_2 / divisor exp(-sigma t) + epsilon
        threshold = threshold_scale * row[decay_index] + threshold_floor
        fire[r] = error_sq - beta1 * theta - threshold > 0.0
        bound = beta1 * theta + threshold
        if error_sq <= 0.0:
            margin[r] = -math.inf
        elif bound <= 0.0:
            margin[r] = math.inf
        else:
            margin[r] = math.log(error_sq) - math.log(bound)


@njit
def extrapolate_rows(
    values: np.ndarray,
    velocity_start: int,
    error_start: int,
    leader_start: int,
    pinned_index: int,
    neighbour_start: int,
    mask_start: int,
    age_start: int,
    own_age_index: int,
    degree: int,
    own_share: float = 0.0,
) -> None:
    """Act on predictions instead of held broadcasts, in place (SI rows (R, size)).

    A follower knows its own state exactly, and each in-neighbour's broadcast hat z_j
    with the time a_j since it was sent (observation v2's ages), so hat x_j + hat v_j a_j
    predicts x_j(t) at constant velocity. Here:

    - the leader relative (pinned rows only) and every real neighbour slot use, for the
      own state, the true state z_i moved ``own_share`` of the way to the prediction the
      neighbours make of it, (hat x_i + hat v_i a_i, hat v_i): 0 (default) the true state,
      1 the prediction (the neighbours' view of it: a symmetric consensus);
    - each neighbour slot's position part uses the neighbour's prediction
      hat x_j + hat v_j a_j (its velocity part stays hat v_j, as held);
    - the measurement error becomes hat x_i + hat v_i a_i - x_i (position part): the
      error of the prediction the neighbours make of this follower, which the trigger
      (28) then measures (a model-based trigger: it fires when the extrapolation is
      off, not merely because time passed); its velocity part stays hat v_i - v_i.

    Padding slots (mask 0) are left alone. Offsets as in the layout (SI): own velocity,
    measurement error, leader relative, pinned, neighbour relative, neighbour mask,
    neighbour age, the window's own age, and the slot count (the graph's in-degree d).
    """
    for r in range(values.shape[0]):
        row = values[r]
        own_age = row[own_age_index]
        pinned = row[pinned_index]
        for k in range(STATE_WIDTH):
            # the own held state -> the own true state (hat z_i - (hat z_i - z_i)) ...
            shift = -row[error_start + k]
            if own_share != 0.0:  # ... then own_share of the way to its prediction
                ahead = row[error_start + k]  # prediction - true state: hat z_i - z_i ...
                if k < DOF:  # ... + hat v_i a_i for the positions
                    ahead += (row[velocity_start + k] + row[error_start + DOF + k]) * own_age
                shift += own_share * ahead
            if pinned > 0.0:
                row[leader_start + k] += shift
            for slot in range(degree):
                if row[mask_start + slot] > 0.0:
                    row[neighbour_start + STATE_WIDTH * slot + k] += shift
        for k in range(DOF):
            hat_v = row[velocity_start + k] + row[error_start + DOF + k]  # v_i + (hat v_i - v_i)
            row[error_start + k] += hat_v * own_age  # what the listeners predict, minus x_i
            own_v = row[velocity_start + k]  # the own velocity in the slots, as moved above
            if own_share != 0.0:
                own_v += own_share * row[error_start + DOF + k]
            for slot in range(degree):
                if row[mask_start + slot] <= 0.0:
                    continue
                base = neighbour_start + STATE_WIDTH * slot
                neighbour_v = own_v - row[base + DOF + k]  # own_v - (own_v - hat v_j)
                row[base + k] -= neighbour_v * row[age_start + slot]


def extrapolation_offsets(layout: ObservationLayout) -> tuple[int, ...]:
    """:func:`extrapolate_rows`' offsets in ``layout``."""
    return (
        layout["own_velocity"].start,
        layout["measurement_error"].start,
        layout["leader_relative"].start,
        layout["pinned"].start,
        layout["neighbour_relative"].start,
        layout["neighbour_mask"].start,
        layout["neighbour_age"].start,
        layout["window"].start + 2,
        layout["neighbour_mask"].size,
    )


class NominalIETPolicy:
    """The nominal IET consensus controller (27), acting from observations.

    ``policy(obs)`` maps a dict agent -> observation to a dict agent -> action in
    ``env.action_space(agent)``: u / u_m clipped to [-1, 1]. In ``learned``
    communication mode the extra component asks for a broadcast (+1) exactly
    when the paper's trigger function g_i of (28), evaluated from the
    observation, is positive (the window-start samples stay the environment's).

    Args:
        env: the environment (its observation layout and configuration are read).
        gain: the diagonal of K.
    """

    def __init__(self, env: MultiAUVEnv, gain: tuple[float, ...] = PAPER_GAIN) -> None:
        self.layout = env.observation_layout
        self.config = env.config
        self.agents = list(env.possible_agents)
        self.gain = np.asarray(gain, dtype=float)
        if self.gain.shape != (5,) or not np.all(np.isfinite(self.gain)):
            raise ValueError(f"gain = {gain!r} is invalid: expected 5 finite numbers")
        self.learned = env.config.comms.mode == "learned"
        self.threshold_divisor = float(env.config.comms.threshold_divisor or env.config.n_agents)
        layout = self.layout
        self._neighbour_start = layout["neighbour_relative"].start
        self._degree = layout["neighbour_relative"].shape[0]
        self._leader_start = layout["leader_relative"].start
        self._error_start = layout["measurement_error"].start
        self._decay_index = layout["trigger_decay"].start  # exp(-sigma t)

    def kernel_parameters(
        self,
    ) -> tuple[np.ndarray, int, int, int, int, int, float, float, float]:
        """What :func:`nominal_rows` takes after the observations: gain, the layout's
        offsets, beta_1, beta_2 / divisor (sigma is in the observation's decay), epsilon."""
        comms = self.config.comms
        return (
            self.gain,
            self._neighbour_start,
            self._degree,
            self._leader_start,
            self._error_start,
            self._decay_index,
            float(comms.beta1),
            float(comms.beta2 / self.threshold_divisor),
            float(comms.threshold_floor),
        )

    def control_and_trigger(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(27) and whether the trigger (28) fires, from observations (..., size).

        Returns:
            (u, fire): (..., 5) unsaturated control, m/s^2 and rad/s^2; (...,) g_i > 0.
        """
        return self.control_and_trigger_values(self.layout.si(obs))

    def control_and_trigger_values(self, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`control_and_trigger` from observations in SI units (``layout.si(obs)``)."""
        lead = values.shape[:-1]
        rows = np.ascontiguousarray(values, dtype=float).reshape(-1, values.shape[-1])
        u = np.empty((rows.shape[0], DOF))
        fire = np.empty(rows.shape[0], dtype=np.bool_)
        nominal_rows(rows, *self.kernel_parameters(), u, fire, np.empty(len(rows)))
        return u.reshape(*lead, DOF), fire.reshape(lead)

    def to_action(self, u: np.ndarray, fire: np.ndarray) -> np.ndarray:
        """u / u_m clipped to [-1, 1], plus the broadcast component in ``learned`` mode."""
        action = np.minimum(np.maximum(u / self.config.dynamics.u_max, -1.0), 1.0)
        if self.learned:
            action = np.concatenate([action, np.where(fire, 1.0, -1.0)[..., None]], axis=-1)
        return action.astype(np.float32)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Actions for stacked observations (..., size) -> (..., action_dim), float32."""
        return self.to_action(*self.control_and_trigger(obs))

    def __call__(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        agents = [a for a in self.agents if a in observations]
        actions = self.act(np.stack([observations[a] for a in agents]))
        return dict(zip(agents, actions, strict=True))
