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


@pytest.mark.filterwarnings("ignore:PettingZoo in TorchRL is tested")
def test_make_env_applies_the_comm_mode_and_overrides_and_refuses_unknown_fields():
    from auv_marl.integrations.torchrl import GROUP, make_env

    env = make_env("consensus_rl", comm_mode="learned", shield=True, seed=3, max_time=2.0)
    assert env.group_map == {GROUP: [f"auv_{i}" for i in range(1, 6)]}
    assert env.full_action_spec[GROUP, "action"].shape[-1] == 6  # the broadcast request
    assert "shield_status" in env.observation_spec[GROUP, "info"]
    with pytest.raises(ValueError, match=r"EnvConfig fields \['max_tme'\] are unknown"):
        make_env("consensus_rl", max_tme=2.0)
    with pytest.raises(auv_marl.scenarios.UnknownScenarioError, match="no_such_scenario"):
        make_env("no_such_scenario")


@pytest.mark.filterwarnings("ignore:PettingZoo in TorchRL is tested")
@pytest.mark.filterwarnings("ignore::UserWarning")
def test_the_torchrl_mappo_example_trains_and_writes_its_results(tmp_path, capsys):
    """training/torchrl_mappo.py: two collect-and-update iterations under the shield,
    metrics per iteration, and an actor that loads back and acts within the bounds."""
    import math

    import torch

    from auv_marl.jsonio import loads
    from auv_marl.training import torchrl_mappo

    argv = ["--iterations", "2", "--frames-per-batch", "200", "--minibatch-size", "100",
            "--epochs", "1", "--shield", "--no-progress", "--out", str(tmp_path)]  # fmt: skip
    assert torchrl_mappo.main(argv) == 0
    assert "2 iterations, 400 frames" in capsys.readouterr().out
    from auv_marl.runs import read_manifest

    assert {"metrics.json", "policy.pt"} <= set(read_manifest(tmp_path)["files"])
    assert torchrl_mappo.main(argv) == 2  # a run folder: not written over silently
    assert "is not empty" in capsys.readouterr().err
    history = loads((tmp_path / "metrics.json").read_text())
    assert [row["iteration"] for row in history] == [0, 1]
    for row in history:
        for key in ("reward_per_agent_step", "position_error", "loss_objective", "loss_critic"):
            assert math.isfinite(row[key]), (key, row)
    options = torchrl_mappo.MappoOptions(shield=True)
    env, actor, _ = torchrl_mappo.build(options)
    actor.load_state_dict(torch.load(tmp_path / "policy.pt"))
    acted = actor(env.reset())
    action = acted["auv", "action"]
    assert action.shape == (5, 5) and bool((action.abs() <= 1.0 + 1e-6).all())
    with pytest.raises(ValueError, match="minibatch_size = 500 is invalid"):
        torchrl_mappo.MappoOptions(frames_per_batch=200, minibatch_size=500)
    assert torchrl_mappo.main(["--iterations", "0", "--no-progress"]) == 2
    assert "iterations = 0 is invalid" in capsys.readouterr().err
