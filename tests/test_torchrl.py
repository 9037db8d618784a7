"""TorchRL takes the PettingZoo face as it is: its ``PettingZooWrapper`` builds specs
from the flat infos (auv_marl.infos), ``check_env_specs`` passes and a 50-step rollout
runs through the end of an episode and the reset after it, for every scenario, in event
and learned communication, unshielded and shielded."""

import dataclasses

import pytest

import auv_marl
from auv_marl.infos import BASE_KEYS, SHIELD_KEYS

torchrl = pytest.importorskip("torchrl", reason="the torchrl extra: pip install '.[torchrl]'")
from torchrl.envs.libs.pettingzoo import PettingZooWrapper  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402


@pytest.mark.filterwarnings("ignore:PettingZoo in TorchRL is tested")
@pytest.mark.parametrize("scenario", auv_marl.scenarios.names())
@pytest.mark.parametrize("mode", ["event", "learned"])
@pytest.mark.parametrize("shielded", [False, True], ids=["plain", "shielded"])
def test_torchrl_wraps_checks_and_rolls_out_every_scenario(scenario, mode, shielded):
    config = auv_marl.scenarios.make(scenario)
    decision = config.dynamics.dt * config.decision_interval
    config = dataclasses.replace(
        config,
        comms=dataclasses.replace(config.comms, mode=mode),
        max_time=30 * decision,  # 30 decisions: the rollout passes an episode's end
    )
    env = PettingZooWrapper(
        env=auv_marl.parallel_env(config=config, shield=shielded), return_state=True, seed=0
    )
    check_env_specs(env, seed=0)
    rollout = env.rollout(50, break_when_any_done=False)
    (group,) = env.group_map  # one group: every AUV shares the specs
    keys = BASE_KEYS + (SHIELD_KEYS if shielded else ())
    assert set(rollout["next", group, "info"].keys()) == set(keys)
    n = config.n_agents
    assert rollout["next", group, "reward"].shape == (50, n, 1)
    assert rollout[group, "action"].shape == (50, n, 6 if mode == "learned" else 5)
    done = rollout["next", "done"].squeeze(-1)
    assert done.any() and not done.all()  # an episode ended, and the next one ran
    time = rollout["next", group, "info", "time"][:, 0]
    first = int(done.nonzero()[0])
    assert time[first + 1] < time[first]  # the clock restarted: reset after the end
