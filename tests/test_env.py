"""The PettingZoo face: API compliance, determinism, bad input, spaces, rendering."""

import dataclasses
import warnings

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import auv_marl
from auv_marl import ActionError
from auv_marl.config import CommsConfig, RewardConfig
from auv_marl.infos import BASE_KEYS, reward_terms
from auv_marl.rewards import TERMS

ALL = auv_marl.scenarios.names()


def _env(name: str, **overrides):
    return auv_marl.parallel_env(config=auv_marl.scenarios.make(name, **overrides))


@pytest.mark.parametrize("name", ALL)
def test_parallel_api(name):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the API test passes an unknown reset option on purpose
        parallel_api_test(auv_marl.parallel_env(name), num_cycles=400)


def test_parallel_api_learned_mode():
    cfg = auv_marl.scenarios.make("consensus_rl", comms=CommsConfig(mode="learned"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        parallel_api_test(auv_marl.parallel_env(config=cfg), num_cycles=300)


def _trace(env, seed, steps):
    obs, infos = env.reset(seed=seed)
    rng = np.random.default_rng(123)  # the same actions for both envs
    trace = [(obs, infos)]
    for _ in range(steps):
        if not env.agents:
            obs, infos = env.reset()
        actions = {a: rng.uniform(-1, 1, env.action_dim).astype(np.float32) for a in env.agents}
        trace.append(env.step(actions))
    return trace


def _same(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, tuple | list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray):
        return np.array_equal(a, b)
    return a == b


@pytest.mark.parametrize("name", ALL)
def test_multi_step_determinism(name):
    steps = 320
    first = _trace(auv_marl.parallel_env(name), seed=7, steps=steps)
    second = _trace(auv_marl.parallel_env(name), seed=7, steps=steps)
    assert len(first) == steps + 1
    assert _same(first, second)
    other = _trace(auv_marl.parallel_env(name), seed=8, steps=steps)
    assert not _same(first, other)


def test_reset_seed_restarts_the_stream():
    env = auv_marl.parallel_env("obstacles_rl")
    a, _ = env.reset(seed=3)
    env.reset()
    b, _ = env.reset(seed=3)
    assert _same(a, b)
    c, _ = env.reset()
    assert not _same(b, c)  # an unseeded reset continues the stream


@pytest.mark.parametrize("name", ALL)
def test_spaces_and_observations(name):
    env = auv_marl.parallel_env(name)
    obs, infos = env.reset(seed=0)
    assert env.agents == [f"auv_{i + 1}" for i in range(env.config.n_agents)]
    for agent in env.agents:
        assert env.observation_space(agent) is env.observation_space(agent)
        assert env.observation_space(agent).contains(obs[agent])
        assert env.action_space(agent) == env.action_space(agent)
        assert env.action_space(agent).shape == (5,)
        assert obs[agent].dtype == np.float32
        for key in (
            "triggered",
            "trigger_count",
            "window_active",
            "position_error",
            "velocity_error",
            "min_obstacle_distance",
            "collision",
        ):
            assert key in infos[agent]
    state = env.state()
    assert env.state_space.contains(state)
    # observations do not share memory with the env's internals or with each other
    sim = env.simulation
    internals = (sim.x, sim.v, sim.hat_x, sim.hat_v, sim.leader_x, sim.obstacle_distances)
    for agent in env.agents:
        assert not any(np.shares_memory(obs[agent], array) for array in internals)
        assert not np.shares_memory(
            obs[agent], obs[env.agents[-1 if agent != env.agents[-1] else 0]]
        )


@pytest.mark.parametrize("name", ALL)
def test_observations_vary_and_initial_states_are_random(name):
    env = auv_marl.parallel_env(name)
    first, _ = env.reset(seed=0)
    second, _ = env.reset(seed=1)
    assert not np.array_equal(first["auv_1"], second["auv_1"])
    layout = env.observation_layout
    history = []
    obs = first
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(60):
        if not env.agents:
            break
        obs, *_ = env.step({a: rng.uniform(-1, 1, 5).astype(np.float32) for a in env.agents})
        history.append(obs["auv_2"])
    history = np.array(history)
    for name_ in ("own_velocity", "measurement_error", "window"):
        part = history[:, layout[name_].slice]
        assert np.any(part.std(axis=0) > 0), name_


def test_observation_layout_decodes_to_si_values():
    env = auv_marl.parallel_env("paper")
    obs, _ = env.reset(seed=0)
    sim = env.simulation
    d = env.observation_layout.decode(obs["auv_1"])
    np.testing.assert_allclose(d["own_velocity"], sim.v[0, 0], rtol=1e-6)
    np.testing.assert_allclose(
        d["leader_relative"][:5], sim.hat_x[0, 0] - sim.leader_x[0], rtol=1e-5
    )
    # nearest obstacle first, relative position in metres
    nearest = int(np.argmin(sim.obstacle_distances[0, 0]))
    expected = sim.obstacle_positions[0, nearest] - sim.x[0, 0, :3]
    if d["obstacle_mask"][0]:
        np.testing.assert_allclose(d["obstacles"][0, :3], expected, rtol=1e-5)
    assert "neighbour_relative" in env.observation_layout.describe()


def test_snapshot_is_read_only_and_complete():
    env = auv_marl.parallel_env("paper")
    env.reset(seed=0)
    snap = env.snapshot()
    assert snap.positions.shape == (5, 3) and snap.velocities.shape == (5, 3)
    assert snap.leader_position.shape == (3,) and snap.leader_velocity.shape == (3,)
    assert snap.obstacle_positions.shape == (5, 3) and snap.obstacle_velocities.shape == (5, 3)
    np.testing.assert_allclose(snap.safety_distances, 15.0)
    with pytest.raises(ValueError):
        snap.positions[0, 0] = 1.0
    np.testing.assert_allclose(snap.leader_position, [320.0, 0.0, 10.0])


def _valid(env):
    return {a: np.zeros(env.action_dim, np.float32) for a in env.agents}


@pytest.mark.parametrize(
    ("mutate", "needle"),
    [
        (lambda acts: acts.update(auv_1=np.array([np.nan, 0, 0, 0, 0])), "NaN"),
        (lambda acts: acts.update(auv_2=np.array([np.inf, 0, 0, 0, 0])), "auv_2"),
        (lambda acts: acts.update(auv_1=np.zeros(4)), "shape"),
        (lambda acts: acts.update(auv_1=np.zeros((5, 1))), "shape"),
        (lambda acts: acts.update(auv_1="fast"), "auv_1"),
        (lambda acts: acts.update(auv_9=np.zeros(5)), "unknown agents"),
        (lambda acts: acts.pop("auv_3"), "missing"),
    ],
)
def test_bad_actions_raise_and_leave_the_env_usable(mutate, needle):
    env = auv_marl.parallel_env("paper_nominal")
    env.reset(seed=0)
    env.step(_valid(env))
    before = env.snapshot()
    actions = _valid(env)
    mutate(actions)
    with pytest.raises(ActionError, match=needle):
        env.step(actions)
    after = env.snapshot()
    assert after.time == before.time
    np.testing.assert_array_equal(after.states, before.states)
    env.step(_valid(env))  # still usable
    assert env.snapshot().time > before.time


def test_actions_must_be_a_dict():
    env = auv_marl.parallel_env("paper_nominal")
    env.reset(seed=0)
    with pytest.raises(ActionError, match="dict"):
        env.step([np.zeros(5)] * 5)


def test_out_of_range_actions_are_clipped_and_reported():
    env = auv_marl.parallel_env("paper_nominal")
    env.reset(seed=0)
    actions = _valid(env)
    actions["auv_1"] = np.array([5.0, -3.0, 0, 0, 0], np.float32)
    _, _, _, _, infos = env.step(actions)
    assert infos["auv_1"]["action_clipped"] and not infos["auv_2"]["action_clipped"]
    np.testing.assert_allclose(env.simulation.applied_u[0, 0, :2], [10.0, -10.0])


def test_unknown_agent_space_and_step_after_end():
    env = auv_marl.parallel_env("paper_nominal")
    with pytest.raises(ActionError, match="unknown agent"):
        env.action_space("auv_0")
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})


def test_unknown_reset_option_warns_and_initial_state_option():
    env = auv_marl.parallel_env("paper_nominal")
    with pytest.warns(UserWarning, match="colour"):
        env.reset(seed=0, options={"colour": "red"})
    state = np.zeros((5, 10))
    state[:, 0] = 320.0
    env.reset(seed=0, options={"initial_state": state})
    np.testing.assert_allclose(env.snapshot().states[:, 0], 320.0)
    with pytest.raises(ValueError, match="initial_state"):
        env.reset(options={"initial_state": np.zeros((4, 10))})


def test_bad_render_mode_and_unknown_scenario():
    with pytest.raises(ValueError, match="render_mode"):
        auv_marl.parallel_env("paper", render_mode="ascii")
    with pytest.raises(KeyError, match="unknown scenario 'atlantis'"):
        auv_marl.parallel_env("atlantis")
    with pytest.raises(ValueError, match="not both"):
        auv_marl.parallel_env("paper", config=auv_marl.scenarios.make("paper"))


def test_truncation_at_the_time_limit_and_decision_interval():
    env = _env("consensus_rl", max_time=2.0)
    env.reset(seed=0)
    steps = 0
    while env.agents:
        _, _, terms, truncs, infos = env.step(_valid(env))
        steps += 1
    assert steps == 20  # 2 s at 0.1 s per decision
    assert all(truncs.values()) and not any(terms.values())
    assert infos["auv_1"]["time"] == pytest.approx(2.0)


def test_collision_terminates_and_is_penalised():
    env = auv_marl.parallel_env("paper")
    obs, _ = env.reset(seed=0)
    from auv_marl.policies import NominalIETPolicy

    policy = NominalIETPolicy(env)  # no avoidance: it runs into obstacle 1
    while env.agents:
        obs, rewards, terms, truncs, infos = env.step(policy(obs))
    assert all(terms.values()) and not any(truncs.values())
    hit = [a for a in infos if infos[a]["collision"]]
    assert hit
    assert infos[hit[0]]["min_obstacle_distance"] < 15.0
    assert infos[hit[0]]["reward_collision"] == -100.0
    assert rewards[hit[0]] < -100.0


def test_reward_terms_sum_to_the_reward():
    env = auv_marl.parallel_env("obstacles_rl")
    env.reset(seed=2)
    rng = np.random.default_rng(0)
    for _ in range(20):
        if not env.agents:
            break
        acts = {a: rng.uniform(-1, 1, 5).astype(np.float32) for a in env.agents}
        _, rewards, _, _, infos = env.step(acts)
        for agent, reward in rewards.items():
            terms = reward_terms(infos[agent])
            assert reward == pytest.approx(sum(terms.values()))
            assert tuple(terms) == TERMS
            assert tuple(infos[agent]) == BASE_KEYS  # the infos' literal flat dict
            assert infos[agent]["reward_tracking"] < 0


def test_rgb_array_render_is_an_image_and_human_mode_runs():
    env = auv_marl.parallel_env("paper", render_mode="rgb_array")
    env.reset(seed=0)
    env.step(_valid(env))
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    assert frame.std() > 5  # not blank
    env.close()
    human = auv_marl.parallel_env("paper_nominal", render_mode="human")
    human.reset(seed=0)
    assert human.render() is None
    human.close()


def test_render_without_mode_warns():
    env = auv_marl.parallel_env("paper_nominal")
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None


def test_formation_offsets_shift_the_consensus_target():
    offsets = tuple((0.0, 5.0 * i, 0.0, 0.0, 0.0) for i in range(5))
    cfg = dataclasses.replace(auv_marl.scenarios.make("paper_nominal"), formation_offsets=offsets)
    env = auv_marl.parallel_env(config=cfg)
    from auv_marl.policies import NominalIETPolicy
    from auv_marl.rollout import rollout

    run = rollout(env, NominalIETPolicy(env), seed=0)
    assert run.metrics["final_position_error"] < 1.2
    spread = np.ptp(run.states[-1, :, 1] - np.array([o[1] for o in offsets]))
    assert spread < 2.0


def test_reward_terms_match_their_definitions():
    env = _env("consensus_rl")  # decision 0.1 s = 10 physics steps
    env.reset(seed=0)
    w = env.config.reward
    full = {a: np.ones(5, np.float32) for a in env.agents}
    for k in range(10):
        _, _, _, _, infos = env.step(full)
        active_steps = sum(((10 * k + j) % 100) < 80 for j in range(10))
        expected = -w.control_effort * 5.0 * 0.01 * active_steps
        assert infos["auv_1"]["reward_control_effort"] == pytest.approx(expected)
        count = infos["auv_1"]["trigger_count"]
    assert infos["auv_1"]["reward_collision"] == 0.0
    assert count > 0


def _broadcast_costs(charge_forced: bool, request: float) -> tuple[float, int, np.ndarray]:
    """A `learned`-mode episode of `consensus_rl` (3 s), every agent requesting a broadcast
    at every decision (request = 1) or never (-1): the summed broadcast terms, the charged
    count they imply, and the trigger counts."""
    reward = RewardConfig(charge_forced_broadcasts=charge_forced)
    cfg = auv_marl.scenarios.make(
        "consensus_rl", comms=CommsConfig(mode="learned"), reward=reward, max_time=3.0
    )
    env = auv_marl.parallel_env(config=cfg)
    env.reset(seed=0)
    action = np.array([0, 0, 0, 0, 0, request], np.float32)
    total = 0.0
    while env.agents:
        _, _, _, _, infos = env.step({a: action for a in env.agents})
        total += sum(info["reward_broadcast"] for info in infos.values())
    return total, round(-total / reward.broadcast), env.simulation.trigger_counts[0]


def test_forced_samples_are_charged_only_if_asked():
    """The forced window-start samples pay the broadcast cost only with
    charge_forced_broadcasts; a requested broadcast always pays, also when a forced sample
    falls in the same physics step."""
    _, charged, forced = _broadcast_costs(True, -1.0)  # every broadcast is a forced sample
    assert charged == (forced - 1).sum() > 0  # all but the one at reset, which no step pays
    total, charged, _ = _broadcast_costs(False, -1.0)
    assert total == 0.0 and charged == 0
    # the infos still report the uncharged broadcasts
    reward = RewardConfig(charge_forced_broadcasts=False)
    cfg = auv_marl.scenarios.make(
        "consensus_rl", comms=CommsConfig(mode="learned"), reward=reward, max_time=3.0
    )
    env = auv_marl.parallel_env(config=cfg)
    env.reset(seed=0)
    reported = 0
    while env.agents:
        _, _, _, _, infos = env.step({a: -np.ones(6, np.float32) for a in env.agents})
        reported += sum(info["triggered"] for info in infos.values())
    assert reported == (env.simulation.trigger_counts - 1).sum() > 0
    _, charged, counts = _broadcast_costs(False, 1.0)
    # 3 s of 0.1 s decisions, windows of 0.8 s per 1 s period: 24 decisions start in one
    assert charged == (counts - forced).sum() == 24 * len(counts)


def test_neighbour_tracking_credits_the_followers_a_broadcast_reaches():
    cfg = auv_marl.scenarios.make("consensus_rl", reward=RewardConfig(neighbour_tracking=0.5))
    env = auv_marl.parallel_env(config=cfg)
    env.reset(seed=0)
    adjacency = env.simulation.graph.adjacency  # [j, i] = 1: j receives i's broadcasts
    agents = env.possible_agents
    for _ in range(5):
        rewards, infos = env.step({a: np.full(5, 0.3, np.float32) for a in agents})[1::3]
        tracking = np.array([infos[a]["reward_tracking"] for a in agents])
        for i, agent in enumerate(agents):
            listeners = np.flatnonzero(adjacency[:, i])
            expected = 0.5 * tracking[listeners].mean() if len(listeners) else 0.0
            terms = reward_terms(infos[agent])
            assert terms["neighbour_tracking"] == pytest.approx(expected, rel=1e-12)
            assert rewards[agent] == pytest.approx(sum(terms.values()), rel=1e-12)
    assert any(adjacency[:, i].any() for i in range(len(agents)))


def test_the_shield_correction_term_is_what_the_shield_changed():
    reward = RewardConfig(shield_correction=2.0)
    cfg = auv_marl.scenarios.make("obstacles_rl", reward=reward)
    env = auv_marl.parallel_env(config=cfg, shield=True)
    applied = []
    env.add_action_filter(lambda sim, u: applied.append(u.copy()) or u)
    env.reset(seed=3)
    u_max, h = cfg.dynamics.u_max, cfg.dynamics.dt
    rng = np.random.default_rng(0)
    seen = 0.0
    for _ in range(60):
        if not env.agents:
            break
        actions = {a: rng.uniform(-1, 1, 5).astype(np.float32) for a in env.agents}
        commanded = np.stack([actions[a] for a in env.possible_agents]).astype(float) * u_max
        applied.clear()
        _, _, _, _, infos = env.step(actions)
        for i, agent in enumerate(env.possible_agents):
            change = sum(np.linalg.norm(u[0, i] - commanded[i]) for u in applied)
            expected = -2.0 * change * h / u_max
            assert infos[agent]["reward_shield_correction"] == pytest.approx(expected)
            seen += expected
    assert seen < 0  # the shield did correct some inputs
    unshielded = auv_marl.parallel_env(config=cfg)
    unshielded.reset(seed=3)
    _, _, _, _, infos = unshielded.step(actions)
    assert all(info["reward_shield_correction"] == 0.0 for info in infos.values())


def test_collisions_without_termination_keep_the_episode_going():
    cfg = auv_marl.scenarios.make("paper", terminate_on_collision=False, max_time=20.0)
    env = auv_marl.parallel_env(config=cfg)
    from auv_marl.policies import NominalIETPolicy

    policy = NominalIETPolicy(env)
    obs, _ = env.reset(seed=0)
    hits = 0
    while env.agents:
        obs, _, terms, truncs, infos = env.step(policy(obs))
        assert not any(terms.values())
        for info in infos.values():
            if info["collision"]:
                hits += 1
                assert info["reward_collision"] == -cfg.reward.collision
    assert all(truncs.values())
    assert hits > 1
    assert infos["auv_1"]["time"] == pytest.approx(20.0)


def test_pettingzoo_seed_test_and_aec_face():
    from pettingzoo.test import api_test, parallel_seed_test

    parallel_seed_test(lambda: auv_marl.parallel_env("obstacles_rl"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        api_test(auv_marl.env("consensus_rl"), num_cycles=200)
