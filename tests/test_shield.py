"""The CBF shield: API, infos and statistics, pass-through of broadcasts, hostile policies."""

import dataclasses
import warnings

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test
from pettingzoo.utils.wrappers import BaseParallelWrapper

import auv_marl
from auv_marl import cbf
from auv_marl.config import CBFConfig, CommsConfig
from auv_marl.infos import shield_status_name
from auv_marl.wrappers import CBFShield

pytestmark = pytest.mark.kernels  # also run bounds-checked (make test-bounds)

SEEDS = range(20)


class _Passthrough(BaseParallelWrapper):
    """Another PettingZoo parallel wrapper, to check that the shield composes."""


@pytest.mark.parametrize("name", ["paper", "obstacles_rl", "consensus_rl"])
def test_shield_passes_the_parallel_api(name):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        parallel_api_test(CBFShield(auv_marl.parallel_env(name)), num_cycles=300)
        parallel_api_test(_Passthrough(CBFShield(_Passthrough(auv_marl.parallel_env(name)))), 200)


def test_shield_infos_and_statistics():
    env = CBFShield(auv_marl.parallel_env("obstacles_rl"))
    _, infos = env.reset(seed=0)
    assert infos["auv_1"]["shield_status"] == 0  # passthrough
    statuses = set()
    steps = 0
    while env.agents:
        toward = {}
        sim = env.unwrapped.simulation
        for i, agent in enumerate(env.agents):
            k = int(np.argmin(sim.obstacle_distances[0, i]))
            d = sim.obstacle_positions[0, k] - sim.x[0, i, :3]
            toward[agent] = np.concatenate([d / np.abs(d).max(), [0, 0]]).astype(np.float32)
        _obs, _, _, _, infos = env.step(toward)
        steps += 1
        for info in infos.values():
            assert shield_status_name(info["shield_status"]) in cbf.STATUSES
            assert info["shield_active"] == (info["shield_status"] != 0)
            assert info["shield_correction"] >= 0
            statuses.add(shield_status_name(info["shield_status"]))
    stats = env.episode_statistics()
    assert stats["filtered_steps"] == steps * 10 * 5
    counts = stats["status_counts"]
    assert sum(counts.values()) == stats["filtered_steps"]
    assert stats["intervention_rate"] == pytest.approx(
        1 - counts["passthrough"] / sum(counts.values())
    )
    assert "solved" in statuses and stats["mean_correction"] > 0
    env.reset(seed=1)
    assert env.episode_statistics()["filtered_steps"] == 0


def test_learned_broadcast_component_passes_unchanged():
    cfg = auv_marl.scenarios.make("consensus_rl", comms=CommsConfig(mode="learned"))
    plain = auv_marl.parallel_env(config=cfg)
    shielded = CBFShield(auv_marl.parallel_env(config=cfg))
    rng = np.random.default_rng(0)
    plain.reset(seed=0)
    shielded.reset(seed=0)
    for _ in range(50):
        actions = {a: rng.uniform(-1, 1, 6).astype(np.float32) for a in plain.agents}
        _, _, _, _, a = plain.step(actions)
        _, _, _, _, b = shielded.step(actions)
        assert [a[x]["trigger_count"] for x in a] == [b[x]["trigger_count"] for x in b]


def test_shield_refuses_other_environments():
    from pettingzoo.test.example_envs import generated_agents_parallel_v0

    with pytest.raises(TypeError, match="auv_marl"):
        CBFShield(generated_agents_parallel_v0.env())


def test_bad_actions_still_raise_under_the_shield():
    env = CBFShield(auv_marl.parallel_env("paper"))
    env.reset(seed=0)
    actions = {a: np.zeros(5, np.float32) for a in env.agents}
    actions["auv_1"] = np.array([np.nan, 0, 0, 0, 0])
    with pytest.raises(auv_marl.ActionError, match="NaN"):
        env.step(actions)
    actions["auv_1"] = np.zeros(3)
    with pytest.raises(auv_marl.ActionError, match="shape"):
        env.step(actions)


def _hostile(kind, env, rng):
    sim = env.unwrapped.simulation
    fixed = np.sign(rng.normal(size=3))

    def policy(obs):
        out = {}
        for i, agent in enumerate(env.agents):
            if kind == "random":
                a = rng.uniform(-1, 1, 5)
            elif kind == "toward_nearest":
                k = int(np.argmin(sim.obstacle_distances[0, i]))
                d = sim.obstacle_positions[0, k] - sim.x[0, i, :3]
                a = np.concatenate([d / np.abs(d).max(), rng.uniform(-1, 1, 2)])
            else:
                a = np.concatenate([fixed, [1.0, -1.0]])
            out[agent] = a.astype(np.float32)
        return out

    return policy


def _closest_approach(env, policy, seed):
    """min over every physics instant of (d - D_s), with no collision or exception."""
    sim = env.unwrapped.simulation
    record = []

    def probe(simulation, u):
        record.append(
            (simulation.obstacle_distances[0] - simulation.obstacles.safety_distances[0]).min()
        )
        return u

    env.unwrapped.add_action_filter(probe)
    obs, _ = env.reset(seed=seed)
    while env.agents:
        obs, _, terms, _, infos = env.step(policy(obs))
        assert not any(terms.values())
        assert not any(info["collision"] for info in infos.values())
    record.append((sim.obstacle_distances[0] - sim.obstacles.safety_distances[0]).min())
    return min(record)


SCENARIOS = {
    "paper": lambda: auv_marl.scenarios.make("paper", max_time=12.0),
    "obstacles_rl": lambda: auv_marl.scenarios.make("obstacles_rl", max_time=12.0),
}


@pytest.mark.parametrize("scenario", sorted(SCENARIOS))
@pytest.mark.parametrize("kind", ["random", "toward_nearest", "fixed_direction"])
def test_hostile_policies_never_breach_the_barrier(scenario, kind):
    worst = np.inf
    for seed in SEEDS:
        env = CBFShield(auv_marl.parallel_env(config=SCENARIOS[scenario]()))
        worst = min(
            worst, _closest_approach(env, _hostile(kind, env, np.random.default_rng(seed)), seed)
        )
    assert worst >= -1e-3


def test_fault_injection_in_an_episode(fail_solver):
    """A solver that reports failure mid-episode: the fallbacks act and are reported."""
    config = dataclasses.replace(SCENARIOS["paper"](), cbf=CBFConfig(closed_form=False))
    env = CBFShield(auv_marl.parallel_env(config=config))
    policy = _hostile("toward_nearest", env, np.random.default_rng(0))
    obs, _ = env.reset(seed=0)
    seen = set()
    for step in range(1200):
        if step == 300:
            fail_solver()
        if step == 700:
            fail_solver(relaxed=True)
        obs, _, _terms, _truncs, infos = env.step(policy(obs))
        seen |= {shield_status_name(info["shield_status"]) for info in infos.values()}
        if not env.agents:
            break
    assert {"relaxed", "fallback"} <= seen
    counts = env.episode_statistics()["status_counts"]
    assert counts["relaxed"] > 0 and counts["fallback"] > 0


def test_agent_agent_constraints_keep_auvs_apart():
    cfg = dataclasses.replace(
        auv_marl.scenarios.make("consensus_rl", max_time=10.0),
        agent_collision_distance=2.0,
    )
    env = CBFShield(auv_marl.parallel_env(config=cfg))
    sim = env.unwrapped.simulation
    env.reset(seed=0)
    closest = np.inf
    while env.agents:
        # everyone drives at the centroid of the team
        centre = sim.x[0, :, :3].mean(axis=0)
        actions = {}
        for i, agent in enumerate(env.agents):
            d = centre - sim.x[0, i, :3]
            actions[agent] = np.concatenate([d / max(np.abs(d).max(), 1e-9), [0, 0]]).astype(
                np.float32
            )
        _obs, _, terms, _, _infos = env.step(actions)
        p = sim.x[0, :, :3]
        gaps = np.linalg.norm(p[:, None] - p[None], axis=-1) + np.eye(5) * 1e9
        closest = min(closest, gaps.min())
        assert not any(terms.values())
    assert closest >= 2.0 - 1e-3


def test_an_environment_is_shielded_once():
    env = auv_marl.parallel_env("paper")
    with pytest.raises(ValueError, match="already inside a CBFShield"):
        CBFShield(_Passthrough(CBFShield(env)))
    with pytest.raises(ValueError, match="already has a shield"):
        CBFShield(auv_marl.parallel_env("paper", shield=True))


def test_the_wrapper_does_not_change_the_env_it_wraps():
    """Stepping the wrapped env directly (or after discarding the wrapper) is unshielded."""
    config = SCENARIOS["paper"]()
    bare, wrapped = auv_marl.parallel_env(config=config), auv_marl.parallel_env(config=config)
    shielded = CBFShield(wrapped)
    assert wrapped.shield_stage is None
    policy = _hostile("toward_nearest", bare, np.random.default_rng(0))
    obs, _ = bare.reset(seed=0)
    wrapped.reset(seed=0)
    while bare.agents:
        actions = policy(obs)
        obs, _, terms, _, _ = bare.step(actions)
        wrapped.step(actions)
    assert any(terms.values()) and not wrapped.agents  # both collided, at the same instant
    np.testing.assert_array_equal(bare.simulation.z, wrapped.simulation.z)
    # through the wrapper, steps are filtered
    shielded.reset(seed=0)
    shielded.step({a: np.ones(5, np.float32) for a in shielded.agents})
    assert shielded.episode_statistics()["filtered_steps"] == 5


def test_hostile_sweep_quick():
    """benchmarks/hostile_shield.py --quick: hostile policies on paper, obstacles_rl,
    moving_obstacles and head_on at u_max 10 and 1000, v_max 2 and 20, AUV-AUV
    avoidance on obstacles_rl: no physics instant below D_s - 1e-3, no lost guarantee;
    what the shield refuses, it refuses with the reason."""
    from benchmarks.hostile_shield import TOLERANCE, sweep

    result = sweep(quick=True, seeds=2, max_time=12.0, log=lambda line: None)
    assert result["episodes"] >= 100
    assert min(row["min_clearance"] for row in result["rows"]) >= -TOLERANCE
    assert not result["breaches"]
    assert sum(row["unguarded"] for row in result["rows"]) == 0
    reasons = " ".join(reason for _, reason in result["refused"])
    assert "moving_obstacles" in " ".join(label for label, _ in result["refused"])
    assert "it can run an AUV down" in reasons


@pytest.mark.parametrize("solver", ["active_set", "osqp"])
def test_same_seed_same_run_with_every_backend(solver):
    """Two shielded runs with the same seed are identical, whatever the backend (OSQP is
    set up afresh for each QP, so no solver state carries over)."""
    config = auv_marl.scenarios.make("obstacles_rl", max_time=6.0, agent_collision_distance=2.0)
    config = dataclasses.replace(config, cbf=CBFConfig(solver=solver, closed_form=False))
    runs = []
    for _ in range(2):
        env = auv_marl.parallel_env(config=config, shield=True)
        policy = _hostile("toward_nearest", env, np.random.default_rng(3))
        obs, _ = env.reset(seed=3)
        states = []
        while env.agents:
            obs, *_ = env.step(policy(obs))
            states.append(env.simulation.z.copy())
        runs.append((np.array(states), env.episode_statistics()))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    assert runs[0][1] == runs[1][1] and runs[0][1]["status_counts"]["solved"] > 0


@pytest.mark.parametrize("u_max", [10.0, 200.0])
def test_a_line_of_auvs_pressed_from_both_ends_keeps_apart(u_max):
    """Five AUVs in a line 3.6 m apart (contact at 3 m), the outer two on each side driven
    at full thrust towards the middle one: the split pair rows cannot hold the middle AUV
    (pushed from both sides), the joint QP over the env's AUVs makes the outer ones brake."""
    from auv_marl.shield import Shield
    from auv_marl.simulation import Simulation

    base = auv_marl.scenarios.make("consensus_rl")
    config = dataclasses.replace(
        base,
        max_time=3.0,
        dynamics=dataclasses.replace(base.dynamics, u_max=u_max),
        agent_collision_distance=3.0,
        terminate_on_collision=False,
    )
    sim, shield = Simulation(config, 1), Shield(config, 1)
    start = np.zeros((1, 5, 10))
    start[0, :, 0] = 3.6 * np.arange(5)
    start[0, :, 2] = 10.0
    start[0, :, 5] = [1.0, 1.0, 0.0, -1.0, -1.0]
    sim.reset([np.random.default_rng(0)], initial_state=start)
    shield.reset_envs(sim=sim)
    assert shield.unbrakeable_start[0] == 0
    push = np.zeros((1, 5, 5))
    push[0, :2, 0], push[0, 3:, 0] = u_max, -u_max
    closest = np.inf
    for _ in range(config.steps_per_episode):
        sim.step(shield(sim, push))
        p = sim.x[0, :, :3]
        closest = min(closest, float(np.linalg.norm(np.diff(p, axis=0), axis=1).min()))
    assert closest >= 3.0 - 1e-3
    assert shield.rescued > 0  # the joint QP acted
