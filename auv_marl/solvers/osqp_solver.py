"""The OSQP backend: each QP set up afresh, converged to 1e-10 and polished.

The independent reference for the active-set backend (the tests compare the two),
and a backend of its own (``CBFConfig(solver="osqp")``). Each problem gets a new
OSQP set-up sized to its rows, without warm starting: OSQP keeps its adapted step
size and iterates between solves, so a reused set-up would make a solution depend
on the problems solved before it; a fresh one makes it a function of the problem
alone (the same run for the same seed, and a pickled filter resumes identically).
It costs a set-up per QP (tens of microseconds), which a reference can afford.

The norm bound uses the same tangent cuts as the active-set backend.
"""

from __future__ import annotations

import numpy as np
import osqp
import scipy.sparse as sparse

from auv_marl.config import CBFConfig
from auv_marl.solvers import FAILED, SOLVED, QPBatch
from auv_marl.solvers.active_set import NORM_CUTS

__all__ = ["OSQPSolver"]

_INFINITY = 1e30
"""OSQP's OSQP_INFTY: a bound at or beyond it is no bound."""
_SOLVED = int(osqp.SolverStatus.OSQP_SOLVED)
_SOLVED_INACCURATE = int(osqp.SolverStatus.OSQP_SOLVED_INACCURATE)


class OSQPSolver:
    """One OSQP set-up per QP (see the module docstring).

    Args:
        config: ``max_iter`` is OSQP's iteration limit per solve.
    """

    name = "osqp"

    def __init__(self, config: CBFConfig | None = None) -> None:
        config = config if config is not None else CBFConfig()
        self.settings = {
            "verbose": False,
            "eps_abs": 1e-10,
            "eps_rel": 1e-10,
            "polishing": True,
            "max_iter": config.max_iter,
            "warm_starting": False,
        }

    def _solve(
        self,
        P: sparse.csc_matrix,
        q: np.ndarray,
        A: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
    ) -> tuple[int, np.ndarray]:
        problem = osqp.OSQP()
        problem.setup(P, q, sparse.csc_matrix(A), lower, upper, **self.settings)
        result = problem.solve(raise_error=False)
        return int(result.info.status_val), np.array(result.x, dtype=float)

    def solve(self, batch: QPBatch, select: np.ndarray, u: np.ndarray) -> np.ndarray:
        codes = np.full(len(select), FAILED, dtype=np.int64)
        cuts = NORM_CUTS if np.isfinite(batch.norm) else 0
        identity = sparse.identity(3, format="csc")
        for i in np.flatnonzero(select).tolist():
            G = batch.G[i][batch.valid[i]]
            rows = [G, np.eye(3)]
            lower = [np.full(len(G), -_INFINITY), batch.lower[i]]
            upper = [batch.g[i][batch.valid[i]], batch.upper[i]]
            for cut in range(cuts + 1):
                status, x = self._solve(
                    identity,
                    -batch.u_nom[i],
                    np.vstack(rows),
                    np.concatenate(lower),
                    np.concatenate(upper),
                )
                if status != _SOLVED:
                    break
                radius = float(np.linalg.norm(x))
                if cuts == 0 or radius <= batch.norm * (1.0 + 1e-9):
                    codes[i], u[i] = SOLVED, x
                    break
                if cut == cuts:
                    break
                rows.append((x / radius)[None])
                lower.append(np.array([-_INFINITY]))
                upper.append(np.array([batch.norm]))
        return codes

    def solve_relaxed(
        self, batch: QPBatch, select: np.ndarray, slack_weight: float, u: np.ndarray
    ) -> np.ndarray:
        codes = np.full(len(select), FAILED, dtype=np.int64)
        for i in np.flatnonzero(select).tolist():
            G = batch.G[i][batch.valid[i]]
            m = len(G)
            # x = [u (3), s (m)]: G u - s <= g, lower <= u <= upper, s >= 0
            A = np.block(
                [[G, -np.eye(m)], [np.eye(3), np.zeros((3, m))], [np.zeros((m, 3)), np.eye(m)]]
            )
            lower = np.concatenate([np.full(m, -_INFINITY), batch.lower[i], np.zeros(m)])
            upper = np.concatenate(
                [batch.g[i][batch.valid[i]], batch.upper[i], np.full(m, _INFINITY)]
            )
            P = sparse.diags(np.concatenate([np.ones(3), np.full(m, slack_weight)]), format="csc")
            q = np.concatenate([-batch.u_nom[i], np.zeros(m)])
            status, x = self._solve(P, q, A, lower, upper)
            if status not in (_SOLVED, _SOLVED_INACCURATE):
                continue
            v = np.clip(x[:3], batch.lower[i], batch.upper[i])
            radius = float(np.linalg.norm(v))
            codes[i], u[i] = SOLVED, v * (batch.norm / radius if radius > batch.norm else 1.0)
        return codes
