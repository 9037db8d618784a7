"""Zeroing control barrier functions and the minimally invasive QP filter, eqs. (75)-(78).

Only the translational input u_T = [u_x, u_y, u_z] is filtered (the paper's
Section 3.3). For an AUV i at p, with velocity nu and known translational drift
f (the delayed residual of (23)), and an obstacle o at p_o with velocity nu_o,
known acceleration u_o and acceleration bound u_mo::

    dp = p - p_o,  dv = nu - nu_o,  d = ||dp||,  a = u_m + u_mo,  D_s = R_0 + R_o

    h_io = sqrt(2 a (d - D_s)) + dp.dv / d                                        (75)

h_io >= 0 says the AUV can still stop its approach in time with the relative
braking a. Its time derivative along v' = f + u is

    h' = a (dp.dv) / (d sqrt(2 a (d - D_s))) + (||dv||^2 + dp.(u + f - u_o)) / d
         - (dp.dv)^2 / d^3,

and the ZCBF condition h' >= -kappa(h), kappa(h) = alpha h^3 (6), is the linear
constraint (77) on u, written here with unit rows n = dp / d (so its residual is
in m/s^2):

    -n.u <= [ alpha h^3 d + ||dv||^2 - (dp.dv)^2 / d^2 + a (dp.dv) / sqrt(2a(d - D_s)) ] / d
            + n.(f - u_o)                                                          (77)

For two AUVs i, j (relative dp = p_i - p_j, dv = nu_i - nu_j, a = 2 u_m) the
constraint on u_i - u_j is split between them (Wang, Ames & Egerstedt 2017):
AUV i takes ``agent_share`` (half by default) of the right-hand side and its
own drift.

The QP (78) per agent: u* = argmin ||u - u_nom||^2 subject to (77) for every
object in the avoidance neighbourhood and the input bound (a box |u_k| <= u_m
by default: linear and exact; or ||u|| <= u_m, enforced with tangent cuts).
Objects whose constraint cannot bind anywhere in the box (its right-hand side
exceeds u_m ||n||_1) satisfy it for every admissible input; they form no row
(this is the avoidance neighbourhood N_ci, computed exactly instead of the
paper's garbled bound D_t).

Status of every filtered action, never dropped:
- ``passthrough``: the (bounded) nominal action already satisfies every constraint;
- ``solved``: the QP was solved; the result meets every constraint to ``tolerance``.
  When one barrier row is active and no input bound, the solution is the projection
  of u_nom onto that row's boundary, u_nom - lambda G_j with lambda >= 0 (its KKT
  conditions are checked, so it is the QP's exact solution); in every other case
  OSQP solves it (``CBFConfig.closed_form = False`` sends every QP to OSQP);
- ``relaxed``: the QP was infeasible or did not converge; a slack-relaxed QP
  (min ||u - u_nom||^2 + w ||s||^2, constraints relaxed by s >= 0) gave the action;
- ``fallback``: the AUV is inside a barrier (d <= D_s, where the square root is
  undefined) or the relaxed QP failed too: maximum push-out from the most
  critical object.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import osqp
import scipy.sparse as sparse

from auv_marl._jit import njit
from auv_marl.config import CBFConfig

__all__ = [
    "STATUSES",
    "BarrierRows",
    "FilterResult",
    "QPFilter",
    "SafetyResult",
    "agent_rows",
    "obstacle_rows",
    "safety_filter",
    "stack_rows",
]

STATUSES = ("passthrough", "solved", "relaxed", "fallback")
PASSTHROUGH, SOLVED, RELAXED, FALLBACK = range(4)
_INSIDE_EPS = 1e-9
_ACTIVE_TOL = 1e-5
_NORM_CUTS = 24


class BarrierRows(NamedTuple):
    """Linear barrier constraints G u <= g on each agent's translational input.

    A named tuple (cheap to build at every physics step) of arrays.

    Attributes:
        G: (N, K, 3) unit rows -dp / d.
        g: (N, K) right-hand sides, m/s^2.
        h: (N, K) barrier values (75), m/s (nan inside the barrier).
        clearance: (N, K) d - D_s, m.
        valid: (N, K) a real row (not padding, inside the neighbourhood).
        inside: (N, K) the agent is inside this barrier (d <= D_s).
        direction: (N, K, 3) unit vector from the object to the agent (push-out direction).
    """

    G: np.ndarray
    g: np.ndarray
    h: np.ndarray
    clearance: np.ndarray
    valid: np.ndarray
    inside: np.ndarray
    direction: np.ndarray


@njit
def barrier_row(
    dp: np.ndarray,
    dv: np.ndarray,
    relative_drift: np.ndarray,
    safety: float,
    braking: float,
    share: float,
    alpha: float,
    u_max: float,
    valid: bool,
    G: np.ndarray,
    direction: np.ndarray,
) -> tuple[float, float, float, bool, bool]:
    """(75)/(77) for one pair; see the module docstring.

    Args:
        dp, dv, relative_drift: (3,) p - p_o, nu - nu_o, f - u_o.
        safety: D_s, m.  braking: the relative braking a.  share: the pair's part taken.
        valid: a real pair (not padding).
        G, direction: (3,) written: the row -n (zero when unusable) and n = dp / d.

    Returns:
        (g, h, clearance, valid row, inside): g = inf and h = nan when the row is unusable
        (padding or inside), clearance = inf for padding; "valid row" is False also for
        a row that cannot bind anywhere in the box (its g exceeds u_m ||G||_1).
    """
    d = math.sqrt(dp[0] * dp[0] + dp[1] * dp[1] + dp[2] * dp[2])
    clearance = d - safety
    inside = valid and clearance <= _INSIDE_EPS
    usable = valid and not inside
    scale = d if d > 0.0 else 1.0
    for k in range(3):
        direction[k] = dp[k] / scale
    if not usable:
        G[:] = 0.0
        return math.inf, math.nan, clearance if valid else math.inf, False, inside
    radial = (dp[0] * dv[0] + dp[1] * dv[1] + dp[2] * dv[2]) / d  # n . dv
    root = math.sqrt(2.0 * braking * clearance)
    h = root + radial
    speed_sq = dv[0] * dv[0] + dv[1] * dv[1] + dv[2] * dv[2]
    rhs = (alpha * h**3 * d + speed_sq - radial**2 + braking * radial * d / root) / d
    drift = (
        direction[0] * relative_drift[0]
        + direction[1] * relative_drift[1]
        + direction[2] * relative_drift[2]
    )
    g = share * rhs + drift
    norm_1 = 0.0
    for k in range(3):
        G[k] = -direction[k]
        norm_1 += abs(direction[k])
    # Rows that cannot bind for any |u_k| <= u_m are dropped: max_u G.u = u_m ||G||_1.
    return g, h, clearance, g < u_max * norm_1, False


@njit
def _pair_rows(
    dp: np.ndarray,
    dv: np.ndarray,
    relative_drift: np.ndarray,
    safety: np.ndarray,
    braking: np.ndarray,
    share: float,
    alpha: float,
    u_max: float,
    valid: np.ndarray,
    G: np.ndarray,
    g: np.ndarray,
    h: np.ndarray,
    clearance: np.ndarray,
    valid_out: np.ndarray,
    inside: np.ndarray,
    direction: np.ndarray,
) -> None:
    for i in range(dp.shape[0]):
        for k in range(dp.shape[1]):
            g[i, k], h[i, k], clearance[i, k], valid_out[i, k], inside[i, k] = barrier_row(
                dp[i, k],
                dv[i, k],
                relative_drift[i, k],
                safety[i, k],
                braking[i, k],
                share,
                alpha,
                u_max,
                valid[i, k],
                G[i, k],
                direction[i, k],
            )


def empty_rows(N: int, K: int) -> BarrierRows:
    """Uninitialised rows for N agents and K objects (filled by the kernels)."""
    return BarrierRows(
        G=np.empty((N, K, 3)),
        g=np.empty((N, K)),
        h=np.empty((N, K)),
        clearance=np.empty((N, K)),
        valid=np.empty((N, K), dtype=np.bool_),
        inside=np.empty((N, K), dtype=np.bool_),
        direction=np.empty((N, K, 3)),
    )


def _rows(
    dp: np.ndarray,
    dv: np.ndarray,
    relative_drift: np.ndarray,
    safety: np.ndarray,
    braking: np.ndarray,
    share: float,
    alpha: float,
    u_max: float,
    valid: np.ndarray,
) -> BarrierRows:
    """(75)/(77) for pairs with leading shape (N, K); see :func:`barrier_row`."""
    N, K = dp.shape[:2]
    rows = empty_rows(N, K)

    def dense(array: np.ndarray, shape: tuple[int, ...], dtype: type = float) -> np.ndarray:
        return np.ascontiguousarray(np.broadcast_to(array, shape), dtype=dtype)

    _pair_rows(
        dense(dp, (N, K, 3)),
        dense(dv, (N, K, 3)),
        dense(relative_drift, (N, K, 3)),
        dense(safety, (N, K)),
        dense(braking, (N, K)),
        float(share),
        float(alpha),
        float(u_max),
        dense(valid, (N, K), np.bool_),
        *rows,  # the outputs, in BarrierRows' field order
    )
    return rows


def obstacle_rows(
    positions: np.ndarray,
    velocities: np.ndarray,
    drifts: np.ndarray,
    obstacle_positions: np.ndarray,
    obstacle_velocities: np.ndarray,
    obstacle_accelerations: np.ndarray,
    safety_distances: np.ndarray,
    acceleration_bounds: np.ndarray,
    u_max: float,
    alpha: float,
    valid: np.ndarray | None = None,
) -> BarrierRows:
    """Constraints (77) of N agents against K obstacles each.

    Args:
        positions, velocities, drifts: (N, 3) agent translational state and drift f_T.
        obstacle_positions, obstacle_velocities, obstacle_accelerations: (N, K, 3)
            the obstacles each agent considers (broadcast (K, 3) to all agents).
        safety_distances, acceleration_bounds: (N, K) D_s and u_mo.
        u_max: the agents' input bound u_m.  alpha: kappa gain.
        valid: (N, K) which slots are real (default all).
    """
    dp = positions[:, None, :] - obstacle_positions
    dv = velocities[:, None, :] - obstacle_velocities
    relative_drift = drifts[:, None, :] - obstacle_accelerations
    shape = dp.shape[:2]
    mask = np.ones(shape, dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
    return _rows(
        dp,
        dv,
        relative_drift,
        np.broadcast_to(safety_distances, shape),
        u_max + np.broadcast_to(acceleration_bounds, shape),
        1.0,
        alpha,
        u_max,
        mask,
    )


def agent_rows(
    positions: np.ndarray,
    velocities: np.ndarray,
    drifts: np.ndarray,
    distance: float,
    u_max: float,
    alpha: float,
    share: float = 0.5,
) -> BarrierRows:
    """Constraints of every AUV against every other (N, N - 1 rows each), responsibility split.

    Args:
        positions, velocities, drifts: (N, 3).
        distance: AUV-AUV safety distance, m.
        share: the part of each pairwise constraint an AUV takes.
    """
    N = positions.shape[0]
    others = np.array([[j for j in range(N) if j != i] for i in range(N)], dtype=np.int64)
    others = others.reshape(N, max(N - 1, 0))
    dp = positions[:, None, :] - positions[others]
    dv = velocities[:, None, :] - velocities[others]
    shape = dp.shape[:2]
    return _rows(
        dp,
        dv,
        np.broadcast_to(drifts[:, None, :], dp.shape),
        np.full(shape, float(distance)),
        np.full(shape, 2.0 * u_max),
        share,
        alpha,
        u_max,
        np.ones(shape, dtype=bool),
    )


def stack_rows(*parts: BarrierRows) -> BarrierRows:
    """Concatenate the rows of several constraint sets along K."""
    return BarrierRows(
        *(np.concatenate([getattr(p, f) for p in parts], axis=1) for f in BarrierRows._fields)
    )


class FilterResult(NamedTuple):
    """Filtered actions of N agents (a named tuple of arrays).

    Attributes:
        u: (N, 3) filtered translational inputs, m/s^2.
        status: (N,) int codes into STATUSES.
        active: (N,) number of barrier rows active at the solution.
        correction: (N,) ||u - u_nom||, m/s^2.
        max_violation: (N,) max over rows of G u - g (<= tolerance unless relaxed/fallback).
    """

    u: np.ndarray
    status: np.ndarray
    active: np.ndarray
    correction: np.ndarray
    max_violation: np.ndarray

    @property
    def status_names(self) -> list[str]:
        return [STATUSES[s] for s in self.status]


def _bound(u: np.ndarray, u_max: float, input_bound: str) -> np.ndarray:
    """The nearest point of the input set: a clip (box) or a radial scaling (norm)."""
    if input_bound == "box":
        return np.minimum(np.maximum(u, -u_max), u_max)  # np.clip, without its overhead
    norm = np.linalg.norm(u, axis=-1, keepdims=True)
    return u * np.minimum(1.0, u_max / np.maximum(norm, 1e-300))


def _csc_dense(rows: int, cols: int) -> sparse.csc_matrix:
    """A CSC matrix with every entry in its pattern (so any values can be updated later)."""
    data = np.ones(rows * cols)
    indices = np.tile(np.arange(rows), cols)
    indptr = np.arange(0, rows * cols + 1, rows)
    return sparse.csc_matrix((data, indices, indptr), shape=(rows, cols))


_OSQP_INFINITY = 1e30
"""OSQP's OSQP_INFTY: a bound at or beyond it is no bound (osqp's wrapper clips to it too)."""
_SOLVED = int(osqp.SolverStatus.OSQP_SOLVED)
_SOLVED_INACCURATE = int(osqp.SolverStatus.OSQP_SOLVED_INACCURATE)


class _Problem:
    """One OSQP problem, set up once, then updated and solved (warm-started) many times.

    The updates go to osqp's extension solver object directly when it has one (osqp >= 1.0):
    on these 3-variable QPs the public ``OSQP.update``/``OSQP.solve`` cost about twice the
    solve itself (they re-clip the bounds, keep copies for derivatives and build a
    namespace of every info field per call), which the filter pays at every active
    physics step. Otherwise the public methods are used.
    """

    def __init__(self, P: sparse.csc_matrix, A: sparse.csc_matrix, settings: dict) -> None:
        m, n = A.shape
        self.problem = osqp.OSQP()
        self.problem.setup(
            P, np.zeros(n), A, np.full(m, -_OSQP_INFINITY), np.full(m, _OSQP_INFINITY), **settings
        )
        ext = getattr(self.problem, "_solver", None)
        direct = all(hasattr(ext, name) for name in ("update_data_vec", "update_data_mat", "solve"))
        self._ext = ext if direct else None

    def solve(
        self, q: np.ndarray, lower: np.ndarray, upper: np.ndarray, Ax: np.ndarray
    ) -> tuple[int, np.ndarray]:
        """(status value, x) after updating q, the bounds and the values of A (CSC order)."""
        ext = self._ext
        if ext is None:
            self.problem.update(q=q, l=lower, u=upper, Ax=Ax)
            result = self.problem.solve(raise_error=False)
            return int(result.info.status_val), np.array(result.x, dtype=float)
        ext.update_data_vec(q=q, l=lower, u=upper)
        ext.update_data_mat(P_x=None, P_i=None, A_x=Ax, A_i=None)
        ext.solve()
        return int(ext.info.status_val), np.array(ext.solution.x, dtype=float)


class _AgentSolvers:
    """The exact and the relaxed QP of one agent, each an OSQP problem set up once."""

    def __init__(self, rows: int, u_max: float, config: CBFConfig) -> None:
        self.rows = rows
        self.u_max = u_max
        self.config = config
        cuts = _NORM_CUTS if config.input_bound == "norm" else 0
        self.cuts = cuts
        settings = {
            "verbose": False,
            "eps_abs": 1e-10,
            "eps_rel": 1e-10,
            "polishing": True,
            "max_iter": config.max_iter,
            "warm_starting": True,
        }
        # exact: x = u (3); A = [G (rows); I3 (box); cuts], its values kept transposed
        # (3, rows + 3 + cuts) so that A_T.ravel() is the CSC value order of the dense pattern
        exact_rows = rows + 3 + cuts
        self.exact = _Problem(sparse.csc_matrix(np.eye(3)), _csc_dense(exact_rows, 3), settings)
        self._A_T = np.zeros((3, exact_rows))
        self._A_T[:, rows : rows + 3] = np.eye(3)
        self._lower = np.full(exact_rows, -_OSQP_INFINITY)
        self._upper = np.full(exact_rows, _OSQP_INFINITY)
        self._lower[rows : rows + 3], self._upper[rows : rows + 3] = -u_max, u_max
        # relaxed: x = [u (3), s (rows)]; min |u - u_nom|^2 + w |s|^2 subject to
        # G u - s <= g (rows), the box on u (3 rows), s >= 0 (rows)
        P = sparse.diags(np.concatenate([np.ones(3), np.full(rows, config.slack_weight)]))
        A = sparse.csc_matrix(
            (self._relaxed_values(np.zeros((rows, 3))), *self._relaxed_structure(rows)),
            shape=(2 * rows + 3, 3 + rows),
        )
        self.relaxed = _Problem(P.tocsc(), A, settings)

    @staticmethod
    def _relaxed_structure(rows: int) -> tuple[np.ndarray, np.ndarray]:
        """CSC (indices, indptr) of [[G, -I], [I3, 0], [0, I]], every G entry explicit."""
        indices = [np.append(np.arange(rows), rows + j) for j in range(3)]
        indices += [np.array([i, rows + 3 + i]) for i in range(rows)]
        counts = [rows + 1] * 3 + [2] * rows
        return np.concatenate(indices), np.concatenate([[0], np.cumsum(counts)])

    @staticmethod
    def _relaxed_values(G: np.ndarray) -> np.ndarray:
        """CSC values of the relaxed constraint matrix, in :meth:`_relaxed_structure` order."""
        rows = G.shape[0]
        columns = [np.append(G[:, j], 1.0) for j in range(3)]
        return np.concatenate([*columns, np.tile([-1.0, 1.0], rows)])

    def _box_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        # the norm bound keeps the box too (the ball lies inside it), which bounds the cuts
        return np.full(3, -self.u_max), np.full(3, self.u_max)

    def solve_exact(self, u_nom: np.ndarray, G: np.ndarray, g: np.ndarray) -> np.ndarray | None:
        """argmin ||u - u_nom||^2 s.t. G u <= g and the input bound; None if not solved."""
        k = len(g)
        tol = self.config.tolerance
        A_T, lower, upper = self._A_T, self._lower, self._upper
        A_T[:, k : self.rows] = 0.0
        A_T[:, self.rows + 3 :] = 0.0
        upper[k : self.rows] = _OSQP_INFINITY
        upper[self.rows + 3 :] = _OSQP_INFINITY
        A_T[:, :k] = G.T
        upper[:k] = g  # OSQP's polished solution meets g to ~1e-12; checked against tol below
        first_cut = self.rows + 3
        q = -np.asarray(u_nom, dtype=float)
        for cut in range(self.cuts + 1):
            status, u = self.exact.solve(q, lower, upper, A_T.ravel())
            if status != _SOLVED:
                return None
            if self.config.input_bound == "box" or cut == self.cuts:
                break
            norm = float(np.linalg.norm(u))
            if norm <= self.u_max * (1.0 + 1e-9):
                break
            # a tangent plane of the ball at the radial projection: valid for every admissible u
            A_T[:, first_cut + cut] = u / norm
            upper[first_cut + cut] = self.u_max
        if self.config.input_bound == "norm" and np.linalg.norm(u) > self.u_max * (1 + 1e-7):
            return None
        if k and float((G @ u - g).max()) > tol:
            return None
        if np.abs(u).max() > self.u_max * (1 + 1e-9) + tol:
            return None
        return u

    def solve_relaxed(self, u_nom: np.ndarray, G: np.ndarray, g: np.ndarray) -> np.ndarray | None:
        """The slack-relaxed QP; None if OSQP fails on it too."""
        k, rows = len(g), self.rows
        G_full = np.zeros((rows, 3))
        G_full[:k] = G
        g_full = np.full(rows, _OSQP_INFINITY)
        g_full[:k] = g
        low_box, high_box = self._box_bounds()
        lower = np.concatenate([np.full(rows, -_OSQP_INFINITY), low_box, np.zeros(rows)])
        upper = np.concatenate([g_full, high_box, np.full(rows, _OSQP_INFINITY)])
        status, x = self.relaxed.solve(
            np.concatenate([-u_nom, np.zeros(rows)]), lower, upper, self._relaxed_values(G_full)
        )
        if status not in (_SOLVED, _SOLVED_INACCURATE):
            return None
        return _bound(x[:3], self.u_max, self.config.input_bound)


def _push_out(direction: np.ndarray, u_max: float, input_bound: str) -> np.ndarray:
    """The largest admissible acceleration along ``direction`` (away from the object)."""
    norm = float(np.linalg.norm(direction))
    if norm == 0.0:
        return np.zeros(3)
    unit = direction / norm
    if input_bound == "box":
        return unit * (u_max / np.abs(unit).max())
    return unit * u_max


@njit
def _check(
    G: np.ndarray,
    g: np.ndarray,
    valid: np.ndarray,
    inside: np.ndarray,
    u: np.ndarray,
    u_nom: np.ndarray,
    tolerance: float,
    active: np.ndarray,
    correction: np.ndarray,
    max_violation: np.ndarray,
    need: np.ndarray,
) -> None:
    """Per agent, for inputs u (N, 3) against rows (N, K): the number of active rows
    (G u - g > -_ACTIVE_TOL), ||u - u_nom||, max over rows of G u - g (-inf without
    rows), and whether u needs the QP (a row violated beyond ``tolerance``, or inside)."""
    for i in range(u.shape[0]):
        count = 0
        worst = -math.inf
        is_inside = False
        for k in range(g.shape[1]):
            is_inside |= inside[i, k]
            if not valid[i, k]:
                continue
            r = G[i, k, 0] * u[i, 0] + G[i, k, 1] * u[i, 1] + G[i, k, 2] * u[i, 2] - g[i, k]
            worst = max(worst, r)
            count += r > -_ACTIVE_TOL
        change = 0.0
        for j in range(3):
            change += (u[i, j] - u_nom[i, j]) ** 2
        active[i] = count
        correction[i] = math.sqrt(change)
        max_violation[i] = worst
        need[i] = worst > tolerance or is_inside


@njit
def _closed_form(
    G: np.ndarray,
    g: np.ndarray,
    valid: np.ndarray,
    inside: np.ndarray,
    u_nom: np.ndarray,
    u_max: float,
    norm_bound: bool,
    tolerance: float,
    need: np.ndarray,
    u: np.ndarray,
) -> None:
    """The QP's exact solution where it has one active barrier row and no active bound.

    For the agents in ``need`` (not inside a barrier): with j the row u_nom violates most,
    the candidate u = u_nom - lambda G_j, lambda = (G_j u_nom - g_j) / ||G_j||^2 > 0, is the
    projection of u_nom onto that row's boundary. If it meets every row (to ``tolerance``)
    and the input bound strictly, it satisfies the KKT conditions of (78) with the one
    multiplier lambda >= 0, so it is the QP's unique solution; the agent is then written
    to ``u`` and taken out of ``need``. The others are left for OSQP.
    """
    for i in range(u.shape[0]):
        if not need[i]:
            continue
        worst, j = -math.inf, -1
        for k in range(g.shape[1]):
            if inside[i, k]:
                j = -1
                break
            if valid[i, k]:
                r = G[i, k, 0] * u_nom[i, 0] + G[i, k, 1] * u_nom[i, 1] + G[i, k, 2] * u_nom[i, 2]
                r -= g[i, k]
                if r > worst:
                    worst, j = r, k
        if j < 0 or worst <= 0.0:
            continue
        a = G[i, j]
        scale = worst / (a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
        c0, c1, c2 = (
            u_nom[i, 0] - scale * a[0],
            u_nom[i, 1] - scale * a[1],
            u_nom[i, 2] - scale * a[2],
        )
        if norm_bound:
            admissible = c0 * c0 + c1 * c1 + c2 * c2 < u_max * u_max
        else:
            admissible = abs(c0) < u_max and abs(c1) < u_max and abs(c2) < u_max
        for k in range(g.shape[1]):
            if admissible and valid[i, k]:
                r = G[i, k, 0] * c0 + G[i, k, 1] * c1 + G[i, k, 2] * c2 - g[i, k]
                admissible = r <= tolerance
        if admissible:
            u[i, 0], u[i, 1], u[i, 2] = c0, c1, c2
            need[i] = False


class QPFilter:
    """The QP (78) of N agents with one persistent OSQP set-up per agent (set up once).

    Args:
        n_agents: N.
        max_rows: the most barrier rows an agent's QP can hold; beyond it, the rows
            of the nearest objects are kept.
        u_max: u_m, m/s^2.
        config: tolerances, input bound, slack weight.
    """

    def __init__(self, n_agents: int, max_rows: int, u_max: float, config: CBFConfig) -> None:
        if u_max <= 0 or not np.isfinite(u_max):
            raise ValueError(f"u_max = {u_max!r} is invalid: expected a finite value > 0")
        self.n_agents = n_agents
        self.max_rows = max(int(max_rows), 1)
        self.u_max = float(u_max)
        self.config = config
        self.solvers = [_AgentSolvers(self.max_rows, self.u_max, config) for _ in range(n_agents)]
        self.solve_counts = {"closed_form": 0, "osqp": 0}
        """QPs solved since construction: in closed form, and given to OSQP (exact QP)."""

    def filter(self, u_nom: np.ndarray, rows: BarrierRows) -> FilterResult:
        """Filter the nominal translational inputs (N, 3) against ``rows`` (N, K)."""
        cfg = self.config
        u_nom = np.asarray(u_nom, dtype=float)
        u = _bound(u_nom, self.u_max, cfg.input_bound)
        N = len(u)
        status = np.zeros(N, dtype=np.int64)
        active = np.empty(N, dtype=np.int64)
        correction, max_violation = np.empty(N), np.empty(N)
        need = np.empty(N, dtype=np.bool_)
        report = (rows.G, rows.g, rows.valid, rows.inside, u, u_nom, cfg.tolerance)
        outputs = (active, correction, max_violation, need)
        # the fast path: agents whose bounded nominal input meets every row keep it
        _check(*report, *outputs)
        if need.any():
            status[need] = SOLVED
            requested = int(need.sum())
            if cfg.closed_form:
                _closed_form(
                    rows.G,
                    rows.g,
                    rows.valid,
                    rows.inside,
                    u_nom,
                    self.u_max,
                    cfg.input_bound == "norm",
                    cfg.tolerance,
                    need,
                    u,
                )
            remaining = np.flatnonzero(need).tolist()
            self.solve_counts["closed_form"] += requested - len(remaining)
            for i in remaining:
                u[i], status[i] = self._filter_one(i, u_nom[i], rows, bool(rows.inside[i].any()))
            _check(*report, *outputs)  # of the filtered inputs
        return FilterResult(
            u=u, status=status, active=active, correction=correction, max_violation=max_violation
        )

    def _filter_one(
        self, i: int, u_nom: np.ndarray, rows: BarrierRows, inside: bool
    ) -> tuple[np.ndarray, int]:
        bound = self.config.input_bound
        if inside:
            # the square root of (75) is undefined: push straight out of the deepest barrier
            k = int(np.argmin(np.where(rows.inside[i], rows.clearance[i], np.inf)))
            return _push_out(rows.direction[i, k], self.u_max, bound), FALLBACK
        index = np.flatnonzero(rows.valid[i])
        if len(index) > self.max_rows:
            index = index[np.argsort(rows.clearance[i, index])[: self.max_rows]]
        G, g = rows.G[i, index], rows.g[i, index]
        solver = self.solvers[i]
        self.solve_counts["osqp"] += 1
        u = solver.solve_exact(u_nom, G, g)
        if u is not None:
            return u, SOLVED
        u = solver.solve_relaxed(u_nom, G, g)
        if u is not None:
            return u, RELAXED
        worst = index[int(np.argmax(G @ _bound(u_nom, self.u_max, bound) - g))]
        return _push_out(rows.direction[i, worst], self.u_max, bound), FALLBACK


@dataclass(frozen=True)
class SafetyResult:
    """The filtered action of one agent.

    Attributes:
        u: (3,) filtered translational acceleration, m/s^2.
        status: "passthrough" | "solved" | "relaxed" | "fallback".
        active: number of barrier constraints active at the solution.
        correction: ||u - u_nom||, m/s^2.
        barrier: (m,) h of (75) per obstacle, m/s (nan inside the barrier).
    """

    u: np.ndarray
    status: str
    active: int
    correction: float
    barrier: np.ndarray


def _array(name: str, value: object, shape: tuple[int, ...]) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} = {value!r} is not numeric: expected shape {shape}") from err
    if array.shape != shape:
        raise ValueError(f"{name} has shape {array.shape}: expected {shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} = {array.tolist()} contains NaN or infinite values")
    return array


_FILTERS: dict[tuple[int, float, CBFConfig], QPFilter] = {}


def safety_filter(
    u_nom: np.ndarray,
    position: np.ndarray,
    velocity: np.ndarray,
    obstacle_positions: np.ndarray,
    obstacle_velocities: np.ndarray,
    safety_distance: float | np.ndarray = 15.0,
    u_max: float = 10.0,
    alpha: float = 0.1,
    *,
    obstacle_accelerations: np.ndarray | None = None,
    obstacle_acceleration_bounds: float | np.ndarray = 0.0,
    drift: np.ndarray | None = None,
    input_bound: str = "box",
    closed_form: bool = True,
) -> SafetyResult:
    """Filter one AUV's nominal translational acceleration with the CBF-QP (75)-(78).

    For users with their own simulator: the AUV follows p'' = drift + u, obstacles
    are spheres (centre distance D_s = R_0 + R_o).

    Args:
        u_nom: (3,) nominal acceleration, m/s^2.
        position, velocity: (3,) of the AUV, m and m/s.
        obstacle_positions, obstacle_velocities: (m, 3) centres and velocities.
        safety_distance: D_s, m, a scalar or (m,).
        u_max: input bound u_m (box per component, or norm), m/s^2.
        alpha: the kappa(h) = alpha h^3 gain.
        obstacle_accelerations: (m, 3) known obstacle accelerations (default zero).
        obstacle_acceleration_bounds: u_mo, m/s^2, a scalar or (m,).
        drift: (3,) known drift of the AUV's dynamics (default zero).
        input_bound: "box" or "norm".
        closed_form: solve single-active-row QPs in closed form (else OSQP solves all).

    Raises:
        ValueError: NaN or infinite values, wrong shapes, non-positive distances or
            bounds, negative acceleration bounds, an unknown input bound.
    """
    u_nom = _array("u_nom", u_nom, (3,))
    position = _array("position", position, (3,))
    velocity = _array("velocity", velocity, (3,))
    obstacles = np.asarray(obstacle_positions, dtype=float)
    m = obstacles.shape[0] if obstacles.ndim == 2 else -1
    if m < 0:
        raise ValueError(f"obstacle_positions has shape {obstacles.shape}: expected (m, 3)")
    obstacles = _array("obstacle_positions", obstacles, (m, 3))
    obstacle_velocities = _array("obstacle_velocities", obstacle_velocities, (m, 3))
    accelerations = (
        np.zeros((m, 3))
        if obstacle_accelerations is None
        else _array("obstacle_accelerations", obstacle_accelerations, (m, 3))
    )
    distances = _array("safety_distance", np.broadcast_to(safety_distance, (m,)), (m,))
    if np.any(distances <= 0):
        raise ValueError(f"safety_distance = {safety_distance!r} is invalid: expected values > 0")
    bounds = _array(
        "obstacle_acceleration_bounds", np.broadcast_to(obstacle_acceleration_bounds, (m,)), (m,)
    )
    if np.any(bounds < 0):
        raise ValueError(
            f"obstacle_acceleration_bounds = {obstacle_acceleration_bounds!r} is invalid: "
            "expected values >= 0"
        )
    drift = np.zeros(3) if drift is None else _array("drift", drift, (3,))
    if not (isinstance(u_max, (int, float)) and np.isfinite(u_max) and u_max > 0):
        raise ValueError(f"u_max = {u_max!r} is invalid: expected a finite value > 0")
    if not (isinstance(alpha, (int, float)) and np.isfinite(alpha) and alpha > 0):
        raise ValueError(f"alpha = {alpha!r} is invalid: expected a finite value > 0")
    config = CBFConfig(alpha=float(alpha), input_bound=input_bound, closed_form=closed_form)
    rows = obstacle_rows(
        position[None],
        velocity[None],
        drift[None],
        obstacles[None],
        obstacle_velocities[None],
        accelerations[None],
        distances[None],
        bounds[None],
        float(u_max),
        float(alpha),
    )
    key = (max(m, 1), float(u_max), config)
    qp = _FILTERS.get(key)
    if qp is None:
        qp = _FILTERS[key] = QPFilter(1, max(m, 1), float(u_max), config)
    result = qp.filter(u_nom[None], rows)
    return SafetyResult(
        u=result.u[0],
        status=STATUSES[int(result.status[0])],
        active=int(result.active[0]),
        correction=float(result.correction[0]),
        barrier=rows.h[0],
    )
