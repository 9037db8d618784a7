"""Per-agent reward terms, accumulated over the physics steps of one decision.

Weights come from :class:`~auv_marl.config.RewardConfig`. Per follower i, over a
decision of ``decision_interval`` physics steps of h seconds:

================  ======================================================================
tracking          -w * sum_k h (||p_i - delta_i - p_0|| + ||v_i - v_0|| + ||att_i - att_0||)
control_effort    -w * sum_k h ||u_applied / u_m||^2
broadcast         -w * (physics steps of the decision with a broadcast; those whose only
                  broadcasts were forced window-start samples only with
                  ``charge_forced_broadcasts``)
collision         -w if the follower was in collision at an instant of the decision
safety_margin     -w * sum_k h clip(1 - (min_o (d_io - D_s,o)) / margin, 0, 1)
shield_correction -w * sum_k h ||u_shielded - u|| / u_m (what the CBF shield changed of
                  the commanded input u; 0 without a shield)
neighbour_        w * mean over i's out-neighbours j (the followers receiving i's
tracking          broadcasts) of j's weighted tracking term (<= 0; 0 without out-neighbours)
================  ======================================================================

Running terms are time integrals, so their scale does not depend on the decision
interval. Arrays are (B, n), batched like the core; the PettingZoo face reads row 0.

``RewardConfig.form = "bounded"`` (the RL tasks of version 1, docs/tasks.md) divides
every running term by the decision's duration (a mean rate, so the reward per decision
does not grow with the interval either) and replaces the tracking integral by the mean of
the saturated error x / (1 + x), with x = ||e_p|| / s_p + ||e_v|| / s_v + ||e_att|| / s_a
(``error_scales``): in [-w, 0] per decision, near 0 for the expert and near -w for a
team left behind. ``shaping`` adds w_s (gamma Phi(s') - Phi(s)) with Phi = -x, x at the
decision's first and last instants (Phi = 0 at a terminal state): the potential-based
shaping of Ng, Harada and Russell (1999), which leaves the optimal policy of the
gamma-discounted task unchanged and pays for closing a gap however large it is. A
collision, which ends the whole team's episode, costs every follower of the team
w_collision + w_tracking x (the decisions the episode had left): ending the episode is
never cheaper than finishing it at the tracking term's worst. The raw terms (``raw``) are
the integrals in both forms.
"""

from __future__ import annotations

import math

import numpy as np

from auv_marl._jit import njit
from auv_marl.config import RewardConfig
from auv_marl.simulation import Simulation

__all__ = ["TERMS", "RewardAccumulator"]

TERMS = (
    "tracking",
    "control_effort",
    "broadcast",
    "collision",
    "safety_margin",
    "shield_correction",
    "neighbour_tracking",
)


TRACKING, EFFORT, BROADCAST, COLLISION, MARGIN, SHIELD, NEIGHBOURS = range(len(TERMS))


@njit
def _accumulate(
    errors: np.ndarray,
    applied_u: np.ndarray,
    distances: np.ndarray,
    safety_distances: np.ndarray,
    broadcast: np.ndarray,
    forced_broadcast: np.ndarray,
    charge_forced: bool,
    collided: np.ndarray,
    commanded: np.ndarray,
    shielded: np.ndarray,
    dt: float,
    effort_scale: float,
    correction_scale: float,
    margin: float,
    live: np.ndarray,
    raw: np.ndarray,
) -> None:
    """Add one physics step to the raw (unweighted) terms ``raw`` (len(TERMS), B, n).

    Args:
        errors: (3, B, n) tracking errors.  applied_u: (B, n, 5).
        distances: (B, n, m) to obstacle centres.  safety_distances: (B, m).
        broadcast, collided: (B, n) this step's broadcasts and collisions.
        forced_broadcast: (B, n) broadcasts that were forced samples only; charged if
            ``charge_forced``.
        commanded, shielded: (B, n, 5) the input commanded and what the shield made of it
            (the same array without a shield).
        live: (B,) the envs whose episode still runs in this decision (the others add nothing).
    """
    B, n = applied_u.shape[0], applied_u.shape[1]
    for b in range(B):
        if not live[b]:
            continue
        for i in range(n):
            raw[TRACKING, b, i] += (errors[0, b, i] + errors[1, b, i] + errors[2, b, i]) * dt
            square = 0.0
            for k in range(applied_u.shape[2]):
                square += applied_u[b, i, k] * applied_u[b, i, k]
            raw[EFFORT, b, i] += square * effort_scale
            charged = broadcast[b, i] and (charge_forced or not forced_broadcast[b, i])
            raw[BROADCAST, b, i] += 1.0 if charged else 0.0
            change = 0.0
            for k in range(commanded.shape[2]):
                change += (shielded[b, i, k] - commanded[b, i, k]) ** 2
            raw[SHIELD, b, i] += math.sqrt(change) * correction_scale
            if collided[b, i]:
                raw[COLLISION, b, i] = 1.0
            if distances.shape[2] == 0:
                continue
            gap = math.inf
            for o in range(distances.shape[2]):
                gap = min(gap, distances[b, i, o] - safety_distances[b, o])
            raw[MARGIN, b, i] += min(max(1.0 - gap / margin, 0.0), 1.0) * dt


@njit
def _accumulate_bounded(
    errors: np.ndarray,
    inverse_scales: np.ndarray,
    dt: float,
    live: np.ndarray,
    saturated: np.ndarray,
    last_x: np.ndarray,
    steps: np.ndarray,
) -> None:
    """Add one physics step of the bounded form: ``saturated`` (B, n) += dt x / (1 + x),
    ``last_x`` (B, n) = x, ``steps`` (B,) += 1, for the ``live`` (B,) envs; x is the scaled
    error sum_k errors[k] * inverse_scales[k] (errors (3, B, n))."""
    for b in range(errors.shape[1]):
        if not live[b]:
            continue
        steps[b] += 1
        for i in range(errors.shape[2]):
            x = (
                errors[0, b, i] * inverse_scales[0]
                + errors[1, b, i] * inverse_scales[1]
                + errors[2, b, i] * inverse_scales[2]
            )
            saturated[b, i] += x / (1.0 + x) * dt
            last_x[b, i] = x


@njit
def _weigh(
    raw: np.ndarray, negative_weights: np.ndarray, terms: np.ndarray, reward: np.ndarray
) -> None:
    """terms = raw * negative_weights (len(TERMS), B, n) and reward = their sum over the
    terms, added in TERMS order (B, n)."""
    for b in range(raw.shape[1]):
        for i in range(raw.shape[2]):
            total = 0.0
            for t in range(raw.shape[0]):
                value = raw[t, b, i] * negative_weights[t]
                terms[t, b, i] = value
                total = value if t == 0 else total + value
            reward[b, i] = total


class RewardAccumulator:
    """Accumulates the raw terms of a decision for a batch, then weights them.

    ``raw`` (len(TERMS), B, n) holds, in TERMS order, the integrated tracking error
    (m s + ...), the integrated effort, the number of physics steps with a charged
    broadcast (a step may hold two: a request at its start, the instant's at its end), whether a
    collision happened (0 or 1), the integrated near-miss ramp and the integrated
    shield correction (s).
    """

    def __init__(self, config: RewardConfig, sim: Simulation) -> None:
        self.config = config
        self.sim = sim
        self.raw = np.zeros((len(TERMS), sim.num_envs, sim.n_agents))
        self._every_env = np.ones(sim.num_envs, dtype=np.bool_)
        self._effort_scale = sim.dt / sim.config.dynamics.u_max**2
        self._correction_scale = sim.dt / sim.config.dynamics.u_max
        w = config
        weights = (
            w.tracking,
            w.control_effort,
            w.broadcast,
            w.collision,
            w.safety_margin,
            w.shield_correction,
            0.0,  # neighbour_tracking: no raw term of its own, formed from the others'
        )
        self._negative_weights = -np.array(weights, dtype=float)
        # mean over out-neighbours: row i averages the followers j with a_ji = 1
        receives = sim.graph.adjacency.T.astype(float)  # [i, j] = a_ji
        listeners = receives.sum(axis=1, keepdims=True)
        self._credit = config.neighbour_tracking * np.divide(
            receives, listeners, out=np.zeros_like(receives), where=listeners > 0
        )

        self.bounded = config.form == "bounded"
        B, n = sim.num_envs, sim.n_agents
        self._inverse_scales = 1.0 / np.array(config.error_scales, dtype=float)
        self._saturated = np.zeros((B, n))  # integral of x / (1 + x) over the decision
        self._first_x = np.zeros((B, n))  # x at the decision's first instant
        self._last_x = np.zeros((B, n))  # x at its latest accumulated instant
        self._steps = np.zeros(B, dtype=np.int64)  # physics steps accumulated per env
        self._first_step = np.zeros(B, dtype=np.int64)  # the step index at the decision's start
        # the running terms, averaged in the bounded form
        self._running = np.zeros(len(TERMS), dtype=np.bool_)
        self._running[[TRACKING, EFFORT, MARGIN, SHIELD]] = True

    def scaled_error(self) -> np.ndarray:
        """x (B, n) of the bounded form at the simulation's present instant (dimensionless)."""
        return np.tensordot(self._inverse_scales, self.sim.tracking_error_array(), axes=1)

    def start(self) -> None:
        """Zero the accumulators at the start of a decision."""
        self.raw.fill(0.0)
        if self.bounded:
            self._saturated.fill(0.0)
            self._steps.fill(0)
            self._first_step[:] = self.sim.step_index
            self._first_x[:] = self.scaled_error()
            self._last_x[:] = self._first_x

    def add_physics_step(
        self,
        live: np.ndarray | None = None,
        commanded: np.ndarray | None = None,
        shielded: np.ndarray | None = None,
    ) -> None:
        """Add the physics step the simulation just made (for the ``live`` (B,) envs);
        ``commanded`` and ``shielded`` (B, n, 5): the input commanded and the shield's
        (None: no shield, no correction)."""
        sim = self.sim
        if commanded is None or shielded is None:
            commanded = shielded = sim.applied_u
        _accumulate(
            sim.tracking_error_array(),
            sim.applied_u,
            sim.obstacle_distances,
            sim.obstacles.safety_distances,
            sim.broadcast,
            sim.forced_broadcast,
            self.config.charge_forced_broadcasts,
            sim.collided,
            commanded,
            shielded,
            sim.dt,
            self._effort_scale,
            self._correction_scale,
            self.config.margin,
            self._every_env if live is None else live,
            self.raw,
        )
        if self.bounded:
            _accumulate_bounded(
                sim.tracking_error_array(),
                self._inverse_scales,
                sim.dt,
                self._every_env if live is None else live,
                self._saturated,
                self._last_x,
                self._steps,
            )

    def weighted(self, terminated: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The weighted terms of the decision, (len(TERMS), B, n) in TERMS order (all <= 0;
        the bounded form's tracking term with ``shaping`` may be positive), and the reward,
        their sum (B, n). ``terminated`` (B,): the envs whose episode ended in this decision
        by a collision or a loss of control (the bounded form's terminal terms)."""
        raw = self.raw
        terms, reward = np.empty_like(raw), np.empty(raw.shape[1:])
        _weigh(raw, self._negative_weights, terms, reward)
        if self.bounded:
            ended = np.zeros(raw.shape[1], dtype=bool) if terminated is None else terminated
            self._bound(terms, reward, np.asarray(ended, dtype=bool).reshape(-1))
        if self.config.neighbour_tracking:  # (weight 0: the term is zero, nothing to add)
            terms[NEIGHBOURS] = terms[TRACKING] @ self._credit.T
            reward += terms[NEIGHBOURS]
        return terms, reward

    def _bound(self, terms: np.ndarray, reward: np.ndarray, terminated: np.ndarray) -> None:
        """Turn the integral form's weighted ``terms`` and ``reward`` (in place) into the
        bounded form's: running terms over the decision's duration, the saturated tracking
        term, the shaping and the team-wide collision penalty (see the module's docstring);
        ``terminated`` (B,): the envs whose episode ended by a collision or lost control."""
        config, sim = self.config, self.sim
        duration = self._steps * sim.dt
        # an env that accumulated no step (its episode had ended) gets 0 from every term
        inverse = np.divide(1.0, duration, out=np.zeros_like(duration), where=duration > 0)
        terms[self._running] *= inverse[None, :, None]
        terms[TRACKING] = -config.tracking * self._saturated * inverse[:, None]
        if config.shaping:
            # Phi(s') = -x at the decision's last instant; 0 at a terminal state (a
            # collision or lost control: Ng et al.'s condition for an unchanged optimum)
            last = np.where(terminated[:, None], 0.0, self._last_x)
            potential_change = config.shaping_gamma * -last + self._first_x
            terms[TRACKING] += np.where(
                duration[:, None] > 0, config.shaping * potential_change, 0.0
            )
        # a collision ends the whole team's episode: every follower pays the penalty plus
        # the tracking term's bound (1) for each decision the episode had left, so ending
        # it early is never cheaper than finishing it at the worst tracking
        # (without terminate_on_collision the episode goes on: each collider pays w, once a
        # decision, as in the integral form)
        collided = (self.raw[COLLISION].max(axis=1) > 0) & terminated  # (B,)
        if collided.any():
            interval = sim.config.decision_interval
            ended_at = self._first_step + self._steps
            left = np.ceil(np.maximum(sim.config.steps_per_episode - ended_at, 0) / interval)
            penalty = config.collision + config.tracking * left
            terms[COLLISION] = np.where(collided[:, None], -penalty[:, None], terms[COLLISION])
        reward[:] = terms[: len(TERMS) - 1].sum(axis=0)
