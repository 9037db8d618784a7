"""TorchRL takes the PettingZoo face as it is: its ``PettingZooWrapper`` builds specs
from the flat infos (auv_marl.infos), ``check_env_specs`` passes and a 50-step rollout
runs, for every scenario in its own communication mode and shielded in learned mode."""

import dataclasses

import pytest

import auv_marl
from auv_marl.infos import BASE_KEYS, SHIELD_KEYS

torchrl = pytest.importorskip("torchrl", reason="the torchrl extra: pip install '.[torchrl]'")
from torchrl.envs.libs.pettingzoo import PettingZooWrapper  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402


@pytest.mark.filterwarnings("ignore:PettingZoo in TorchRL is tested")
@pytest.mark.parametrize("scenario", auv_marl.scenarios.names())
@pytest.mark.parametrize("shielded", [False, True], ids=["own_mode", "shielded_learned"])
def test_torchrl_wraps_checks_and_rolls_out_every_scenario(scenario, shielded):
    config = auv_marl.scenarios.make(scenario)
    if shielded:
        config = dataclasses.replace(
            config, comms=dataclasses.replace(config.comms, mode="learned")
        )
    env = PettingZooWrapper(
        env=auv_marl.parallel_env(config=config, shield=shielded), return_state=True, seed=0
    )
    check_env_specs(env, seed=0)
    rollout = env.rollout(50, break_when_any_done=False)
    assert rollout.batch_size[0] == 50
    (group,) = env.group_map  # one group: every AUV shares the specs
    info = rollout["next", group, "info"]
    keys = BASE_KEYS + (SHIELD_KEYS if shielded else ())
    assert set(info.keys()) == set(keys)
    n = config.n_agents
    assert rollout["next", group, "reward"].shape == (50, n, 1)
    action_dim = 6 if config.comms.mode == "learned" else 5  # the broadcast component
    assert rollout[group, "action"].shape == (50, n, action_dim)
    assert rollout["state"].shape[0] == 50
