"""The per-agent infos of the PettingZoo face: flat, numeric, the same keys always.

Every value is a Python bool, int or float, and every agent has the same keys at
``reset`` and at every ``step``, for every scenario and communication mode, so that
clients which turn infos into tensor specs (TorchRL's ``PettingZooWrapper``, BenchMARL,
RLlib) can. A shielded env (``parallel_env(..., shield=True)`` or
:class:`~auv_marl.wrappers.CBFShield`) adds :data:`SHIELD_KEYS`, at reset too.

=========================  ==============================================================
key                        value
=========================  ==============================================================
triggered                  bool: this agent broadcast during the step
trigger_count              int: its broadcasts this episode (forced samples included)
window_active              bool: a communication window is open
position_error             float, m: ||p_i - p_0 - delta_i|| to its formation slot
velocity_error             float, m/s
attitude_error             float, rad
min_obstacle_distance      float, m: to the nearest obstacle centre (inf without one)
collision                  bool
lost_control               bool: a full-model vehicle lost control (its pitch reached 85
                           deg, or its state blew up); it ends the episode (always False
                           with model (23))
action_clipped             bool: its action was clipped to [-1, 1]
messages_delivered         int: messages from its in-neighbours that reached it this
                           episode (with the ideal channel, all their broadcasts)
messages_lost              int: those lost (out of range, or the channel's loss chance;
                           acoustic channel, docs/communication.md)
messages_collided          int: those lost to collisions at it (acoustic, with a bit rate)
broadcasts_blocked         int: its broadcasts that had to wait (its modem busy, outside
                           its TDMA slot), each counted once
message_age                float, s: the age of the oldest message it holds of an
                           in-neighbour (0 without one)
time                       float, s
reward_<term>              float: each weighted reward term of
                           :data:`auv_marl.rewards.TERMS` (0.0 at reset); they sum to
                           the reward
shield_active              bool (shielded): a QP or a fallback changed the action
shield_correction          float, m/s^2 (shielded): the step's largest ||u_f - u||
shield_status              int (shielded): the step's most severe filter status, a code
                           of :data:`SHIELD_STATUS_CODES`
shield_unguarded           bool (shielded): a physics step of the step was outside the
                           guarantee (a slack-relaxed QP, a fallback, the full vehicle's
                           failed exact check: docs/safety.md)
=========================  ==============================================================

Before the infos were flat, ``reward_terms`` was one nested dict and ``shield_status``
a string:
:func:`reward_terms` and :func:`shield_status_name` give them back from a flat info.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from auv_marl.filter import STATUSES
from auv_marl.rewards import TERMS

__all__ = [
    "BASE_KEYS",
    "CHANNEL_KEYS",
    "REWARD_KEYS",
    "SHIELD_KEYS",
    "SHIELD_STATUS_CODES",
    "reward_terms",
    "shield_status_name",
]

REWARD_KEYS = tuple(f"reward_{term}" for term in TERMS)
"""``reward_<term>`` for each term of :data:`auv_marl.rewards.TERMS`, in its order."""

CHANNEL_KEYS = (
    "messages_delivered",
    "messages_lost",
    "messages_collided",
    "broadcasts_blocked",
    "message_age",
)
"""The channel's keys, in the order of :meth:`auv_marl.simulation.Simulation.channel_summary`."""

BASE_KEYS = (
    "triggered",
    "trigger_count",
    "window_active",
    "position_error",
    "velocity_error",
    "attitude_error",
    "min_obstacle_distance",
    "collision",
    "lost_control",
    "action_clipped",
    *CHANNEL_KEYS,
    "time",
    *REWARD_KEYS,
)
"""Every agent's info keys, in order, at reset and at every step."""

SHIELD_KEYS = ("shield_active", "shield_correction", "shield_status", "shield_unguarded")
"""The keys a shielded env adds."""

SHIELD_STATUS_CODES = dict(enumerate(STATUSES))
"""``shield_status`` code -> name, in order of severity (auv_marl.filter): 0
passthrough (the action unchanged), 1 solved (the QP changed it), 2 relaxed (the QP was
infeasible: its safety rows alone, or a slack-relaxed QP), 3 fallback (inside a
barrier, or the relaxed QP failed too: the largest admissible push out)."""


def reward_terms(info: Mapping[str, Any]) -> dict[str, float]:
    """The weighted reward terms of one agent's info, by term name (what
    ``info["reward_terms"]`` was before the infos were flat)."""
    return {term: float(info[key]) for term, key in zip(TERMS, REWARD_KEYS, strict=True)}


def shield_status_name(code: int) -> str:
    """The name of a ``shield_status`` code (:data:`SHIELD_STATUS_CODES`).

    Raises:
        ValueError: not one of the codes.
    """
    integer = isinstance(code, (int, np.integer)) and not isinstance(code, bool)
    if not integer or int(code) not in SHIELD_STATUS_CODES:
        raise ValueError(
            f"shield_status = {code!r} is invalid: expected one of "
            f"{sorted(SHIELD_STATUS_CODES)} ({SHIELD_STATUS_CODES})"
        )
    return SHIELD_STATUS_CODES[int(code)]
