"""Memory safety of the compiled kernels: no kernel reads or writes past an array's end.

numba checks no bounds, so a kernel that indexes past an array's end corrupts memory (a
wrong result at best, glibc's "double free or corruption" at worst) instead of raising.
``make test`` therefore runs the kernel tests (the files marked ``kernels``) a second
time with ``NUMBA_BOUNDSCHECK=1`` and a cache of their own, where such an access raises
IndexError; :func:`test_the_checked_tier_checks_bounds` makes sure that tier really runs
bounds-checked machine code (not kernels cached without the checks).

The stress tests pose the active-set kernel and the shield's joint AUV-AUV QP problems
with many rows and degenerate geometry (duplicated, opposite, nearly dependent rows,
AUVs in a line or on top of each other, non-finite rows of a blown-up state): each ends
in a status, and a solution reported is a solution.
"""

import math
import os

import numba
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from auv_marl.shield import _joint
from auv_marl.simulation import _tracking_errors
from auv_marl.solvers.active_set import (
    INACCURATE,
    INFEASIBLE,
    ITERATION_LIMIT,
    OPTIMAL,
    WORKSPACE_TOO_SMALL,
    iteration_limit,
    project,
    workspace,
)

pytestmark = pytest.mark.kernels
EXAMPLES = int(os.environ.get("HYP_EXAMPLES", "150"))
CHECKED = bool(numba.config.BOUNDSCHECK)


@pytest.mark.skipif(not CHECKED, reason="only the NUMBA_BOUNDSCHECK=1 tier checks bounds")
def test_the_checked_tier_checks_bounds():
    """A package kernel that reads past an array's end raises in this tier: its machine code
    was compiled with the checks (a kernel loaded from a cache compiled without them would
    read on). The read is a few numbers past the end of a small array (harmless even
    unchecked)."""
    assert os.environ.get("NUMBA_CACHE_DIR"), "the checked tier needs a cache of its own"
    z = np.zeros((1, 3, 10))
    offsets = np.zeros((1, 10))  # one row for three AUVs
    with pytest.raises(IndexError):
        _tracking_errors(z, offsets, np.zeros((1, 10)), np.empty((3, 1, 3)))


def test_a_workspace_smaller_than_the_problem_is_a_status():
    A, b = np.eye(4), np.ones(4)
    x0, x = np.full(4, 5.0), np.empty(4)
    assert project(A, b, 4, 4, x0, x, 100, workspace(4, 4))[0] == OPTIMAL
    np.testing.assert_allclose(x, 1.0)
    for work in (workspace(3, 4), workspace(4, 3)):  # too few variables, too few rows
        assert project(A, b, 4, 4, x0, x, 100, work)[0] == WORKSPACE_TOO_SMALL
    assert project(A, b, 5, 4, x0, x, 100, workspace(4, 5))[0] == WORKSPACE_TOO_SMALL
    assert project(A, b, 4, 5, x0, np.empty(5), 100, workspace(5, 4))[0] == WORKSPACE_TOO_SMALL


def _degenerate_rows(rng: np.random.Generator, dim: int, rows: int) -> tuple[np.ndarray, ...]:
    """``rows`` rows in ``dim`` variables, most of them dependent on a few: duplicates,
    opposites, sums and nearly dependent combinations (perturbed by 1e-14 .. 1e-6)."""
    base = rng.normal(size=(max(1, dim // 2), dim))
    A = np.empty((rows, dim))
    b = rng.normal(scale=5.0, size=rows)
    for r in range(rows):
        kind = rng.integers(5)
        if kind == 0 or r == 0:
            A[r] = base[rng.integers(len(base))]
        elif kind == 1:  # a duplicate or an opposite of an earlier row
            k = rng.integers(r)
            sign = rng.choice([-1.0, 1.0])
            A[r], b[r] = sign * A[k], sign * b[k] + rng.choice([0.0, 1e-12, 1.0])
        elif kind == 2:  # a combination of earlier rows, nearly dependent
            weights = rng.normal(size=r)
            A[r] = weights @ A[:r] + 10.0 ** rng.uniform(-14, -6) * rng.normal(size=dim)
        elif kind == 3:  # a unit axis (a box row)
            A[r] = 0.0
            A[r, rng.integers(dim)] = rng.choice([-1.0, 1.0])
        else:
            A[r] = rng.normal(size=dim)
    return A, b


@settings(max_examples=EXAMPLES, deadline=None)
@given(seed=st.integers(0, 10**9), dim=st.integers(1, 30), rows=st.integers(0, 120))
def test_the_active_set_ends_in_a_status_on_degenerate_rows(seed, dim, rows):
    """Property: many rows, most dependent, from a point far outside: the kernel returns a
    status with at most ``dim`` active rows, and an OPTIMAL point meets every row (before
    the capacity check, 7 % of such problems wrote past the factorisation's end)."""
    rng = np.random.default_rng(seed)
    A, b = _degenerate_rows(rng, dim, rows)
    x0 = rng.normal(scale=50.0, size=dim)
    x = np.empty(dim)
    work = workspace(dim, rows)
    status, active = project(A, b, rows, dim, x0, x, iteration_limit(rows, dim), work)
    assert status in (OPTIMAL, INFEASIBLE, ITERATION_LIMIT, INACCURATE)
    assert 0 <= active <= dim
    if status == OPTIMAL and rows:
        scale = 1.0 + np.abs(b) + np.abs(A) @ np.abs(x)
        assert np.all(A[:rows] @ x - b <= 1e-6 * scale)


def _joint_problem(rng: np.random.Generator, n: int, m: int, geometry: str):
    """The arrays of :func:`auv_marl.shield._joint` for one env of n AUVs and m obstacles:
    unit rows from positions in degenerate arrangements, right-hand sides that bind."""
    K = m + n - 1
    if geometry == "line":
        positions = np.zeros((n, 3))
        positions[:, 0] = np.arange(n) * 3.0 + rng.normal(scale=1e-9, size=n)
    elif geometry == "stacked":  # every AUV (nearly) at one point
        positions = rng.normal(scale=1e-12, size=(n, 3))
    else:
        positions = rng.normal(scale=4.0, size=(n, 3))
    obstacles = positions[rng.integers(n, size=m)] + rng.normal(scale=5.0, size=(m, 3))
    if m and geometry != "random":
        obstacles[:] = obstacles[0]  # coincident obstacles
    G = np.zeros((n, K, 3))
    for i in range(n):
        others = [obstacles[o] for o in range(m)] + [positions[j] for j in range(n) if j != i]
        for k, p in enumerate(others):
            d = positions[i] - p
            norm = np.linalg.norm(d)
            G[i, k] = -(d / norm if norm > 0 else np.array([0.0, 0.0, -1.0]))
    g = rng.normal(scale=20.0, size=(n, K)) - rng.uniform(0, 30.0)
    valid = rng.random((n, K)) < 0.9
    if geometry == "blown_up":  # a lost vehicle's rows: not finite
        g[rng.integers(n)] = rng.choice([np.nan, np.inf, -np.inf])
        G[rng.integers(n), rng.integers(K)] = np.nan
    u_max = 10.0 ** rng.uniform(0, 3)
    lower, upper = np.full((n, 3), -u_max), np.full((n, 3), u_max)
    u_nom = rng.uniform(-u_max, u_max, size=(n, 3))
    active = rng.random(n) < 0.8
    drift = rng.normal(scale=2.0, size=(n, 3))
    inside = np.zeros((n, K), dtype=bool)
    return u_nom, G, g, valid, inside, -G, lower, upper, active, drift


@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 10**9),
    n=st.integers(2, 12),
    m=st.integers(0, 8),
    geometry=st.sampled_from(["random", "line", "stacked", "blown_up"]),
)
def test_the_joint_qp_ends_in_a_status_on_degenerate_geometry(seed, n, m, geometry):
    """Property: the shield's joint QP over n AUVs (3 n variables, every obstacle row, each
    pair's whole row, the boxes) never fails: it solves an env or leaves it, and what it
    writes meets every row to the tolerance and every box."""
    rng = np.random.default_rng(seed)
    problem = _joint_problem(rng, n, m, geometry)
    u_nom, G, g, valid, inside, direction, lower, upper, active, drift = problem
    u = np.full((n, 3), 123.0)
    solved = np.zeros(1, dtype=np.bool_)
    tolerance = 1e-6
    _joint(np.ones(1, dtype=np.bool_), n, m, u_nom, G, g, valid, inside, direction, lower,
           upper, active, drift, tolerance, u, solved)  # fmt: skip
    if not solved[0]:
        assert np.all(u == 123.0)  # nothing written
        return
    assert np.all(np.isfinite(u))
    assert np.all((lower - tolerance <= u) & (u <= upper + tolerance) | ~active[:, None])
    assert np.all(np.abs(u[~active]) <= tolerance)  # (an AUV whose actuators are off)
    for i in range(n):
        for o in range(m):
            if valid[i, o] and math.isfinite(g[i, o]):
                assert G[i, o] @ u[i] - g[i, o] <= tolerance


@pytest.mark.parametrize(
    "name, model, u_max, v_max, agents, kind, seeds, steps",
    [
        ("paper", "full", 1000.0, 60.0, 3.0, "random", [754878, 570406, 177241, 428597], 300),
        ("obstacles_rl", "linearised", 10.0, 20.0, 5.0, "toward", [942388, 726050, 197440,
                                                                   853435], 200),
    ],
)  # fmt: skip
def test_the_hostile_runs_that_wrote_past_the_factorisation_run_clean(
    name, model, u_max, v_max, agents, kind, seeds, steps
):
    """Two runs of benchmarks/kernel_fuzz.py where the kernels before the capacity checks
    indexed out of bounds (in the checked tier: IndexError at steps 247 and 161; unchecked,
    a memory corruption): dt 0.005 s, AUV-AUV rows on, a hostile policy, the full vehicle
    losing control on the way. They run to the end, the states stay finite."""
    import dataclasses
    import warnings

    import auv_marl
    from auv_marl.shield import Shield
    from auv_marl.simulation import Simulation
    from benchmarks.hostile_shield import _policy

    base = auv_marl.scenarios.make(name)
    dynamics = dataclasses.replace(base.dynamics, model=model, residual="zero", u_max=u_max,
                                   v_max=v_max, dt=0.005, delay=0.015)  # fmt: skip
    config = dataclasses.replace(
        base,
        max_time=5.0,
        dynamics=dynamics,
        agent_collision_distance=agents,
        terminate_on_collision=False,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # (the full vehicle's residual-bound note)
        sim, shield = Simulation(config, 4), Shield(config, 4)
    sim.reset([np.random.default_rng(seed) for seed in seeds])
    act = _policy(kind, np.random.default_rng(seeds[0]))
    for step in range(steps):
        sim.step(shield(sim, act(sim, step)))
    assert np.isfinite(sim.z).all()
