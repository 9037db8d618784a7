"""Decentralised observations: what follower i could know, as one flat float32 vector.

The layout is a sequence of named slices (:class:`ObservationLayout`); each has a
unit and a scale (the vector holds value / scale). ``layout.decode(obs)`` gives
back SI values by name, which is how the analytic policies read observations.
With p = ``position_scale`` (m) and s = ``velocity_scale`` (m/s), generalised
positions are scaled by [p, p, p, 1, 1] and velocities by [s, s, s, 1, 1]
(angles stay in rad, rates in rad/s). tx = hat x - delta (formation offsets).

=====================  =========  ==========================================================
slice                  size       content (SI unit before scaling)
=====================  =========  ==========================================================
own_velocity           5          v_i (m/s, rad/s)
own_attitude           2          [theta_i, psi_i] (rad)
measurement_error      10         [hat x_i - x_i, hat v_i - v_i] (m, rad, m/s, rad/s)
own_drift              5          f(x_i(t - tau), v_i(t - tau)) / u_m (dimensionless; the
                                  full vehicle: the residual of its last step)
leader_relative        10         [tx_i - x_0(t), hat v_i - v_0(t)] if pinned, else 0
pinned                 1          c_i
neighbour_relative     10 * d     per in-neighbour slot: [tx_i - tx_j, hat v_i - hat v_j]
neighbour_mask         d          1 for a real in-neighbour, 0 for padding
neighbour_age          d          per in-neighbour slot: time since its latest broadcast / T
                                  (how stale hat x_j is; 0 for padding)
obstacles              11 * k     per observed obstacle within sensing range: centre minus
                                  own position (m), its velocity minus own (m/s), its
                                  acceleration / u_m, D_s (m), its acceleration bound
                                  u_mo / u_m; most critical first (lowest barrier value h
                                  (75); inside D_s, deepest first), or nearest first with
                                  ``ObstacleConfig.slot_order = "distance"``
obstacle_mask          k          1 for a real obstacle slot
window                 3          [window active, phase (t mod T) / T, time since own last
                                  broadcast / T]
trigger_decay          1          exp(-sigma t), the decay of the trigger's threshold (28)
shield_correction      3          the shield's last correction of the translational input,
                                  (u_shielded - u) / u_m at the latest physics step (0
                                  without a shield)
own_prediction_error   5          hat x_i + hat v_i a_i - x_i (m, rad): how far the
                                  constant-velocity prediction the listeners make of
                                  follower i (a_i: the age of its latest broadcast, s)
                                  is from its true generalised position
neighbour_prediction   10 * d     per in-neighbour slot: [(x_i - delta_i) - (hat x_j +
                                  hat v_j a_j - delta_j), v_i - hat v_j] (m, rad, m/s,
                                  rad/s): the own true state against the neighbour's
                                  constant-velocity prediction (0 for padding)
leader_prediction      10         [x_i - delta_i - x_0(t), v_i - v_0(t)] if pinned, else
                                  0: the own true state against the leader
consensus_own_error    10         (number of in-neighbours + c_i) [hat x_i + hat v_i a_i
                                  - x_i, hat v_i - v_i]: the own prediction error, counted
                                  once per consensus term it enters
trigger_threshold      1          (beta_2 / divisor) exp(-sigma t) + epsilon, the trigger's
                                  (28) own threshold (m^2 + (m/s)^2; scaled by p^2;
                                  epsilon: ``CommsConfig.threshold_floor``, 0 by default)
=====================  =========  ==========================================================

Version 4 (:data:`OBSERVATION_VERSION`) against 3: ``trigger_threshold``. v3's
``trigger_decay`` gives exp(-sigma t) but not beta_2 / divisor, which depends on the
team's size (the divisor is n by default: beta_2 / n is 80 m^2 for 5 AUVs, 33.3 for
12), so no function of a v3 observation is the trigger (28) of every scenario. With it,
(28) of every :class:`~auv_marl.policies.ExpertPolicy` is a ratio of two quadratic
forms of the observation (:class:`auv_marl.baselines.networks.TriggerHead`; the expert itself
computes the threshold from its config, the same number).

Version 3 against 2: the four prediction slots at the end.
They are functions of the other slots, but through products (an age times a velocity,
the pinning flag or the in-degree times the own error), which an MLP fits poorly to the
precision a 12-deep consensus needs. With them, the consensus (27) of every
:class:`~auv_marl.policies.ExpertPolicy` (the paper's, the predictive one at any
``own_share``) is an exact linear function of the observation wherever its
acceleration is not clipped by the input box (tested in tests/test_observations_versions.py;
docs/training.md, "What a learned policy sees").

Version 2 against 1: no episode-fraction clock t / max_time
(it meant other things in 30 s and 120 s episodes; the trigger's own decay
exp(-sigma t) replaces it), the in-neighbours' broadcast ages, the shield's correction,
and the obstacle slots ordered by criticality by default.

The vectors are in the world frame (the analytic policies and the shield work there).
:class:`HeadingFrame` gives the same observation in the agent's own heading frame
(every horizontal pair rotated by -psi_i, psi_i itself removed) and turns actions given
in that frame back into the world's: a policy that acts in it is invariant to the
path's heading.

d = the graph's maximum in-degree, k = ``ObstacleConfig.max_observed``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from auv_marl._jit import inline_njit, njit
from auv_marl.config import EnvConfig
from auv_marl.dynamics import ATTITUDE, DOF, STATE_WIDTH
from auv_marl.simulation import Simulation

__all__ = [
    "FRAMES",
    "OBSERVATION_VERSION",
    "OBSTACLE_FEATURES",
    "HeadingFrame",
    "ObservationBuilder",
    "ObservationLayout",
    "Slot",
    "build_state",
    "state_size",
]

OBSERVATION_VERSION = 4
"""The version of the layout below. A learned checkpoint records the version it was
trained on, and one trained on another is refused with a clear error
(:class:`auv_marl.baselines.learned.Checkpoint`): the same sizes may mean other things."""
OBSTACLE_FEATURES = 11
"""Per obstacle slot: relative position (3), relative velocity (3), acceleration (3), D_s, u_mo."""


@dataclass(frozen=True)
class Slot:
    """One named slice of the observation vector."""

    name: str
    start: int
    shape: tuple[int, ...]
    unit: str
    scale: np.ndarray
    """Broadcastable to ``shape``: the vector stores value / scale."""
    size: int = field(init=False)
    slice: slice = field(init=False)

    def __post_init__(self) -> None:
        size = int(np.prod(self.shape))
        object.__setattr__(self, "size", size)
        object.__setattr__(self, "slice", slice(self.start, self.start + size))


class ObservationLayout:
    """The named slices of an observation, their units and scales."""

    def __init__(self, config: EnvConfig, max_in_degree: int) -> None:
        p, s = config.position_scale, config.velocity_scale
        u_m = config.dynamics.u_max
        self.position_scale = np.array([p, p, p, 1.0, 1.0])
        self.velocity_scale = np.array([s, s, s, 1.0, 1.0])
        state_scale = np.concatenate([self.position_scale, self.velocity_scale])
        k = config.obstacles.max_observed
        obstacle_scale = np.array([p, p, p, s, s, s, u_m, u_m, u_m, p, u_m])
        spec: list[tuple[str, tuple[int, ...], str, np.ndarray]] = [
            ("own_velocity", (5,), "m/s, rad/s", self.velocity_scale),
            ("own_attitude", (2,), "rad", np.ones(2)),
            ("measurement_error", (10,), "m, rad, m/s, rad/s", state_scale),
            ("own_drift", (5,), "m/s^2, rad/s^2", np.full(5, u_m)),
            ("leader_relative", (10,), "m, rad, m/s, rad/s", state_scale),
            ("pinned", (1,), "1", np.ones(1)),
            ("neighbour_relative", (max_in_degree, 10), "m, rad, m/s, rad/s", state_scale),
            ("neighbour_mask", (max_in_degree,), "1", np.ones(1)),
            ("neighbour_age", (max_in_degree,), "s", np.full(1, config.comms.period)),
            ("obstacles", (k, OBSTACLE_FEATURES), "m, m/s, m/s^2, m, m/s^2", obstacle_scale),
            ("obstacle_mask", (k,), "1", np.ones(1)),
            ("window", (3,), "1, 1, s", np.array([1.0, 1.0, config.comms.period])),
            ("trigger_decay", (1,), "1", np.ones(1)),
            ("shield_correction", (3,), "m/s^2", np.full(3, u_m)),
            ("own_prediction_error", (5,), "m, rad", self.position_scale),
            ("neighbour_prediction", (max_in_degree, 10), "m, rad, m/s, rad/s", state_scale),
            ("leader_prediction", (10,), "m, rad, m/s, rad/s", state_scale),
            ("consensus_own_error", (10,), "m, rad, m/s, rad/s", state_scale),
            ("trigger_threshold", (1,), "m^2 + (m/s)^2", np.full(1, p * p)),
        ]
        self.slots: dict[str, Slot] = {}
        start = 0
        for name, shape, unit, scale in spec:
            slot = Slot(name, start, shape, unit, scale)
            self.slots[name] = slot
            start += slot.size
        self.size = start
        self._scale = np.concatenate(
            [np.broadcast_to(slot.scale, slot.shape).ravel() for slot in self.slots.values()]
        )

    def __getitem__(self, name: str) -> Slot:
        return self.slots[name]

    @property
    def scale(self) -> np.ndarray:
        """(size,) each entry's scale: SI value = entry * scale (a copy)."""
        return self._scale.copy()

    def si(self, obs: np.ndarray) -> np.ndarray:
        """Observations (..., size) in SI units, float64: value = entry * scale."""
        return np.asarray(obs, dtype=float) * self._scale

    def decode(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        """SI values by name from observations of shape (..., size)."""
        values = self.si(obs)  # one product, then views
        lead = values.shape[:-1]
        return {
            name: values[..., slot.slice].reshape(*lead, *slot.shape)
            for name, slot in self.slots.items()
        }

    def describe(self) -> str:
        """A text table of the layout."""
        rows = [f"{'slice':<20} {'indices':<12} {'shape':<10} unit"]
        for slot in self.slots.values():
            span = f"{slot.start}:{slot.start + slot.size}"
            rows.append(f"{slot.name:<20} {span:<12} {slot.shape!s:<10} {slot.unit}")
        return "\n".join(rows)


FRAMES = ("world", "heading")
"""The frames a policy may see observations and give actions in (:class:`HeadingFrame`)."""


class HeadingFrame:
    """Observations and actions in each agent's own heading frame.

    The frame turns with the agent's yaw psi_i about the vertical: every horizontal (x, y)
    pair of the observation (own velocity and drift, measurement error, leader and
    neighbour relatives, the obstacles' relative position, velocity and acceleration,
    the shield's correction) is rotated by -psi_i, and psi_i itself is set to 0 (the yaw
    differences, pitch and rates do not change with the heading). A policy that sees
    :meth:`observe` and acts through :meth:`to_world` does the same thing on a path
    heading 0 rad as on one heading 1.6 rad.

    The pairs include the v3 prediction slots (the own prediction error, each neighbour
    prediction's and the leader prediction's position and velocity parts, the own
    error's). The action's horizontal pair is rotated back by psi_i and clipped to the
    world's box: a frame action in [-sqrt 2, sqrt 2] (:attr:`action_bound`) reaches
    every corner of the world's [-1, 1] box. The invariance is exact while the
    horizontal action stays within the unit disc (useful actions are 0.04-0.2 of the
    bound); beyond it the world's per-axis box (and its per-axis speed limit, the
    shield's input box) clips it by an amount that depends on the heading, and a frame
    action beyond +-sqrt 2 is clipped in the frame first, which turns its direction
    (training/imitate.py's loss models the world's clip only; a wide frame bound,
    measured in docs/training.md, "What was left before v4", did no better).

    Args:
        layout: the observation layout (world frame) the env builds.
    """

    def __init__(self, layout: ObservationLayout) -> None:
        pairs: list[tuple[int, int]] = []

        def add(name: str, offsets: tuple[int, ...], stride: int = 0) -> None:
            slot = layout[name]
            rows = slot.shape[0] if len(slot.shape) == 2 else 1
            for row in range(rows):
                for offset in offsets:
                    first = slot.start + row * stride + offset
                    pairs.append((first, first + 1))

        add("own_velocity", (0,))
        add("measurement_error", (0, 5))
        add("own_drift", (0,))
        add("leader_relative", (0, 5))
        add("neighbour_relative", (0, 5), stride=10)
        add("obstacles", (0, 3, 6), stride=OBSTACLE_FEATURES)
        add("shield_correction", (0,))
        add("own_prediction_error", (0,))
        add("neighbour_prediction", (0, 5), stride=10)
        add("leader_prediction", (0, 5))
        add("consensus_own_error", (0, 5))
        self.layout = layout
        self.first = np.array([p[0] for p in pairs], dtype=np.int64)
        self.second = np.array([p[1] for p in pairs], dtype=np.int64)
        self.yaw_index = layout["own_attitude"].start + 1  # psi_i, rad (scale 1)

    action_bound = math.sqrt(2.0)
    """Bound of the frame action's horizontal components."""

    def yaw(self, obs: np.ndarray) -> np.ndarray:
        """(...,) psi_i, rad, from world-frame observations (..., size)."""
        return np.asarray(obs)[..., self.yaw_index]

    def observe(self, obs: np.ndarray) -> np.ndarray:
        """World-frame observations (..., size) in the heading frame (a new array, its dtype)."""
        obs = np.asarray(obs)
        psi = obs[..., self.yaw_index : self.yaw_index + 1]
        c, s = np.cos(psi), np.sin(psi)
        x, y = obs[..., self.first], obs[..., self.second]
        out = obs.copy()
        out[..., self.first] = c * x + s * y
        out[..., self.second] = c * y - s * x
        out[..., self.yaw_index] = 0.0
        return out

    def to_world(self, action: np.ndarray, obs: np.ndarray) -> np.ndarray:
        """Frame actions (..., dim) of the agents whose world-frame observations are ``obs``
        (..., size) as world actions, clipped to [-1, 1] (a new float32 array)."""
        return np.clip(self.rotate(action, self.yaw(obs)), -1.0, 1.0).astype(np.float32)

    def to_frame(self, action: np.ndarray, obs: np.ndarray) -> np.ndarray:
        """World actions (..., dim) in the heading frame (float32): what a policy acting in
        the frame gives for them."""
        return self.rotate(action, -self.yaw(obs)).astype(np.float32)

    @staticmethod
    def rotate(action: np.ndarray, angle: np.ndarray) -> np.ndarray:
        """Actions (..., dim) with their horizontal pair turned by ``angle`` (...,) rad
        (a new float64 array): +psi_i takes frame actions to the world, -psi_i back."""
        action = np.array(action, dtype=float)
        c, s = np.cos(angle), np.sin(angle)
        x, y = action[..., 0].copy(), action[..., 1].copy()
        action[..., 0] = c * x - s * y
        action[..., 1] = s * x + c * y
        return action


# Where _observe writes the fields that have no start argument of their own: their
# starts in the layout, passed as one int array in this order (the kernel's own names).
_STARTS = (
    "own_velocity",
    "own_attitude",
    "measurement_error",
    "own_drift",
    "leader_relative",
    "trigger_decay",
    "shield_correction",
    "neighbour_prediction",
    "leader_prediction",
    "consensus_own_error",
    "trigger_threshold",
)


@inline_njit
def _nearest(distances: np.ndarray, take: int, order: np.ndarray) -> None:
    """The indices of the ``take`` smallest ``distances`` (m,), nearest first (a tie goes to
    the lower index), into ``order`` (>= take,): O(m take), no allocation (numba's argsort
    of a few obstacles costs more than the rest of an observation)."""
    kept = 0
    for o in range(distances.shape[0]):
        d = distances[o]
        if kept == take and d >= distances[order[kept - 1]]:
            continue
        slot = kept if kept < take else take - 1
        while slot > 0 and distances[order[slot - 1]] > d:
            order[slot] = order[slot - 1]
            slot -= 1
        order[slot] = o
        kept = min(kept + 1, take)


@inline_njit
def _barrier_keys(
    z: np.ndarray,
    features: np.ndarray,
    distances: np.ndarray,
    sensing_range: float,
    u_max: float,
    keys: np.ndarray,
) -> None:
    """Per obstacle (m,), into ``keys``: the barrier value h (75) of the agent (its state z
    (10,)) and the obstacle (``features`` (m, 11)), with braking u_max + u_mo; at or inside
    D_s, gap - 1e9 (before all others, the deepest first); +inf beyond ``sensing_range``
    (never observed). The lowest is the most critical."""
    for o in range(features.shape[0]):
        d = distances[o]
        gap = d - features[o, 9]
        if not d < sensing_range:
            keys[o] = math.inf
        elif gap <= 0.0:
            keys[o] = gap - 1e9  # before every h (which is far smaller), deepest first
        else:
            radial = 0.0
            for k in range(3):
                radial += (z[k] - features[o, k]) * (z[5 + k] - features[o, 3 + k])
            keys[o] = math.sqrt(2.0 * (u_max + features[o, 10]) * gap) + radial / d


@njit
def _observe(
    z: np.ndarray,
    hat_z: np.ndarray,
    heard: bool,
    heard_z: np.ndarray,
    heard_step: np.ndarray,
    offsets_z: np.ndarray,
    leader_z: np.ndarray,
    drift: np.ndarray,
    template: np.ndarray,
    inverse: np.ndarray,
    starts: np.ndarray,
    neighbours: np.ndarray,
    neighbour_inverse: np.ndarray,
    neighbour_start: int,
    neighbour_age: np.ndarray,
    age_start: int,
    obstacle_features: np.ndarray,
    distances: np.ndarray,
    max_observed: int,
    sensing_range: float,
    by_barrier: bool,
    u_max: float,
    obstacle_inverse: np.ndarray,
    obstacle_start: int,
    mask_start: int,
    window_active: np.ndarray,
    step_index: np.ndarray,
    last_broadcast_step: np.ndarray,
    dt: float,
    period: float,
    sigma: float,
    window_start: int,
    correction: np.ndarray,
    correction_inverse: float,
    prediction_start: int,
    prediction_inverse: np.ndarray,
    consensus_count: np.ndarray,
    threshold: float,
    threshold_floor: float,
    out: np.ndarray,
) -> None:
    """Write every follower's observation (the module's layout) into out (B, n, size).

    Args:
        z, hat_z: (B, n, 10) states and latest broadcasts.  offsets_z: (n, 10) [delta, 0].
        heard: whether follower i's view of neighbour j is ``heard_z[b, i, j]`` (B, n, n,
            10), sent at ``heard_step[b, i, j]`` (the acoustic channel), else ``hat_z[b, j]``
            sent at ``last_broadcast_step[b, j]`` (the ideal channel).
        leader_z: (B, 10).  drift: (B, n, 5) f of the delayed states.
        template: (n, size) the constant entries (pinned, neighbour mask), zero elsewhere.
        inverse: (n, size) 1 / scale per entry of the layout (the ``leader_relative`` part
            zero for unpinned followers).
        starts: (len(_STARTS),) where the fields named in ``_STARTS`` start, in that order.
        neighbours: (n, d) in-neighbour per slot (any index for padding, whose inverse is 0).
        neighbour_inverse: (n, d, 10).  neighbour_age: (n, d) dt / T for a real
            in-neighbour, 0 for padding.
        obstacle_features: (B, m, 11) [centre, velocity, acceleration, D_s, u_mo].
        distances: (B, n, m) follower to obstacle-centre distances.
        by_barrier: fill the slots by the barrier value h (75) (with braking u_max + u_mo),
            lowest first (``ObstacleConfig.slot_order = "barrier"``), else nearest first.
        obstacle_inverse: (11,) 1 / scale per obstacle feature.
        window_active: (B, n).  step_index: (B,).  last_broadcast_step: (B, n).
        correction: (B, n, 3) the shield's last correction, m/s^2 (zeros without one);
            written times ``correction_inverse`` (1 / u_m) into ``shield_correction``.
        prediction_start: where ``own_prediction_error`` starts.
        prediction_inverse: (5,) 1 / the position scale (the neighbour slots take
            ``neighbour_inverse``, the leader and own-error slots the ``leader_relative``
            and ``measurement_error`` parts of ``inverse``).
        consensus_count: (n,) sum_j a_ij + c_i, the own state's weight in the sum s_i.
        threshold, threshold_floor: (beta_2 / divisor) and epsilon over the
            ``trigger_threshold`` scale: that entry is threshold exp(-sigma t) + floor.
    """
    B, n = z.shape[0], z.shape[1]
    velocity_at, attitude_at, error_at, drift_at, leader_at = starts[0:5]
    decay_at, correction_at, neighbour_prediction_at = starts[5:8]
    leader_prediction_at, own_error_at, threshold_at = starts[8:11]
    d = neighbours.shape[1]
    m = obstacle_features.shape[1]
    take = min(max_observed, m)
    features = obstacle_features.shape[2]
    order = np.empty(max(take, 1), dtype=np.int64)
    keys = np.empty(m)
    for b in range(B):
        t = step_index[b] * dt
        decay = math.exp(-sigma * t)  # the same for every follower of the env
        for i in range(n):
            row = out[b, i]
            row[:] = template[i]
            inv = inverse[i]
            for j in range(DOF):
                row[velocity_at + j] = z[b, i, DOF + j] * inv[velocity_at + j]
            for j in range(2):
                row[attitude_at + j] = z[b, i, ATTITUDE.start + j] * inv[attitude_at + j]
            for j in range(STATE_WIDTH):
                row[error_at + j] = (hat_z[b, i, j] - z[b, i, j]) * inv[error_at + j]
            for j in range(DOF):
                row[drift_at + j] = drift[b, i, j] * inv[drift_at + j]
            for j in range(STATE_WIDTH):  # leader relative: tx_i - x_0, hat v_i - v_0
                relative = hat_z[b, i, j] - offsets_z[i, j] - leader_z[b, j]
                row[leader_at + j] = relative * inv[leader_at + j]
            for slot in range(d):
                nb = neighbours[i, slot]
                view = heard_z[b, i, nb] if heard else hat_z[b, nb]
                sent = heard_step[b, i, nb] if heard else last_broadcast_step[b, nb]
                base = neighbour_start + STATE_WIDTH * slot
                for j in range(STATE_WIDTH):
                    relative = (hat_z[b, i, j] - offsets_z[i, j]) - (view[j] - offsets_z[nb, j])
                    row[base + j] = relative * neighbour_inverse[i, slot, j]
                row[age_start + slot] = (step_index[b] - sent) * neighbour_age[i, slot]
            if take > 0:
                if by_barrier:
                    _barrier_keys(z[b, i], obstacle_features[b], distances[b, i],
                                  sensing_range, u_max, keys)  # fmt: skip
                    _nearest(keys, take, order)
                else:
                    _nearest(distances[b, i], take, order)
                for slot in range(take):
                    o = order[slot]
                    if distances[b, i, o] >= sensing_range:
                        break  # nearest first: the remaining slots are unseen as well
                    base = obstacle_start + features * slot
                    for j in range(features):
                        value = obstacle_features[b, o, j]
                        if j < 3:
                            value -= z[b, i, j]  # centre minus own position
                        elif j < 6:
                            value -= z[b, i, DOF + j - 3]  # velocity minus own velocity
                        row[base + j] = value * obstacle_inverse[j]
                    row[mask_start + slot] = 1.0
            row[window_start] = 1.0 if window_active[b, i] else 0.0
            row[window_start + 1] = (t % period) / period
            row[window_start + 2] = (step_index[b] - last_broadcast_step[b, i]) * (dt / period)
            row[decay_at] = decay
            for k in range(3):
                row[correction_at + k] = correction[b, i, k] * correction_inverse
            # the constant-velocity predictions hat x + hat v a (a: the broadcast's age, s);
            # the own prediction's error also once per term of s_i (consensus_own_error)
            own_age = (step_index[b] - last_broadcast_step[b, i]) * dt
            count = consensus_count[i]
            for j in range(DOF):
                predicted = hat_z[b, i, j] + hat_z[b, i, DOF + j] * own_age
                row[prediction_start + j] = (predicted - z[b, i, j]) * prediction_inverse[j]
                row[own_error_at + j] = count * (predicted - z[b, i, j]) * prediction_inverse[j]
                own_rate_error = hat_z[b, i, DOF + j] - z[b, i, DOF + j]
                rate_at = own_error_at + DOF + j  # its scale: measurement_error's rate part
                row[rate_at] = count * own_rate_error * inv[error_at + DOF + j]
            for slot in range(d):
                nb = neighbours[i, slot]
                view = heard_z[b, i, nb] if heard else hat_z[b, nb]
                sent = heard_step[b, i, nb] if heard else last_broadcast_step[b, nb]
                age = (step_index[b] - sent) * dt
                base = neighbour_prediction_at + STATE_WIDTH * slot
                for j in range(DOF):
                    predicted = view[j] + view[DOF + j] * age - offsets_z[nb, j]
                    relative = (z[b, i, j] - offsets_z[i, j]) - predicted
                    row[base + j] = relative * neighbour_inverse[i, slot, j]  # 0 for padding
                    relative_v = z[b, i, DOF + j] - view[DOF + j]
                    row[base + DOF + j] = relative_v * neighbour_inverse[i, slot, DOF + j]
            for j in range(STATE_WIDTH):  # the true own state against the leader (0 unpinned)
                relative = z[b, i, j] - offsets_z[i, j] - leader_z[b, j]
                row[leader_prediction_at + j] = relative * inv[leader_at + j]
            row[threshold_at] = threshold * decay + threshold_floor


class ObservationBuilder:
    """Fills observations for a simulation; the constant parts are computed once."""

    dtype: type = np.float32
    """The observations' type: the spaces' float32 (``benchmarks/float32_effect.py`` sets
    float64 on one builder to measure what the rounding changes)."""

    def __init__(self, sim: Simulation, layout: ObservationLayout) -> None:
        self.sim = sim
        self.layout = layout
        n = sim.n_agents
        self.starts = np.array([layout[name].start for name in _STARTS], dtype=np.int64)
        # 1 / scale per entry of the layout; the leader part is zero for unpinned followers.
        self.inverse = np.tile(1.0 / layout.scale, (n, 1))
        self.inverse[:, layout["leader_relative"].slice] *= sim.pinning[:, None]
        neighbours = sim.graph.neighbours  # (n, d), -1 = padding
        valid = neighbours >= 0
        self.safe_neighbours = np.ascontiguousarray(np.where(valid, neighbours, 0), dtype=np.int64)
        nb = layout["neighbour_relative"]
        self.neighbour_start = nb.start
        self.neighbour_inverse = np.ascontiguousarray(
            np.broadcast_to(valid[:, :, None] / nb.scale, (*valid.shape, 10))
        )  # (n, d, 10), zero for padding
        self.obstacle_start = layout["obstacles"].start
        self.obstacle_inverse = 1.0 / layout["obstacles"].scale
        self.mask_start = layout["obstacle_mask"].start
        self.window_start = layout["window"].start
        self.age_start = layout["neighbour_age"].start
        self.neighbour_age = np.ascontiguousarray(valid * (sim.dt / sim.config.comms.period))
        self.correction_inverse = 1.0 / float(sim.config.dynamics.u_max)
        self.prediction_start = layout["own_prediction_error"].start
        threshold_scale = float(layout["trigger_threshold"].scale[0])
        self.threshold = sim.config.comms.beta2 / sim.threshold_divisor / threshold_scale
        self.threshold_floor = sim.config.comms.threshold_floor / threshold_scale
        self.consensus_count = np.ascontiguousarray(valid.sum(axis=1) + sim.pinning, dtype=float)
        self.prediction_inverse = 1.0 / layout.position_scale
        self._no_correction = np.zeros((sim.num_envs, n, 3))
        self._unheard_z = np.zeros(
            (0, 0, 0, STATE_WIDTH)
        )  # (the ideal channel: nothing heard apart)
        self._unheard_step = np.zeros((0, 0, 0), dtype=np.int64)
        self.template = np.zeros((n, layout.size))
        self.template[:, layout["pinned"].slice] = sim.pinning[:, None]
        self.template[:, layout["neighbour_mask"].slice] = valid.astype(float)
        self.period = sim.config.comms.period
        self.max_observed = sim.config.obstacles.max_observed
        self.sensing_range = sim.config.obstacles.sensing_range
        self.by_barrier = sim.config.obstacles.slot_order == "barrier"
        self.u_max = float(sim.config.dynamics.u_max)
        self._features = np.empty((0, 0, OBSTACLE_FEATURES))
        self._features_version = -1

    def _obstacle_features(self) -> np.ndarray:
        """(B, m, OBSTACLE_FEATURES) [centre, velocity, acceleration, D_s, u_mo] now, the
        velocity and the bound relative to the water (with a current, an obstacle's
        velocity minus the own is the relative velocity a sonar measures); kept while the
        obstacles stand still in still water and the field is not drawn again."""
        sim = self.sim
        obstacles = sim.obstacles
        still = not obstacles.is_moving and not sim.has_current
        if still and self._features_version == obstacles.version:
            return self._features
        self._features = np.concatenate(
            [
                sim.obstacle_positions,
                sim.obstacle_water_velocities,
                sim.obstacle_accelerations,
                obstacles.safety_distances[..., None],
                sim.obstacle_acceleration_bounds[..., None],
            ],
            axis=-1,
        )
        self._features_version = obstacles.version if still else -1
        return self._features

    def build(self, correction: np.ndarray | None = None) -> np.ndarray:
        """Every follower's observation, (B, n, layout.size) float32 (a new array).

        Args:
            correction: (B, n, 3) the shield's last correction of the translational
                input, m/s^2 (:attr:`Shield.last_correction
                <auv_marl.shield.Shield.last_correction>`); None: no shield, zeros.
        """
        sim = self.sim
        out: np.ndarray = np.empty((sim.num_envs, sim.n_agents, self.layout.size), dtype=self.dtype)
        heard = sim.acoustic
        _observe(
            sim.z,
            sim.hat_z,
            heard,
            sim.heard_z if heard else self._unheard_z,
            sim.heard_step if heard else self._unheard_step,
            sim.offsets_z,
            sim.leader_z,
            sim.drift,
            self.template,
            self.inverse,
            self.starts,
            self.safe_neighbours,
            self.neighbour_inverse,
            self.neighbour_start,
            self.neighbour_age,
            self.age_start,
            self._obstacle_features(),
            sim.obstacle_distances,
            self.max_observed,
            self.sensing_range,
            self.by_barrier,
            self.u_max,
            self.obstacle_inverse,
            self.obstacle_start,
            self.mask_start,
            sim.window_active,
            sim.step_index,
            sim.last_broadcast_step,
            sim.dt,
            self.period,
            float(sim.config.comms.sigma),
            self.window_start,
            self._no_correction if correction is None else correction,
            self.correction_inverse,
            self.prediction_start,
            self.prediction_inverse,
            self.consensus_count,
            self.threshold,
            self.threshold_floor,
            out,
        )
        return out


def state_size(config: EnvConfig) -> int:
    """Length of :func:`build_state`'s vector."""
    return 20 * config.n_agents + 8 + 7 * config.obstacles.count + 2


def build_state(sim: Simulation, layout: ObservationLayout) -> np.ndarray:
    """The global state for centralised critics, (B, state_size) float32.

    Per follower [x_i - delta_i - x_0, v_i - v_0, hat x_i - x_i, hat v_i - v_i] (scaled as
    in the observations), then the leader's [z_0 / p, theta_0, psi_0, v_0 (scaled)], then per
    obstacle [centre - leader position (/ p), velocity (/ s), D_s / p], then
    [phase (t mod T) / T, t / max_time]. Everything is relative to the leader, so the state
    does not grow with the distance travelled.
    """
    cfg = sim.config
    B = sim.num_envs
    ps, vs = layout.position_scale, layout.velocity_scale
    per_agent = np.concatenate(
        [
            (sim.x - sim.offsets - sim.leader_x[:, None]) / ps,
            (sim.v - sim.leader_v[:, None]) / vs,
            (sim.hat_x - sim.x) / ps,
            (sim.hat_v - sim.v) / vs,
        ],
        axis=-1,
    ).reshape(B, -1)
    leader = np.concatenate([sim.leader_x[:, 2:] / ps[2:], sim.leader_v / vs], axis=-1)
    p_scale = cfg.position_scale
    obstacles = np.concatenate(
        [
            (sim.obstacle_positions - sim.leader_x[:, None, :3]) / p_scale,
            sim.obstacle_velocities / cfg.velocity_scale,
            sim.obstacles.safety_distances[..., None] / p_scale,
        ],
        axis=-1,
    ).reshape(B, -1)
    period = cfg.comms.period
    clock = np.stack([(sim.time % period) / period, sim.time / cfg.max_time], axis=-1)
    return np.concatenate([per_agent, leader, obstacles, clock], axis=-1).astype(np.float32)
