"""The dynamics core against closed-form solutions; the delay really reads x(t - tau)."""

import os

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from auv_marl.config import DynamicsConfig, EnvConfig
from auv_marl.dynamics import DelayBuffer, integrate_held_acceleration, make_residual
from auv_marl.simulation import Simulation

pytestmark = pytest.mark.kernels  # also run bounds-checked (make test-bounds)

EXAMPLES = int(os.environ.get("HYP_EXAMPLES", "150"))
"""Examples per property test (raise it to search harder)."""


def test_held_acceleration_matches_closed_form():
    rng = np.random.default_rng(1)
    x0, v0 = rng.normal(size=(2, 3, 5)), rng.normal(size=(2, 3, 5))
    a = rng.normal(size=(2, 3, 5))
    x, v = x0, v0
    dt, steps = 0.01, 250
    for _ in range(steps):
        x, v = integrate_held_acceleration(x, v, a, dt, v_max=1e9)
    t = dt * steps
    np.testing.assert_allclose(v, v0 + a * t, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(x, x0 + v0 * t + 0.5 * a * t * t, rtol=1e-10, atol=1e-10)


def test_velocity_bound_is_exact_within_a_step():
    x, v = np.zeros((1, 1, 5)), np.full((1, 1, 5), 19.0)
    a = np.full((1, 1, 5), 500.0)  # reaches 20 m/s after 2 ms of a 10 ms step
    x1, v1 = integrate_held_acceleration(x, v, a, 0.01, v_max=20.0)
    t_star = 1.0 / 500.0
    expected = 19.0 * t_star + 0.5 * 500.0 * t_star**2 + 20.0 * (0.01 - t_star)
    np.testing.assert_allclose(v1, 20.0)
    np.testing.assert_allclose(x1, expected, rtol=1e-12)
    # and from below
    x2, v2 = integrate_held_acceleration(x, -v, -a, 0.01, v_max=20.0)
    np.testing.assert_allclose(v2, -20.0)
    np.testing.assert_allclose(x2, -expected, rtol=1e-12)


def _sim(residual: str, delay: float = 0.03, **dyn) -> Simulation:
    cfg = EnvConfig(
        n_agents=2,
        max_time=2.0,
        dynamics=DynamicsConfig(residual=residual, delay=delay, **dyn),
    )
    sim = Simulation(cfg)
    sim.reset([np.random.default_rng(0)])
    return sim


def test_zero_residual_with_constant_control_is_a_parabola():
    sim = _sim("zero")
    x0, v0 = sim.x.copy(), sim.v.copy()
    u = np.full_like(sim.x, 0.3)
    for _ in range(60):  # 0.6 s, all inside the first window
        sim.step(u)
    t = 0.6
    np.testing.assert_allclose(sim.v, v0 + 0.3 * t, atol=1e-12)
    np.testing.assert_allclose(sim.x, x0 + v0 * t + 0.15 * t * t, atol=1e-10)


def test_damping_reads_the_state_from_tau_ago():
    c = 0.7
    sim = _sim("damping", delay=0.03, damping=c)
    d = sim.config.dynamics.delay_steps
    assert d == 3
    history = [sim.v.copy()]
    u = np.zeros_like(sim.x)
    for k in range(40):
        v_before = sim.v.copy()
        sim.step(u)
        history.append(sim.v.copy())
        # before t = 0 the history is the initial state
        delayed = history[max(k - d, 0)]
        np.testing.assert_allclose(sim.v, v_before - c * delayed * 0.01, rtol=0, atol=1e-13)
        # and it is *not* the current state (the velocities change every step)
        if k > d:
            assert not np.allclose(sim.v, v_before - c * v_before * 0.01, atol=1e-9)


def test_nonlinear_residual_reads_delayed_pitch():
    sim = _sim("nonlinear", delay=0.05)
    d = sim.config.dynamics.delay_steps
    f = make_residual(sim.config.dynamics)
    states = [(sim.x.copy(), sim.v.copy())]  # states[k] = state at physics step k
    for k in range(30):
        v_before = sim.v.copy()
        sim.step(np.zeros_like(sim.x))
        xd, vd = states[max(k - d, 0)]
        np.testing.assert_allclose(sim.v, v_before + f(xd, vd) * 0.01, atol=1e-13)
        states.append((sim.x.copy(), sim.v.copy()))


def test_residuals_are_zero_at_zero_and_lipschitz():
    rng = np.random.default_rng(2)
    for residual in ("zero", "damping", "nonlinear"):
        cfg = DynamicsConfig(residual=residual)
        f = make_residual(cfg)
        zero = np.zeros((4, 5))
        np.testing.assert_allclose(f(zero, zero), 0.0)
        alpha, beta = cfg.lipschitz
        for _ in range(50):
            x, y, v, w = rng.normal(scale=3, size=(4, 5))
            lhs = np.linalg.norm(f(x, v) - f(y, w))
            assert lhs <= alpha * np.linalg.norm(x - y) + beta * np.linalg.norm(v - w) + 1e-12


def test_delay_visibly_matters_for_the_nonlinear_residual():
    def final(delay: float) -> np.ndarray:
        cfg = EnvConfig(
            n_agents=1,
            max_time=10.0,
            dynamics=DynamicsConfig(residual="nonlinear", delay=delay, damping=2.0, restoring=30.0),
        )
        sim = Simulation(cfg)
        sim.reset([np.random.default_rng(3)])
        for _ in range(500):
            sim.step(np.zeros_like(sim.x))
        return sim.x.copy()

    short, long = final(0.01), final(0.1)
    assert np.max(np.abs(short - long)) > 0.05


def test_delay_buffer_rejects_non_positive_delay():
    with pytest.raises(ValueError, match="delay_steps"):
        DelayBuffer(0, (1, 1, 5))


def test_actuators_off_outside_windows():
    sim = _sim("zero")
    u = np.full_like(sim.x, 1.0)
    for _ in range(80):
        sim.step(u)
    v_window_end = sim.v.copy()
    for _ in range(20):  # [0.8, 1.0): off-window, no obstacles
        assert not sim.window_active.any()
        sim.step(u)
    np.testing.assert_allclose(sim.v, v_window_end)


@settings(max_examples=EXAMPLES, deadline=None)
@given(
    v0=st.floats(-20.0, 20.0),
    a=st.floats(-3000.0, 3000.0),
    dt=st.floats(1e-3, 0.1),
)
def test_bounded_integration_equals_fine_substepping(v0, a, dt):
    """Exactness under the bound: compare with the integral of the clipped velocity profile."""
    v_max = 20.0
    x1, v1 = integrate_held_acceleration(np.zeros(1), np.array([v0]), np.array([a]), dt, v_max)
    assert abs(v1[0]) <= v_max + 1e-12
    # velocity profile v(s) = clip(v0 + a s, -v_max, v_max) is exact for a held a;
    # integrate it piecewise analytically at many points as an independent check
    s = np.linspace(0.0, dt, 20001)
    profile = np.clip(v0 + a * s, -v_max, v_max)
    x_ref = np.trapezoid(profile, s)
    assert v1[0] == pytest.approx(np.clip(v0 + a * dt, -v_max, v_max), abs=1e-9)
    assert x1[0] == pytest.approx(x_ref, abs=1e-6 * max(1.0, abs(x_ref)))
