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
   by finite differences, a(u) ~ a(u0) + J (u - u0); each row -n.u <= g becomes
   -n.J u <= g + n.(I - J) u0 (:func:`affine_rows`);
3. **the exact check** of the input the QP chose: every AUV's next instant and every
   object's, predicted exactly, must be brakeable, c+ >= 0 and s+ <= sqrt(2 b c+) with the
   braking b the rows assume (:func:`brakeable_margins`); where it is not, the form is taken
   again at the chosen input and the QP solved again (up to :data:`LINEARISATIONS` times),
   then the largest push out along the most critical normal is tried. A step where no
   candidate keeps the next instant brakeable is unguarded (counted), and the candidate
   with the best margin is applied.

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
from auv_marl.barrier import BarrierRows
from auv_marl.config import CBFConfig, EnvConfig
from auv_marl.dynamics import DOF, POSITION, RATES
from auv_marl.filter import FALLBACK, FilterResult, _push_out, check
from auv_marl.simulation import Simulation

__all__ = [
    "LINEARISATIONS",
    "Lookahead",
    "affine_response",
    "affine_rows",
    "brakeable_margins",
    "next_states",
]

LINEARISATIONS = 3
"""The most control-affine forms taken per physics step (at the nominal input, then at
each input the QP chose that failed the exact check)."""
PROBE = 1e-4
"""The finite-difference step of the Jacobian, a fraction of u_max."""
CLEARANCE_TOL = 1e-9
"""The exact check accepts a next-instant clearance down to -CLEARANCE_TOL m (rounding)."""
SPEED_TOL = 1e-9
"""... and an approach speed above sqrt(2 b c+) by SPEED_TOL m/s at most."""


def affine_response(
    sim: Simulation, u: np.ndarray, agents: np.ndarray, u_max: float
) -> tuple[np.ndarray, np.ndarray]:
    """a(u) and its Jacobian for the followers ``agents`` (P,) (flat indices) under the inputs
    u (B * n, 5) (only the translational part is varied): a (P, 3) the translational
    acceleration the next step realises, (v+ - v) / dt (rates through the water), and J
    (P, 3, 3), J[p, :, k] = (a(u + h e_k) - a(u)) / h with h = PROBE u_max."""
    P = len(agents)
    base = np.ascontiguousarray(u[agents], dtype=float)
    h = PROBE * u_max
    inputs = np.concatenate([base] + [base] * 3)
    for k in range(3):
        inputs[(k + 1) * P : (k + 2) * P, k] += h
    rates = sim.z.reshape(-1, 2 * DOF)[agents][:, RATES][:, POSITION]
    predicted = sim.predict(inputs, np.tile(agents, 4))[:, RATES][:, POSITION]
    accelerations = (predicted - np.tile(rates, (4, 1))) / sim.dt
    a = accelerations[:P]
    J = np.empty((P, 3, 3))
    for k in range(3):
        J[:, :, k] = (accelerations[(k + 1) * P : (k + 2) * P] - a) / h
    return a, J


@njit
def affine_rows(
    agents: np.ndarray,
    J: np.ndarray,
    u0: np.ndarray,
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
    """The rows of the problems ``agents`` (P,) posed on the control-affine form at u0:
    from the rows (G0, g0, g_safe0) computed with the drift a(u0) - u0, every usable
    row (finite g0) becomes G = G0 J, g = g0 + n.(I - J) u0 (g_safe likewise; n =
    ``direction``, the unit outward normal), and takes part where it can bind in the box,
    g < u_max ||G||_1 (as :func:`auv_marl.barrier.barrier_row` decides for unit rows);
    written into (G, g, g_safe, valid), which hold the other problems' rows unchanged."""
    for q in range(agents.shape[0]):
        p = agents[q]
        shift = np.empty(3)
        for c in range(3):
            value = u0[p, c]
            for k in range(3):
                value -= J[q, c, k] * u0[p, k]
            shift[c] = value  # (I - J) u0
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
                delta += direction[p, k, c] * shift[c]
            g[p, k] = g0[p, k] + delta
            g_safe[p, k] = g_safe0[p, k] + delta
            valid[p, k] = g[p, k] < u_max * reach


def next_states(sim: Simulation, u: np.ndarray) -> np.ndarray:
    """Every follower's next instant (B * n, 10) under the inputs u (B * n, 5), exactly as
    the step will give it (an env frozen by a loss of control keeps its state)."""
    z = sim.z.reshape(-1, 2 * DOF).copy()
    moving = np.repeat(~sim.lost_control.any(axis=1), sim.n_agents)
    agents = np.flatnonzero(moving)
    if len(agents):
        z[agents] = sim.predict(u[agents], agents)
    return z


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
    them on the control-affine form, solves, checks exactly and corrects."""

    def __init__(self, config: EnvConfig, num_envs: int, cbf: CBFConfig) -> None:
        self.u_max = float(config.dynamics.u_max)
        self.norm = self.u_max if cbf.input_bound == "norm" else math.inf
        self.tolerance = float(cbf.tolerance)
        self.agent_distance = float(config.agent_collision_distance) if config.n_agents > 1 else 0.0
        size = num_envs * config.n_agents
        self._inputs = np.zeros((size, DOF))  # the inputs of the latest predictions
        self._predicted = np.zeros((size, 2 * DOF))  # ... and the states they gave
        self._accelerations = np.zeros((size, 3))  # a(u0) of the current step
        self.relinearised = 0
        """Agent-steps where the form was taken again at the QP's input (it failed the check)."""
        self.pushed = 0
        """Agent-steps where the push out replaced the QP's input (the QP's failed the check)."""

    def start(self, sim: Simulation, u: np.ndarray) -> np.ndarray:
        """The drift (B, n, 5) the rows of this physics step are posed with: a(u0) - u0 for
        each follower that moves, u0 the commanded input within +/- u_max (its attitude
        part as commanded), the last step's residual elsewhere."""
        B, n = sim.num_envs, sim.n_agents
        inputs = np.array(u, dtype=float).reshape(B * n, DOF)
        np.clip(inputs[:, POSITION], -self.u_max, self.u_max, out=inputs[:, POSITION])
        moving = np.flatnonzero(np.repeat(~sim.lost_control.any(axis=1), n))
        self._inputs[:] = inputs
        self._predicted[:] = sim.z.reshape(B * n, 2 * DOF)
        drift = np.array(sim.drift, dtype=float).reshape(B * n, DOF)
        self._accelerations[:] = 0.0
        if len(moving):
            self._predicted[moving] = sim.predict(inputs[moving], moving)
            rates = sim.z.reshape(B * n, 2 * DOF)[moving][:, DOF : DOF + 3]
            a = (self._predicted[moving, DOF : DOF + 3] - rates) / sim.dt
            self._accelerations[moving] = a
            on = sim.window_active.reshape(-1)[moving]
            # (an AUV whose actuators are off drifts by all of a: its input does not act)
            drift[moving, :3] = a - np.where(on[:, None], inputs[moving, :3], 0.0)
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
        """The inputs of this physics step (the filter's result, problem b * n + i) and the
        problems whose next instant is not brakeable whatever was tried (B * n,) bool."""
        n = sim.n_agents
        on = sim.window_active.reshape(-1) & np.repeat(~sim.lost_control.any(axis=1), n)
        affine = BarrierRows(*(np.array(array) for array in rows))
        u0 = self._inputs[:, :3].copy()
        drift = self._accelerations.copy()
        drift[on] -= u0[on]
        # (the rows that can bind somewhere in the box, judged on unit rows; an AUV left out
        # whose next instant fails the check is posed on the form then)
        near = on & rows.valid.any(axis=1)
        self._pose(sim, rows, affine, np.flatnonzero(near), u0, drift)
        result = solve(sim, u_nom, affine, lower, upper, drift)
        objects = sim.next_objects()
        for attempt in range(LINEARISATIONS):
            failed = on & (self._margins(sim, objects, result.u) < -SPEED_TOL)
            if not failed.any() or attempt == LINEARISATIONS - 1:
                break
            agents = np.flatnonzero(failed)
            self.relinearised += len(agents)
            self._pose(sim, rows, affine, agents, result.u, drift)
            result = solve(sim, u_nom, affine, lower, upper, drift)
        if failed.any():
            failed = self._push_out(sim, objects, u_nom, affine, lower, upper, result, failed)
        return result, failed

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
        (B * n, 3) (into ``affine``, from ``rows``), and their drift a - J at."""
        if not len(agents):
            return
        inputs = self._inputs.copy()
        inputs[:, :3] = at
        a, J = affine_response(sim, inputs, agents, self.u_max)
        affine_rows(agents, J, at, self.u_max, rows.G, rows.g, rows.g_safe, rows.direction,
                    affine.G, affine.g, affine.g_safe, affine.valid)  # fmt: skip
        drift[agents] = a - np.einsum("pck,pk->pc", J, at[agents])

    def _next(self, sim: Simulation, u: np.ndarray) -> np.ndarray:
        """Every follower's next state (B * n, 10) under the translational inputs u (B * n, 3)
        (the commanded attitude inputs), predicting only where an input changed."""
        inputs = self._inputs.copy()
        inputs[:, :3] = u
        moving = np.repeat(~sim.lost_control.any(axis=1), sim.n_agents)
        changed = np.flatnonzero(moving & (inputs != self._inputs).any(axis=1))
        if len(changed):
            self._predicted[changed] = sim.predict(inputs[changed], changed)
            self._inputs[changed] = inputs[changed]
        return self._predicted

    def _margins(
        self, sim: Simulation, objects: tuple[np.ndarray, ...], u: np.ndarray
    ) -> np.ndarray:
        """:func:`brakeable_margins` of the next instant (``objects``: what
        :meth:`Simulation.next_objects` gives) under the inputs u (B * n, 3)."""
        positions, velocities, current = objects
        margins = np.empty(sim.num_envs * sim.n_agents)
        brakeable_margins(self._next(sim, u), current, positions, velocities,
                          sim.obstacles.safety_distances, sim.off_window_braking,
                          self.agent_distance, sim.pair_braking, sim.n_agents,
                          margins)  # fmt: skip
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
        """Where the QP's input failed the check, the largest push out along the most
        critical normal (the filter's fallback) if its next instant has the better margin;
        returns where the check still fails."""
        chosen = result.u.copy()
        before = self._margins(sim, objects, chosen)
        within = np.zeros(len(failed), dtype=np.bool_)
        np.any(rows.inside, axis=1, out=within)
        push = chosen.copy()
        _push_out(failed, within, rows.G, rows.g, rows.valid, rows.inside, rows.clearance,
                  rows.direction, chosen, lower, upper, self.norm, push)  # fmt: skip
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
