"""The RL tasks of version 1 (docs/tasks.md): the bounded reward by hand on small scenes,
the action scale, and the task scenarios against version 0."""

import dataclasses

import numpy as np
import pytest

import auv_marl
from auv_marl.config import ConfigError, RewardConfig
from auv_marl.rewards import TERMS

TRACKING, EFFORT = TERMS.index("tracking"), TERMS.index("control_effort")


def _scene(reward: RewardConfig, decision_interval: int = 1, gap: float = 10.0):
    """consensus_rl with the reward, every follower on its slot with the leader's velocity,
    follower 1 ``gap`` m ahead along x; the env after that reset."""
    config = dataclasses.replace(
        auv_marl.scenarios.make("consensus_rl"),
        reward=reward,
        decision_interval=decision_interval,
    )
    env = auv_marl.parallel_env(config=config)
    env.reset(seed=0)
    sim = env.unwrapped.simulation
    state = np.zeros((config.n_agents, 10))
    state[:, :5] = sim.leader_x[0] + sim.offsets
    state[:, 5:] = sim.leader_v[0]
    state[0, 0] += gap
    env.reset(seed=0, options={"initial_state": state})
    return env


def _zero(env, first_axis: float = 0.0):
    action = np.zeros(env.action_dim, dtype=np.float32)
    action[0] = first_axis
    return {a: action for a in env.agents}


def test_the_bounded_tracking_term_by_hand():
    # x = 10 m / 10 m = 1 (no velocity or attitude error): x / (1 + x) = 0.5 per decision;
    # the followers on their slots score 0. One physics step moves the gap by O(h^2 f).
    env = _scene(RewardConfig(form="bounded", error_scales=(10.0, 20.0, 1.0)))
    _, rewards, *_, infos = env.step(_zero(env))
    assert infos["auv_1"]["reward_tracking"] == pytest.approx(-0.5, abs=2e-3)
    assert infos["auv_2"]["reward_tracking"] == pytest.approx(0.0, abs=2e-3)
    # a 30 m gap at scale 10: 3 / 4; the same per decision at 10 physics steps
    for interval in (1, 10):
        env = _scene(RewardConfig(form="bounded"), decision_interval=interval, gap=30.0)
        _, rewards, *_, infos = env.step(_zero(env))
        assert infos["auv_1"]["reward_tracking"] == pytest.approx(-0.75, abs=5e-3)
        assert rewards["auv_1"] == pytest.approx(sum(infos["auv_1"][f"reward_{t}"] for t in TERMS))


def test_the_integral_form_is_unchanged_and_scales_with_the_interval():
    # the integral form: -w sum_k h ||e||: 10 m for 0.01 s is -0.1; for 0.1 s, -1.0
    for interval, expected in ((1, -0.1), (10, -1.0)):
        env = _scene(RewardConfig(), decision_interval=interval)
        *_, infos = env.step(_zero(env))
        assert infos["auv_1"]["reward_tracking"] == pytest.approx(expected, rel=5e-3)


def test_running_terms_are_averaged_over_the_decision():
    # full thrust on one axis: ||u / u_m||^2 = 1 at every physics step; the bounded form's
    # effort term is then -w per decision whatever the interval (the integral's is -w K h)
    for interval in (1, 10):
        env = _scene(RewardConfig(form="bounded", control_effort=0.01), interval, gap=0.0)
        *_, infos = env.step(_zero(env, 1.0))
        # (inside the first window: the whole input is applied)
        assert infos["auv_1"]["reward_control_effort"] == pytest.approx(-0.01, rel=1e-9)


def test_the_shaping_term_is_the_potential_difference():
    # Phi = -x; with x nearly constant over one step the shaping is w (1 - gamma) (-x)
    reward = RewardConfig(form="bounded", shaping=2.0, shaping_gamma=0.9)
    env = _scene(reward)
    sim = env.unwrapped.simulation
    before = sim.tracking_error_array()[:, 0, 0] @ (1 / np.array(reward.error_scales))
    *_, infos = env.step(_zero(env))
    after = sim.tracking_error_array()[:, 0, 0] @ (1 / np.array(reward.error_scales))
    saturated = -after / (1 + after)  # one physics step: its mean is its only instant
    expected = saturated + 2.0 * (0.9 * -after + before)
    assert infos["auv_1"]["reward_tracking"] == pytest.approx(expected, rel=1e-9)
    assert before == pytest.approx(1.0, abs=1e-3)


def test_the_vector_core_gives_the_same_bounded_rewards():
    from auv_marl.vector import VectorAUVEnv

    config = auv_marl.scenarios.make("obstacles_rl_v1")
    vector = VectorAUVEnv(config, 2)
    vector.reset([5, 6])
    envs = [auv_marl.parallel_env(config=config) for _ in range(2)]
    for env, seed in zip(envs, (5, 6), strict=True):
        env.reset(seed=seed)
    rng = np.random.default_rng(0)
    for _ in range(30):
        actions = rng.uniform(-0.3, 0.3, (2, config.n_agents, 5))
        _, rewards, *_ = vector.step(actions)
        for copy, env in enumerate(envs):
            step = env.step(dict(zip(env.agents, actions[copy], strict=True)))
            np.testing.assert_allclose(rewards[copy], list(step[1].values()), rtol=1e-12)


def test_bad_reward_settings_name_the_field():
    with pytest.raises(ConfigError, match="form"):
        RewardConfig(form="squared")
    with pytest.raises(
        ConfigError,
        match=r"error_scales = \(10.0, 0.0, 1.0\) is invalid: expected a sequence of 3 "
        r"numbers in \(0, 1e\+06\]",
    ):
        RewardConfig(form="bounded", error_scales=(10.0, 0.0, 1.0))
    with pytest.raises(ConfigError, match="shaping"):
        RewardConfig(shaping=1.0)  # the integral form has no potential
    with pytest.raises(ConfigError, match="shaping_gamma"):
        RewardConfig(form="bounded", shaping_gamma=1.5)


def test_the_action_scale_maps_the_unit_box_to_the_bound():
    # +/-1 is +/-u_m on every axis; beyond it, clipped to the bound
    env = _scene(RewardConfig(form="bounded"), gap=0.0)
    sim = env.unwrapped.simulation
    u_max = env.unwrapped.config.dynamics.u_max
    for value, applied in ((1.0, u_max), (-1.0, -u_max), (0.5, 0.5 * u_max), (3.0, u_max)):
        env.reset(seed=0)
        action = np.full(5, value, dtype=np.float32)
        env.step({a: action for a in env.agents})
        np.testing.assert_allclose(sim.applied_u[0], applied, rtol=1e-6)


def test_the_v1_tasks_share_the_v0_physics():
    for v0, v1 in (("consensus_rl", "consensus_rl_v1"), ("obstacles_rl", "obstacles_rl_v1")):
        old, new = auv_marl.scenarios.make(v0), auv_marl.scenarios.make(v1)
        assert dataclasses.replace(new, reward=old.reward) == old
        assert new.reward.form == "bounded"


def _collision_scene(reward: RewardConfig):
    """consensus_rl_v1 with one obstacle around follower 1's start: it collides at once."""
    from auv_marl.config import ObstacleConfig, ObstacleSpec

    probe = auv_marl.parallel_env("consensus_rl_v1")
    probe.reset(seed=0)
    start = probe.unwrapped.simulation.x[0, 0, :3]
    config = dataclasses.replace(
        auv_marl.scenarios.make("consensus_rl_v1"),
        reward=reward,
        obstacles=ObstacleConfig(
            obstacles=(ObstacleSpec(centre=tuple(start), safety_distance=3.0),)
        ),
    )
    env = auv_marl.parallel_env(config=config)
    env.reset(seed=0)
    return env, config


def test_a_collision_costs_every_follower_the_rest_of_the_episode():
    # the bounded form: w + (decisions left) to each follower; the episode ends at once
    env, config = _collision_scene(RewardConfig(form="bounded"))
    _, _, terminations, *_, infos = env.step(_zero(env))
    assert all(terminations.values()) and env.unwrapped.simulation.step_index[0] == 1
    # from the collision instant (the first physics step) on, rounded up: 200 of 0.1 s
    left = -(-(config.steps_per_episode - 1) // config.decision_interval)
    for agent in env.possible_agents:
        assert infos[agent]["reward_collision"] == pytest.approx(-(100.0 + left))
    # the integral form: the collider alone pays w
    env, _ = _collision_scene(RewardConfig())
    *_, infos = env.step(_zero(env))
    assert infos["auv_1"]["reward_collision"] == -100.0
    assert infos["auv_2"]["reward_collision"] == 0.0


def test_the_shaping_potential_is_zero_at_a_terminal_state():
    reward = RewardConfig(form="bounded", shaping=1.0, shaping_gamma=0.9)
    env, _ = _collision_scene(reward)
    sim = env.unwrapped.simulation
    before = sim.tracking_error_array()[:, 0, 1] @ (1 / np.array(reward.error_scales))
    *_, infos = env.step(_zero(env))
    after = sim.tracking_error_array()[:, 0, 1] @ (1 / np.array(reward.error_scales))
    steps = env.unwrapped.config.decision_interval  # (the collision is at its first step)
    assert sim.step_index[0] == 1 and steps == 10
    # gamma * 0 - Phi(s) = x(s): the follower's one accumulated instant is its saturated part
    expected = -after / (1 + after) + before
    assert infos["auv_2"]["reward_tracking"] == pytest.approx(expected, rel=1e-9)


def test_the_neighbour_credit_uses_the_bounded_tracking_term():
    config = dataclasses.replace(
        auv_marl.scenarios.make("consensus_rl_v1"),
        reward=RewardConfig(form="bounded", neighbour_tracking=1.0),
    )
    env = auv_marl.parallel_env(config=config)
    env.reset(seed=1)
    *_, infos = env.step(_zero(env))
    adjacency = env.unwrapped.simulation.graph.adjacency  # a_ij: i hears j
    tracking = np.array([infos[a]["reward_tracking"] for a in env.possible_agents])
    for i, agent in enumerate(env.possible_agents):
        listeners = np.flatnonzero(adjacency[:, i])
        expected = tracking[listeners].mean() if listeners.size else 0.0
        assert infos[agent]["reward_neighbour_tracking"] == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("task", ["consensus_rl_v1", "obstacles_rl_v1"])
def test_on_the_v1_tasks_the_expert_scores_best(task):
    # no shortcut: colliding, doing nothing, random actions and the unavoiding consensus
    # all return less than the expert on the same seeds
    from auv_marl.baselines.policies import RandomPolicy
    from auv_marl.episodes import run_episode
    from auv_marl.policies import ExpertPolicy, NominalIETPolicy

    def score(make):
        returns = []
        for seed in (10_000, 10_001):
            env = auv_marl.parallel_env(task)
            returns.append(run_episode(env, make(env, seed), seed=seed)["return"])
        return np.mean(returns)

    expert = score(lambda env, seed: ExpertPolicy(env))
    assert expert > score(lambda env, seed: lambda obs: _zero(env))
    assert expert > score(lambda env, seed: RandomPolicy(env, seed))
    if task == "obstacles_rl_v1":
        assert expert > score(lambda env, seed: NominalIETPolicy(env))
