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


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_the_torchrl_mappo_recipe_trains_and_writes_a_loadable_policy(tmp_path, capsys):
    """training/torchrl_mappo.py: two collect-and-update iterations under the shield, in
    learned communication; metrics and evaluations per iteration, and an actor the
    benchmark's loader acts with (the smoke run of the recipe)."""
    import math

    from auv_marl.baselines.learned import Checkpoint
    from auv_marl.jsonio import loads
    from auv_marl.runs import read_manifest
    from auv_marl.training import torchrl_mappo

    argv = ["--scenario", "obstacles_rl_v1", "--curriculum", "consensus_rl_v1:400",
            "--timesteps", "1000", "--envs", "2",
            "--steps-per-env", "20", "--minibatch-size", "20", "--epochs", "1", "--shield",
            "--comm-mode", "learned", "--eval-freq", "200", "--eval-episodes", "1",
            "--no-progress", "--out", str(tmp_path)]  # fmt: skip
    assert torchrl_mappo.main(argv) == 0
    assert "1000 agent-steps: final team error" in capsys.readouterr().out
    files = set(read_manifest(tmp_path)["files"])
    assert {"metrics.json", "policy.pt", "config.json", "evaluations.json"} <= files
    assert "learning_curve.png" in files
    assert torchrl_mappo.main(argv) == 2  # a run folder: not written over silently
    assert "is not empty" in capsys.readouterr().err
    history = loads((tmp_path / "metrics.json").read_text())
    assert [row["iteration"] for row in history] == [0, 1, 2, 3, 4]  # 200 agent-steps each
    for row in history:
        for key in ("reward_per_agent_step", "loss_objective", "loss_critic", "kl_approx"):
            assert math.isfinite(row[key]), (key, row)
    evaluations = loads((tmp_path / "evaluations.json").read_text())
    assert [row["timesteps"] for row in evaluations] == [200, 400, 600, 800, 1000]
    config = loads((tmp_path / "config.json").read_text())
    assert config["options"]["library"] == "torchrl" and config["options"]["algo"] == "mappo"
    checkpoint = Checkpoint(tmp_path / "policy.pt")
    env = auv_marl.parallel_env(
        config=checkpoint.configure(auv_marl.scenarios.make("obstacles_rl_v1"))
    )
    observations, _ = env.reset(seed=0)
    actions = checkpoint.policy(env)(observations)
    assert all(a.shape == (6,) and (abs(a) <= 1.0 + 1e-6).all() for a in actions.values())
    with pytest.raises(ValueError, match="minibatch_size = 500 is invalid"):
        torchrl_mappo.MappoOptions(envs=2, steps_per_env=100, minibatch_size=500)
    assert torchrl_mappo.main(["--timesteps", "0", "--no-progress"]) == 2
    assert "timesteps = 0 is invalid" in capsys.readouterr().err


@pytest.mark.parametrize("frame", ["world", "heading"])
def test_the_vector_env_is_the_pettingzoo_face_batched(frame):
    """make_vector_env: specs check, and env b equals a PettingZoo env reset with seed
    s + b, step for step, through an episode's end and the partial reset after it."""
    import numpy as np
    import torch

    from auv_marl.integrations.torchrl import GROUP, make_vector_env
    from auv_marl.observations import HeadingFrame, build_state

    env = make_vector_env("obstacles_rl_v1", 2, seed=7, frame=frame, max_time=1.5)
    check_env_specs(env, seed=7)
    env = make_vector_env("obstacles_rl_v1", 2, seed=7, frame=frame, max_time=1.5)
    faces = [auv_marl.parallel_env(config=env.config) for _ in range(2)]
    observed = [face.reset(seed=7 + b)[0] for b, face in enumerate(faces)]
    heading = HeadingFrame(faces[0].observation_layout)
    rng = np.random.default_rng(0)
    state = env.reset()
    for _ in range(20):  # 15 decisions an episode: one reset on the way
        actions = rng.uniform(-1, 1, (2, 5, 5)).astype(np.float32)
        state.set((GROUP, "action"), torch.as_tensor(actions))
        result = env.step(state)
        for b, face in enumerate(faces):
            world = np.stack([observed[b][a] for a in face.possible_agents])
            acted = actions[b] if frame == "world" else heading.to_world(actions[b], world)
            observed[b], rewards, _, truncations, _ = face.step(
                dict(zip(face.possible_agents, acted, strict=True))
            )
            stacked = np.stack([observed[b][a] for a in face.possible_agents])
            seen = stacked if frame == "world" else heading.observe(stacked)
            np.testing.assert_allclose(result["next", GROUP, "observation"][b], seen, atol=1e-6)
            np.testing.assert_allclose(
                result["next", GROUP, "reward"][b, :, 0], list(rewards.values()), rtol=1e-6
            )
            np.testing.assert_allclose(
                result["next", "state"][b],
                build_state(face.simulation, face.observation_layout)[0],
                atol=1e-6,
            )
            assert bool(result["next", "done"][b]) == truncations["auv_1"]
            if not face.agents:
                observed[b] = face.reset()[0]  # continues env b's generator, as the core
        state = env.step_mdp(result)
        done = result["next", "done"]
        if done.any():
            state = env.reset(state.set("_reset", done))


def test_make_vector_env_refuses_bad_arguments():
    from auv_marl.integrations.torchrl import make_vector_env

    with pytest.raises(ValueError, match="num_envs = 0 is invalid"):
        make_vector_env("consensus_rl_v1", 0)
    with pytest.raises(ValueError, match="frame = 'body' is invalid"):
        make_vector_env("consensus_rl_v1", 2, frame="body")
    with pytest.raises(auv_marl.scenarios.UnknownScenarioError, match="no_such"):
        make_vector_env("no_such", 2)
