"""RLlib on Ray: a local one-node Ray cluster, one PPO iteration of training/rllib_train.py
with 2 env runners on consensus_rl under the shield (joined with --address), and its
checkpoint run as the benchmark's `learned` rows and by training/evaluate.py."""

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import auv_marl
from auv_marl import jsonio
from auv_marl.cli import main as cli_main

pytest.importorskip("ray.rllib", reason="the rllib extra: pip install '.[rllib]'")
from auv_marl.integrations import rllib

ROOT = Path(__file__).resolve().parents[1]

pytestmark = [
    pytest.mark.filterwarnings("ignore::DeprecationWarning"),
    pytest.mark.filterwarnings("ignore::UserWarning"),
    pytest.mark.filterwarnings("ignore::ResourceWarning"),
]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """rllib_train.py's folder after one iteration, run as a user runs it (its own
    process) against a one-node Ray cluster it joins with --address."""
    from ray.cluster_utils import Cluster

    out = tmp_path_factory.mktemp("rllib")
    # 2 env runners and the driver's learner, one logical CPU each
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 3})
    try:
        argv = ["--scenario", "consensus_rl", "--shield", "--iterations", "1",
                "--num-env-runners", "2", "--train-batch-size", "400",
                "--minibatch-size", "80", "--epochs", "1", "--address", cluster.address,
                "--out", str(out)]  # fmt: skip
        done = subprocess.run(
            [sys.executable, str(ROOT / "training" / "rllib_train.py"), *argv],
            capture_output=True,
            text=True,
            timeout=600,
        )
    finally:
        cluster.shutdown()
    assert done.returncode == 0, done.stderr[-3000:]
    assert "iteration 1/1" in done.stdout
    return out


def test_one_iteration_with_two_env_runners_logs_the_env_metrics(trained):
    (row,) = jsonio.loads((trained / "progress.json").read_text())
    assert row["env_steps"] >= 400 and row["env_steps_per_s"] > 0
    assert row["iteration_seconds"] > 0 and row["rllib_sampling_timer_s"] > 0
    assert row["episodes"] >= 1  # 200-decision episodes: at least one ended
    for key in ("final_error", "mean_error", "collided", "broadcasts_per_agent_per_s",
                "shield_intervention_rate", "shield_fallbacks"):  # fmt: skip
        assert math.isfinite(row[f"auv_marl/{key}"]), key
    options = jsonio.loads((trained / "config.json").read_text())["options"]
    assert options["library"] == "rllib" and options["num_env_runners"] == 2
    assert rllib.module_path(trained / "checkpoint").is_dir()


def test_the_checkpoint_is_the_benchmarks_learned_policy(trained, tmp_path, capsys):
    checkpoint = trained / "checkpoint"
    out = tmp_path / "bench"
    argv = ["benchmark", "--suite", "quick", "--scenarios", "consensus_rl", "--seeds", "1",
            "--policies", "learned,learned_shield", "--checkpoint", str(checkpoint),
            "--workers", "1", "--no-progress", "--out", str(out)]  # fmt: skip
    assert cli_main(argv) == 0
    summary = jsonio.loads((out / "results.json").read_text())["summary"]
    assert {row["policy"] for row in summary} == {"learned", "learned_shield"}
    printed = capsys.readouterr().out
    assert "| learned_shield |" in printed


def test_the_checkpoint_acts_like_its_module_and_evaluate_runs_it(trained, capsys):
    from auv_marl.baselines.learned import Checkpoint
    from auv_marl.training import evaluate

    checkpoint = Checkpoint(trained / "checkpoint")
    env = auv_marl.parallel_env("consensus_rl")
    obs, _ = env.reset(seed=0)
    policy = checkpoint.policy(env)
    first, again = policy(obs), policy(obs)
    for agent in env.possible_agents:  # deterministic, within the action space
        assert np.array_equal(first[agent], again[agent])
        assert env.action_space(agent).contains(first[agent])
    result = evaluate.evaluate(str(trained / "checkpoint"), 1, None, None, 0, quiet=True)
    assert set(result) == {"learned", "expert"}
    assert "learned + shield" in capsys.readouterr().out  # trained shielded, evaluated so


def test_bad_settings_fail_before_ray_starts():
    with pytest.raises(ValueError, match=r"env_config keys \['sheild'\] are unknown"):
        rllib.ppo_config({"scenario": "consensus_rl", "sheild": True})
    with pytest.raises(auv_marl.scenarios.UnknownScenarioError):
        rllib.ppo_config(rllib.env_config("no_such_scenario"))
    with pytest.raises(ValueError, match="num_env_runners = -1 is invalid"):
        rllib.ppo_config(rllib.env_config("consensus_rl"), num_env_runners=-1)
    bound = r"minibatch_size = 200 is invalid: expected in \[1, train_batch_size / n_agents = 80\]"
    with pytest.raises(ValueError, match=bound):
        rllib.ppo_config(rllib.env_config("consensus_rl"), train_batch_size=400, minibatch_size=200)
    with pytest.raises(ValueError, match=r"EnvConfig fields \['max_tme'\] are unknown"):
        rllib.ppo_config(rllib.env_config("consensus_rl", overrides={"max_tme": 1.0}))


def test_an_rllib_checkpoint_folder_without_the_shared_module_is_refused(tmp_path):
    from auv_marl.baselines.learned import Checkpoint, CheckpointError

    folder = tmp_path / "checkpoint"
    folder.mkdir()
    (tmp_path / "config.json").write_text(
        jsonio.dumps(
            {
                "options": {"library": "rllib", "algo": "ppo", "comm_mode": "event"},
                "observation_version": auv_marl.observations.OBSERVATION_VERSION,
            }
        )
    )
    checkpoint = Checkpoint(folder)
    with pytest.raises(CheckpointError, match="no module 'shared'"):
        _ = checkpoint.model
    (tmp_path / "config.json").write_text(
        jsonio.dumps(
            {
                "options": {"algo": "ppo", "comm_mode": "event"},
                "observation_version": auv_marl.observations.OBSERVATION_VERSION,
            }
        )
    )
    with pytest.raises(CheckpointError, match="an SB3 checkpoint is a file"):
        Checkpoint(folder)


def test_an_address_without_a_ray_head_is_an_error_not_a_wait(tmp_path, capsys):
    from auv_marl.training import rllib_train

    out = tmp_path / "run"
    assert rllib_train.main(["--address", "127.0.0.1:1", "--out", str(out)]) == 2
    assert "--address 127.0.0.1:1: no Ray head answers there" in capsys.readouterr().err
    assert not out.exists()  # nothing written
    assert rllib_train.main(["--address", "nohostport", "--out", str(out)]) == 2
    assert "expected HOST:PORT" in capsys.readouterr().err
