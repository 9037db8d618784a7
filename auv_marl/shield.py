"""The CBF shield as a stage of the simulation core: every agent of every env, one batched QP.

``Shield(config, num_envs)`` filters the translational part of the input u (B, n, 5)
of a :class:`~auv_marl.simulation.Simulation` before each physics step (also inside
a decision interval, where a policy's action is held), from the privileged state:
every obstacle (its true velocity and acceleration), each agent's true drift and,
when ``agent_collision_distance > 0``, the other AUVs (responsibility split). All
(B, n) QPs of a step are posed by one compiled kernel and solved by one call of the
QP filter (:mod:`auv_marl.filter`); attitude inputs and broadcasts pass unchanged.

Both faces take it at construction (``parallel_env(..., shield=True)``,
``VectorAUVEnv(..., shield=True)``); the PettingZoo wrapper
:class:`~auv_marl.wrappers.CBFShield` lends one to an env for its own steps.

## The guarantee (docs/safety.md)
With ``CBFConfig.sampled_data`` (the default), at every physics instant every AUV is
at least D_s from every obstacle centre (and ``agent_collision_distance`` from every
other AUV), whatever the policy commands, for any u_max, v_max and obstacle motion the
configuration admits, as long as the episode starts brakeable (approach speed below
sqrt(2 b c) for each pair; checked at each reset, warned and counted where not) and
each QP is feasible (it is from a brakeable state, one object at a time). Configurations
under which no filter can guarantee it (an obstacle at least as fast as v_max; u_max
too small to brake against an obstacle's acceleration, the drift and one step's
margins) are refused at construction with a :class:`~auv_marl.config.ConfigError`
(:func:`~auv_marl.barrier.guarantee_problems`). A step where the guarantee could not be
kept (the input missed the sampled-data condition: a slack-relaxed QP, a fallback) is
counted (``unguarded_steps``). AUV-AUV conflicts that the split pair rows cannot meet
(an AUV squeezed between others) go to one QP over all the env's AUVs (:func:`_joint`).
On the full vehicle the rows are posed on the drift the coming step realises and on the
vehicle's control-affine form, and every step is checked on the vehicle model
(:mod:`auv_marl.lookahead`); a step that fails the check is counted too.

Per env and agent it keeps the most severe status and the largest correction of the
current env step (``start_step`` zeroes them), and the episode's status counts and
summed corrections (``reset_envs`` zeroes them).
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np

from auv_marl._jit import njit
from auv_marl.barrier import (
    BarrierRows,
    HoldModel,
    barrier_row,
    check_guarantee,
    empty_rows,
    hold_tuple,
    input_box,
    store_normal,
)
from auv_marl.config import CBFConfig, EnvConfig
from auv_marl.dynamics import POSITION, RATES
from auv_marl.filter import (
    FALLBACK,
    PASSTHROUGH,
    RELAXED,
    SOLVED,
    STATUSES,
    FilterResult,
    QPFilter,
    check,
)
from auv_marl.lookahead import FAILED as FAILED_CHECK
from auv_marl.lookahead import UNCHECKED, Lookahead
from auv_marl.simulation import Simulation
from auv_marl.solvers.active_set import OPTIMAL, iteration_limit, project, workspace

__all__ = ["Shield", "state_rows"]


@njit
def _state_rows(
    z: np.ndarray,
    drift: np.ndarray,
    active: np.ndarray,
    obstacle_positions: np.ndarray,
    obstacle_velocities: np.ndarray,
    obstacle_accelerations: np.ndarray,
    safety_distances: np.ndarray,
    acceleration_bounds: np.ndarray,
    speed_bounds: np.ndarray,
    u_max: float,
    alpha: float,
    agent_distance: float,
    share: float,
    hold: tuple[float, float, float, float, float],
    G: np.ndarray,
    g: np.ndarray,
    h: np.ndarray,
    clearance: np.ndarray,
    valid: np.ndarray,
    inside: np.ndarray,
    direction: np.ndarray,
    g_safe: np.ndarray,
) -> None:
    """Every barrier row of every agent of every env: problem b * n + i, obstacles first,
    then (when ``agent_distance`` > 0) the other AUVs in index order. An agent whose
    actuators are off over the coming step (``active`` (B, n) False) has no usable row:
    nothing it commands is applied, so there is nothing to filter."""
    B, n = z.shape[0], z.shape[1]
    m = obstacle_positions.shape[1]
    for b in range(B):
        for i in range(n):
            row = b * n + i
            on = active[b, i]
            x, v, f = z[b, i], z[b, i, RATES], drift[b, i]
            for o in range(m):
                p, w, a = (
                    obstacle_positions[b, o],
                    obstacle_velocities[b, o],
                    obstacle_accelerations[b, o],
                )
                rhs, safe, value, gap, binds, entered, n0, n1, n2 = barrier_row(
                    x[0] - p[0], x[1] - p[1], x[2] - p[2], v[0] - w[0], v[1] - w[1], v[2] - w[2],
                    f[0] - a[0], f[1] - a[1], f[2] - a[2], safety_distances[b, o],
                    u_max + acceleration_bounds[b, o], speed_bounds[b, o], 1.0, alpha, u_max, on,
                    1.0, hold,
                )  # fmt: skip
                g[row, o], g_safe[row, o], h[row, o], clearance[row, o] = rhs, safe, value, gap
                valid[row, o], inside[row, o] = binds, entered
                store_normal(G, direction, row, o, n0, n1, n2, on and not entered)
            if agent_distance <= 0.0:
                continue
            slot = m
            for j in range(n):
                if j == i:
                    continue
                y, u = z[b, j], z[b, j, RATES]
                rhs, safe, value, gap, binds, entered, n0, n1, n2 = barrier_row(
                    x[0] - y[0], x[1] - y[1], x[2] - y[2], v[0] - u[0], v[1] - u[1], v[2] - u[2],
                    f[0], f[1], f[2], agent_distance, 2.0 * u_max, 0.0, share, alpha, u_max, on,
                    2.0, hold,
                )  # fmt: skip
                g[row, slot], g_safe[row, slot], h[row, slot], clearance[row, slot] = (
                    rhs, safe, value, gap
                )  # fmt: skip
                valid[row, slot], inside[row, slot] = binds, entered
                store_normal(G, direction, row, slot, n0, n1, n2, on and not entered)
                slot += 1


def state_rows(
    sim: Simulation,
    cbf: CBFConfig,
    hold: HoldModel | None = None,
    drift: np.ndarray | None = None,
) -> BarrierRows:
    """Every barrier row of every agent of ``sim`` from the privileged state, (B * n, K):
    all obstacles, and the other AUVs when ``agent_collision_distance > 0`` (none for an
    agent whose actuators are off over the coming step: see :func:`_state_rows`), with the
    drift ``drift`` (B, n, 5) (default the simulation's, ``sim.drift``)."""
    config = sim.config
    B, n = sim.num_envs, sim.n_agents
    distance = config.agent_collision_distance if n > 1 else 0.0
    K = sim.obstacles.count + (n - 1 if distance > 0 else 0)
    rows = empty_rows(B * n, K)
    _state_rows(
        sim.z,
        sim.drift if drift is None else drift,
        sim.window_active,
        sim.obstacle_positions,
        sim.obstacle_water_velocities,  # (the AUVs' rates are through the water)
        sim.obstacle_accelerations,
        sim.obstacles.safety_distances,
        sim.obstacle_acceleration_bounds,
        sim.obstacle_speed_bounds,
        float(config.dynamics.u_max),
        float(cbf.alpha),
        float(distance),
        float(cbf.agent_share),
        hold_tuple(hold),
        *rows,
    )
    return rows


@njit
def _joint(
    rescue: np.ndarray,
    n: int,
    m: int,
    u_nom: np.ndarray,
    G: np.ndarray,
    g: np.ndarray,
    valid: np.ndarray,
    inside: np.ndarray,
    direction: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    active: np.ndarray,
    drift: np.ndarray,
    tolerance: float,
    u: np.ndarray,
    solved: np.ndarray,
) -> None:
    """One QP per env in ``rescue`` (B,) over all its AUVs' inputs (3 n variables):
    min sum_i ||u_i - u_nom,i||^2 s.t. every obstacle row of each AUV, each AUV pair's
    whole row on u_i - u_j (the sum of its two halves: G_ij (u_i - u_j) <= g_ij + g_ji),
    and each AUV's box. Where it is solved (and checked to ``tolerance``), the env's
    inputs are written to ``u`` (B * n, 3) and ``solved`` (B,) is set.

    Rows are (B * n, K): obstacles in slots 0 .. m - 1, then the other AUVs in index order;
    each half keeps its own row on its own input (the two are opposite unit rows for model
    (23); the full vehicle's control-affine form turns each by its own Jacobian), and
    ``direction`` holds each row's unit normal n. An env with an AUV inside a barrier is
    left alone (its fallback pushes out). An AUV whose actuators are off (``active``
    (B * n,) False) has its input fixed at zero (none acts) and no half-row of its own; its
    pairs' whole rows are then the other AUV's half doubled (the bracket) plus the drift
    difference n.(f_i - f_j) (``drift`` (B * n, 3) f_T, the drift each half was posed with).
    """
    dim = 3 * n
    pairs = n * (n - 1) // 2
    capacity = n * m + pairs + 6 * n
    A = np.zeros((capacity, dim))
    b = np.empty(capacity)
    x0 = np.empty(dim)
    x = np.empty(dim)
    work = workspace(dim, capacity)
    for env in range(rescue.shape[0]):
        solved[env] = False
        if not rescue[env]:
            continue
        first = env * n
        entered = False
        for i in range(n):
            for k in range(G.shape[1]):
                entered |= inside[first + i, k]
        if entered:
            continue
        rows = 0
        A[:] = 0.0
        for i in range(n):
            p = first + i
            for j in range(3):
                x0[3 * i + j] = u_nom[p, j]
            for o in range(m):
                if valid[p, o]:
                    for j in range(3):
                        A[rows, 3 * i + j] = G[p, o, j]
                    b[rows] = g[p, o]
                    rows += 1
            for j in range(i + 1, n):
                slot_i = m + j - 1  # j > i: j's slot in i's rows
                slot_j = m + i  # i < j: i's slot in j's rows
                q = first + j
                if not (valid[p, slot_i] or valid[q, slot_j]):
                    continue  # neither half can bind: nor can the whole
                whole = g[p, slot_i] + g[q, slot_j]
                if not math.isfinite(whole):
                    # one AUV is off: g_half = bracket / 2 + n.f_own, so the whole row is
                    # 2 (g_half - n.f_own) + n.(f_p - f_q), n = n_pq (q's normal is -n)
                    normal_drift = 0.0
                    for c in range(3):
                        normal_drift += direction[p, slot_i, c] * (drift[p, c] - drift[q, c])
                    if math.isfinite(g[p, slot_i]):
                        own = 0.0
                        for c in range(3):
                            own += direction[p, slot_i, c] * drift[p, c]
                        whole = 2.0 * (g[p, slot_i] - own) + normal_drift
                    elif math.isfinite(g[q, slot_j]):
                        own = 0.0
                        for c in range(3):
                            own += direction[q, slot_j, c] * drift[q, c]
                        whole = 2.0 * (g[q, slot_j] - own) + normal_drift
                    else:
                        continue
                q_half = math.isfinite(g[q, slot_j])  # (else q is off: its input is zero)
                for c in range(3):
                    A[rows, 3 * i + c] = G[p, slot_i, c]
                    A[rows, 3 * j + c] = G[q, slot_j, c] if q_half else -G[p, slot_i, c]
                b[rows] = whole
                rows += 1
        for i in range(n):
            on = active[first + i]
            for c in range(3):
                A[rows, 3 * i + c] = 1.0
                b[rows] = upper[first + i, c] if on else 0.0
                A[rows + 1, 3 * i + c] = -1.0
                b[rows + 1] = -lower[first + i, c] if on else 0.0
                rows += 2
        status, _ = project(A, b, rows, dim, x0, x, iteration_limit(rows, dim), work)
        if status != OPTIMAL:
            continue
        ok = True
        for r in range(rows):
            lhs = 0.0
            for c in range(dim):
                lhs += A[r, c] * x[c]
            ok = ok and lhs - b[r] <= tolerance
        if not ok:
            continue
        solved[env] = True
        for i in range(n):
            for c in range(3):
                u[first + i, c] = x[3 * i + c]


def _unbrakeable(
    rel: np.ndarray,
    dv: np.ndarray,
    safety: np.ndarray,
    braking: np.ndarray | float,
    mask: np.ndarray | None = None,
) -> np.ndarray:
    """Per env, the pairs (axes 1, 2) with approach speed above sqrt(2 b c) (or inside)."""
    d = np.linalg.norm(rel, axis=-1)
    clearance = d - safety
    approach = -(rel * dv).sum(axis=-1) / np.maximum(d, 1e-12)
    bad = (clearance <= 0.0) | (
        (approach > 0.0) & (approach**2 > 2.0 * braking * np.maximum(clearance, 0.0))
    )
    if mask is not None:
        bad &= mask
    return bad.sum(axis=(1, 2))


@njit
def _record(
    status: np.ndarray,
    correction: np.ndarray,
    safety_violation: np.ndarray,
    tolerance: float,
    step_status: np.ndarray,
    step_correction: np.ndarray,
    episode_counts: np.ndarray,
    episode_correction: np.ndarray,
    episode_clipped: np.ndarray,
    episode_unguarded: np.ndarray,
    verdicts: np.ndarray,
    step_unguarded: np.ndarray,
) -> None:
    """The figures of one physics step. ``episode_clipped`` counts the pass-through inputs
    that were still moved: clipped to the velocity bound's box of the sampled-data
    condition. An agent-step is unguarded where the full vehicle's exact check failed
    (``verdicts`` (P,), :mod:`auv_marl.lookahead`'s), and, where nothing was checked
    (UNCHECKED: model (23), whose rows are exact), where its input misses the
    sampled-data condition or is a fallback."""
    n = step_status.shape[1]
    for p in range(status.shape[0]):
        b, i = p // n, p % n
        step_status[b, i] = max(step_status[b, i], status[p])
        step_correction[b, i] = max(step_correction[b, i], correction[p])
        clipped = status[p] == 0 and correction[p] > 0.0
        episode_clipped[b, i] += clipped
        episode_counts[b, i, status[p]] += 1
        episode_correction[b, i] += correction[p]
        missed = safety_violation[p] > tolerance or status[p] == FALLBACK
        if verdicts[p] == FAILED_CHECK or (verdicts[p] == UNCHECKED and missed):
            episode_unguarded[b, i] += 1
            step_unguarded[b, i] = True


class Shield:
    """The shield stage for a simulation of ``num_envs`` envs of ``config``.

    ``shield(sim, u)`` returns the input to apply over the next physics step (B, n, 5).

    Args:
        config: the environment's configuration (bounds, AUV-AUV distance, hold).
        num_envs: B.
        cbf: the filter's settings (default ``config.cbf``).

    Raises:
        auv_marl.config.ConfigError: a configuration under which no filter can keep the
            AUVs out of D_s (see the module docstring).
    """

    def __init__(self, config: EnvConfig, num_envs: int, cbf: CBFConfig | None = None) -> None:
        self.cbf = cbf if cbf is not None else config.cbf
        if not isinstance(self.cbf, CBFConfig):
            raise TypeError(f"cbf must be a CBFConfig, got {type(self.cbf).__name__}")
        check_guarantee(config, self.cbf)
        dynamics = config.dynamics
        self.config = config
        self.hold = HoldModel.from_config(config, self.cbf) if self.cbf.sampled_data else None
        self.filter = QPFilter(dynamics.u_max, self.cbf)
        B, n = num_envs, config.n_agents
        self.num_envs, self.n_agents = B, n
        self.step_status = np.zeros((B, n), dtype=np.int64)
        self.step_correction = np.zeros((B, n))
        self.step_unguarded = np.zeros((B, n), dtype=bool)
        """(B, n) whether a physics step of the current env step was unguarded for the agent
        (``shield_unguarded`` in the infos; see ``episode_unguarded``)."""
        self.last_correction = np.zeros((B, n, 3))
        """(B, n, 3) u_shielded - u of the translational input at the latest physics step,
        m/s^2 (what observation v2's ``shield_correction`` shows); zero after a reset."""
        self.episode_clipped = np.zeros((B, n), dtype=np.int64)
        self.episode_counts = np.zeros((B, n, len(STATUSES)), dtype=np.int64)
        self.episode_correction = np.zeros((B, n))
        self.episode_unguarded = np.zeros((B, n), dtype=np.int64)
        """Agent-steps of the episode whose input misses the sampled-data condition (a
        slack-relaxed QP or a fallback): where the guarantee was not kept."""
        self.unbrakeable_start = np.zeros(B, dtype=np.int64)
        """Per env, the pairs the episode started with that could not brake (no guarantee)."""
        self.last_result: FilterResult | None = None
        """The filter's result of the latest physics step, problem b * n + i."""
        self._pairs = config.agent_collision_distance > 0 and n > 1
        self.rescued = 0
        """Env-steps where one QP over an env's AUVs resolved what the split rows could not."""
        self.lookahead = Lookahead(config, B, self.cbf) if dynamics.model == "full" else None
        """The full vehicle's one-step lookahead (:mod:`auv_marl.lookahead`), or None."""
        self._unchecked = np.full(B * n, UNCHECKED, dtype=np.int64)  # (model (23)'s verdicts)

    def start_step(self) -> None:
        """Zero the per-env-step figures (call before each env step)."""
        self.step_status[:] = 0
        self.step_correction[:] = 0.0
        self.step_unguarded[:] = False

    def reset_envs(self, mask: np.ndarray | None = None, sim: Simulation | None = None) -> None:
        """Zero every figure of the envs in ``mask`` (B,) (all by default): new episodes.

        With ``sim`` (just reset), also check that each of these episodes starts
        brakeable (:meth:`unbrakeable_pairs`): where it does not, the guarantee does not
        hold for that episode; it is counted (``statistics()["unbrakeable_start"]``) and
        warned about.
        """
        envs = slice(None) if mask is None else np.asarray(mask, dtype=bool)
        self.episode_counts[envs] = 0
        self.episode_correction[envs] = 0.0
        self.episode_unguarded[envs] = 0
        self.episode_clipped[envs] = 0
        self.step_status[envs] = 0
        self.step_correction[envs] = 0.0
        self.step_unguarded[envs] = False
        self.last_correction[envs] = 0.0
        if sim is None:
            return
        pairs = self.unbrakeable_pairs(sim)
        self.unbrakeable_start[envs] = pairs[envs]
        if np.any(pairs[envs]):
            warnings.warn(
                "the shield's guarantee does not hold for an episode that starts with an "
                "approach too fast to brake (see Shield.unbrakeable_pairs); the shield "
                "still filters, and counts the steps it cannot keep",
                stacklevel=3,
            )

    def unbrakeable_pairs(self, sim: Simulation) -> np.ndarray:
        """(B,) the number of AUV-obstacle (and AUV-AUV) pairs whose approach cannot be
        stopped from the current state: approach speed s > sqrt(2 b c), b the
        sampled-data braking (:func:`~auv_marl.barrier.sampled_braking`), c the clearance."""
        p, v = sim.x[..., POSITION], sim.v[..., POSITION]
        count = np.zeros(sim.num_envs, dtype=np.int64)
        if sim.obstacles.count:
            rel = p[:, :, None] - sim.obstacle_positions[:, None]
            dv = v[:, :, None] - sim.obstacle_water_velocities[:, None]
            braking = sim.off_window_braking[:, None, :]
            count += _unbrakeable(rel, dv, sim.obstacles.safety_distances[:, None], braking)
        if self._pairs:
            rel = p[:, :, None] - p[:, None]
            dv = v[:, :, None] - v[:, None]
            distance = np.full((1, 1, 1), self.config.agent_collision_distance)
            off = ~np.eye(self.n_agents, dtype=bool)[None]
            count += _unbrakeable(rel, dv, distance, sim.pair_braking, off) // 2
        return count

    def __call__(self, sim: Simulation, u: np.ndarray) -> np.ndarray:
        """The input to apply, (B, n, 5): u with its translational part filtered."""
        B, n = self.num_envs, self.n_agents
        # the full vehicle: the rows are posed with the drift the coming step realises
        drift = sim.drift if self.lookahead is None else self.lookahead.start(sim, u)
        rows = state_rows(sim, self.cbf, self.hold, drift)
        dynamics = self.config.dynamics
        if self.hold is None:
            lower = np.full((B * n, 3), -dynamics.u_max)
            upper = np.full((B * n, 3), dynamics.u_max)
        else:
            lower, upper = input_box(
                sim.v[..., POSITION].reshape(-1, 3),
                drift[..., POSITION].reshape(-1, 3),
                dynamics.u_max,
                dynamics.v_max,
                dynamics.dt,
            )
        u_nom = np.ascontiguousarray(u[..., POSITION].reshape(B * n, 3))
        translational = drift[..., POSITION].reshape(B * n, 3)
        if self.lookahead is None:
            result = self._solve(sim, u_nom, rows, lower, upper, translational)
            verdicts = self._unchecked
        else:
            result, verdicts = self.lookahead.solve(sim, u_nom, rows, lower, upper, self._solve)
        self.last_result = result
        _record(
            result.status,
            result.correction,
            result.safety_violation,
            self.cbf.tolerance,
            self.step_status,
            self.step_correction,
            self.episode_counts,
            self.episode_correction,
            self.episode_clipped,
            self.episode_unguarded,
            verdicts,
            self.step_unguarded,
        )
        filtered = np.array(u, dtype=float)
        filtered[..., POSITION] = result.u.reshape(B, n, 3)
        np.subtract(filtered[..., POSITION], u[..., POSITION], out=self.last_correction)
        return filtered

    def _solve(
        self,
        sim: Simulation,
        u_nom: np.ndarray,
        rows: BarrierRows,
        lower: np.ndarray,
        upper: np.ndarray,
        drift: np.ndarray,
    ) -> FilterResult:
        """The QP of every problem on ``rows`` (the filter, then, with AUV-AUV rows, the
        joint QP where the split rows failed); ``drift`` (B * n, 3) is the translational
        drift the rows were posed with."""
        result = self.filter.filter(u_nom, rows, lower, upper)
        if self._pairs:
            self._rescue(sim, u_nom, rows, lower, upper, result, drift)
        return result

    def _rescue(
        self,
        sim: Simulation,
        u_nom: np.ndarray,
        rows: BarrierRows,
        lower: np.ndarray,
        upper: np.ndarray,
        result: FilterResult,
        drift: np.ndarray,
    ) -> None:
        """AUV-AUV conflicts: where an env's split rows left an AUV without a solution
        (relaxed beyond the guarantee, or a fallback), one QP over the env's AUVs
        (:func:`_joint`) may still meet every whole pair row: with (77) where it can,
        else with the sampled-data rows alone. Statuses: ``solved``, ``relaxed`` (77
        yielded) for the AUVs whose input it changed."""
        B, n, tol = self.num_envs, self.n_agents, self.cbf.tolerance
        lost = (result.safety_violation > tol) | (result.status == FALLBACK)
        rescue = lost.reshape(B, n).any(axis=1)
        if not rescue.any():
            return
        m = self.config.obstacles.count
        u = result.u.copy()
        active = sim.window_active.reshape(B * n)
        drift = np.ascontiguousarray(drift)
        for rhs, status in ((rows.g, SOLVED), (rows.g_safe, RELAXED)):
            solved = np.zeros(B, dtype=np.bool_)
            _joint(
                rescue, n, m, u_nom, rows.G, rhs, rows.valid, rows.inside, rows.direction,
                lower, upper, active, drift, tol, u, solved,
            )  # fmt: skip
            if solved.any():
                agents = np.repeat(solved, n)
                moved = np.abs(u - result.u).max(axis=1) > 0.0
                kept = (result.status == PASSTHROUGH) & ~moved  # untouched by either QP
                result.u[agents] = u[agents]
                result.status[agents & ~kept] = status
                check(
                    rows.G, rows.g, rows.g_safe, rows.valid, rows.inside, result.u, u_nom,
                    tol, result.active, result.correction, result.max_violation,
                    result.safety_violation, np.empty(B * n, dtype=np.bool_),
                )  # fmt: skip
                self.rescued += int(solved.sum())
            rescue &= ~solved
            if not rescue.any():
                return

    def info(self, env: int = 0) -> list[dict[str, Any]]:
        """Per agent of env ``env``: ``shield_active`` (a QP or a fallback changed its input
        at some physics step of this env step), ``shield_correction`` (the largest
        ||u_filtered - u|| of this env step, m/s^2: a pass-through input may still have been
        clipped to the velocity bound's box), ``shield_status`` (the most severe, an
        integer code: :data:`auv_marl.infos.SHIELD_STATUS_CODES`), ``shield_unguarded``
        (a physics step of this env step was unguarded: its input missed the sampled-data
        condition, was a fallback, or failed the full vehicle's exact check)."""
        status = self.step_status[env].tolist()
        correction = self.step_correction[env].tolist()
        unguarded = self.step_unguarded[env].tolist()
        return [
            {
                "shield_active": code != 0,
                "shield_correction": value,
                "shield_status": code,  # auv_marl.infos.SHIELD_STATUS_CODES names it
                "shield_unguarded": lost,
            }
            for code, value, lost in zip(status, correction, unguarded, strict=False)  # n each
        ]

    def statistics(self, env: int, agents: list[str]) -> dict[str, Any]:
        """Env ``env``'s episode figures: ``filtered_steps`` (agent-steps filtered),
        ``intervention_rate`` (fraction not passed through), ``clipped_steps`` (passed
        through but clipped to the velocity bound's box), ``mean_correction`` (m/s^2
        per agent-step), ``unguarded_steps`` (agent-steps whose input missed the
        sampled-data condition: a slack-relaxed QP or a fallback), ``unbrakeable_start``
        (pairs that started too fast to brake: no guarantee for the episode),
        ``status_counts`` and ``per_agent`` counts of each status."""
        counts_per_agent = self.episode_counts[env]
        total = int(counts_per_agent.sum())
        counts = counts_per_agent.sum(axis=0)
        correction = float(self.episode_correction[env].sum())
        return {
            "filtered_steps": total,
            "intervention_rate": float(1.0 - counts[0] / total) if total else 0.0,
            "clipped_steps": int(self.episode_clipped[env].sum()),
            "mean_correction": correction / total if total else 0.0,
            "unguarded_steps": int(self.episode_unguarded[env].sum()),
            "unbrakeable_start": int(self.unbrakeable_start[env]),
            "status_counts": dict(zip(STATUSES, counts.tolist(), strict=True)),
            "per_agent": {
                agent: dict(zip(STATUSES, counts_per_agent[i].tolist(), strict=True))
                for i, agent in enumerate(agents)
            },
        }
