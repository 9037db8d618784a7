"""Communication: the trigger fires exactly when g_i > 0, windows, broadcast, modes, no Zeno."""

import dataclasses

import numpy as np
import pytest

import auv_marl
from auv_marl.config import CommsConfig, EnvConfig, ObstacleConfig, ObstacleSpec
from auv_marl.policies import NominalIETPolicy, iet_consensus_control
from auv_marl.simulation import Simulation

pytestmark = pytest.mark.kernels  # also run bounds-checked (make test-bounds)


def _g_reference(sim, hat_x, hat_v, t, graph):
    """g_i of (28) written out per follower, independently of comms.py."""
    cfg = sim.config.comms
    n = sim.n_agents
    lead_x, lead_v = sim.leader_x[0], sim.leader_v[0]
    out = np.zeros(n)
    for i in range(n):
        sx = graph.pinning[i] * (hat_x[i] - lead_x)
        sv = graph.pinning[i] * (hat_v[i] - lead_v)
        for j in range(n):
            if graph.adjacency[i, j]:
                sx = sx + (hat_x[i] - hat_x[j])
                sv = sv + (hat_v[i] - hat_v[j])
        theta = float(sx @ sx + sv @ sv)
        ex, ev = hat_x[i] - sim.x[0, i], hat_v[i] - sim.v[0, i]
        out[i] = ex @ ex + ev @ ev - cfg.beta1 * theta - cfg.beta2 / n * np.exp(-cfg.sigma * t)
    return out


def _nominal_step(sim):
    u = iet_consensus_control(
        sim.laplacian, sim.pinning, sim.hat_x, sim.hat_v, sim.leader_x, sim.leader_v
    )
    sim.step(np.clip(u, -10, 10))


def test_trigger_fires_exactly_when_g_positive():
    sim = Simulation(EnvConfig(max_time=12.0))
    sim.reset([np.random.default_rng(4)])
    fired_by_g = 0
    for _ in range(1200):
        hat_x, hat_v = sim.hat_x[0].copy(), sim.hat_v[0].copy()
        _nominal_step(sim)
        step = int(sim.step_index[0])
        g = _g_reference(sim, hat_x, hat_v, step * sim.dt, sim.graph)
        in_window = step % 100 < 80
        window_start = step % 100 == 0
        expected = in_window & (window_start | (g > 0))
        np.testing.assert_array_equal(sim.broadcast[0], expected)
        np.testing.assert_allclose(sim.trigger_terms.value[0], g, rtol=1e-9, atol=1e-9)
        fired_by_g += int(np.sum(in_window & ~window_start & (g > 0)))
    assert fired_by_g > 50  # the trigger, not only the forced samples, was exercised


def test_forced_samples_at_window_starts_and_silence_off_window():
    env = auv_marl.parallel_env("paper_nominal")
    policy = NominalIETPolicy(env)
    obs, infos = env.reset(seed=1)
    assert all(info["triggered"] for info in infos.values())  # t = 0 is a window start
    for _ in range(1000):
        obs, _, _, _, infos = env.step(policy(obs))
        step = round(infos["auv_1"]["time"] / 0.01)
        phase = step % 100
        for info in infos.values():
            assert info["window_active"] == (phase < 80)
            if phase == 0:
                assert info["triggered"]
            if phase >= 80:
                assert not info["triggered"]


def test_no_actuation_off_window_but_near_obstacles():
    spec = ObstacleSpec(centre=(320.0, 25.0, 10.0), safety_distance=5.0)
    cfg = EnvConfig(
        max_time=3.0,
        obstacles=ObstacleConfig(obstacles=(spec,)),
        comms=CommsConfig(near_obstacle_radius=40.0),
    )
    sim = Simulation(cfg)
    sim.reset([np.random.default_rng(0)])
    active_off_window = 0
    sent_off_window = 0
    for _ in range(300):
        near = (sim.obstacle_distances[0] < 40.0).any(axis=1)
        in_window = sim.step_index[0] % 100 < 80
        np.testing.assert_array_equal(sim.window_active[0], near | in_window)
        u = np.ones_like(sim.x)
        sim.step(u)
        np.testing.assert_array_equal(
            sim.applied_u[0], u[0] * (near | in_window)[:, None].astype(float)
        )
        active_off_window += int(np.sum(near & ~in_window))
        # broadcasts only where the window is active (in a window, or near the obstacle)
        assert not (sim.broadcast[0] & ~sim.window_active[0]).any()
        sent_off_window += int(np.sum(sim.broadcast[0] & (sim.step_index[0] % 100 >= 80)))
    assert active_off_window > 0
    assert sent_off_window > 0  # the trigger keeps running near the obstacle


def test_minimum_inter_event_time_is_positive_over_a_run():
    from auv_marl.rollout import rollout

    env = auv_marl.parallel_env("paper_nominal")
    run = rollout(env, NominalIETPolicy(env), seed=0)
    gaps = []
    for i in range(run.triggered.shape[1]):
        times = run.times[run.triggered[:, i]]
        gaps.append(np.diff(times).min())
    assert min(gaps) >= 0.1  # well above one step: no Zeno-like chattering
    np.testing.assert_allclose(run.min_inter_event_time, gaps, atol=1e-9)


def _counts(mode: str, **comms) -> np.ndarray:
    cfg = dataclasses.replace(
        auv_marl.scenarios.make("paper_nominal"),
        max_time=5.0,
        comms=CommsConfig(mode=mode, **comms),
    )
    env = auv_marl.parallel_env(config=cfg)
    policy = NominalIETPolicy(env)
    obs, _ = env.reset(seed=0)
    while env.agents:
        obs, _, _, _, infos = env.step(policy(obs))
    return np.array([infos[a]["trigger_count"] for a in env.possible_agents])


def test_continuous_and_periodic_modes():
    # 5 s: windows [k, k + 0.8) hold 80 steps; instants 0..500 inclusive
    np.testing.assert_array_equal(_counts("continuous"), 5 * 80 + 1)
    # every 10 steps from each window start: 8 per window, plus t = 5 s
    np.testing.assert_array_equal(_counts("periodic", periodic_interval=10), 5 * 8 + 1)


def test_learned_mode_broadcasts_on_request_only_in_windows():
    cfg = dataclasses.replace(
        auv_marl.scenarios.make("paper_nominal"),
        max_time=2.0,
        comms=CommsConfig(mode="learned", force_window_start=False),
    )
    env = auv_marl.parallel_env(config=cfg)
    assert env.action_space("auv_1").shape == (6,)
    env.reset(seed=0)
    always = {a: np.array([0, 0, 0, 0, 0, 1.0], np.float32) for a in env.agents}
    never = {a: np.array([0, 0, 0, 0, 0, -1.0], np.float32) for a in env.agents}
    for k in range(200):
        action = always if k % 2 == 0 else never
        _, _, _, _, infos = env.step(action)
        in_window = k % 100 < 80  # the request is taken at the step's start, t_k
        assert infos["auv_1"]["triggered"] == (k % 2 == 0 and in_window)


def test_nominal_in_learned_mode_reproduces_the_event_trigger():
    learned = _counts("learned")
    event = _counts("event")
    assert np.all(np.abs(learned - event) <= 0.15 * event + 2)


def test_threshold_divisor_changes_the_counts():
    literal = _counts("event")
    assert np.all(_counts("event", threshold_divisor=1.0) <= literal)
    assert np.any(_counts("event", threshold_divisor=50.0) > literal)


def test_forced_samples_are_counted_apart():
    """forced_counts: one per window start per follower (the first at t = 0), in event and
    learned modes; none in periodic mode; never more than the trigger counts."""
    for mode, forced in (("event", 4), ("learned", 4), ("periodic", 0)):
        cfg = auv_marl.scenarios.make("paper_nominal", comms=CommsConfig(mode=mode), max_time=3.0)
        env = auv_marl.parallel_env(config=cfg)
        env.reset(seed=0)
        while env.agents:
            env.step({a: np.zeros(env.action_dim, np.float32) for a in env.agents})
        sim = env.simulation
        assert sim.forced_counts[0].tolist() == [forced] * cfg.n_agents  # t = 0, 1, 2, 3 s
        assert np.all(sim.trigger_counts >= sim.forced_counts)
