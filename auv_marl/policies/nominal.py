"""The paper's nominal intermittent event-triggered (IET) consensus controller, eq. (27).

    u_i(t) = -K sum_j a_ij [(tx_i - tx_j) + (hat v_i - hat v_j)]
             -K c_i [(tx_i - x_0(t)) + (hat v_i - v_0(t))],      tx = hat x - delta

with K = diag(2, 2, 2, 1, 1) (the paper's K = K_c). Every term is a broadcast
sample (held between events) except the leader's current state, which pinned
followers receive continuously (Remark 2). The controller is unsaturated; the
environment clips the action to +/- u_m (DIGEST decision).

:class:`NominalIETPolicy` acts from each agent's observation alone;
:func:`iet_consensus_control` computes the same from the privileged stacked
state with the Laplacian, and a test checks the two agree.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from auv_marl.comms import consensus_disagreement

if TYPE_CHECKING:
    from auv_marl.env import MultiAUVEnv

__all__ = ["PAPER_GAIN", "NominalIETPolicy", "iet_consensus_control"]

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
    """(27) for all followers from the stacked broadcast buffer.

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
    return -np.asarray(gain) * (s[..., :5] + s[..., 5:])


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

    def control(self, obs: np.ndarray) -> np.ndarray:
        """Unsaturated (27) from stacked observations (..., size) -> (..., 5)."""
        return self.control_and_trigger(obs)[0]

    def control_and_trigger(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(27) and whether the trigger (28) fires, from observations (..., size).

        Returns:
            (u, fire): (..., 5) unsaturated control, m/s^2 and rad/s^2; (...,) g_i > 0.
        """
        return self.control_and_trigger_decoded(self.layout.decode(obs))

    def control_and_trigger_decoded(
        self, decoded: dict[str, np.ndarray]
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`control_and_trigger` from observations already decoded by the layout."""
        neighbours = decoded["neighbour_relative"].sum(axis=-2)  # padding slots are zero
        s = neighbours + decoded["leader_relative"]
        s_x, s_v = s[..., :5], s[..., 5:]
        u = -self.gain * (s_x + s_v)
        comms = self.config.comms
        error = decoded["measurement_error"]
        error_sq = np.einsum("...k,...k->...", error, error)
        theta = np.einsum("...k,...k->...", s, s)
        t = decoded["window"][..., 3]
        threshold = comms.beta2 / self.threshold_divisor * np.exp(-comms.sigma * t)
        return u, error_sq - comms.beta1 * theta - threshold > 0

    def to_action(self, u: np.ndarray, fire: np.ndarray) -> np.ndarray:
        """u / u_m clipped to [-1, 1], plus the broadcast component in ``learned`` mode."""
        action = np.clip(u / self.config.dynamics.u_max, -1.0, 1.0)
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
