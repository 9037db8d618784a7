"""The minimally invasive QP filter (78), batched over any number of agents and envs.

For P problems (an agent each, of any number of envs) with barrier rows G u <= g
(:mod:`auv_marl.barrier`) and an input set (the box lower <= u <= upper, by default
|u_k| <= u_m, and ||u|| <= u_m for ``input_bound="norm"``)::

    u* = argmin ||u - u_nom||^2  s.t.  G u <= g,  u in the input set               (78)

Rows that cannot bind anywhere in the box are not rows (:func:`~auv_marl.barrier.barrier_row`):
the avoidance neighbourhood N_ci, computed exactly instead of the paper's garbled D_t.
The QP is solved by the backend ``CBFConfig.solver`` names (:mod:`auv_marl.solvers`);
this module does everything around it, in compiled kernels over the whole batch:

Status of every filtered action, never dropped:
- ``passthrough``: the bounded nominal action (its nearest point of the input set)
  already satisfies every row;
- ``solved``: the QP was solved; the result meets every row to ``tolerance``. When one
  barrier row is active and no input bound, the solution is the projection of u_nom
  onto that row, u_nom - lambda G_j, lambda >= 0 (its KKT conditions are checked, so it
  is the QP's exact solution; ``CBFConfig.closed_form``); the backend solves the rest;
- ``relaxed``: the QP was infeasible (or the backend failed on it). With the
  sampled-data condition on, its rows alone (g_safe, the safety guarantee) are tried
  first: where they are feasible, (77) yields to them and safety holds
  (``safety_violation`` <= tolerance); else the slack-relaxed QP
  min ||u - u_nom||^2 + w ||s||^2 (the safety rows relaxed by s >= 0) gives the action;
- ``fallback``: the agent is inside a barrier (d <= D_s, where the square root of (75)
  is undefined), or the relaxed QP failed too: the largest admissible push straight
  out of the deepest (or most violated) barrier.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from auv_marl import solvers
from auv_marl._jit import njit
from auv_marl.barrier import BarrierRows
from auv_marl.config import CBFConfig
from auv_marl.solvers import QPBatch
from auv_marl.solvers.active_set import is_compiled, solve_exact

__all__ = [
    "FALLBACK",
    "PASSTHROUGH",
    "RELAXED",
    "SOLVED",
    "STATUSES",
    "FilterResult",
    "QPFilter",
    "bound_and_check",
    "check",
    "solve_outside",
]

STATUSES = ("passthrough", "solved", "relaxed", "fallback")
"""Status names, in order of severity; a status code indexes this tuple."""
PASSTHROUGH, SOLVED, RELAXED, FALLBACK = range(4)
ACTIVE_TOL = 1e-5
"""A row counts as active at u when G u - g > -ACTIVE_TOL."""


class FilterResult(NamedTuple):
    """Filtered actions of P problems (a named tuple of arrays).

    Attributes:
        u: (P, 3) filtered translational inputs, m/s^2.
        status: (P,) int codes into STATUSES.
        active: (P,) number of barrier rows active at the solution.
        correction: (P,) ||u - u_nom||, m/s^2.
        max_violation: (P,) max over rows of G u - g (<= tolerance unless relaxed/fallback).
        safety_violation: (P,) max over rows of G u - g_safe, the sampled-data condition
            alone (<= tolerance wherever the guarantee holds); -inf without rows.
    """

    u: np.ndarray
    status: np.ndarray
    active: np.ndarray
    correction: np.ndarray
    max_violation: np.ndarray
    safety_violation: np.ndarray

    @property
    def status_names(self) -> list[str]:
        return [STATUSES[s] for s in self.status]


@njit
def bound_and_check(
    u_nom: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    norm: float,
    G: np.ndarray,
    g: np.ndarray,
    g_safe: np.ndarray,
    valid: np.ndarray,
    inside: np.ndarray,
    tolerance: float,
    u: np.ndarray,
    active: np.ndarray,
    correction: np.ndarray,
    max_violation: np.ndarray,
    safety_violation: np.ndarray,
    need: np.ndarray,
    within: np.ndarray,
) -> None:
    """u = the nearest point of the input set to u_nom (a radial scaling into the ball,
    then the box), and :func:`_check` of it; ``within`` (P,) is set where some barrier
    is entered (d <= D_s)."""
    for i in range(u.shape[0]):
        scale = 1.0
        if math.isfinite(norm):
            radius = math.sqrt(u_nom[i, 0] ** 2 + u_nom[i, 1] ** 2 + u_nom[i, 2] ** 2)
            if radius > norm:
                scale = norm / radius
        for k in range(3):
            u[i, k] = min(max(u_nom[i, k] * scale, lower[i, k]), upper[i, k])
        is_inside = False
        for k in range(g.shape[1]):
            is_inside |= inside[i, k]
        within[i] = is_inside
    check(
        G, g, g_safe, valid, inside, u, u_nom, tolerance,
        active, correction, max_violation, safety_violation, need,
    )  # fmt: skip


@njit
def check(
    G: np.ndarray,
    g: np.ndarray,
    g_safe: np.ndarray,
    valid: np.ndarray,
    inside: np.ndarray,
    u: np.ndarray,
    u_nom: np.ndarray,
    tolerance: float,
    active: np.ndarray,
    correction: np.ndarray,
    max_violation: np.ndarray,
    safety_violation: np.ndarray,
    need: np.ndarray,
) -> None:
    """Per problem, for inputs u (P, 3) against rows (P, K): the number of active rows
    (G u - g > -ACTIVE_TOL), ||u - u_nom||, max over rows of G u - g and of G u - g_safe
    (-inf without rows), and whether u needs the QP (a row violated beyond
    ``tolerance``, or inside)."""
    for i in range(u.shape[0]):
        count = 0
        worst = -math.inf
        worst_safe = -math.inf
        is_inside = False
        for k in range(g.shape[1]):
            is_inside |= inside[i, k]
            if not valid[i, k]:
                continue
            lhs = G[i, k, 0] * u[i, 0] + G[i, k, 1] * u[i, 1] + G[i, k, 2] * u[i, 2]
            r = lhs - g[i, k]
            worst = max(worst, r)
            worst_safe = max(worst_safe, lhs - g_safe[i, k])
            count += r > -ACTIVE_TOL
        change = 0.0
        for j in range(3):
            change += (u[i, j] - u_nom[i, j]) ** 2
        active[i] = count
        correction[i] = math.sqrt(change)
        max_violation[i] = worst
        safety_violation[i] = worst_safe
        need[i] = worst > tolerance or is_inside


@njit
def _closed_form(
    G: np.ndarray,
    g: np.ndarray,
    valid: np.ndarray,
    u_nom: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    norm: float,
    tolerance: float,
    need: np.ndarray,
    u: np.ndarray,
) -> None:
    """The QP's exact solution where it has one active barrier row and no active bound.

    For the problems in ``need`` (none inside a barrier): with j the row u_nom violates
    most, the candidate u = u_nom - lambda G_j, lambda = (G_j u_nom - g_j) / ||G_j||^2 > 0,
    is the projection of u_nom onto that row's boundary. If it meets every row (to
    ``tolerance``) and the input bound strictly, it satisfies the KKT conditions of (78)
    with the one multiplier lambda >= 0, so it is the QP's unique solution; it is then
    written to ``u`` and the problem taken out of ``need``. The others are left.
    """
    for i in range(u.shape[0]):
        if not need[i]:
            continue
        worst, j = -math.inf, -1
        for k in range(g.shape[1]):
            if valid[i, k]:
                r = G[i, k, 0] * u_nom[i, 0] + G[i, k, 1] * u_nom[i, 1] + G[i, k, 2] * u_nom[i, 2]
                r -= g[i, k]
                if r > worst:
                    worst, j = r, k
        if j < 0 or worst <= 0.0:
            continue
        a = G[i, j]
        scale = worst / (a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
        c = np.empty(3)
        admissible = True
        for k in range(3):
            c[k] = u_nom[i, k] - scale * a[k]
            admissible = admissible and lower[i, k] < c[k] < upper[i, k]
        if math.isfinite(norm):
            admissible = admissible and c[0] * c[0] + c[1] * c[1] + c[2] * c[2] < norm * norm
        for k in range(g.shape[1]):
            if admissible and valid[i, k]:
                r = G[i, k, 0] * c[0] + G[i, k, 1] * c[1] + G[i, k, 2] * c[2] - g[i, k]
                admissible = r <= tolerance
        if admissible:
            u[i, 0], u[i, 1], u[i, 2] = c[0], c[1], c[2]
            need[i] = False


@njit
def _verify(
    G: np.ndarray,
    g: np.ndarray,
    valid: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    norm: float,
    tolerance: float,
    u: np.ndarray,
    solved: np.ndarray,
) -> None:
    """Clear ``solved`` where a backend's solution misses a row by more than ``tolerance``
    or leaves the input set (so an inaccurate backend result is never passed on)."""
    for i in range(u.shape[0]):
        if not solved[i]:
            continue
        ok = True
        for k in range(3):
            ok = ok and lower[i, k] - tolerance <= u[i, k] <= upper[i, k] + tolerance
        if math.isfinite(norm):
            ok = ok and math.sqrt(u[i, 0] ** 2 + u[i, 1] ** 2 + u[i, 2] ** 2) <= norm * (1 + 1e-7)
        for k in range(g.shape[1]):
            if ok and valid[i, k]:
                r = G[i, k, 0] * u[i, 0] + G[i, k, 1] * u[i, 1] + G[i, k, 2] * u[i, 2] - g[i, k]
                ok = r <= tolerance
        solved[i] = ok


@njit
def _push_out(
    select: np.ndarray,
    within: np.ndarray,
    G: np.ndarray,
    g: np.ndarray,
    valid: np.ndarray,
    inside: np.ndarray,
    clearance: np.ndarray,
    direction: np.ndarray,
    bounded: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    norm: float,
    u: np.ndarray,
) -> None:
    """The fallback of the selected problems: the largest admissible push along the
    direction out of the deepest barrier entered (``within``), else out of the row the
    bounded nominal input violates most."""
    for i in range(u.shape[0]):
        if not select[i]:
            continue
        best, pick = math.inf, -1
        for k in range(g.shape[1]):
            if within[i]:
                if inside[i, k] and clearance[i, k] < best:
                    best, pick = clearance[i, k], k
            elif valid[i, k]:
                excess = G[i, k, 0] * bounded[i, 0] + G[i, k, 1] * bounded[i, 1]
                excess += G[i, k, 2] * bounded[i, 2] - g[i, k]
                if -excess < best:  # the most violated row: the largest G u - g
                    best, pick = -excess, k
        unit = np.zeros(3)
        if pick >= 0:
            length = math.sqrt(
                direction[i, pick, 0] ** 2 + direction[i, pick, 1] ** 2 + direction[i, pick, 2] ** 2
            )
            if length > 0.0:
                for k in range(3):
                    unit[k] = direction[i, pick, k] / length
        reach = norm if math.isfinite(norm) else math.inf
        for k in range(3):
            if unit[k] > 0.0:
                reach = min(reach, upper[i, k] / unit[k])
            elif unit[k] < 0.0:
                reach = min(reach, lower[i, k] / unit[k])
        reach = max(reach, 0.0) if math.isfinite(reach) else 0.0
        for k in range(3):
            u[i, k] = min(max(unit[k] * reach, lower[i, k]), upper[i, k])


@njit
def solve_outside(
    u_nom: np.ndarray,
    G: np.ndarray,
    g: np.ndarray,
    g_safe: np.ndarray,
    valid: np.ndarray,
    inside: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    norm: float,
    tolerance: float,
    closed_form: bool,
    need: np.ndarray,
    within: np.ndarray,
    status: np.ndarray,
    u: np.ndarray,
    active: np.ndarray,
    correction: np.ndarray,
    max_violation: np.ndarray,
    safety_violation: np.ndarray,
    solve_counts: np.ndarray,
) -> bool:
    """:meth:`QPFilter.solve_needed` in one compiled call, for the active-set backend, where
    it takes its common course: no problem in ``need`` is inside a barrier, and each is
    solved exactly, in closed form (``closed_form``) or by
    :func:`~auv_marl.solvers.active_set.solve_exact`, with a verified solution. Then the
    statuses (SOLVED), inputs and checks are written as the Python path writes them, the
    counts (closed form, backend) (2,) added to, and True returned; else nothing is
    written and False returned (the Python path takes the problems)."""
    P = u.shape[0]
    for i in range(P):
        if need[i] and within[i]:
            return False
    x = u.copy()  # committed only if every problem is solved
    todo = need.copy()
    requested = 0
    for i in range(P):
        requested += todo[i]
    if closed_form:
        _closed_form(G, g, valid, u_nom, lower, upper, norm, tolerance, todo, x)
    remaining = 0
    for i in range(P):
        remaining += todo[i]
    if remaining:
        codes = np.full(P, solvers.FAILED, dtype=np.int64)
        solve_exact(u_nom, G, g, valid, lower, upper, norm, todo, x, codes)
        solved = todo & (codes == solvers.SOLVED)
        _verify(G, g, valid, lower, upper, norm, tolerance, x, solved)
        for i in range(P):
            if todo[i] and not solved[i]:
                return False
    for i in range(P):
        if need[i]:
            status[i] = SOLVED
            for k in range(3):
                u[i, k] = x[i, k]
    check(
        G, g, g_safe, valid, inside, u, u_nom, tolerance, active, correction, max_violation,
        safety_violation, need,
    )  # fmt: skip
    solve_counts[0] += requested - remaining
    solve_counts[1] += remaining
    return True


class QPFilter:
    """The QP (78) of any number of problems per call (see the module docstring).

    Args:
        u_max: u_m, m/s^2: the box |u_k| <= u_m (and the ball's radius for a norm bound).
        config: tolerances, input bound, slack weight, closed form, the backend.

    Raises:
        ValueError: u_max not finite and > 0.
        auv_marl.solvers.UnknownSolverError: an unregistered backend name.
    """

    def __init__(self, u_max: float, config: CBFConfig) -> None:
        if not (isinstance(u_max, (int, float)) and math.isfinite(u_max) and u_max > 0):
            raise ValueError(f"u_max = {u_max!r} is invalid: expected a finite value > 0")
        self.u_max = float(u_max)
        self.config = config
        self.norm = self.u_max if config.input_bound == "norm" else math.inf
        self.solver = solvers.make(config.solver, config)
        self.counts = np.zeros(2, dtype=np.int64)
        """QPs solved since construction: in closed form, and given to the backend (see
        :attr:`solve_counts`); compiled callers add to it."""

    @property
    def solve_counts(self) -> dict[str, int]:
        """QPs solved since construction: in closed form, and given to the backend (a new
        dict on each read, from :attr:`counts`; to reset them, zero ``counts``)."""
        closed_form, solver = self.counts.tolist()
        return {"closed_form": closed_form, "solver": solver}

    @property
    def compiled_backend(self) -> bool:
        """Whether the backend's exact QP is the compiled active-set kernel, which
        :func:`solve_outside` calls (the filter's fast course of its slow path): the
        active-set backend with its own ``solve`` (not a subclass's or a patched one)."""
        return is_compiled(self.solver)

    def filter(
        self,
        u_nom: np.ndarray,
        rows: BarrierRows,
        lower: np.ndarray | None = None,
        upper: np.ndarray | None = None,
    ) -> FilterResult:
        """Filter the nominal translational inputs (P, 3) against ``rows`` (P, K).

        Args:
            u_nom: (P, 3) nominal inputs, m/s^2 (any magnitude).
            rows: the barrier rows of each problem.
            lower, upper: (P, 3) a tighter box within +/- u_m (the hold model's), or None.
        """
        cfg = self.config
        u_nom = np.ascontiguousarray(u_nom, dtype=float)
        P = u_nom.shape[0]
        if lower is None or upper is None:
            lower = np.full((P, 3), -self.u_max)
            upper = np.full((P, 3), self.u_max)
        u = np.empty((P, 3))
        active = np.empty(P, dtype=np.int64)
        correction, max_violation, safety_violation = np.empty(P), np.empty(P), np.empty(P)
        need = np.empty(P, dtype=np.bool_)
        within = np.empty(P, dtype=np.bool_)
        G, g, g_safe = rows.G, rows.g, rows.g_safe
        bound_and_check(
            u_nom, lower, upper, self.norm, G, g, g_safe, rows.valid, rows.inside, cfg.tolerance,
            u, active, correction, max_violation, safety_violation, need, within,
        )  # fmt: skip
        result = FilterResult(
            u, np.zeros(P, dtype=np.int64), active, correction, max_violation, safety_violation
        )
        if need.any():  # else the fast path: every bounded nominal input meets its rows
            self.solve_needed(u_nom, rows, lower, upper, need, within, result)
        return result

    def solve_needed(
        self,
        u_nom: np.ndarray,
        rows: BarrierRows,
        lower: np.ndarray,
        upper: np.ndarray,
        need: np.ndarray,
        within: np.ndarray,
        result: FilterResult,
    ) -> None:
        """The slow path of :meth:`filter`, in place: the problems in ``need`` (``within``
        a barrier or not) get their status and input in ``result``, whose bounded nominal
        inputs and checks :func:`bound_and_check` wrote; then every figure is checked anew."""
        if self.compiled_backend and solve_outside(
            u_nom, rows.G, rows.g, rows.g_safe, rows.valid, rows.inside, lower, upper,
            self.norm, self.config.tolerance, self.config.closed_form, need, within,
            result.status, result.u, result.active, result.correction, result.max_violation,
            result.safety_violation, self.counts,
        ):  # fmt: skip
            return
        self.solve_in_python(u_nom, rows, lower, upper, need, within, result)

    def solve_in_python(
        self,
        u_nom: np.ndarray,
        rows: BarrierRows,
        lower: np.ndarray,
        upper: np.ndarray,
        need: np.ndarray,
        within: np.ndarray,
        result: FilterResult,
    ) -> None:
        """:meth:`solve_needed` without its compiled course, for a caller that has tried
        :func:`solve_outside` already (every backend, fallbacks and relaxations)."""
        self._solve_statuses(u_nom, rows, lower, upper, need, within, result)
        check(
            rows.G, rows.g, rows.g_safe, rows.valid, rows.inside, result.u, u_nom,
            self.config.tolerance, result.active, result.correction, result.max_violation,
            result.safety_violation, need,
        )  # fmt: skip

    def _solve_statuses(
        self,
        u_nom: np.ndarray,
        rows: BarrierRows,
        lower: np.ndarray,
        upper: np.ndarray,
        need: np.ndarray,
        within: np.ndarray,
        result: FilterResult,
    ) -> None:
        """The statuses and inputs (written into ``result``) of the problems in ``need``."""
        cfg, norm, tol = self.config, self.norm, self.config.tolerance
        G, g, valid = rows.G, rows.g, rows.valid
        status, u = result.status, result.u
        status[need] = SOLVED
        bounded = u.copy()

        def push_out(select: np.ndarray) -> None:
            status[select] = FALLBACK
            _push_out(
                select, within, G, g, valid, rows.inside, rows.clearance, rows.direction,
                bounded, lower, upper, norm, u,
            )  # fmt: skip

        pushed = need & within
        if pushed.any():
            push_out(pushed)
        todo = need & ~within
        requested = int(todo.sum())
        if requested and cfg.closed_form:
            _closed_form(G, g, valid, u_nom, lower, upper, norm, tol, todo, u)
        remaining = int(todo.sum())
        self.counts[0] += requested - remaining
        if not remaining:
            return
        self.counts[1] += remaining
        batch = QPBatch(u_nom, G, g, valid, lower, upper, norm)
        failed = self._exact(batch, todo, u)
        if not failed.any():
            return
        status[failed] = RELAXED
        # (77) yields to the sampled-data condition alone (the guarantee) where they conflict
        batch = batch._replace(g=rows.g_safe)
        tighter = failed & np.any(valid & (rows.g_safe > g), axis=1)
        if tighter.any():
            failed &= ~tighter | self._exact(batch, tighter, u)
        if failed.any():
            relaxed = self.solver.solve_relaxed(batch, failed, cfg.slack_weight, u)
            lost = failed & (relaxed != solvers.SOLVED)
            if lost.any():
                push_out(lost)

    def _exact(self, batch: QPBatch, select: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The backend's exact QP of the ``select``-ed problems; True where it failed (or
        its solution missed a row or the input set by more than the tolerance)."""
        solved = (self.solver.solve(batch, select, u) == solvers.SOLVED) & select
        _verify(
            batch.G, batch.g, batch.valid, batch.lower, batch.upper, batch.norm,
            self.config.tolerance, u, solved,
        )  # fmt: skip
        return select & ~solved
