"""Intermittent communication windows and the event trigger (28).

Time is cut into periods [kT, (k+1)T); control and communication are active on
[kT, kT + omega) and off on [kT + omega, (k+1)T) (h(t) = 1, then 0). Near an
obstacle an agent's off-windows are suppressed (it stays active), as the
paper's obstacle-avoidance simulation does.

Broadcast, not request-response: at an event a follower samples its own state
and sends it once to all its out-neighbours. Since every receiver of a message
gets the same message at once, the broadcast buffer is one array of each
sender's latest broadcast, ``hat_x, hat_v`` (B, n, 5): follower i's own latest
sample is row i, and what it holds of an in-neighbour j is row j.

Event trigger (28), with measurement errors e_x = hat x_i - x_i(t),
e_v = hat v_i - v_i(t), and formation offsets delta (zero in the paper)::

    Theta_i = || sum_j a_ij (tx_i - tx_j) + c_i (tx_i - x_0(t)) ||^2
            + || sum_j a_ij (hat v_i - hat v_j) + c_i (hat v_i - v_0(t)) ||^2,
            tx = hat x - delta
    g_i = ||e_x||^2 + ||e_v||^2 - beta_1 Theta_i - (beta_2 / divisor) exp(-sigma t)

Follower i broadcasts when g_i > 0 inside an active window, and at every window
start kT (``force_window_start``). All the functions here work on stacked
arrays; the simulation core calls them.
"""

from __future__ import annotations

import numpy as np

from auv_marl.config import CommsConfig

__all__ = ["TriggerTerms", "consensus_disagreement", "event_trigger", "window_phase"]


def window_phase(
    step: np.ndarray, steps_per_period: int, window_steps: int
) -> tuple[np.ndarray, np.ndarray]:
    """(in_window, window_start) booleans for integer physics steps ``step`` (B,)."""
    phase = step % steps_per_period
    return phase < window_steps, phase == 0


def consensus_disagreement(
    laplacian: np.ndarray,
    pinning: np.ndarray,
    tx: np.ndarray,
    hv: np.ndarray,
    leader_x: np.ndarray,
    leader_v: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The two sums of (27)/(28) for all followers at once.

    Args:
        laplacian: (n, n) L = D - A.
        pinning: (n,) c_i.
        tx: (B, n, 5) broadcast positions minus formation offsets.
        hv: (B, n, 5) broadcast velocities.
        leader_x, leader_v: (B, 5) the leader's current state.

    Returns:
        (s_x, s_v), each (B, n, 5): sum_j a_ij (tx_i - tx_j) + c_i (tx_i - x_0), and the same in v.
    """
    c = pinning[:, None]
    s_x = laplacian @ tx + c * (tx - leader_x[:, None, :])
    s_v = laplacian @ hv + c * (hv - leader_v[:, None, :])
    return s_x, s_v


class TriggerTerms:
    """The parts of g_i (28), each (B, n): g = error_sq - beta_1 Theta - threshold."""

    __slots__ = ("error_sq", "theta", "threshold", "value")

    def __init__(
        self, error_sq: np.ndarray, theta: np.ndarray, threshold: np.ndarray, beta1: float
    ):
        self.error_sq = error_sq
        self.theta = theta
        self.threshold = threshold
        self.value = error_sq - beta1 * theta - threshold


def event_trigger(
    config: CommsConfig,
    divisor: float,
    t: np.ndarray,
    x: np.ndarray,
    v: np.ndarray,
    hat_x: np.ndarray,
    hat_v: np.ndarray,
    s_x: np.ndarray,
    s_v: np.ndarray,
) -> TriggerTerms:
    """Evaluate g_i of (28) for every follower.

    Args:
        config: beta_1, beta_2, sigma.
        divisor: the divisor of beta_2 (n, literally).
        t: (B,) time, s.
        x, v: (B, n, 5) current states.
        hat_x, hat_v: (B, n, 5) latest broadcasts (before this instant's events).
        s_x, s_v: (B, n, 5) from :func:`consensus_disagreement` on the same broadcasts.
    """
    e_x = hat_x - x
    e_v = hat_v - v
    error_sq = np.einsum("bnk,bnk->bn", e_x, e_x) + np.einsum("bnk,bnk->bn", e_v, e_v)
    theta = np.einsum("bnk,bnk->bn", s_x, s_x) + np.einsum("bnk,bnk->bn", s_v, s_v)
    threshold = (config.beta2 / divisor) * np.exp(-config.sigma * t)[:, None]
    return TriggerTerms(error_sq, theta, np.broadcast_to(threshold, error_sq.shape), config.beta1)
