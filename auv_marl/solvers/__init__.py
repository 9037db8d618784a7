"""QP solver backends of the CBF filter, behind one small interface.

The filter (:mod:`auv_marl.filter`) hands a backend a batch of P projection QPs,

    min ||u - u_nom||^2  s.t.  G u <= g (the valid rows),  lower <= u <= upper,
                               and ||u|| <= norm when ``norm`` is finite,

and a mask of the problems to solve. A backend is any object with

- ``solve(batch, select, u) -> codes``: the exact QP of each selected problem; writes
  its solution into ``u`` (P, 3) and returns (P,) codes, SOLVED or FAILED
  (infeasible, or not solved to the backend's accuracy);
- ``solve_relaxed(batch, select, slack_weight, u) -> codes``: the slack-relaxed QP
  min ||u - u_nom||^2 + w ||s||^2, G u - s <= g, s >= 0, the box (the result then
  radially scaled into the ball for a norm bound), for the problems whose exact QP failed.

Everything else (the bound, the pass-through fast path, the statuses, the fallback
inside a barrier, the final checks) is the filter's, so a backend only solves. A new
backend is a new module plus one :func:`register` call; ``CBFConfig.solver`` names it.

Built in:

- ``"active_set"``: a compiled dual active-set (Goldfarb-Idnani) method, exact, one
  call for the whole batch (:mod:`auv_marl.solvers.active_set`);
- ``"osqp"``: OSQP, one problem at a time, tightly converged and polished
  (:mod:`auv_marl.solvers.osqp_solver`), the independent reference;
- ``"auto"`` (the default) is ``"active_set"``.

This module imports no solver: the built-ins are imported on first use, so the
configuration layer can validate a name without loading OSQP or numba.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import TYPE_CHECKING, NamedTuple, Protocol

import numpy as np

if TYPE_CHECKING:
    from auv_marl.config import CBFConfig

__all__ = [
    "FAILED",
    "SOLVED",
    "QPBatch",
    "Solver",
    "UnknownSolverError",
    "make",
    "names",
    "register",
]

SOLVED, FAILED = 0, 1


class QPBatch(NamedTuple):
    """P projection QPs (arrays, float64 unless said).

    Attributes:
        u_nom: (P, 3) the points to project, m/s^2.
        G: (P, K, 3) barrier rows.  g: (P, K) right-hand sides.
        valid: (P, K) bool, the rows that take part.
        lower, upper: (P, 3) the input box (per problem: the hold model may tighten it).
        norm: ||u|| <= norm, or inf for the box alone.
    """

    u_nom: np.ndarray
    G: np.ndarray
    g: np.ndarray
    valid: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    norm: float


class Solver(Protocol):
    """What the filter calls (see the module docstring)."""

    name: str

    def solve(self, batch: QPBatch, select: np.ndarray, u: np.ndarray) -> np.ndarray: ...

    def solve_relaxed(
        self, batch: QPBatch, select: np.ndarray, slack_weight: float, u: np.ndarray
    ) -> np.ndarray: ...


class UnknownSolverError(ValueError):
    """No solver backend of that name is registered."""


SolverFactory = Callable[["CBFConfig"], Solver]
"""Builds a backend from the filter's settings (a :class:`~auv_marl.config.CBFConfig`)."""

_BUILT_IN = {
    "active_set": ("auv_marl.solvers.active_set", "ActiveSetSolver"),
    "osqp": ("auv_marl.solvers.osqp_solver", "OSQPSolver"),
}
_ALIASES = {"auto": "active_set"}
_REGISTRY: dict[str, SolverFactory] = {}


def names() -> tuple[str, ...]:
    """Every name ``CBFConfig.solver`` accepts, "auto" first."""
    return (*_ALIASES, *_BUILT_IN, *(name for name in _REGISTRY if name not in _BUILT_IN))


def register(name: str, factory: SolverFactory) -> None:
    """Make ``factory`` (CBFConfig -> backend) selectable as ``CBFConfig(solver=name)``."""
    if not isinstance(name, str) or not name or name in _ALIASES or name in _BUILT_IN:
        raise ValueError(f"solver name = {name!r} is invalid: expected a new, non-empty name")
    _REGISTRY[name] = factory


def make(name: str, config: CBFConfig) -> Solver:
    """The backend called ``name`` ("auto" resolves to the default), built from ``config``.

    Raises:
        UnknownSolverError: naming the valid values.
    """
    resolved = _ALIASES.get(name, name)
    if resolved in _BUILT_IN:
        module, attribute = _BUILT_IN[resolved]
        factory = getattr(importlib.import_module(module), attribute)
    elif resolved in _REGISTRY:
        factory = _REGISTRY[resolved]
    else:
        raise UnknownSolverError(f"solver = {name!r} is unknown: expected one of {names()}")
    return factory(config)
