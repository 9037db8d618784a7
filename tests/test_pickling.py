"""The shielded env, CBFShield, the expert and the shielded vector env pickle and deep-copy;
a copy continues exactly as the original; SuperSuit's vector wrappers take a shielded env."""

import copy
import pickle

import numpy as np
import pytest

import auv_marl
from auv_marl.policies import ExpertPolicy
from auv_marl.vector import VectorAUVEnv
from auv_marl.wrappers import CBFShield

COPIES = {"pickle": lambda x: pickle.loads(pickle.dumps(x)), "deepcopy": copy.deepcopy}


def _hostile_actions(env, rng):
    """Full thrust at the nearest obstacle: the shield works at every step."""
    sim = env.unwrapped.simulation
    actions = {}
    for i, agent in enumerate(env.possible_agents):
        k = int(np.argmin(sim.obstacle_distances[0, i]))
        d = sim.obstacle_positions[0, k] - sim.x[0, i, :3]
        actions[agent] = np.concatenate([d / np.abs(d).max(), rng.uniform(-1, 1, 2)])
    return {a: v.astype(np.float32) for a, v in actions.items()}


def _run(env, steps, seed=1):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(steps):
        if not env.agents:
            break
        obs, rewards, _, _, infos = env.step(_hostile_actions(env, rng))
        out.append((obs, rewards, infos))
    return out


def _same(a, b):
    assert len(a) == len(b)
    for (obs_a, rew_a, info_a), (obs_b, rew_b, info_b) in zip(a, b, strict=True):
        for agent in obs_a:
            np.testing.assert_array_equal(obs_a[agent], obs_b[agent])
        assert rew_a == rew_b and info_a == info_b


@pytest.mark.parametrize("how", sorted(COPIES))
@pytest.mark.parametrize("kind", ["shield=True", "CBFShield"])
@pytest.mark.parametrize("solver", ["auto", "osqp"])
def test_a_copied_shielded_env_continues_as_the_original(how, kind, solver):
    config = auv_marl.scenarios.make("paper", max_time=40.0)
    cbf = config.cbf.__class__(solver=solver)
    if kind == "CBFShield":
        env = CBFShield(auv_marl.parallel_env(config=config), cbf=cbf)
    else:
        env = auv_marl.parallel_env(config=config, shield=cbf)
    env.reset(seed=0)
    for _ in range(1500):  # up to the first obstacle, where the shield acts
        env.step({a: np.zeros(5, np.float32) for a in env.agents})
    twin = COPIES[how](env)
    first, second = _run(env, 100), _run(twin, 100)
    _same(first, second)
    assert any(info["shield_active"] for _, _, infos in first for info in infos.values())


@pytest.mark.parametrize("how", sorted(COPIES))
def test_a_copied_expert_acts_as_the_original(how):
    env = auv_marl.parallel_env("paper")
    expert = ExpertPolicy(env)
    obs, _ = env.reset(seed=0)
    for _ in range(1400):
        obs, *_ = env.step(expert(obs))
    twin_env, twin = COPIES[how]((env, expert))
    twin_obs = {a: o.copy() for a, o in obs.items()}
    for _ in range(100):
        obs, *_ = env.step(expert(obs))
        twin_obs, *_ = twin_env.step(twin(twin_obs))
        for agent in obs:
            np.testing.assert_array_equal(obs[agent], twin_obs[agent])
    assert twin.status_counts == expert.status_counts and expert.status_counts["solved"] > 0


@pytest.mark.parametrize("how", sorted(COPIES))
def test_a_copied_shielded_vector_env_continues_as_the_original(how):
    vector = VectorAUVEnv(auv_marl.scenarios.make("obstacles_rl"), 4, shield=True)
    obs = vector.reset([0, 1, 2, 3])
    rng = np.random.default_rng(0)
    for _ in range(30):
        vector.step(rng.uniform(-1, 1, (4, 5, 5)))
    twin = COPIES[how](vector)
    for _ in range(100):
        actions = rng.uniform(-1, 1, (4, 5, 5))
        a, b = vector.step(actions), twin.step(actions)
        for x, y in zip(a, b, strict=True):
            np.testing.assert_array_equal(x, y)
        ended = a[2] | a[3]
        if ended.any():
            np.testing.assert_array_equal(vector.reset_envs(ended), twin.reset_envs(ended))
    np.testing.assert_array_equal(vector.shield.episode_counts, twin.shield.episode_counts)
    assert obs.shape == (4, 5, vector.layout.size)


def test_supersuit_vectorises_a_shielded_env():
    ss = pytest.importorskip("supersuit")
    env = auv_marl.parallel_env("obstacles_rl", shield=True)
    vec = ss.pettingzoo_env_to_vec_env_v1(env)
    vec = ss.concat_vec_envs_v1(vec, 2, num_cpus=0, base_class="gymnasium")
    obs, _ = vec.reset(seed=0)
    assert obs.shape == (10, env.observation_layout.size)
    rng = np.random.default_rng(0)
    for _ in range(40):
        obs, rewards, _, _, infos = vec.step(rng.uniform(-1, 1, (10, 5)))
    assert obs.shape == (10, env.observation_layout.size) and np.isfinite(rewards).all()
    assert {"shield_status", "shield_active"} <= set(infos[0])
