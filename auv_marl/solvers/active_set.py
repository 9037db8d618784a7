"""A batched dual active-set solver (Goldfarb-Idnani) for the tiny projection QPs of the filter.

Every QP the filter poses is a projection: minimise 1/2 ||x - x0||^2 subject to
linear rows A x <= b (the identity Hessian of (78), and of its slack relaxation
after the change of variables sigma = sqrt(w) s). For such a QP the dual
active-set method of Goldfarb & Idnani (1983), the method behind quadprog and,
in a refined form, DAQP (Arnstrom, Bemporad & Axehill 2022), is exact and finite:

1. start at the unconstrained minimum x = x0 with no active row;
2. pick the most violated row p; if none is violated beyond a rounding
   tolerance, x is the QP's KKT point (primal feasible, multipliers >= 0): stop;
3. move along z = (I - Q Q^T) a_p (the part of a_p orthogonal to the active rows,
   Q an orthonormal basis of them) while the multipliers of the active rows,
   lambda - t r with r = R^-1 Q^T a_p, stay >= 0; if p is met first, add it,
   else drop the row whose multiplier reached zero and repeat step 3;
   a row p that lies in the span of the active rows (z = 0) and no multiplier
   that can decrease means the rows are infeasible.

With 3 variables at most three rows are active at once and Q, R are 3 x 3, so
each iteration is a few dozen flops; the factorisation is rebuilt by modified
Gram-Schmidt after a drop (cheaper, at this size, than an update). One compiled
call solves every selected problem of a batch; nothing loops in Python.

The exact QP's rows are the barrier rows G u <= g, the box lower <= u <= upper
and, for a norm bound ||u|| <= u_m, tangent cuts of the ball added at the radial
projection of each iterate (the outer approximation the OSQP backend uses too).
The relaxed QP min ||u - u_nom||^2 + w ||s||^2, G u - s <= g, s >= 0, box, is the
projection of (u_nom, 0) in the variables (u, sigma = sqrt(w) s): rows
[G_i, -e_i / sqrt(w)] (y) <= g_i, -sigma <= 0 and the box, in 3 + K dimensions.
"""

from __future__ import annotations

import math

import numpy as np

from auv_marl._jit import njit
from auv_marl.config import CBFConfig
from auv_marl.solvers import FAILED, SOLVED, QPBatch

__all__ = [
    "ActiveSetSolver",
    "is_compiled",
    "iteration_limit",
    "project",
    "solve_exact",
    "workspace",
]

Workspace = tuple[np.ndarray, ...]
"""The scratch arrays of :func:`project` (:func:`workspace`)."""
OPTIMAL, INFEASIBLE, ITERATION_LIMIT, WORKSPACE_TOO_SMALL, INACCURATE = range(5)
"""Statuses of :func:`project`; every one but OPTIMAL leaves ``x`` unusable (INACCURATE:
rounding left an active row violated, on rows too close to dependent to factorise)."""
NORM_CUTS = 24
"""Tangent cuts of the ball at most (the norm bound), as in the OSQP backend."""
_ADD_TOL = 1e-12
"""A row is violated when a.x - b exceeds this times (1 + |b|) (rounding of a.x - b)."""
_DEPENDENT = 1e-20
"""A row whose part orthogonal to the active rows has ||z||^2 below this times ||a||^2
is taken to lie in their span."""
_REORTHOGONALISE = 1e-8
"""A row whose orthogonal part has ||z||^2 below this times ||a||^2 is orthogonalised a
second time (Gram-Schmidt loses the digits the first pass cancels; twice is enough)."""
_ACCURACY = 1e-9
"""An OPTIMAL point meets every row, the active ones too, to this times the row's scale
(1 + |b| + sum |a_k x_k|)."""


@njit
def iteration_limit(rows: int, dim: int) -> int:
    """Iterations allowed: each adds or drops a row, and cycling is the only way to need more
    than a few passes over the rows."""
    return 20 * (rows + dim) + 50


@njit
def _factorise(
    A: np.ndarray, active: np.ndarray, count: int, dim: int, Q: np.ndarray, R: np.ndarray
) -> None:
    """Q R = [a_active[0], ...] by modified Gram-Schmidt: Q (dim, count), R upper triangular."""
    for j in range(count):
        row = active[j]
        for k in range(dim):
            Q[k, j] = A[row, k]
        for i in range(j):
            dot = 0.0
            for k in range(dim):
                dot += Q[k, i] * Q[k, j]
            R[i, j] = dot
            for k in range(dim):
                Q[k, j] -= dot * Q[k, i]
        norm = 0.0
        for k in range(dim):
            norm += Q[k, j] * Q[k, j]
        norm = math.sqrt(norm)
        R[j, j] = norm
        for i in range(j + 1, count):
            R[i, j] = 0.0
        for k in range(dim):
            Q[k, j] /= norm


@njit
def _reorthogonalise(Q: np.ndarray, count: int, dim: int, w: np.ndarray, z: np.ndarray) -> float:
    """A second Gram-Schmidt pass of z against Q's ``count`` columns (its coefficients added
    to w, so that w stays Q^T a); returns the new ||z||^2."""
    for j in range(count):
        dot = 0.0
        for k in range(dim):
            dot += Q[k, j] * z[k]
        w[j] += dot
        for k in range(dim):
            z[k] -= dot * Q[k, j]
    zz = 0.0
    for k in range(dim):
        zz += z[k] * z[k]
    return zz


@njit
def _checked(
    A: np.ndarray, b: np.ndarray, dim: int, x: np.ndarray, active: np.ndarray, count: int
) -> int:
    """OPTIMAL if every active row holds at x to its rounding (:data:`_ACCURACY`), else
    INACCURATE (the inactive rows were checked by the caller); a point that is not finite
    (from inputs that are not) is INACCURATE too."""
    for k in range(dim):
        if not math.isfinite(x[k]):
            return INACCURATE
    for j in range(count):
        row = active[j]
        residual, scale = -b[row], 1.0 + abs(b[row])
        for k in range(dim):
            term = A[row, k] * x[k]
            residual += term
            scale += abs(term)
        if not residual <= _ACCURACY * scale:  # (NaN too)
            return INACCURATE
    return OPTIMAL


@njit
def project(
    A: np.ndarray,
    b: np.ndarray,
    rows: int,
    dim: int,
    x0: np.ndarray,
    x: np.ndarray,
    max_iter: int,
    work: Workspace,
) -> tuple[int, int]:
    """argmin 1/2 ||x - x0||^2 s.t. A[:rows, :dim] x <= b[:rows], by Goldfarb-Idnani.

    At most ``dim`` rows are active at once: a working set that spans the space takes no
    further row (a row violated there lies in the span of the active ones, whatever the
    rounding of its orthogonal part says), so the factorisation never outgrows its
    ``dim`` columns. Arrays smaller than the problem are a status, not a write past
    their end (numba checks no bounds).

    Args:
        A, b: the rows (at least ``rows`` x ``dim``) and right-hand sides.
        x0: (dim,) the point to project.  x: (dim,) written: the solution.
        max_iter: iteration limit.
        work: (Q (dim, dim), R (dim, dim), active (dim,) int, multipliers (dim,),
            w (dim,), z (dim,), r (dim,), is_active (rows,) bool) scratch arrays
            (:func:`workspace`).

    Returns:
        (OPTIMAL | INFEASIBLE | ITERATION_LIMIT | WORKSPACE_TOO_SMALL | INACCURATE, number
        of active rows).
    """
    Q, R, active, lam, w, z, r, is_active = work
    if (
        rows < 0
        or dim < 1
        or A.shape[0] < rows
        or A.shape[1] < dim
        or b.shape[0] < rows
        or x0.shape[0] < dim
        or x.shape[0] < dim
        or is_active.shape[0] < rows
        or min(Q.shape[0], Q.shape[1], R.shape[0], R.shape[1]) < dim
        or min(active.shape[0], lam.shape[0], w.shape[0], z.shape[0], r.shape[0]) < dim
    ):
        return WORKSPACE_TOO_SMALL, 0
    for k in range(dim):
        x[k] = x0[k]
    for i in range(rows):
        is_active[i] = False
    count = 0
    iterations = 0
    while True:
        p, worst = -1, 0.0
        for i in range(rows):
            if is_active[i]:
                continue
            s = -b[i]
            for k in range(dim):
                s += A[i, k] * x[k]
            if s > _ADD_TOL * (1.0 + abs(b[i])) and s > worst:
                p, worst = i, s
        if p < 0:
            return _checked(A, b, dim, x, active, count), count
        norm_p = 0.0
        for k in range(dim):
            norm_p += A[p, k] * A[p, k]
        lam_p = 0.0
        while True:
            iterations += 1
            if iterations > max_iter:
                return ITERATION_LIMIT, count
            for j in range(count):
                dot = 0.0
                for k in range(dim):
                    dot += Q[k, j] * A[p, k]
                w[j] = dot
            zz = 0.0
            for k in range(dim):
                value = A[p, k]
                for j in range(count):
                    value -= Q[k, j] * w[j]
                z[k] = value
                zz += value * value
            if count and zz < _REORTHOGONALISE * norm_p:
                zz = _reorthogonalise(Q, count, dim, w, z)
            for j in range(count - 1, -1, -1):
                value = w[j]
                for i in range(j + 1, count):
                    value -= R[j, i] * r[i]
                r[j] = value / R[j, j]
            partial, drop = math.inf, -1
            for j in range(count):
                if r[j] > 0.0:
                    ratio = lam[j] / r[j]
                    if ratio < partial:
                        partial, drop = ratio, j
            violation = -b[p]
            for k in range(dim):
                violation += A[p, k] * x[k]
            # (with count == dim the active rows span the space: p is in their span)
            independent = count < dim and zz > _DEPENDENT * norm_p
            full = violation / zz if independent else math.inf
            if drop < 0 and not independent:
                return INFEASIBLE, count
            step = min(partial, full)
            if independent:
                for k in range(dim):
                    x[k] -= step * z[k]
            for j in range(count):
                lam[j] -= step * r[j]
            lam_p += step
            if independent and full <= partial:
                norm_z = math.sqrt(zz)
                for k in range(dim):
                    Q[k, count] = z[k] / norm_z
                for j in range(count):
                    R[j, count] = w[j]
                    R[count, j] = 0.0
                R[count, count] = norm_z
                active[count] = p
                lam[count] = lam_p
                is_active[p] = True
                count += 1
                break
            # a multiplier reached zero first: that row leaves the active set
            is_active[active[drop]] = False
            for j in range(drop, count - 1):
                active[j] = active[j + 1]
                lam[j] = lam[j + 1]
            count -= 1
            _factorise(A, active, count, dim, Q, R)


@njit
def workspace(dim: int, rows: int) -> Workspace:
    """Scratch arrays of :func:`project` for ``dim`` variables and ``rows`` rows."""
    return (
        np.empty((dim, dim)),
        np.empty((dim, dim)),
        np.empty(dim, dtype=np.int64),
        np.empty(dim),
        np.empty(dim),
        np.empty(dim),
        np.empty(dim),
        np.empty(rows, dtype=np.bool_),
    )


@njit
def _box_rows(
    A: np.ndarray, b: np.ndarray, first: int, lower: np.ndarray, upper: np.ndarray, dim: int
) -> None:
    """Rows first .. first + 5: e_k u <= upper_k and -e_k u <= -lower_k (the first 3 of x)."""
    for k in range(3):
        for j in range(dim):
            A[first + k, j] = 0.0
            A[first + 3 + k, j] = 0.0
        A[first + k, k] = 1.0
        b[first + k] = upper[k]
        A[first + 3 + k, k] = -1.0
        b[first + 3 + k] = -lower[k]


@njit
def solve_exact(
    u_nom: np.ndarray,
    G: np.ndarray,
    g: np.ndarray,
    valid: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    norm: float,
    select: np.ndarray,
    u: np.ndarray,
    codes: np.ndarray,
) -> None:
    """The exact QP (78) of every selected problem (the arrays of a :class:`QPBatch`);
    ``codes`` SOLVED or FAILED, u written where SOLVED. Compiled callers (the filter's
    kernels) call it directly; :meth:`ActiveSetSolver.solve` is its Python face."""
    P, K = g.shape
    cuts = NORM_CUTS if math.isfinite(norm) else 0
    capacity = K + 6 + cuts
    A = np.empty((capacity, 3))
    b = np.empty(capacity)
    x = np.empty(3)
    work = workspace(3, capacity)
    for i in range(P):
        if not select[i]:
            continue
        rows = 0
        for k in range(K):
            if valid[i, k]:
                for j in range(3):
                    A[rows, j] = G[i, k, j]
                b[rows] = g[i, k]
                rows += 1
        _box_rows(A, b, rows, lower[i], upper[i], 3)
        rows += 6
        code = FAILED
        for cut in range(cuts + 1):
            status, _ = project(A, b, rows, 3, u_nom[i], x, iteration_limit(rows, 3), work)
            if status != OPTIMAL:
                break
            radius = math.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2])
            if cuts == 0 or radius <= norm * (1.0 + 1e-9):
                code = SOLVED
                break
            if cut == cuts:
                break
            # a tangent plane of the ball at the radial projection: valid for every admissible u
            for j in range(3):
                A[rows, j] = x[j] / radius
            b[rows] = norm
            rows += 1
        codes[i] = code
        if code == SOLVED:
            for j in range(3):
                u[i, j] = x[j]


@njit
def _solve_relaxed(
    u_nom: np.ndarray,
    G: np.ndarray,
    g: np.ndarray,
    valid: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    norm: float,
    select: np.ndarray,
    slack_weight: float,
    u: np.ndarray,
    codes: np.ndarray,
) -> None:
    """The slack-relaxed QP of every selected problem, in the variables (u, sqrt(w) s)."""
    P, K = g.shape
    dim_max = 3 + K
    capacity = 2 * K + 6
    A = np.empty((capacity, dim_max))
    b = np.empty(capacity)
    y0 = np.zeros(dim_max)
    y = np.empty(dim_max)
    work = workspace(dim_max, capacity)
    scale = 1.0 / math.sqrt(slack_weight)
    for i in range(P):
        if not select[i]:
            continue
        m = 0
        for k in range(K):
            m += 1 if valid[i, k] else 0
        dim = 3 + m
        for j in range(3):
            y0[j] = u_nom[i, j]
        for j in range(3, dim):
            y0[j] = 0.0
        row = 0
        for k in range(K):
            if not valid[i, k]:
                continue
            for j in range(dim):
                A[row, j] = 0.0
                A[m + row, j] = 0.0
            for j in range(3):
                A[row, j] = G[i, k, j]
            A[row, 3 + row] = -scale
            b[row] = g[i, k]
            A[m + row, 3 + row] = -1.0
            b[m + row] = 0.0
            row += 1
        _box_rows(A, b, 2 * m, lower[i], upper[i], dim)
        status, _ = project(A, b, 2 * m + 6, dim, y0, y, iteration_limit(2 * m + 6, dim), work)
        if status != OPTIMAL:
            codes[i] = FAILED
            continue
        codes[i] = SOLVED
        radius = math.sqrt(y[0] * y[0] + y[1] * y[1] + y[2] * y[2])
        shrink = norm / radius if radius > norm else 1.0
        for j in range(3):
            u[i, j] = y[j] * shrink


class ActiveSetSolver:
    """The compiled dual active-set backend: exact, batched, stateless (pickles as is)."""

    name = "active_set"

    def __init__(self, config: CBFConfig | None = None) -> None:
        # The method is finite: its iteration limit (a guard against cycling on degenerate
        # ties) follows from each problem's size, so no setting of the config applies.
        del config

    def solve(self, batch: QPBatch, select: np.ndarray, u: np.ndarray) -> np.ndarray:
        codes = np.full(len(select), FAILED, dtype=np.int64)
        solve_exact(*batch, select, u, codes)
        return codes

    def solve_relaxed(
        self, batch: QPBatch, select: np.ndarray, slack_weight: float, u: np.ndarray
    ) -> np.ndarray:
        codes = np.full(len(select), FAILED, dtype=np.int64)
        _solve_relaxed(*batch, select, float(slack_weight), u, codes)
        return codes


_SOLVE = ActiveSetSolver.solve


def is_compiled(solver: object) -> bool:
    """Whether ``solver`` is this backend with its own :meth:`ActiveSetSolver.solve` (not a
    subclass's override or a patched one), so that a compiled caller may call
    :func:`solve_exact` in its place."""
    return getattr(type(solver), "solve", None) is _SOLVE
