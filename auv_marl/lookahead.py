"""The shield's one-step lookahead for the full vehicle (``DynamicsConfig.model = "full"``).

Model (23) holds the acceleration f + u over a physics step, so the shield's barrier rows
(:mod:`auv_marl.barrier`) are exact there. The full vehicle's translational acceleration
over a step depends on its state, its delayed state and, nonlinearly, on the input (the
delayed linearisation maps u through the attitude tau_d ago; the quadratic drag changes
within the step), so a drift read from the last step, or assumed within
``VehicleConfig.residual_bound``, can be far from what the coming step does. The shield
therefore asks the vehicle model itself (:meth:`auv_marl.simulation.Simulation.predict`,
the step's own kernel, bit for bit) at every physics step:

1. **the drift at the current state**: the acceleration a(u0) = (v+ - v) / dt the coming
   step realises under the bounded nominal input u0, so f = a(u0) - u0 (the rows are
   posed with it instead of the last step's residual);
2. **the control-affine form** for every AUV with a barrier row: the Jacobian J of a(u)
   by finite differences, a(u) ~ a(u0) + J (u - u0); each row -n.u <= g (posed with the
   drift f) becomes -n.J u <= g + n.(a(u0) - J u0 - f), at u0: g + n.(I - J) u0
   (:func:`affine_rows`);
3. **the exact check** of the input the QP chose: every AUV's next instant and every
   object's, predicted exactly, must be brakeable, c+ >= 0 and s+ <= sqrt(2 b c+) with the
   braking b the rows assume (:func:`brakeable_margins`); where it is not, the form is taken
   again at the chosen input (the rows posed on a(u1) + J1 (u - u1)) and the QP solved
   again (up to :data:`FORMS` forms), then the largest push along J^T n of the most
   critical row is tried. A step where no candidate keeps the next instant brakeable (a
   prediction that is not finite among them) is unguarded (counted), and the candidate
   with the best margin is applied; a checked step is guarded, whatever its QP's status.

So, up to the instant a vehicle loses control, every physics instant the shield reaches
through a checked step is outside every D_s (c+ >= 0 is checked on the exact prediction);
what the guarantee still assumes of the future is the braking b (the drift bound in it):
a step where the vehicle cannot deliver it is a failed check, counted, not a silent one.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from auv_marl._jit import njit
from auv_marl.barrier import BarrierRows, braking_table
from auv_marl.config import CBFConfig, EnvConfig
from auv_marl.dynamics import DOF, POSITION, RATES
from auv_marl.filter import FALLBACK, FilterResult, _push_out, check
from auv_marl.simulation import Simulation

__all__ = [
    "FORMS",
    "Lookahead",
    "affine_response",
    "affine_rows",
    "brakeable_margins",
]

FORMS = 3
"""The most control-affine forms taken per physics step (at the nominal input, then at
each input the QP chose that failed the exact check)."""
UNCHECKED, CHECKED, FAILED = -1, 0, 1
"""The verdicts :meth:`Lookahead.solve` gives each problem: not checked (its actuators
are off, or its env is frozen: the rows' own rule applies), its next instant checked
brakeable, or not."""
PROBE = 1e-4
"""The finite-difference step of the Jacobian, a fraction of u_max."""
CLEARANCE_TOL = 1e-9
"""The exact check accepts a next-instant clearance down to -CLEARANCE_TOL m (rounding)."""
SPEED_TOL = 1e-9
"""... and an approach speed above sqrt(2 b c+) by SPEED_TOL m/s at most."""


def affine_response(
    sim: Simulation,
    u: np.ndarray,
    agents: np.ndarray,
    u_max: float,
    known: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """a(u) and its Jacobian for the followers ``agents`` (P,) (flat indices) under the inputs
    u (B * n, 5) (only the translational part is varied): a (P, 3) the translational
    acceleration the next step realises, (v+ - v) / dt (rates through the water), and J
    (P, 3, 3), J[p, :, k] = (a(u + h e_k) - a(u)) / h with h = PROBE u_max. ``known``
    (P, 3): a(u), already predicted (then only the three probes are)."""
    P = len(agents)
    base = np.ascontiguousarray(u[agents], dtype=float)
    h = PROBE * u_max
    probes = 3 if known is not None else 4
    inputs = np.concatenate([base] * probes)
    for k in range(3):
        inputs[(probes - 3 + k) * P : (probes - 2 + k) * P, k] += h
    rates = sim.z.reshape(-1, 2 * DOF)[agents][:, RATES][:, POSITION]
    predicted = sim.predict(inputs, np.tile(agents, probes))[:, RATES][:, POSITION]
    accelerations = (predicted - np.tile(rates, (probes, 1))) / sim.dt
    if known is not None:
        accelerations = np.concatenate([known, accelerations])
    a = accelerations[:P]
    J = np.empty((P, 3, 3))
    for k in range(3):
        J[:, :, k] = (accelerations[(k + 1) * P : (k + 2) * P] - a) / h
    return a, J


@njit
def affine_rows(
    agents: np.ndarray,
    J: np.ndarray,
    shift: np.ndarray,
    u_max: float,
    G0: np.ndarray,
    g0: np.ndarray,
    g_safe0: np.ndarray,
    direction: np.ndarray,
    G: np.ndarray,
    g: np.ndarray,
    g_safe: np.ndarray,
    valid: np.ndarray,
) -> None:
    """The rows of the problems ``agents`` (P,) posed on a control-affine form a(u) ~ J u +
    f_J: from the rows (G0, g0, g_safe0) posed with a drift f0 (a(u) = u + f0), every
    usable row (finite g0) becomes G = G0 J, g = g0 + n.shift (g_safe likewise), with
    ``shift`` (P, 3) = f_J - f0 and n = ``direction`` the row's unit outward normal; it
    takes part where it can bind in the box, g < u_max ||G||_1 (as
    :func:`auv_marl.barrier.barrier_row` decides for unit rows). Written into (G, g, g_safe,
    valid), which hold the other problems' rows unchanged."""
    for q in range(agents.shape[0]):
        p = agents[q]
        for k in range(g0.shape[1]):
            if not math.isfinite(g0[p, k]):
                continue
            reach = 0.0
            for c in range(3):
                entry = 0.0
                for j in range(3):
                    entry += G0[p, k, j] * J[q, j, c]
                G[p, k, c] = entry
                reach += abs(entry)
            delta = 0.0
            for c in range(3):
                delta += direction[p, k, c] * shift[q, c]
            g[p, k] = g0[p, k] + delta
            g_safe[p, k] = g_safe0[p, k] + delta
            valid[p, k] = g[p, k] < u_max * reach


@njit
def brakeable_margins(
    z: np.ndarray,
    current: np.ndarray,
    obstacle_positions: np.ndarray,
    obstacle_velocities: np.ndarray,
    safety_distances: np.ndarray,
    braking: np.ndarray,
    agent_distance: float,
    pair_braking: float,
    n: int,
    margins: np.ndarray,
) -> None:
    """The exact check of a next instant: per follower (problem b * n + i), the least over
    the obstacles (and, with ``agent_distance`` > 0, the other followers) of the margin
    sqrt(2 b max(c, 0)) - s, m/s, with c = d - D_s the clearance and s the approach speed;
    -inf where c < -CLEARANCE_TOL. The instant is brakeable for a follower where its margin
    is at least -SPEED_TOL.

    Args:
        z: (B * n, 10) the followers' next states (positions over ground, rates through the
            water).  current: (B, 3) the water's velocity then.
        obstacle_positions, obstacle_velocities: (B, m, 3) over ground, then.
        safety_distances, braking: (B, m) D_s and the braking b of each obstacle.
        margins: (B * n,) written.
    """
    B, m = obstacle_positions.shape[0], obstacle_positions.shape[1]
    for b in range(B):
        for i in range(n):
            p = b * n + i
            worst = math.inf
            for o in range(m):
                dp0 = z[p, 0] - obstacle_positions[b, o, 0]
                dp1 = z[p, 1] - obstacle_positions[b, o, 1]
                dp2 = z[p, 2] - obstacle_positions[b, o, 2]
                dv0 = z[p, DOF] + current[b, 0] - obstacle_velocities[b, o, 0]
                dv1 = z[p, DOF + 1] + current[b, 1] - obstacle_velocities[b, o, 1]
                dv2 = z[p, DOF + 2] + current[b, 2] - obstacle_velocities[b, o, 2]
                worst = min(
                    worst,
                    _margin(dp0, dp1, dp2, dv0, dv1, dv2, safety_distances[b, o], braking[b, o]),
                )
            if agent_distance > 0.0:
                for j in range(n):
                    if j == i:
                        continue
                    q = b * n + j
                    worst = min(
                        worst,
                        _margin(
                            z[p, 0] - z[q, 0], z[p, 1] - z[q, 1], z[p, 2] - z[q, 2],
                            z[p, DOF] - z[q, DOF], z[p, DOF + 1] - z[q, DOF + 1],
                            z[p, DOF + 2] - z[q, DOF + 2], agent_distance, pair_braking,
                        ),
                    )  # fmt: skip
            margins[p] = worst


@njit
def _margin(
    dp0: float,
    dp1: float,
    dp2: float,
    dv0: float,
    dv1: float,
    dv2: float,
    safety: float,
    braking: float,
) -> float:
    """sqrt(2 b max(c, 0)) - s for one pair (see :func:`brakeable_margins`)."""
    d = math.sqrt(dp0 * dp0 + dp1 * dp1 + dp2 * dp2)
    clearance = d - safety
    if not clearance >= -CLEARANCE_TOL:  # (NaN too)
        return -math.inf
    approach = -(dp0 * dv0 + dp1 * dv1 + dp2 * dv2) / d if d > 0.0 else 0.0
    return math.sqrt(2.0 * braking * max(clearance, 0.0)) - approach


Solve = Callable[
    [Simulation, np.ndarray, BarrierRows, np.ndarray, np.ndarray, np.ndarray], FilterResult
]
"""The shield's QP over every problem (the filter, then the joint AUV-AUV QP), on given rows,
box and drift (B * n, 3): what :meth:`Lookahead.solve` calls on each control-affine form."""


class Lookahead:
    """The full vehicle's lookahead for a shield of ``num_envs`` envs (see the module
    docstring): :meth:`start` predicts the drift the rows are posed with, :meth:`solve` poses
    them on the control-affine form, solves, checks exactly and corrects.

    Args:
        config: the environment's configuration.  num_envs: B.
        cbf: the shield's filter settings (its input bound, and the hold of the braking b
            the rows and the exact check assume).
    """

    def __init__(self, config: EnvConfig, num_envs: int, cbf: CBFConfig) -> None:
        self.config, self.cbf = config, cbf
        self.u_max = float(config.dynamics.u_max)
        self.norm = self.u_max if cbf.input_bound == "norm" else math.inf
        self.tolerance = float(cbf.tolerance)
        self.agent_distance = float(config.agent_collision_distance) if config.n_agents > 1 else 0.0
        size = num_envs * config.n_agents
        self._inputs = np.zeros((size, DOF))  # the inputs of the latest predictions
        self._predicted = np.zeros((size, 2 * DOF))  # ... and the states they gave
        self._accelerations = np.zeros((size, 3))  # a at those inputs
        self._base_drift = np.zeros((size, 3))  # the drift the rows were posed with
        self._jacobians = np.zeros((size, 3, 3))  # each problem's latest form (I: none)
        self._blown = np.zeros(size, dtype=bool)  # a prediction that is not finite
        self._braking: tuple[tuple[int, int], np.ndarray, float] | None = None
        self.relinearised = 0
        """Agent-steps whose rows were posed on the form again, at the QP's input (it
        failed the check), since construction."""
        self.pushed = 0
        """Agent-steps where the push out replaced the QP's input (the QP's failed the
        check, the push's next instant had the better margin), since construction."""

    def start(self, sim: Simulation, u: np.ndarray) -> np.ndarray:
        """The drift (B, n, 5) the rows of this physics step are posed with: a(u0) - u0 for
        each follower that moves, u0 the commanded input within +/- u_max (its attitude
        part as commanded), the last step's residual elsewhere (a frozen env, or a
        follower whose prediction is not finite: its check fails)."""
        B, n = sim.num_envs, sim.n_agents
        inputs = np.array(u, dtype=float).reshape(B * n, DOF)
        np.clip(inputs[:, POSITION], -self.u_max, self.u_max, out=inputs[:, POSITION])
        moving = np.flatnonzero(np.repeat(~sim.lost_control.any(axis=1), n))
        states = sim.z.reshape(B * n, 2 * DOF)
        self._inputs[:] = inputs
        self._predicted[:] = states
        self._jacobians[:] = np.eye(3)
        self._blown[:] = False
        drift = np.array(sim.drift, dtype=float).reshape(B * n, DOF)
        self._accelerations[:] = drift[:, :3]
        if len(moving):
            predicted = sim.predict(inputs[moving], moving)
            finite = np.isfinite(predicted).all(axis=1)
            self._blown[moving[~finite]] = True
            moving, predicted = moving[finite], predicted[finite]
            self._predicted[moving] = predicted
            a = (predicted[:, DOF : DOF + 3] - states[moving, DOF : DOF + 3]) / sim.dt
            self._accelerations[moving] = a
            on = sim.window_active.reshape(-1)[moving]
            # (an AUV whose actuators are off drifts by all of a: its input does not act)
            drift[moving, :3] = a - np.where(on[:, None], inputs[moving, :3], 0.0)
        self._base_drift[:] = drift[:, :3]
        return drift.reshape(B, n, DOF)

    def solve(
        self,
        sim: Simulation,
        u_nom: np.ndarray,
        rows: BarrierRows,
        lower: np.ndarray,
        upper: np.ndarray,
        solve: Solve,
    ) -> tuple[FilterResult, np.ndarray]:
        """The inputs of this physics step (the filter's result, problem b * n + i) and each
        problem's verdict (B * n,): UNCHECKED, CHECKED or FAILED (no candidate tried kept
        its next instant brakeable)."""
        n = sim.n_agents
        on = sim.window_active.reshape(-1) & np.repeat(~sim.lost_control.any(axis=1), n)
        affine = BarrierRows(*(np.array(array) for array in rows))
        drift = self._base_drift.copy()
        # (the rows that can bind somewhere in the box, judged on unit rows; an AUV left out
        # whose next instant fails the check is posed on the form then)
        near = on & rows.valid.any(axis=1) & ~self._blown
        self._pose(sim, rows, affine, np.flatnonzero(near), self._inputs[:, :3].copy(), drift)
        result = solve(sim, u_nom, affine, lower, upper, drift)
        objects = self._objects(sim)
        posed_again = np.zeros(len(on), dtype=bool)
        for attempt in range(FORMS):
            failed = on & (self._margins(sim, objects, result.u) < -SPEED_TOL)
            if not failed.any() or attempt == FORMS - 1:
                break
            agents = np.flatnonzero(failed & ~self._blown)
            posed_again[agents] = True
            self._pose(sim, rows, affine, agents, result.u, drift)
            result = solve(sim, u_nom, affine, lower, upper, drift)
        self.relinearised += int(posed_again.sum())
        if failed.any():
            failed = self._push_out(sim, objects, u_nom, affine, lower, upper, result, failed)
        verdict = np.full(len(on), UNCHECKED, dtype=np.int64)
        verdict[on] = np.where(failed[on], FAILED, CHECKED)
        return result, verdict

    def _pose(
        self,
        sim: Simulation,
        rows: BarrierRows,
        affine: BarrierRows,
        agents: np.ndarray,
        at: np.ndarray,
        drift: np.ndarray,
    ) -> None:
        """Pose the rows of ``agents`` on the control-affine form at the inputs ``at``
        (B * n, 3) (into ``affine``, from ``rows``, which were posed with the drift of
        :meth:`start`), and set their drift to the form's, a(at) - J at."""
        if not len(agents):
            return
        inputs = self._inputs.copy()
        inputs[:, :3] = at
        # (at the inputs start() predicted, a is known: only the probes are predicted)
        known = (inputs[agents] == self._inputs[agents]).all() and not self._blown[agents].any()
        a, J = affine_response(
            sim, inputs, agents, self.u_max, self._accelerations[agents] if known else None
        )
        form = a - np.einsum("pck,pk->pc", J, at[agents])
        affine_rows(agents, J, form - self._base_drift[agents], self.u_max, rows.G, rows.g,
                    rows.g_safe, rows.direction, affine.G, affine.g, affine.g_safe,
                    affine.valid)  # fmt: skip
        drift[agents] = form
        self._jacobians[agents] = J

    def _next(self, sim: Simulation, u: np.ndarray) -> np.ndarray:
        """Every follower's next state (B * n, 10) under the translational inputs u (B * n, 3)
        (the commanded attitude inputs), predicting only where an input changed; a
        prediction that is not finite is kept as the current state and marked."""
        inputs = self._inputs.copy()
        inputs[:, :3] = u
        changed = np.flatnonzero((inputs != self._inputs).any(axis=1))
        if len(changed):
            predicted = sim.predict(inputs[changed], changed)
            finite = np.isfinite(predicted).all(axis=1)
            self._blown[changed] = ~finite
            kept = changed[finite]
            states = sim.z.reshape(-1, 2 * DOF)
            self._predicted[kept] = predicted[finite]
            self._accelerations[kept] = (
                predicted[finite, DOF : DOF + 3] - states[kept, DOF : DOF + 3]
            ) / sim.dt
            self._predicted[changed[~finite]] = states[changed[~finite]]
            self._inputs[changed] = inputs[changed]
        return self._predicted

    def _objects(self, sim: Simulation) -> tuple[np.ndarray, ...]:
        """What the next instant holds (:meth:`Simulation.next_objects`), and the braking b
        of each obstacle (B, m) and of an AUV pair with the shield's hold, as the rows
        have it (computed again when a reset draws the obstacles anew)."""
        key = (id(sim.obstacles), sim.obstacles.version)
        if self._braking is None or self._braking[0] != key:
            braking, _ = braking_table(self.config, sim.obstacle_acceleration_bounds,
                                       sim.obstacle_speed_bounds, sim.obstacles.safety_distances,
                                       1.0, self.cbf)  # fmt: skip
            pair, _ = braking_table(self.config, np.zeros(1), np.zeros(1),
                                    np.array([self.agent_distance]), 2.0, self.cbf)  # fmt: skip
            self._braking = (key, braking, float(pair[0]))
        positions, velocities, current = sim.next_objects()
        return positions, velocities, current, self._braking[1], np.array([self._braking[2]])

    def _margins(
        self, sim: Simulation, objects: tuple[np.ndarray, ...], u: np.ndarray
    ) -> np.ndarray:
        """:func:`brakeable_margins` of the next instant (``objects``: :meth:`_objects`)
        under the inputs u (B * n, 3); -inf where the prediction is not finite."""
        positions, velocities, current, braking, pair = objects
        margins = np.empty(sim.num_envs * sim.n_agents)
        brakeable_margins(self._next(sim, u), current, positions, velocities,
                          sim.obstacles.safety_distances, braking, self.agent_distance,
                          float(pair[0]), sim.n_agents, margins)  # fmt: skip
        margins[self._blown] = -math.inf
        return margins

    def _push_out(
        self,
        sim: Simulation,
        objects: tuple[np.ndarray, ...],
        u_nom: np.ndarray,
        rows: BarrierRows,
        lower: np.ndarray,
        upper: np.ndarray,
        result: FilterResult,
        failed: np.ndarray,
    ) -> np.ndarray:
        """Where the QP's input failed the check, the largest push that raises the realised
        outward acceleration most, along J^T n of the most critical row (the filter's
        fallback on the form), if its next instant has the better margin; returns where the
        check still fails."""
        chosen = result.u.copy()
        before = self._margins(sim, objects, chosen)
        within = np.zeros(len(failed), dtype=np.bool_)
        np.any(rows.inside, axis=1, out=within)
        # the push along J^T n: n.(J u) grows fastest along it
        toward = np.einsum("pjc,pkj->pkc", self._jacobians, rows.direction)
        push = chosen.copy()
        _push_out(failed, within, rows.G, rows.g, rows.valid, rows.inside, rows.clearance,
                  np.ascontiguousarray(toward), chosen, lower, upper, self.norm,
                  push)  # fmt: skip
        after = self._margins(sim, objects, push)
        better = failed & (after > before)
        if better.any():
            self.pushed += int(better.sum())
            result.u[better] = push[better]
            result.status[better] = FALLBACK
            check(rows.G, rows.g, rows.g_safe, rows.valid, rows.inside, result.u, u_nom,
                  self.tolerance, result.active, result.correction, result.max_violation,
                  result.safety_violation, np.empty(len(failed), dtype=np.bool_))  # fmt: skip
        final = np.where(better, after, before)
        return failed & (final < -SPEED_TOL)
