"""The CBF-QP filter: constraint (77) is the barrier's derivative; QP optimal; failures handled."""

import itertools
import os

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from auv_marl import cbf
from auv_marl.cbf import obstacle_rows, safety_filter

pytestmark = pytest.mark.kernels  # also run bounds-checked (make test-bounds)

U_MAX = 10.0

EXAMPLES = int(os.environ.get("HYP_EXAMPLES", "150"))
"""Examples per property test (raise it to search harder)."""


def _barrier(p, v, p_o, v_o, ds, a):
    dp, dv = p - p_o, v - v_o
    d = np.linalg.norm(dp)
    return np.sqrt(2 * a * (d - ds)) + dp @ dv / d


@settings(max_examples=EXAMPLES, deadline=None)
@given(
    seed=st.integers(0, 10**6),
    clearance=st.floats(0.05, 40.0),
)
def test_constraint_is_the_zcbf_condition(seed, clearance):
    """-n.u <= g  <=>  dh/dt >= -alpha h^3 (checked by finite differences along p'' = f + u)."""
    rng = np.random.default_rng(seed)
    p_o = rng.normal(scale=20, size=3)
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    ds, u_mo, alpha = rng.uniform(3, 15), rng.uniform(0, 2), 0.1
    p = p_o + direction * (ds + clearance)
    v, v_o = rng.normal(scale=3, size=3), rng.normal(scale=1, size=3)
    f, u_o = rng.normal(scale=0.5, size=3), rng.normal(scale=0.5, size=3)
    u = rng.uniform(-U_MAX, U_MAX, size=3)
    a = U_MAX + u_mo
    rows = obstacle_rows(
        p[None],
        v[None],
        f[None],
        p_o[None, None],
        v_o[None, None],
        u_o[None, None],
        np.array([[ds]]),
        np.array([[u_mo]]),
        U_MAX,
        alpha,
    )
    h = _barrier(p, v, p_o, v_o, ds, a)
    np.testing.assert_allclose(rows.h[0, 0], h, rtol=1e-12)
    eps = 1e-6
    acc, acc_o = f + u, u_o
    h_next = _barrier(
        p + v * eps + 0.5 * acc * eps**2,
        v + acc * eps,
        p_o + v_o * eps + 0.5 * acc_o * eps**2,
        v_o + acc_o * eps,
        ds,
        a,
    )
    h_prev = _barrier(
        p - v * eps + 0.5 * acc * eps**2,
        v - acc * eps,
        p_o - v_o * eps + 0.5 * acc_o * eps**2,
        v_o - acc_o * eps,
        ds,
        a,
    )
    h_dot = (h_next - h_prev) / (2 * eps)
    # G u <= g  is  h_dot + alpha h^3 >= 0, scaled by 1 / d (rows are unit)
    d = np.linalg.norm(p - p_o)
    slack = rows.g[0, 0] - rows.G[0, 0] @ u
    np.testing.assert_allclose(slack * d, (h_dot + alpha * h**3) * d, rtol=1e-4, atol=1e-4 * d)


def _exact_qp(u0, G, g, u_max):
    """min ||u - u0||^2 s.t. G u <= g, |u_k| <= u_max, by enumerating active sets."""
    A = np.vstack([G, np.eye(3), -np.eye(3)])
    b = np.concatenate([g, np.full(3, u_max), np.full(3, u_max)])
    best, best_cost = None, np.inf
    for size in range(4):
        for subset in itertools.combinations(range(len(b)), size):
            S = list(subset)
            if size == 0:
                u = u0.copy()
            else:
                As, bs = A[S], b[S]
                gram = As @ As.T
                if np.linalg.matrix_rank(gram) < size:
                    continue
                u = u0 - As.T @ np.linalg.solve(gram, As @ u0 - bs)
            if np.all(A @ u <= b + 1e-9):
                cost = float(np.sum((u - u0) ** 2))
                if cost < best_cost:
                    best, best_cost = u, cost
    return best


def _scene(seed, n_obstacles, near):
    rng = np.random.default_rng(seed)
    position = rng.normal(scale=10, size=3)
    velocity = rng.normal(scale=4, size=3)
    directions = rng.normal(size=(n_obstacles, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    ds = rng.uniform(5, 15, size=n_obstacles)
    gaps = rng.uniform(0.2, 8.0 if near else 60.0, size=n_obstacles)
    centres = position + directions * (ds + gaps)[:, None]
    obstacle_velocities = rng.normal(scale=0.5, size=(n_obstacles, 3))
    u_nom = rng.uniform(-15, 15, size=3)
    return u_nom, position, velocity, centres, obstacle_velocities, ds


def _static_rows(p, v, centres, velocities, ds):
    """The rows of one AUV without drift against obstacles of zero acceleration."""
    m = len(ds)
    zeros = np.zeros((1, m))
    return obstacle_rows(
        p[None],
        v[None],
        np.zeros((1, 3)),
        centres[None],
        velocities[None],
        np.zeros((1, m, 3)),
        ds[None],
        zeros,
        U_MAX,
        0.1,
    )


@pytest.mark.parametrize("closed_form", [True, False], ids=["closed_form", "osqp_only"])
@settings(max_examples=EXAMPLES, deadline=None)
@given(seed=st.integers(0, 10**6), n_obstacles=st.integers(1, 4))
def test_filter_satisfies_constraints_and_is_optimal(closed_form, seed, n_obstacles):
    u_nom, p, v, centres, velocities, ds = _scene(seed, n_obstacles, near=True)
    res = safety_filter(
        u_nom, p, v, centres, velocities, safety_distance=ds, u_max=U_MAX, closed_form=closed_form
    )
    rows = _static_rows(p, v, centres, velocities, ds)
    G, g = rows.G[0][rows.valid[0]], rows.g[0][rows.valid[0]]
    assume(res.status in ("passthrough", "solved"))
    assert np.all(G @ res.u <= g + 1e-6)
    assert np.all(np.abs(res.u) <= U_MAX + 1e-6)
    exact = _exact_qp(u_nom, G, g, U_MAX)
    assert exact is not None
    np.testing.assert_allclose(res.u, exact, atol=1e-5)


@settings(max_examples=EXAMPLES, deadline=None)
@given(seed=st.integers(0, 10**6), n_obstacles=st.integers(1, 4))
def test_safe_nominal_is_returned_unchanged(seed, n_obstacles):
    u_nom, p, v, centres, velocities, ds = _scene(seed, n_obstacles, near=False)
    u_nom = np.clip(u_nom, -U_MAX, U_MAX)
    rows = _static_rows(p, v, centres, velocities, ds)
    assume(np.all(rows.G[0] @ u_nom <= rows.g[0]) and not rows.inside.any())
    res = safety_filter(u_nom, p, v, centres, velocities, safety_distance=ds, u_max=U_MAX)
    assert res.status == "passthrough"
    np.testing.assert_array_equal(res.u, u_nom)
    assert res.correction == 0.0


def test_norm_bound_option():
    scene = ([3, 30, 0], [0, 0, 0], [0, 15, 0], [[0.5, 30, 0]], [[0, 0, 0]])
    res = safety_filter(*scene, input_bound="norm")
    assert res.status == "solved"
    assert np.linalg.norm(res.u) <= U_MAX * (1 + 1e-6)
    box = safety_filter(*scene)
    assert box.status == "solved"
    far = ([10, 0, 10], [0, 0, 0], [0, 0, 0], [[0, 90, 0]], [[0, 0, 0]])
    np.testing.assert_allclose(safety_filter(*far).u, [10, 0, 10])  # the box clips
    ball = safety_filter(*far, input_bound="norm").u
    np.testing.assert_allclose(ball, np.array([1, 0, 1]) * U_MAX / np.sqrt(2))


def test_inside_the_barrier_pushes_straight_out():
    res = safety_filter([5, 0, 0], [0, 0, 0], [1, 0, 0], [[3, 4, 0]], [[0, 0, 0]])
    assert res.status == "fallback"
    direction = -np.array([3, 4, 0]) / 5
    np.testing.assert_allclose(res.u / np.abs(res.u).max(), direction / np.abs(direction).max())
    assert np.abs(res.u).max() == pytest.approx(U_MAX)


def test_infeasible_constraints_are_relaxed():
    # racing at 19 m/s into an obstacle 2 m away: no admissible input meets (77)
    res = safety_filter([0, 0, 0], [0, 0, 0], [0, 19, 0], [[0, 17, 0]], [[0, 0, 0]])
    assert res.status == "relaxed"
    assert res.u[1] == pytest.approx(-U_MAX, abs=1e-3)  # brakes as hard as it can


def test_closed_form_is_the_osqp_solution():
    """Where the closed form applies, OSQP's solution of the same QP is the same point."""
    rng = np.random.default_rng(0)
    qp_closed = cbf.QPFilter(U_MAX, cbf.CBFConfig(solver="osqp"))
    qp_osqp = cbf.QPFilter(U_MAX, cbf.CBFConfig(closed_form=False, solver="osqp"))
    for k, seed in enumerate(rng.integers(0, 10**6, size=400).tolist()):
        u_nom, p, v, centres, velocities, ds = _scene(seed, int(rng.integers(1, 5)), near=True)
        u_nom *= 0.5 if k % 2 else 1.0  # half the nominals inside the box, half beyond it
        rows = _static_rows(p, v, centres, velocities, ds)
        a, b = qp_closed.filter(u_nom[None], rows), qp_osqp.filter(u_nom[None], rows)
        assert a.status_names == b.status_names
        np.testing.assert_allclose(a.u, b.u, atol=1e-8)
    counts = qp_closed.solve_counts
    assert counts["closed_form"] > 30 and counts["solver"] > 30  # both paths were exercised
    assert qp_osqp.solve_counts["closed_form"] == 0


@pytest.mark.parametrize("solver", ["active_set", "osqp"])
def test_solver_failures_fall_back_and_are_reported(fail_solver, solver):
    # the solver alone: the closed form (which cannot fail) would solve this one-row QP itself
    args = ([0, 10, 0], [0, 0, 0], [0, 15, 0], [[0, 30, 0]], [[0, 0, 0]])
    assert safety_filter(*args, solver=solver).status == "solved"
    fail_solver()
    assert safety_filter(*args, solver=solver).status == "solved"  # by the closed form
    res = safety_filter(*args, closed_form=False, solver=solver)
    assert res.status == "relaxed"
    fail_solver(relaxed=True)
    res = safety_filter(*args, closed_form=False, solver=solver)
    assert res.status == "fallback"
    np.testing.assert_allclose(res.u, [0, -U_MAX, 0])


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"u_nom": [np.nan, 0, 0]}, "u_nom"),
        ({"u_nom": [0, 0]}, "u_nom has shape"),
        ({"position": [0, 0, np.inf]}, "position"),
        ({"velocity": [[0, 0, 0]]}, "velocity has shape"),
        ({"obstacle_positions": [1, 2, 3]}, "obstacle_positions"),
        ({"obstacle_velocities": [[0, 0]]}, "obstacle_velocities"),
        ({"safety_distance": -1.0}, "safety_distance"),
        ({"safety_distance": 0.0}, "safety_distance"),
        ({"u_max": 0.0}, "u_max"),
        ({"u_max": -3.0}, "u_max"),
        ({"alpha": -0.1}, "alpha"),
        ({"obstacle_acceleration_bounds": -1.0}, "obstacle_acceleration_bounds"),
        ({"input_bound": "sphere"}, "input_bound"),
    ],
)
def test_bad_input_is_a_clear_error(kwargs, needle):
    args = {
        "u_nom": [0, 1, 0],
        "position": [0, 0, 0],
        "velocity": [0, 1, 0],
        "obstacle_positions": [[0, 30, 0]],
        "obstacle_velocities": [[0, 0, 0]],
    }
    args.update(kwargs)
    with pytest.raises(ValueError, match=needle):
        safety_filter(**args)


def test_agent_rows_split_the_responsibility():
    p = np.array([[0.0, 0, 0], [0, 4, 0]])
    v = np.array([[0.0, 2, 0], [0, -2, 0]])
    rows = cbf.agent_rows(p, v, np.zeros((2, 3)), 2.0, U_MAX, 0.1, share=0.5)
    assert rows.G.shape == (2, 1, 3)
    np.testing.assert_allclose(rows.G[0, 0], [0, 1, 0])
    np.testing.assert_allclose(rows.G[1, 0], [0, -1, 0])
    np.testing.assert_allclose(rows.g[0, 0], rows.g[1, 0])
    full = cbf.agent_rows(p, v, np.zeros((2, 3)), 2.0, U_MAX, 0.1, share=1.0)
    np.testing.assert_allclose(full.g, 2 * rows.g)


@settings(max_examples=EXAMPLES, deadline=None)
@given(
    seed=st.integers(0, 10**6),
    u_max=st.sampled_from([10.0, 50.0, 200.0, 1000.0]),
    clearance=st.floats(0.001, 5.0),
)
def test_sampled_data_row_keeps_the_next_instant_brakeable(seed, u_max, clearance):
    """From a brakeable state, the input filtered with the hold model, held for one step
    (the core's exact integration), ends brakeable: s+ <= sqrt(2 b c+) with the true
    distance and normal, whatever the nominal input."""
    from auv_marl.barrier import HoldModel, hold_tuple, sampled_braking
    from auv_marl.dynamics import integrate_held_acceleration

    rng = np.random.default_rng(seed)
    dt, v_max, ds = 0.01, 20.0, 10.0
    hold = HoldModel(dt, v_max, 0.0, np.sqrt(3.0) * u_max)
    b, _ = sampled_braking(u_max, 0.0, 0.0, ds, 1.0, hold_tuple(hold))
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    p = direction * (ds + clearance)
    approach = rng.uniform(0.0, 1.0) * np.sqrt(2.0 * b * clearance)  # brakeable start
    tangent = np.cross(direction, rng.normal(size=3))
    v = -approach * direction + rng.uniform(0, 5) * tangent / np.linalg.norm(tangent)
    v = np.clip(v, -v_max, v_max)
    u_nom = rng.uniform(-1.0, 1.0, size=3) * u_max * 3.0
    res = safety_filter(
        u_nom, p, v, [[0.0, 0.0, 0.0]], [[0.0, 0.0, 0.0]], safety_distance=ds,
        u_max=u_max, hold=hold,
    )  # fmt: skip
    assert res.status in ("passthrough", "solved", "relaxed")
    x_next, v_next = integrate_held_acceleration(p, v, res.u, dt, v_max)
    d_next = np.linalg.norm(x_next)
    assert d_next >= ds - 1e-9
    s_next = -(x_next @ v_next) / d_next
    assert s_next <= np.sqrt(2.0 * b * (d_next - ds)) + 1e-9


def test_extreme_magnitudes_are_refused_or_filtered_never_passed_through():
    """1e155 m/s made (77)'s row overflow to NaN, which was dropped as a row that cannot
    bind: the input passed unchecked. Past LIMITS the call is refused; up to them the
    row stays finite and acts."""
    from auv_marl.cbf import LIMITS

    base = dict(
        u_nom=np.zeros(3),
        position=np.array([100.0, 0.0, 0.0]),
        obstacle_positions=np.zeros((1, 3)),
        obstacle_velocities=np.zeros((1, 3)),
    )
    with pytest.raises(ValueError, match=r"velocity = \[-1e\+155, 0.0, 0.0\] is out of range"):
        safety_filter(velocity=np.array([-1e155, 0.0, 0.0]), **base)
    fast = safety_filter(velocity=np.array([-LIMITS["velocity"], 0.0, 0.0]), **base)
    assert fast.status != "passthrough" and fast.u[0] > 0  # braking, away from it
    assert np.isfinite(fast.barrier).all()
    far = dict(base, position=np.array([LIMITS["position"] / 2, 0.0, 0.0]))
    assert safety_filter(velocity=np.zeros(3), **far).status == "passthrough"


def test_at_the_exact_centre_the_push_out_has_a_defined_direction():
    centre = dict(
        u_nom=np.zeros(3),
        position=np.zeros(3),
        obstacle_positions=np.zeros((1, 3)),
        obstacle_velocities=np.zeros((1, 3)),
    )
    moving = safety_filter(velocity=np.array([0.0, 2.0, 0.0]), **centre)
    assert moving.status == "fallback"
    np.testing.assert_allclose(moving.u, [0.0, 10.0, 0.0])  # out the way it is moving
    still = safety_filter(velocity=np.zeros(3), **centre)
    np.testing.assert_allclose(still.u, [0.0, 0.0, -10.0])  # up, towards the surface


@pytest.mark.parametrize(
    ("name", "value"),
    [("u_max", True), ("alpha", False), ("u_max", np.bool_(True)), ("alpha", "0.1")],
)
def test_booleans_and_strings_are_not_numbers_here(name, value):
    args = (np.zeros(3), np.array([50.0, 0, 0]), np.zeros(3), np.zeros((1, 3)), np.zeros((1, 3)))
    with pytest.raises(ValueError, match=f"{name} = .* is invalid: expected a real number"):
        safety_filter(*args, **{name: value})
    with pytest.raises(ValueError, match="position has dtype bool"):
        safety_filter(np.zeros(3), np.ones(3, dtype=bool), *args[2:])
    numpy_scalars = safety_filter(*args, u_max=np.float32(10.0), alpha=np.int64(1))
    assert numpy_scalars.status == "passthrough"
