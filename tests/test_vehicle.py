"""The full 5-DOF vehicle (7)-(22): its equations against an independent integration, the
perfect linearisation against model (23), the delayed one's residual, coasting, control
loss."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import auv_marl
from auv_marl.config import (
    CommsConfig,
    ConfigError,
    DynamicsConfig,
    EnvConfig,
    InitialStateConfig,
    VehicleConfig,
)
from auv_marl.policies import NominalIETPolicy
from auv_marl.shield import Shield
from auv_marl.simulation import LOST_PITCH, Simulation
from auv_marl.vehicle import advance_full, mass_matrix, vehicle_parameters

pytestmark = pytest.mark.kernels  # also run bounds-checked (make test-bounds)

REMUS = VehicleConfig()


def _jacobian(eta):
    theta, psi = eta[3], eta[4]
    ct, st, cp, sp = np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi)
    J = np.zeros((5, 5))
    J[:3, :3] = [[cp * ct, -sp, cp * st], [sp * ct, cp, sp * st], [-st, 0, ct]]
    J[3, 3], J[4, 4] = 1.0, 1.0 / ct
    return J


def _forces(vehicle, eta, nu):
    """Prestero's force sums, the rigid-body Coriolis and the restoring moment, written
    out again (independently of auv_marl/vehicle.py)."""
    u, v, w, q, r = nu
    Xuu, Yvv, Yrr, Zww, Zqq, Mww, Mqq, Nvv, Nrr = vehicle.quadratic_drag
    Xwq, Xqq, Xvr, Xrr, Yuv, Yur, Zuw, Zuq, Muw, Muq, Nuv, Nur = vehicle.cross_terms
    m = vehicle.mass
    return np.array([
        Xuu * u * abs(u) + (Xwq - m) * w * q + Xqq * q * q + (Xvr + m) * v * r + Xrr * r * r,
        Yvv * v * abs(v) + Yrr * r * abs(r) + Yuv * u * v + (Yur - m) * u * r,
        Zww * w * abs(w) + Zqq * q * abs(q) + Zuw * u * w + (Zuq + m) * u * q,
        Mww * w * abs(w) + Mqq * q * abs(q) + Muw * u * w + Muq * u * q
        - vehicle.restoring * np.sin(eta[3]),
        Nvv * v * abs(v) + Nrr * r * abs(r) + Nuv * u * v + Nur * u * r,
    ])  # fmt: skip


def _reference_step(vehicle, z, tau, dt):
    """One step of (7) under a held tau, by scipy's adaptive Runge-Kutta at a tight
    tolerance, from z = [eta, J nu]."""
    M = mass_matrix(vehicle)
    eta0 = z[:5]
    nu0 = np.linalg.solve(_jacobian(eta0), z[5:])

    def rhs(_, y):
        eta, nu = y[:5], y[5:]
        return np.concatenate(
            [_jacobian(eta) @ nu, np.linalg.solve(M, tau + _forces(vehicle, eta, nu))]
        )

    end = solve_ivp(rhs, (0.0, dt), np.concatenate([eta0, nu0]), rtol=1e-12, atol=1e-12).y[:, -1]
    return np.concatenate([end[:5], _jacobian(end[:5]) @ end[5:]])


def _linearising_force(vehicle, z, u_cmd, eps=1e-7):
    """tau giving eta'' = u_cmd at z, with J' nu by central differences."""
    M = mass_matrix(vehicle)
    eta = z[:5]
    nu = np.linalg.solve(_jacobian(eta), z[5:])
    eta_dot = _jacobian(eta) @ nu
    J_dot = (_jacobian(eta + eps * eta_dot) - _jacobian(eta - eps * eta_dot)) / (2 * eps)
    nu_dot = np.linalg.solve(_jacobian(eta), u_cmd - J_dot @ nu)
    return M @ nu_dot - _forces(vehicle, eta, nu)


STATE = np.array([3.0, -2.0, 10.0, 0.2, 0.7, 1.8, 0.9, -0.3, 0.05, -0.1])
DELAYED = np.array([2.9, -2.05, 10.01, 0.199, 0.699, 1.7, 0.95, -0.28, 0.06, -0.12])


BARE = VehicleConfig(linearisation="bare")


def _kernel_step(z, delayed, u, on=True, vehicle=REMUS):
    out, applied, residual = np.empty((1, 1, 10)), np.empty((1, 1, 5)), np.empty((1, 1, 5))
    advance_full(z[None, None], delayed[None, None], u[None, None], np.array([[on]]), 0.01,
                 vehicle_parameters(vehicle), np.zeros(1, dtype=bool), applied, out,
                 residual)  # fmt: skip
    return out[0, 0], residual[0, 0]


def test_a_step_matches_an_independent_integration_of_the_equations():
    u = np.array([1.0, -2.0, 0.5, 0.1, -0.2])
    tau = _linearising_force(REMUS, DELAYED, u)  # the delayed linearisation, held
    expected = _reference_step(REMUS, STATE, tau, 0.01)
    got, _ = _kernel_step(STATE, DELAYED, u)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)
    coasting, _ = _kernel_step(STATE, DELAYED, u, vehicle=BARE)  # the bare hull: tau = 0
    np.testing.assert_allclose(coasting, _reference_step(REMUS, STATE, np.zeros(5), 0.01),
                               rtol=0, atol=1e-9)  # fmt: skip


def test_the_linearisation_of_the_current_state_leaves_only_the_hold():
    u = np.array([1.0, -2.0, 0.5, 0.1, -0.2])
    # no delay: what is left is the hold over the step (the drag moves within it), 0.14
    _, residual = _kernel_step(STATE, STATE, u)
    assert np.abs(residual).max() < 0.2
    _, delayed = _kernel_step(STATE, DELAYED, u)  # 0.1 m/s old: the sway drag misjudged
    assert np.abs(delayed[:3]).max() > 1.0


def _nominal_run(dynamics, seconds=10.0):
    config = dataclasses.replace(
        auv_marl.scenarios.make("paper_nominal"),
        max_time=seconds,
        dynamics=dynamics,
        # continuous broadcasting (an event trigger's decision flips on a 1e-9 difference,
        # and the runs part after it; the paper's windows stay)
        comms=CommsConfig(mode="continuous"),
    )
    env = auv_marl.parallel_env(config=config)
    observations, _ = env.reset(seed=0)
    policy = NominalIETPolicy(env)
    states, residuals = [], []
    while env.agents:
        observations, *_ = env.step(policy(observations))
        states.append(env.simulation.z[0].copy())
        residuals.append(np.abs(env.simulation.drift[0]).max())
    return np.array(states), np.array(residuals)


def test_the_perfect_linearisation_closes_the_loop_as_model_23():
    linearised, _ = _nominal_run(DynamicsConfig())
    full = DynamicsConfig(model="full", vehicle=VehicleConfig(linearisation="continuous"))
    states, residuals = _nominal_run(full)
    assert residuals.max() < 1e-6
    scale = np.maximum(1.0, np.abs(linearised))
    assert (np.abs(states - linearised) / scale).max() < 1e-6


def test_the_delayed_linearisation_leaves_a_residual():
    _, residuals = _nominal_run(DynamicsConfig(model="full"), seconds=2.0)
    assert residuals.max() > 0.1  # tau matters
    assert np.isfinite(residuals).all()


def test_a_coasting_vehicle_slows():
    M = mass_matrix(REMUS)
    z = np.array([0.0, 0.0, 0.0, 0.0, 0.3, 2.0, 0.5, 0.2, 0.0, 0.1])  # level, no restoring
    energies = []
    for _ in range(500):
        nu = np.linalg.solve(_jacobian(z[:5]), z[5:])
        energies.append(0.5 * nu @ (0.5 * (M + M.T)) @ nu)
        z, _ = _kernel_step(z, z, np.zeros(5), vehicle=BARE)
    energies = np.array(energies)
    assert (np.diff(energies) < 0).all()  # drag only takes energy
    assert energies[-1] < 0.5 * energies[0]


def test_a_vehicle_that_pitches_over_loses_control_and_ends_the_episode():
    start = InitialStateConfig(
        low=(0, 0, 0, 1.4, 0, 0, 0, 0, 1.5, 0), high=(0, 0, 0, 1.4, 0, 0, 0, 0, 1.5, 0),
        relative_to_leader=True,
    )  # fmt: skip
    config = EnvConfig(max_time=5.0, dynamics=DynamicsConfig(model="full"), initial_state=start)
    env = auv_marl.parallel_env(config=config)
    env.reset(seed=0)
    ended = False
    while env.agents:
        observations, _, terminations, _, infos = env.step(
            {a: np.zeros(5, dtype=np.float32) for a in env.agents}
        )
        if any(info["lost_control"] for info in infos.values()):
            ended = all(terminations.values())
            break
    assert ended
    assert all(np.isfinite(o).all() for o in observations.values())
    assert np.abs(env.simulation.x[0, :, 3]).max() >= LOST_PITCH


def test_an_env_whose_vehicle_lost_control_is_frozen_until_its_reset():
    """A state that blows up within a step (a follower sliding sideways at 10 km/s: RK4 at
    its substep cap diverges) is not taken: the env keeps its last finite state, and no
    kernel advances it (nothing applied, no broadcast, no window) until its reset; its
    time goes on, and the other env of the batch is not touched."""
    config = EnvConfig(max_time=5.0, dynamics=DynamicsConfig(model="full", v_max=1e4))
    sim = Simulation(config, 2)
    rngs = [np.random.default_rng(b) for b in range(2)]
    sim.reset(rngs)
    start = sim.z.copy()
    start[0, 2, 4], start[0, 2, 5:8] = 0.0, (0.0, 1e4, 0.0)
    sim.reset(rngs, initial_state=start)
    shield = Shield(config, 2)
    frozen, other = sim.z[0].copy(), sim.z[1].copy()
    for _ in range(30):
        sim.step(shield(sim, np.full((2, 5, 5), 5.0)))
        assert np.isfinite(sim.z).all() and np.isfinite(sim.drift).all()
        np.testing.assert_array_equal(sim.z[0], frozen)
        assert sim.lost_control[0].tolist() == [False, False, True, False, False]
        assert not sim.lost_control[1].any()
        assert not sim.window_active[0].any() and not sim.broadcast[0].any()
        np.testing.assert_array_equal(sim.applied_u[0], 0.0)
    assert sim.step_index.tolist() == [30, 30]
    assert np.abs(sim.z[1] - other).max() > 0.1  # the other env moved on
    sim.reset(rngs, env_mask=np.array([True, False]))
    assert not sim.lost_control.any()
    before = sim.z[0].copy()
    sim.step(np.zeros((2, 5, 5)))
    assert np.abs(sim.z[0] - before).max() > 0.0


@pytest.mark.parametrize(
    "build, field",
    [
        (lambda: DynamicsConfig(model="full", residual="damping"), r"DynamicsConfig\.residual"),
        (lambda: DynamicsConfig(vehicle=VehicleConfig(mass=40.0)), r"DynamicsConfig\.vehicle"),
        (lambda: DynamicsConfig(model="rigid"), r"DynamicsConfig\.model"),
        (lambda: VehicleConfig(added_mass=(100.0, *REMUS.added_mass[1:])), "added_mass"),
        (lambda: VehicleConfig(inertia=(3.45, 0.0)), "inertia"),
        (lambda: VehicleConfig(linearisation="exact"), "linearisation"),
        (lambda: VehicleConfig(quadratic_drag=(1.0,) * 8), "quadratic_drag"),
    ],
)
def test_bad_vehicle_settings_name_the_field(build, field):
    with pytest.raises(ConfigError, match=field):
        build()


def test_an_off_window_keeps_the_linearisation_with_no_input():
    # h(t) = 0: u = 0 in the linearised coordinates, so the perfect linearisation holds
    # the rates (eta'' = 0), as (23) does; the bare hull slows
    held, _ = _kernel_step(STATE, STATE, np.ones(5), on=False,
                           vehicle=VehicleConfig(linearisation="continuous"))  # fmt: skip
    np.testing.assert_allclose(held[5:], STATE[5:], rtol=0, atol=1e-9)
    bare, _ = _kernel_step(STATE, STATE, np.ones(5), vehicle=BARE)
    assert np.linalg.norm(bare[5:8]) < np.linalg.norm(STATE[5:8])


def test_the_residual_is_the_drag_the_late_linearisation_misjudged():
    """Level flight in surge, the state measured at another speed: the linearisation
    cancels the drag of u_d, the hull feels that of u, and f_x = X_u|u| (u^2 - u_d^2) /
    (m - X_u.), the bound docs/realism.md gives for one coefficient (to the hold's order)."""
    z = np.zeros(10)
    z[5] = 2.0  # 2 m/s ahead, heading north, level
    delayed = z.copy()
    delayed[5] = 1.9
    _, residual = _kernel_step(z, delayed, np.zeros(5))
    Xuu = REMUS.quadratic_drag[0]
    expected = Xuu * (2.0**2 - 1.9**2) / (REMUS.mass - REMUS.added_mass[0])
    assert residual[0] == pytest.approx(expected, rel=2e-3)
    np.testing.assert_allclose(residual[1:], 0.0, atol=1e-12)


def test_a_partial_reset_keeps_the_other_envs_residual():
    config = dataclasses.replace(auv_marl.scenarios.make("paper_full_dynamics"), max_time=5.0)
    sim = Simulation(config, 3)
    sim.reset([np.random.default_rng(b) for b in range(3)])
    rng = np.random.default_rng(0)
    for _ in range(20):
        sim.step(rng.uniform(-5, 5, size=(3, 5, 5)))
    before = sim.drift.copy()
    assert np.abs(before[1:]).max() > 0.1
    sim.reset([np.random.default_rng(7)] * 3, env_mask=np.array([True, False, False]))
    np.testing.assert_array_equal(sim.drift[1:], before[1:])
    np.testing.assert_array_equal(sim.drift[0], 0.0)


def test_the_shield_warns_that_the_full_vehicle_s_residual_is_assumed():
    config = auv_marl.scenarios.make("paper_full_dynamics")
    with pytest.warns(UserWarning, match=r"VehicleConfig\.residual_bound = 2 m/s\^2"):
        auv_marl.parallel_env(config=config, shield=True)
