"""The shield on the full vehicle (auv_marl.lookahead), and the cases of the shield's
adversarial sweep: the bare hull refused, coefficients that blow the first step up
refused, the norm bound's cornered steps reported, the full vehicle's hostile sweep."""

import dataclasses
import warnings

import numpy as np
import pytest

import auv_marl
from auv_marl.config import (
    ConfigError,
    CurrentConfig,
    DynamicsConfig,
    EnvConfig,
    ObstacleConfig,
    ObstacleSpec,
    TrajectoryConfig,
    VehicleConfig,
)
from auv_marl.lookahead import affine_response, brakeable_margins
from auv_marl.shield import Shield
from auv_marl.simulation import Simulation

pytestmark = pytest.mark.kernels  # also run bounds-checked (make test-bounds)


def _full(name: str, **dynamics) -> EnvConfig:
    base = auv_marl.scenarios.make(name)
    changed = dataclasses.replace(base.dynamics, model="full", residual="zero", **dynamics)
    return dataclasses.replace(base, dynamics=changed, max_time=2.0)


@pytest.mark.parametrize("name", ["paper_full_dynamics", "currents"])
def test_the_prediction_is_the_step_bit_for_bit(name):
    """Simulation.predict gives what the step gives, for any subset of followers, with the
    current carrying them and with some actuators off (an off-window)."""
    config = _full(name)
    sim = Simulation(config, 3)
    sim.reset([np.random.default_rng(b) for b in range(3)])
    rng = np.random.default_rng(1)
    off = False
    for _ in range(120):  # past the first window's end (actuators off)
        u = rng.uniform(-10, 10, size=(3, 5, 5))
        agents = rng.permutation(15)[: rng.integers(1, 16)]
        predicted = sim.predict(u.reshape(15, 5)[agents], agents)
        off |= not sim.window_active.all()
        sim.step(u)
        np.testing.assert_array_equal(predicted, sim.z.reshape(15, 10)[agents])
    assert off and not sim.lost_control.any()


def test_the_control_affine_form_is_the_response_to_first_order():
    config = _full("paper_full_dynamics")
    sim = Simulation(config, 1)
    sim.reset([np.random.default_rng(4)])
    rng = np.random.default_rng(0)
    for _ in range(30):
        sim.step(rng.uniform(-5, 5, size=(1, 5, 5)))
    u = rng.uniform(-5, 5, size=(5, 5))
    agents = np.arange(5)
    a, J = affine_response(sim, u, agents, 10.0)
    for scale in (1e-2, 1e-1):
        step = rng.normal(size=(5, 3)) * scale
        moved = u.copy()
        moved[:, :3] += step
        exact, _ = affine_response(sim, moved, agents, 10.0)
        linear = a + np.einsum("pck,pk->pc", J, step)
        assert np.abs(exact - linear).max() <= 10.0 * scale**2 + 1e-6  # second order
    assert np.abs(J - np.eye(3)).max() > 1e-3  # (the full vehicle's response is not u)


def test_predict_refuses_what_the_kernel_cannot_check():
    sim = Simulation(_full("paper_full_dynamics"), 2)
    sim.reset([np.random.default_rng(b) for b in range(2)])
    with pytest.raises(ValueError, match=r"u has shape \(1, 5\): expected \(3, 5\)"):
        sim.predict(np.zeros((1, 5)), np.arange(3))
    with pytest.raises(ValueError, match=r"agents = .* flat indices b \* n \+ i in \[0, 10\)"):
        sim.predict(np.zeros((1, 5)), np.array([10]))
    with pytest.raises(ValueError, match="agents = "):
        sim.predict(np.zeros((1, 5)), np.array([0.5]))
    linearised = Simulation(auv_marl.scenarios.make("paper"), 1)
    with pytest.raises(ValueError, match="model = 'full'"):
        linearised.predict(np.zeros((1, 5)), np.arange(1))


def test_a_form_taken_again_poses_the_rows_on_the_response_at_that_input():
    """At any input u1, a row posed on a(u1) + J1 (u - u1) holds at u1 exactly when the true
    condition does: G' u1 - g' = -n.a(u1) - (g - n.f0), f0 the drift the row was posed
    with (the form's shift is a(u1) - J1 u1 - f0, not (I - J1) u1)."""
    from auv_marl.shield import state_rows

    config = _full("obstacles_rl")
    sim, shield = Simulation(config, 2), Shield(config, 2)
    sim.reset([np.random.default_rng(b) for b in range(2)])
    rng = np.random.default_rng(3)
    for _ in range(20):
        sim.step(rng.uniform(-3, 3, size=(2, config.n_agents, 5)))
    look = shield.lookahead
    u = rng.uniform(-10, 10, size=(2, config.n_agents, 5))
    drift = look.start(sim, u)
    rows = state_rows(sim, shield.cbf, shield.hold, drift)
    affine = type(rows)(*(np.array(array) for array in rows))
    agents = np.flatnonzero(np.isfinite(rows.g).any(axis=1))
    assert len(agents)
    at = rng.uniform(-10, 10, size=(2 * config.n_agents, 3))
    look._pose(sim, rows, affine, agents, at, drift.reshape(-1, 5)[:, :3].copy())
    inputs = u.reshape(-1, 5).copy()
    inputs[:, :3] = at
    a, _ = affine_response(sim, inputs, agents, config.dynamics.u_max)
    for q, p in enumerate(agents):
        for k in np.flatnonzero(np.isfinite(rows.g[p])):
            n = rows.direction[p, k]
            posed = affine.G[p, k] @ at[p] - affine.g[p, k]
            true = -n @ a[q] - (rows.g[p, k] - n @ look._base_drift[p])
            assert posed == pytest.approx(true, rel=1e-6, abs=1e-6)


def test_the_brakeable_margins_are_the_sampled_data_condition():
    rng = np.random.default_rng(0)
    B, n, m = 2, 3, 4
    z = rng.normal(scale=20.0, size=(B * n, 10))
    current = rng.normal(size=(B, 3))
    positions, velocities = rng.normal(scale=20.0, size=(B, m, 3)), rng.normal(size=(B, m, 3))
    safety, braking = rng.uniform(1, 10, size=(B, m)), rng.uniform(1, 10, size=(B, m))
    margins = np.empty(B * n)
    brakeable_margins(z, current, positions, velocities, safety, braking, 2.0, 3.0, n, margins)
    for b in range(B):
        for i in range(n):
            p = b * n + i
            expected = np.inf
            objects = [(positions[b, o], velocities[b, o] - current[b], safety[b, o],
                        braking[b, o]) for o in range(m)]  # fmt: skip
            objects += [(z[b * n + j, :3], z[b * n + j, 5:8], 2.0, 3.0) for j in range(n) if j != i]
            for where, velocity, distance, brake in objects:
                dp, dv = z[p, :3] - where, z[p, 5:8] - velocity
                d = np.linalg.norm(dp)
                c = d - distance
                s = -(dp @ dv) / d
                expected = min(expected, -np.inf if c < 0 else np.sqrt(2 * brake * c) - s)
            assert margins[p] == pytest.approx(expected, rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("linearisation", ["continuous", "delayed"])
@pytest.mark.parametrize("heading", [0.0, 0.5])
def test_the_shield_keeps_the_full_vehicle_out_from_a_brakeable_approach(linearisation, heading):
    """The issue's hand-placed start (8 m/s towards an obstacle, 5 m of clearance), full
    thrust at it: the lookahead brakes the vehicle (the old shield left 13 steps unguarded
    at a heading of 0.5 rad)."""
    from benchmarks.full_vehicle_approach import approach

    run = approach(linearisation, heading)
    assert run.unbrakeable == 0 and run.flags_agree
    assert run.worst >= -1e-3 and run.unguarded == 0


def test_sliding_sideways_beyond_the_residual_bound_is_reported_before_any_breach():
    """Sliding sideways at 8 m/s, the delayed linearisation misses tens of m/s^2 of sway
    drag (docs/realism.md): no input within u_max brakes the vehicle, so the exact check
    fails; those steps are counted and flagged in the infos before the AUV comes inside."""
    from benchmarks.full_vehicle_approach import approach

    run = approach("delayed", np.pi / 2)
    assert run.unbrakeable == 0 and run.flags_agree
    assert run.unguarded > 0
    assert run.guarded >= -1e-3  # nothing inside D_s before the first unguarded step


def test_the_bare_hull_is_refused_under_the_shield():
    config = _full("obstacles_rl", vehicle=VehicleConfig(linearisation="bare"))
    with pytest.raises(ConfigError, match=r"VehicleConfig\.linearisation = 'bare'"):
        Shield(config, 1)
    with pytest.raises(ConfigError, match=r"VehicleConfig\.linearisation = 'bare'"):
        auv_marl.parallel_env(config=config, shield=True)
    auv_marl.parallel_env(config=config)  # (unshielded, the hull alone is a valid study)


@pytest.mark.parametrize(
    "field, index, value",
    [("cross_terms", 0, 1e9), ("quadratic_drag", 1, -1e9), ("cross_terms", 4, -1e8)],
)
def test_coefficients_whose_first_step_is_not_finite_are_refused_when_built(field, index, value):
    base = auv_marl.scenarios.make("paper_full_dynamics")
    coefficients = list(getattr(base.dynamics.vehicle, field))
    coefficients[index] = value
    vehicle = dataclasses.replace(base.dynamics.vehicle, **{field: tuple(coefficients)})
    dynamics = dataclasses.replace(base.dynamics, vehicle=vehicle)
    with pytest.raises(ConfigError, match=rf"VehicleConfig\.{field}\[{index}\] = "):
        dataclasses.replace(base, dynamics=dynamics)


def test_coefficients_that_integrate_are_accepted():
    base = auv_marl.scenarios.make("paper_full_dynamics")
    drag = list(base.dynamics.vehicle.quadratic_drag)
    drag[1] *= 3.0  # three times the sway drag
    vehicle = dataclasses.replace(base.dynamics.vehicle, quadratic_drag=tuple(drag))
    config = dataclasses.replace(base, dynamics=dataclasses.replace(base.dynamics, vehicle=vehicle))
    env = auv_marl.parallel_env(config=config)
    observations, _ = env.reset(seed=0)
    observations, *_ = env.step({a: np.zeros(5, dtype=np.float32) for a in env.agents})
    assert all(np.isfinite(o).all() for o in observations.values())


@pytest.mark.parametrize("shielded", [True, False])
def test_the_full_vehicle_is_checked_over_ground_in_a_current(shielded):
    """A resting AUV 3 m outside D_s, a 1.5 m/s current carrying it onto the obstacle, no
    command: the exact check takes its ground velocity (its rates through the water plus
    the current), so the shield holds it out against the water; unshielded it drifts in."""
    obstacle = ObstacleSpec(centre=(30.0, 0.0, 10.0), safety_distance=8.0)
    config = EnvConfig(
        n_agents=1,
        max_time=6.0,
        dynamics=DynamicsConfig(model="full"),
        obstacles=ObstacleConfig(obstacles=(obstacle,)),
        trajectory=TrajectoryConfig(kind="transect", speed=1.0, climb_rate=0.0, depth_offset=10.0),
        current=CurrentConfig(mean=(1.5, 0.0, 0.0)),
        terminate_on_collision=False,
    )
    sim = Simulation(config, 1)
    shield = Shield(config, 1) if shielded else None
    start = np.zeros((1, 1, 10))
    start[0, 0, :3] = (19.0, 0.0, 10.0)
    sim.reset([np.random.default_rng(0)], initial_state=start)
    worst = np.inf
    for _ in range(config.steps_per_episode):
        u = np.zeros((1, 1, 5))
        sim.step(u if shield is None else shield(sim, u))
        worst = min(worst, sim.obstacle_distances[0, 0, 0] - 8.0)
    assert not sim.lost_control.any()
    if shielded:
        assert worst >= -1e-3 and shield.episode_unguarded.sum() == 0
    else:
        assert worst < -1.0


def test_the_norm_bound_warns_and_reports_each_cornered_step_in_the_infos():
    """dense_swarm at u_max 1000 with the norm bound: an AUV cornered between two
    obstacles finds no input in the ball that brakes for both (seed 2 of the batch; the
    box stays out there). The shield warns when it is built, and the step is flagged in
    the infos (shield_unguarded) and counted before the AUV comes inside."""
    from benchmarks.hostile_shield import _nearest, _policy

    base = auv_marl.scenarios.make("dense_swarm")
    config = dataclasses.replace(
        base,
        max_time=3.1,
        dynamics=dataclasses.replace(base.dynamics, u_max=1000.0, v_max=20.0),
        cbf=dataclasses.replace(base.cbf, input_bound="norm"),
        terminate_on_collision=False,
    )
    with pytest.warns(UserWarning, match=r"input_bound = 'norm' keeps AUVs out of one object"):
        shield = Shield(config, 8)
    sim = Simulation(config, 8)
    sim.reset([np.random.default_rng(seed) for seed in range(8)])
    act = _policy("toward", np.random.default_rng(7919))
    flagged = np.zeros(8, dtype=bool)
    for step in range(config.steps_per_episode):
        shield.start_step()
        sim.step(shield(sim, act(sim, step)))
        for env in range(8):
            infos = shield.info(env)
            assert [i["shield_unguarded"] for i in infos] == shield.step_unguarded[env].tolist()
        flagged |= shield.step_unguarded.any(axis=1)
        inside = _nearest(sim)[1].min(axis=1) < -1e-3
        assert not (inside & ~flagged).any()  # no breach before a flagged step
    assert flagged[2] and shield.episode_unguarded[2].sum() > 0


def test_the_full_vehicle_s_hostile_sweep_quick():
    """benchmarks/hostile_shield.py --full --quick: paper_full_dynamics and obstacles_rl
    with the full vehicle, u_max 10 and 200, AUV-AUV rows off and on, four hostile
    policies: no crash; from the scenarios' starts no physics instant below D_s - 1 mm
    before a loss of control; from hand-placed approaches (sideways too, where the
    delayed linearisation cannot brake the vehicle) none before the first unguarded step."""
    from benchmarks.hostile_shield import TOLERANCE, sweep

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # (the full vehicle's residual-bound warning)
        result = sweep(quick=True, seeds=2, max_time=6.0, log=lambda line: None, full=True)
    scenario = [row for row in result["rows"] if not row["approach"]]
    approach = [row for row in result["rows"] if row["approach"]]
    assert sum(row["episodes"] for row in scenario) >= 60 and len(approach) >= 60
    assert min(row["min_clearance"] for row in scenario) >= -TOLERANCE
    assert min(row["min_clearance_guarded"] for row in approach) >= -TOLERANCE
    assert sum(row["lost_control"] for row in result["rows"]) > 0  # (the envs were frozen)
