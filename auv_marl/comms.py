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

from typing import NamedTuple

import numpy as np

__all__ = ["TriggerTerms", "consensus_disagreement", "event_trigger", "window_tables"]


def window_tables(steps_per_period: int, window_steps: int) -> tuple[np.ndarray, np.ndarray]:
    """(in_window, window_start) per phase 0 .. steps_per_period - 1 of a period, bool."""
    phase = np.arange(steps_per_period)
    return phase < window_steps, phase == 0


def consensus_disagreement(
    laplacian: np.ndarray, pinning: np.ndarray, tz: np.ndarray, leader_z: np.ndarray
) -> np.ndarray:
    """The two sums of (27)/(28) for all followers at once, positions and velocities together.

    Args:
        laplacian: (n, n) L = D - A.
        pinning: (n,) c_i.
        tz: (B, n, 10) broadcasts [hat x - delta, hat v].
        leader_z: (B, 10) the leader's current [x_0, v_0].

    Returns:
        (B, n, 10): [sum_j a_ij (tx_i - tx_j) + c_i (tx_i - x_0), the same in v].
    """
    return laplacian @ tz + pinning[:, None] * (tz - leader_z[:, None, :])


class TriggerTerms(NamedTuple):
    """The parts of g_i (28), each (B, n): value = error_sq - beta_1 theta - threshold."""

    error_sq: np.ndarray
    theta: np.ndarray
    threshold: np.ndarray
    value: np.ndarray


def event_trigger(
    beta1: float, threshold: np.ndarray, z: np.ndarray, hat_z: np.ndarray, disagreement: np.ndarray
) -> TriggerTerms:
    """Evaluate g_i of (28) for every follower.

    Args:
        beta1: beta_1.
        threshold: (B,) (beta_2 / divisor) exp(-sigma t).
        z: (B, n, 10) current states [x, v].
        hat_z: (B, n, 10) latest broadcasts (before this instant's events).
        disagreement: (B, n, 10) :func:`consensus_disagreement` of the same broadcasts.
    """
    error = hat_z - z
    error_sq = np.einsum("bnk,bnk->bn", error, error)
    theta = np.einsum("bnk,bnk->bn", disagreement, disagreement)
    limit = np.broadcast_to(threshold[:, None], error_sq.shape)
    return TriggerTerms(error_sq, theta, limit, error_sq - beta1 * theta - limit)
