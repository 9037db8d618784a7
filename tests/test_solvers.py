"""The batched active-set backend is exact: it equals a tightly solved OSQP on random scenes.

Scenes mix everything the filter meets: K in 0..8 rows, active and inactive ones,
degenerate ties (duplicated and parallel rows), solutions on the box, tightened boxes
(the hold model's), infeasible row sets (the relaxed QP then), rows from real barriers.
"""

import os

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from auv_marl.barrier import BarrierRows
from auv_marl.config import CBFConfig
from auv_marl.filter import FALLBACK, RELAXED, SOLVED, QPFilter
from auv_marl.solvers import FAILED, QPBatch, UnknownSolverError, make, names, register

pytestmark = pytest.mark.kernels  # also run bounds-checked (make test-bounds)

U_MAX = 10.0
SCENES = int(os.environ.get("SOLVER_SCENES", "10000"))
"""Random scenes of the fixed-seed sweep (the acceptance asks for at least 10^4)."""
EXAMPLES = int(os.environ.get("HYP_EXAMPLES", "150"))


def _rows(G: np.ndarray, g: np.ndarray, valid: np.ndarray) -> BarrierRows:
    """BarrierRows of given rows, nobody inside a barrier."""
    P, K = g.shape
    return BarrierRows(
        G=G,
        g=g,
        h=np.ones((P, K)),
        clearance=np.ones((P, K)),
        valid=valid,
        inside=np.zeros((P, K), dtype=bool),
        direction=-G,
        g_safe=g,
    )


def _scenes(seed: int, P: int) -> tuple[np.ndarray, BarrierRows, np.ndarray, np.ndarray]:
    """P random scenes: (u_nom, rows, lower, upper)."""
    rng = np.random.default_rng(seed)
    K = 8
    G = rng.normal(size=(P, K, 3))
    G /= np.linalg.norm(G, axis=-1, keepdims=True)
    g = rng.normal(scale=6.0, size=(P, K))
    counts = rng.integers(0, K + 1, size=P)
    valid = np.arange(K)[None, :] < counts[:, None]
    kind = rng.integers(0, 6, size=P)
    tie = kind == 1  # a duplicated row and an almost parallel one
    G[tie, 1], g[tie, 1] = G[tie, 0], g[tie, 0]
    G[tie, 2] = G[tie, 0] + 1e-9 * rng.normal(size=(int(tie.sum()), 3))
    G[tie, 2] /= np.linalg.norm(G[tie, 2], axis=-1, keepdims=True)
    g[tie, 2] = g[tie, 0] + 1e-9
    opposite = kind == 2  # two opposite rows: feasible slab or empty set
    G[opposite, 1] = -G[opposite, 0]
    g[opposite, 1] = -g[opposite, 0] + rng.normal(scale=2.0, size=int(opposite.sum()))
    valid[tie | opposite, :3] = True
    u_nom = rng.uniform(-15.0, 15.0, size=(P, 3))
    u_nom[kind == 3] *= 3.0  # far outside the box: box-active solutions
    lower, upper = np.full((P, 3), -U_MAX), np.full((P, 3), U_MAX)
    tight = kind == 4  # a box tightened by the velocity bound
    lower[tight] = rng.uniform(-U_MAX, 0.0, size=(int(tight.sum()), 3))
    upper[tight] = rng.uniform(0.0, U_MAX, size=(int(tight.sum()), 3))
    far = kind == 5  # inactive rows only
    g[far] = np.abs(g[far]) + 40.0
    return u_nom, _rows(G, g, valid), lower, upper


@pytest.mark.parametrize("closed_form", [False, True], ids=["solver_only", "closed_form"])
def test_active_set_equals_osqp_on_random_scenes(closed_form):
    u_nom, rows, lower, upper = _scenes(0, SCENES)
    fast = QPFilter(U_MAX, CBFConfig(solver="active_set", closed_form=closed_form))
    # tightly solved: OSQP's ADMM needs ~10^5 iterations on the tied rows to converge
    tight = CBFConfig(solver="osqp", closed_form=closed_form, max_iter=400_000)
    reference = QPFilter(U_MAX, tight)
    a = fast.filter(u_nom, rows, lower, upper)
    b = reference.filter(u_nom, rows, lower, upper)
    np.testing.assert_array_equal(a.status, b.status)
    np.testing.assert_allclose(a.u, b.u, atol=1e-6, rtol=0)
    np.testing.assert_array_equal(a.active, b.active)
    solved = a.status == SOLVED
    assert np.all(a.max_violation[solved] <= 1e-6)
    assert np.all((a.u >= lower - 1e-9) & (a.u <= upper + 1e-9))
    # every kind of scene was met: pass-through, solved, relaxed (empty sets)
    assert {0, SOLVED, RELAXED} <= set(a.status.tolist())
    assert fast.solve_counts["solver"] > SCENES // 10


def test_the_compiled_course_writes_what_the_python_path_writes(monkeypatch):
    """QPFilter's compiled course of the slow path (filter.solve_outside: closed form and
    the active set in one call) gives the Python path's statuses, inputs, checks and
    counts bit for bit, and hands every batch it cannot finish to that path."""
    from auv_marl import filter as filter_module
    from auv_marl.solvers.active_set import ActiveSetSolver

    genuine = ActiveSetSolver.solve
    u_nom, rows, lower, upper = _scenes(1, 3000)
    compiled, python = QPFilter(U_MAX, CBFConfig()), QPFilter(U_MAX, CBFConfig())
    taken = []
    original = filter_module.solve_outside

    def counted(*args):
        taken.append(original(*args))
        return taken[-1]

    monkeypatch.setattr(filter_module, "solve_outside", counted)
    for start in range(0, len(u_nom), 3):
        part = slice(start, start + 3)
        scene = BarrierRows(*(field[part] for field in rows))
        a = compiled.filter(u_nom[part], scene, lower[part], upper[part])
        with monkeypatch.context() as patch:  # the same QP behind another solve()
            patch.setattr(ActiveSetSolver, "solve", lambda self, *a: genuine(self, *a))
            b = python.filter(u_nom[part], scene, lower[part], upper[part])
        for got, expected in zip(a, b, strict=True):
            np.testing.assert_array_equal(got, expected)
    assert compiled.solve_counts == python.solve_counts
    assert sum(taken) > 100 and not all(taken)  # both courses were taken


def _enumerated(u0, A, b):
    """min ||u - u0||^2 s.t. A u <= b by enumerating active sets of up to 3 rows."""
    import itertools

    best, best_cost = None, np.inf
    for size in range(4):
        for subset in itertools.combinations(range(len(b)), size):
            S = list(subset)
            u = u0.copy()
            if size:
                gram = A[S] @ A[S].T
                if np.linalg.matrix_rank(gram) < size:
                    continue
                u = u0 - A[S].T @ np.linalg.solve(gram, A[S] @ u0 - b[S])
            if np.all(A @ u <= b + 1e-9) and np.sum((u - u0) ** 2) < best_cost:
                best, best_cost = u, float(np.sum((u - u0) ** 2))
    return best


@settings(max_examples=EXAMPLES, deadline=None)
@given(seed=st.integers(0, 10**6), rows=st.integers(0, 6))
def test_active_set_is_the_kkt_point(seed, rows):
    """Property: the backend's solution is the enumerated optimum, or both say infeasible."""
    rng = np.random.default_rng(seed)
    G = rng.normal(size=(1, rows, 3))
    G /= np.maximum(np.linalg.norm(G, axis=-1, keepdims=True), 1e-12)
    g = rng.normal(scale=6.0, size=(1, rows))
    u_nom = rng.uniform(-20, 20, size=(1, 3))
    box = (np.full((1, 3), -U_MAX), np.full((1, 3), U_MAX))
    batch = QPBatch(u_nom, G, g, np.ones((1, rows), bool), *box, np.inf)
    u = np.zeros((1, 3))
    code = make("active_set", CBFConfig()).solve(batch, np.ones(1, bool), u)[0]
    A = np.vstack([G[0], np.eye(3), -np.eye(3)])
    b = np.concatenate([g[0], np.full(6, U_MAX)])
    expected = _enumerated(u_nom[0], A, b)
    if expected is None:
        assert code == FAILED
    else:
        assert code != FAILED
        np.testing.assert_allclose(u[0], expected, atol=1e-7)


def test_norm_bound_agrees_with_osqp_where_osqp_converges():
    """The norm bound (tangent cuts): OSQP stalls on the nearly parallel cuts of some scenes
    (it then reports the QP failed and relaxes it); where it converges the two agree."""
    u_nom, rows, lower, upper = _scenes(1, 500)
    config = {"input_bound": "norm", "closed_form": False}
    a = QPFilter(U_MAX, CBFConfig(solver="active_set", **config))
    b = QPFilter(U_MAX, CBFConfig(solver="osqp", max_iter=400_000, **config))
    a, b = (qp.filter(u_nom, rows, lower, upper) for qp in (a, b))
    assert np.all(a.status <= b.status)  # never worse than the reference
    assert (a.status == b.status).mean() > 0.85
    both = (a.status == b.status) & (a.status <= SOLVED)
    np.testing.assert_allclose(a.u[both], b.u[both], atol=1e-6)
    solved = a.status == SOLVED
    assert np.all(np.linalg.norm(a.u, axis=1) <= U_MAX * (1 + 1e-7))
    assert np.all(a.max_violation[solved] <= 1e-6)


def test_solver_names_and_a_third_backend():
    assert names()[:3] == ("auto", "active_set", "osqp")
    with pytest.raises(ValueError, match=r"CBFConfig.solver = 'gurobi' .*'auto', 'active_set'"):
        CBFConfig(solver="gurobi")
    with pytest.raises(UnknownSolverError, match="gurobi"):
        make("gurobi", CBFConfig())

    class Clipping:
        """A (wrong, but honest about it) backend: reports every QP failed."""

        name = "always_fails"

        def __init__(self, config):
            self.config = config

        def solve(self, batch, select, u):
            return np.full(len(select), FAILED)

        def solve_relaxed(self, batch, select, slack_weight, u):
            return np.full(len(select), FAILED)

    register("always_fails", Clipping)
    assert "always_fails" in names()
    u_nom, rows, lower, upper = _scenes(2, 200)
    result = QPFilter(U_MAX, CBFConfig(solver="always_fails", closed_form=False)).filter(
        u_nom, rows, lower, upper
    )
    # its failures are the filter's fallbacks, never silently passed on
    assert set(result.status.tolist()) <= {0, FALLBACK} and FALLBACK in result.status
    with pytest.raises(ValueError, match="new, non-empty name"):
        register("osqp", Clipping)
