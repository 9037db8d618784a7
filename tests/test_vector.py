"""The batched face equals the PettingZoo face exactly, env by env (shield and collisions too)."""

import numpy as np
import pytest

import auv_marl
from auv_marl.vector import VectorAUVEnv
from auv_marl.wrappers import CBFShield

SEEDS = [5, 6, 7]


def _stack(observations):
    return np.stack([observations[f"auv_{i + 1}"] for i in range(len(observations))])


@pytest.mark.parametrize(
    ("name", "shield", "mode"),
    [
        ("consensus_rl", False, "event"),
        ("obstacles_rl", True, "learned"),
        ("obstacles_rl", False, "event"),
    ],
)
def test_each_env_of_the_batch_is_the_pettingzoo_env(name, shield, mode):
    import dataclasses

    cfg = auv_marl.scenarios.make(name)
    cfg = dataclasses.replace(cfg, comms=dataclasses.replace(cfg.comms, mode=mode))
    vector = VectorAUVEnv(cfg, len(SEEDS), shield=shield)
    obs = vector.reset(SEEDS)
    singles = []
    for b, seed in enumerate(SEEDS):
        env = auv_marl.parallel_env(config=cfg)
        env = CBFShield(env) if shield else env
        first, _ = env.reset(seed=seed)
        np.testing.assert_array_equal(obs[b], _stack(first))
        singles.append(env)
    rng = np.random.default_rng(0)
    ended = 0
    start = vector.layout["obstacles"].start
    for _ in range(300):
        # random, plus full thrust at the nearest observed obstacle: collisions happen
        actions = rng.uniform(-1, 1, (3, 5, vector.action_dim)).astype(np.float32)
        towards = obs[..., start : start + 3]
        scale = np.abs(towards).max(axis=-1, keepdims=True)
        actions[..., :3] = np.where(scale > 0, towards / np.maximum(scale, 1e-9), actions[..., :3])
        obs, rewards, terminated, truncated = vector.step(actions)
        for b, env in enumerate(singles):
            if not env.agents:
                continue
            o, r, term, trunc, _ = env.step(
                {a: actions[b, i] for i, a in enumerate(env.possible_agents)}
            )
            np.testing.assert_array_equal(obs[b], _stack(o))
            np.testing.assert_array_equal(rewards[b], np.array(list(r.values())))
            assert terminated[b] == term["auv_1"] and truncated[b] == trunc["auv_1"]
        ended += int((terminated | truncated).sum())
        if (terminated | truncated).any():
            # the ended envs start again from their own generators, as env.reset() would
            obs = vector.reset_envs(terminated | truncated)
            for b in np.flatnonzero(terminated | truncated).tolist():
                first, _ = singles[b].reset()
                np.testing.assert_array_equal(obs[b], _stack(first))
    if name == "obstacles_rl" and not shield:
        assert ended > 0  # collisions happened and were handled like the PettingZoo face


def test_bad_actions_and_seeds_are_errors():
    vector = VectorAUVEnv(auv_marl.scenarios.make("consensus_rl"), 2)
    vector.reset([0, 1])
    with pytest.raises(ValueError, match="actions have shape"):
        vector.step(np.zeros((2, 5, 6)))
    with pytest.raises(ValueError, match="NaN"):
        vector.step(np.full((2, 5, 5), np.nan))
    with pytest.raises(ValueError, match="seeds"):
        vector.reset([0])
