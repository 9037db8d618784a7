"""The infos contract (auv_marl.infos): flat, numeric, the same keys for every agent at
reset and at every step, in every scenario, communication mode and under the shield;
the helpers give back the reward terms and the status names."""

import dataclasses
import math

import numpy as np
import pytest

import auv_marl
from auv_marl.config import COMM_MODES
from auv_marl.infos import (
    BASE_KEYS,
    REWARD_KEYS,
    SHIELD_KEYS,
    SHIELD_STATUS_CODES,
    reward_terms,
    shield_status_name,
)
from auv_marl.policies import NominalIETPolicy
from auv_marl.rewards import TERMS
from auv_marl.wrappers import CBFShield


def _check(infos, keys):
    for info in infos.values():
        assert tuple(info) == keys
        for key, value in info.items():
            assert type(value) in (bool, int, float), (key, type(value))


@pytest.mark.parametrize("scenario", auv_marl.scenarios.names())
def test_every_scenario_s_infos_are_flat_numbers_with_the_same_keys(scenario):
    """20 steps of every scenario in every communication mode, unshielded and shielded
    both ways (in the core, and the wrapper): the keys never change and every value is
    a bool, int or float."""
    config = auv_marl.scenarios.make(scenario)
    for mode in COMM_MODES:
        for shield in ("none", "core", "wrapper"):
            cfg = dataclasses.replace(config, comms=dataclasses.replace(config.comms, mode=mode))
            env = auv_marl.parallel_env(config=cfg, shield=shield == "core")
            if shield == "wrapper":
                env = CBFShield(env)
            keys = BASE_KEYS + (SHIELD_KEYS if shield != "none" else ())
            _, infos = env.reset(seed=0)
            _check(infos, keys)
            for agent in env.agents:
                env.action_space(agent).seed(0)
            for _ in range(20):
                actions = {a: env.action_space(a).sample() for a in env.agents}
                infos = env.step(actions)[4]
                _check(infos, keys)
                if not env.agents:
                    break


def test_the_keys_hold_through_a_collision_a_reset_and_the_aec_face():
    """The nominal controller (no filter) collides on `paper`: the last step's infos and
    the next reset's have the same keys; the AEC face's infos too."""
    env = auv_marl.parallel_env("paper")
    policy = NominalIETPolicy(env)
    obs, infos = env.reset(seed=0)
    collided = False
    while env.agents:
        obs, _, terminated, _, infos = env.step(policy(obs))
        _check(infos, BASE_KEYS)
        collided = collided or any(info["collision"] for info in infos.values())
    assert collided and any(terminated.values())
    _, infos = env.reset(seed=1)
    _check(infos, BASE_KEYS)
    aec = auv_marl.env("obstacles_rl", shield=True)
    aec.reset(seed=0)
    for agent in aec.agent_iter(max_iter=30):
        _check({agent: aec.infos[agent]}, BASE_KEYS + SHIELD_KEYS)
        aec.step(None if aec.terminations[agent] or aec.truncations[agent] else
                 aec.action_space(agent).sample())  # fmt: skip


def test_the_reward_keys_sum_to_the_reward_and_the_helpers_give_the_old_forms():
    env = auv_marl.parallel_env("obstacles_rl", shield=True)
    _, infos = env.reset(seed=1)
    assert all(info[key] == 0.0 for info in infos.values() for key in REWARD_KEYS)
    assert all(shield_status_name(info["shield_status"]) == "passthrough" for info in
               infos.values())  # fmt: skip
    for _ in range(5):
        actions = {a: np.ones(env.action_space(a).shape, np.float32) for a in env.agents}
        _, rewards, _, _, infos = env.step(actions)
        for agent, info in infos.items():
            terms = reward_terms(info)
            assert tuple(terms) == TERMS
            assert math.isclose(sum(terms.values()), rewards[agent], rel_tol=1e-9, abs_tol=1e-9)
    assert [shield_status_name(code) for code in SHIELD_STATUS_CODES] == [
        "passthrough",
        "solved",
        "relaxed",
        "fallback",
    ]


@pytest.mark.parametrize("code", [-1, 4, True, 1.0, "solved", None])
def test_an_unknown_status_code_is_a_clear_error(code):
    with pytest.raises(ValueError, match="shield_status"):
        shield_status_name(code)
    assert shield_status_name(np.int64(3)) == "fallback"
