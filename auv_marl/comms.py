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

from auv_marl._jit import njit

__all__ = ["TriggerTerms", "consensus_disagreement", "trigger_terms"]


@njit
def _disagreement(
    laplacian: np.ndarray,
    pinning: np.ndarray,
    tz: np.ndarray,
    leader_z: np.ndarray,
    out: np.ndarray,
) -> None:
    B, n, width = tz.shape
    for b in range(B):
        for i in range(n):
            for k in range(width):
                s = pinning[i] * (tz[b, i, k] - leader_z[b, k])
                for j in range(n):
                    if laplacian[i, j] != 0.0:
                        s += laplacian[i, j] * tz[b, j, k]
                out[b, i, k] = s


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
    tz = np.ascontiguousarray(tz, dtype=float)
    out = np.empty_like(tz)
    _disagreement(
        np.asarray(laplacian, dtype=float),
        np.asarray(pinning, dtype=float),
        tz,
        np.ascontiguousarray(leader_z, dtype=float),
        out,
    )
    return out


class TriggerTerms(NamedTuple):
    """The parts of g_i (28), each (B, n): value = error_sq - beta_1 theta - threshold."""

    error_sq: np.ndarray
    theta: np.ndarray
    threshold: np.ndarray
    value: np.ndarray


@njit
def trigger_terms(
    beta1: float,
    threshold: np.ndarray,
    z: np.ndarray,
    hat_z: np.ndarray,
    offsets_z: np.ndarray,
    laplacian: np.ndarray,
    pinning: np.ndarray,
    leader_z: np.ndarray,
    out: np.ndarray,
) -> None:
    """Evaluate g_i of (28) for every follower, into out (4, B, n): TriggerTerms' fields.

    Args:
        beta1: beta_1.
        threshold: (B,) (beta_2 / divisor) exp(-sigma t).
        z: (B, n, 10) current states [x, v].
        hat_z: (B, n, 10) latest broadcasts (before this instant's events).
        offsets_z: (n, 10) [delta, 0].
        laplacian, pinning: (n, n) L and (n,) c_i.
        leader_z: (B, 10) the leader's current [x_0, v_0].
    """
    B, n, width = z.shape
    tz = hat_z - offsets_z
    disagreement = np.empty_like(tz)
    _disagreement(laplacian, pinning, tz, leader_z, disagreement)
    for b in range(B):
        for i in range(n):
            error_sq = 0.0
            theta = 0.0
            for k in range(width):
                e = hat_z[b, i, k] - z[b, i, k]
                error_sq += e * e
                theta += disagreement[b, i, k] * disagreement[b, i, k]
            out[0, b, i] = error_sq
            out[1, b, i] = theta
            out[2, b, i] = threshold[b]
            out[3, b, i] = error_sq - beta1 * theta - threshold[b]
