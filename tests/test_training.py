"""SB3 training: the VecEnv adapter, train.py and evaluate.py as a user calls them."""

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecCheckNan

import auv_marl
from auv_marl import jsonio
from auv_marl.observations import HeadingFrame
from auv_marl.training.common import build_config
from auv_marl.training.sb3_env import AUVVecEnv

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--copies", "1", "--n-steps", "40", "--batch-size", "40", "--eval-episodes", "1"]
"""A tiny budget: one env copy, 40-step rollouts, one evaluation episode."""
SHORT = auv_marl.scenarios.make("consensus_rl", max_time=2.0)  # 20 decisions an episode


def _rollout(seed: int, steps: int = 45) -> tuple[np.ndarray, np.ndarray]:
    env = AUVVecEnv(SHORT, copies=2)
    env.seed(seed)
    obs = [env.reset()]
    rewards = []
    rng = np.random.default_rng(1)
    for _ in range(steps):
        o, r, _, _ = env.step(rng.uniform(-1, 1, (env.num_envs, 5)).astype(np.float32))
        obs.append(o)
        rewards.append(r)
    return np.array(obs), np.array(rewards)


def test_same_seed_same_rollout_and_different_seeds_differ():
    a, ra = _rollout(3)
    b, rb = _rollout(3)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(ra, rb)
    c, _ = _rollout(4)
    assert not np.allclose(a[0], c[0])


def _stacked(observations: dict) -> np.ndarray:
    return np.stack([observations[f"auv_{i + 1}"] for i in range(len(observations))])


def test_the_heading_frame_vec_env_is_the_world_env_seen_turned():
    # 0.5 s episodes: 12 decisions cross two auto-resets (terminal observations in the frame)
    config = dataclasses.replace(build_config("obstacles_rl", "learned", None), max_time=0.5)
    framed, world = AUVVecEnv(config, copies=2, frame="heading"), AUVVecEnv(config, copies=2)
    assert framed.action_space.high[:2] == pytest.approx([np.sqrt(2.0)] * 2)
    assert framed.action_space.high[2:] == pytest.approx([1.0] * 4)
    heading = HeadingFrame(world.vector.layout)
    framed.seed(3)
    world.seed(3)
    seen, obs = framed.reset(), world.reset()
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(12):
        np.testing.assert_allclose(seen, heading.observe(obs), atol=1e-6)
        action = rng.uniform(-1, 1, size=(framed.num_envs, 6)).astype(np.float32)
        seen, r1, done, infos = framed.step(action)
        obs, r2, _, world_infos = world.step(heading.to_world(action, obs))
        np.testing.assert_allclose(r1, r2, rtol=1e-6)
        for slot in np.flatnonzero(done):
            ends += 1
            np.testing.assert_allclose(
                infos[slot]["terminal_observation"],
                heading.observe(world_infos[slot]["terminal_observation"]),
                atol=1e-6,
            )
    assert ends == 2 * framed.num_envs
    with pytest.raises(ValueError, match="frame = 'body'"):
        AUVVecEnv(config, frame="body")


def test_slots_are_copy_major_and_stable():
    env = AUVVecEnv(SHORT, copies=2)
    env.seed(0)
    obs = env.reset()
    assert env.num_envs == 10 and obs.shape == (10, env.observation_space.shape[0])
    for copy in range(2):  # copy c resets with seed + c, as a PettingZoo env would
        single, _ = auv_marl.parallel_env(config=SHORT).reset(seed=copy)
        np.testing.assert_array_equal(obs[copy * 5 : (copy + 1) * 5], _stacked(single))


def test_auto_reset_gives_terminal_observations():
    env = AUVVecEnv(SHORT, copies=1)
    env.seed(0)
    env.reset()
    single = auv_marl.parallel_env(config=SHORT)
    single.reset(seed=0)
    zeros = np.zeros((5, 5), dtype=np.float32)
    for step in range(1, 21):
        obs, _, dones, infos = env.step(zeros)
        expected, *_ = single.step({f"auv_{i + 1}": zeros[i] for i in range(5)})
        assert dones.all() == (step == 20) and dones.any() == (step == 20)
    assert all(info["TimeLimit.truncated"] for info in infos)
    terminal = np.stack([info["terminal_observation"] for info in infos])
    np.testing.assert_array_equal(terminal, _stacked(expected))  # the episode's last ...
    first, _ = single.reset()  # ... and the next episode's first, from the same generator
    np.testing.assert_array_equal(obs, _stacked(first))


def test_passes_sb3_checks_and_trains_with_a_seed():
    env = VecCheckNan(AUVVecEnv(SHORT, copies=1, shield=True), raise_exception=True)
    model = PPO("MlpPolicy", env, seed=0, n_steps=16, batch_size=40, n_epochs=1)
    model.learn(160)  # SuperSuit's ConcatVecEnv fails here: no seed()
    assert model.num_timesteps >= 160
    with pytest.raises(ValueError, match="actions have shape"):
        env.step(np.zeros((3, 5), dtype=np.float32))
    with pytest.raises(ValueError, match="copies"):
        AUVVecEnv(SHORT, copies=0)


def _run(script: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(ROOT / "training" / script), *args],
        capture_output=True,
        text=True,
        timeout=600,
    )


@pytest.mark.parametrize(
    ("algo", "mode", "shield"),
    [
        ("ppo", "event", False),
        ("ppo", "learned", True),
        ("sac", "event", True),
        ("sac", "learned", False),
    ],
)
def test_train_save_load_evaluate(tmp_path, algo, mode, shield):
    out = tmp_path / f"{algo}_{mode}"
    train = _run(
        "train.py",
        "--algo",
        algo,
        "--scenario",
        "obstacles_rl",
        "--total-timesteps",
        "200",
        "--comm-mode",
        mode,
        "--shield" if shield else "--no-shield",
        *TINY,
        "--eval-freq",
        "100",
        "--seed",
        "0",
        "--out",
        str(out),
        "--no-progress",
    )
    assert train.returncode == 0, train.stderr
    assert (out / "model.zip").is_file()
    options = jsonio.loads((out / "config.json").read_text())["options"]
    assert options["algo"] == algo and options["comm_mode"] == mode and options["shield"] is shield
    history = jsonio.loads((out / "evaluations.json").read_text())
    assert history and {"mean_error", "collided", "broadcasts_per_agent_per_s"} <= set(history[0])
    assert (out / "learning_curve.png").is_file() and any((out / "tb").rglob("events*"))
    evaluate = _run(
        "evaluate.py", str(out / "model.zip"), "--episodes", "1", "--json", str(out / "e.json")
    )
    assert evaluate.returncode == 0, evaluate.stderr
    assert "| collision rate |" in evaluate.stdout and "expert" in evaluate.stdout
    summary = jsonio.loads((out / "e.json").read_text())
    assert summary["expert"]["collided"] == 0.0
    if shield:
        assert summary["learned"]["collided"] == 0.0


def test_resume_and_video(tmp_path):
    out = tmp_path / "first"
    args = [
        "--scenario",
        "consensus_rl",
        *TINY,
        "--no-progress",
        "--checkpoint-freq",
        "100",
    ]
    assert _run("train.py", "--total-timesteps", "200", "--out", str(out), *args).returncode == 0
    # without --eval-freq the learning curve has EVAL_POINTS points, however short the run
    history = jsonio.loads((out / "evaluations.json").read_text())
    assert len(history) == 20 and history[-1]["timesteps"] >= 200
    checkpoint = sorted((out / "checkpoints").glob("*.zip"))[-1]
    resumed = _run(
        "train.py",
        "--total-timesteps",
        "200",
        "--out",
        str(tmp_path / "second"),
        "--resume",
        str(checkpoint),
        *args,
    )
    assert resumed.returncode == 0, resumed.stderr
    video = tmp_path / "episode.gif"
    done = _run(
        "evaluate.py",
        str(tmp_path / "second" / "model.zip"),
        "--episodes",
        "1",
        "--video",
        str(video),
    )
    assert done.returncode == 0, done.stderr
    assert video.stat().st_size > 10_000
    from PIL import Image

    with Image.open(video) as gif:  # (the frames' sizes: test_figures.py's rendered frames)
        assert gif.n_frames > 2


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--algo", "dqn"], "--algo 'dqn'"),
        (["--scenario", "nowhere"], "--scenario 'nowhere' is unknown"),
        (["--total-timesteps", "0"], "--total-timesteps 0"),
        (["--total-timesteps", "-5"], "--total-timesteps -5"),
        (["--comm-mode", "radio"], "--comm-mode 'radio'"),
        (["--resume", "missing.zip"], "no such checkpoint"),
        (["--frame", "body"], "--frame 'body' is invalid"),
    ],
)
def test_bad_training_options_are_clear_errors(args, needle):
    done = _run("train.py", *args, "--out", "/tmp/never", "--no-progress")
    assert done.returncode == 2
    assert needle in done.stderr


def test_missing_model_is_a_clear_error(tmp_path):
    done = _run("evaluate.py", str(tmp_path / "none.zip"))
    assert done.returncode == 2 and "no such file" in done.stderr


def test_build_config_applies_mode_and_interval():
    config = build_config("obstacles_rl", "learned", 5)
    assert config.comms.mode == "learned" and config.decision_interval == 5
    with pytest.raises(ValueError, match="comm_mode"):
        build_config("obstacles_rl", "radio", None)


def test_config_files_resolve_with_the_flags_winning(tmp_path):
    from auv_marl.training.train import TrainOptions

    path = tmp_path / "run.toml"
    path.write_text(
        "[algo]\nn_steps = 64\nbatch_size = 32\ngae_lambda = 0.9\n"
        "[policy]\nnet_arch = [32, 32]\n[reward]\nshield_correction = 2.0\n"
    )
    settings = TrainOptions(config=str(path), batch_size=16).settings()
    assert settings["algo"] == {"n_steps": 64, "batch_size": 16, "gae_lambda": 0.9}
    assert settings["policy"] == {"net_arch": [32, 32]}
    assert settings["reward"] == {"shield_correction": 2.0}
    assert TrainOptions().settings()["algo"] == {"n_steps": 512, "batch_size": 256}
    # every shipped file is valid for its algorithm
    for algo in ("ppo", "sac"):
        shipped = Path(__file__).resolve().parents[1] / "training" / "configs" / f"{algo}.toml"
        assert TrainOptions(algo=algo, config=str(shipped)).settings()["reward"]


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("[algo\n", "not valid TOML"),
        ("[optimiser]\nlr = 1\n", "unknown tables ['optimiser']"),
        ("algo = 3\n", "[algo] must be a table"),
        ("[reward]\nbroadcats = 0.1\n", "reward settings ['broadcats'] are unknown"),
        ("[reward]\nbroadcast = -1.0\n", "RewardConfig.broadcast = -1.0 is invalid"),
        ("[algo]\nlearning_rat = 0.1\n", "learning_rat"),
    ],
)
def test_bad_config_files_are_clear_errors(tmp_path, text, needle):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    done = _run(
        "train.py",
        "--config",
        str(path),
        "--scenario",
        "consensus_rl",
        "--total-timesteps",
        "40",
        *TINY,
        "--out",
        str(tmp_path / "out"),
        "--no-progress",
    )
    assert done.returncode == 2, done.stderr
    assert needle in done.stderr


def test_init_and_resume_refuse_a_model_of_another_observation_layout(tmp_path):
    from auv_marl.observations import OBSERVATION_VERSION
    from auv_marl.training.train import TrainOptions

    defaults = TrainOptions()
    model = tmp_path / "model.zip"
    model.write_bytes(b"options are checked before the model is read")
    options = {"algo": "ppo", "comm_mode": defaults.comm_mode, "frame": defaults.frame}
    config = tmp_path / "config.json"
    config.write_text(json.dumps({"options": options}))  # no version: the first layout
    for flag in ("init", "resume"):
        with pytest.raises(ValueError, match=f"--{flag} .* observation layout v1; this auv"):
            TrainOptions(**{flag: str(model)})
    newer = {"options": options, "observation_version": OBSERVATION_VERSION + 1}
    config.write_text(json.dumps(newer))
    with pytest.raises(ValueError, match=f"layout v{OBSERVATION_VERSION + 1}; this auv"):
        TrainOptions(init=str(model))
    current = {"options": options, "observation_version": OBSERVATION_VERSION}
    config.write_text(json.dumps({**current, "observation_slot_order": "distance"}))
    with pytest.raises(ValueError, match="obstacle slots ordered by distance; this run"):
        TrainOptions(resume=str(model))
    config.write_text(json.dumps({**current, "observation_slot_order": "barrier"}))
    assert TrainOptions(resume=str(model)).resume == str(model)


def test_a_training_run_folder_is_refused_when_not_empty_and_an_interrupted_one_is_marked(
    tmp_path, monkeypatch, capsys
):
    """train.py writes model.zip and config.json together, after training; an interrupted
    run leaves no config that a reader could pair with an older model, its manifest says
    interrupted, and the benchmark's loader refuses the folder."""
    from stable_baselines3 import PPO

    from auv_marl.baselines.learned import Checkpoint, CheckpointError
    from auv_marl.training import train as train_script

    out = tmp_path / "run"
    argv = ["--scenario", "consensus_rl", "--total-timesteps", "200", *TINY, "--no-progress",
            "--eval-freq", "200", "--out", str(out)]  # fmt: skip
    assert train_script.main(argv) == 0
    manifest = jsonio.loads((out / "manifest.json").read_text())
    assert manifest["status"] == "complete"
    assert {"model.zip", "config.json", "checkpoints"} <= set(manifest["files"])
    Checkpoint(out / "model.zip")  # a complete run: taken
    capsys.readouterr()
    assert train_script.main(argv) == 2
    assert "is not empty" in capsys.readouterr().err

    def interrupted(self, *args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(PPO, "learn", interrupted)
    assert train_script.main([*argv, "--overwrite"]) == 130
    err = capsys.readouterr().err
    assert "train.py: interrupted" in err
    # (interrupted before its first checkpoint: none is named)
    assert "it saved no checkpoint yet" in err and "checkpoints/" not in err
    assert jsonio.loads((out / "manifest.json").read_text())["status"] == "interrupted"
    assert not (out / "model.zip").exists() and not (out / "config.json").exists()
    (out / "config.json").write_text((out / "checkpoints" / "config.json").read_text())
    (out / "model.zip").write_bytes(b"as if left by hand")
    with pytest.raises(CheckpointError, match="its run is interrupted"):
        Checkpoint(out / "model.zip")


def test_the_interrupt_note_names_the_latest_checkpoint(tmp_path):
    from auv_marl.training.train import TrainOptions, interrupted_note

    options = TrainOptions(out=str(tmp_path))
    assert "it saved no checkpoint yet" in interrupted_note(options)
    (tmp_path / "checkpoints").mkdir()
    for steps in (2000, 10000, 4000):
        (tmp_path / "checkpoints" / f"model_{steps}_steps.zip").write_bytes(b"")
    note = interrupted_note(options)
    assert note.endswith(f"{tmp_path / 'checkpoints' / 'model_10000_steps.zip'} (--resume it)")


def test_the_ppo_scratch_recipe_runs_one_iteration_on_each_task(tmp_path):
    """The smoke run of docs/training.md's SB3 recipe: ppo_scratch.toml on the v1 tasks
    (the obstacle task shielded, in learned communication), one rollout and update each;
    its config.json shows no teacher, no imitation and no init."""
    for scenario, extra in (
        ("consensus_rl_v1", []),
        ("obstacles_rl_v1", ["--shield", "--comm-mode", "learned",
                             "--curriculum", "consensus_rl_v1:100"]),
    ):  # fmt: skip
        out = tmp_path / scenario
        train = _run(
            "train.py", "--algo", "ppo",
            "--config", str(ROOT / "training/configs/ppo_scratch.toml"),
            "--scenario", scenario, *extra, "--total-timesteps", "200", "--n-steps", "10",
            "--batch-size", "50", "--copies", "2", "--eval-episodes", "1", "--seed", "0",
            "--out", str(out), "--no-progress",
        )  # fmt: skip
        assert train.returncode == 0, train.stderr
        written = jsonio.loads((out / "config.json").read_text())
        assert written["options"]["init"] is None and "imitation" not in written
        assert written["options"]["scenario"] == scenario
        assert "form='bounded'" in written["env_config"]
        history = jsonio.loads((out / "evaluations.json").read_text())
        assert history[-1]["timesteps"] >= 200  # (a curriculum's stage counts in the total)


@pytest.mark.parametrize(
    ("curriculum", "needle"),
    [
        ("consensus_rl_v1", "expected SCENARIO:STEPS"),
        ("consensus_rl_v1:0", "STEPS = 0 is invalid"),
        ("consensus_rl_v1:500", "STEPS = 500 is invalid"),
        ("atlantis:100", "atlantis"),
        ("swarm_rl:100", "the same spaces"),
    ],
)
def test_bad_curricula_are_clear_errors(curriculum, needle):
    from auv_marl.training.train import TrainOptions

    with pytest.raises((ValueError, KeyError), match=needle):
        TrainOptions(scenario="obstacles_rl_v1", total_timesteps=500, curriculum=curriculum)
