"""auv-marl as a BenchMARL task: a task per scenario, its config checked, and one MAPPO
iteration of a BenchMARL experiment on a shielded, learned-communication task."""

import math

import pytest

import auv_marl

pytest.importorskip("benchmarl", reason="the benchmarl extra: pip install '.[benchmarl]'")
from benchmarl.algorithms import MappoConfig
from benchmarl.experiment import Experiment, ExperimentConfig
from benchmarl.models.mlp import MlpConfig

from auv_marl.integrations.benchmarl import DEFAULT_CONFIG, AUVTask, task


def test_one_task_per_built_in_scenario_and_a_task_for_any_registered_one():
    built_in = [
        name
        for name, (factory, _) in auv_marl.scenarios._REGISTRY.items()
        if factory.__module__ == "auv_marl.scenarios"
    ]
    assert [member.name.lower() for member in AUVTask] == built_in
    paper = AUVTask.PAPER.get_task()
    assert paper.config == DEFAULT_CONFIG and paper.scenario == "paper"
    auv_marl.scenarios.register(
        "Tiny_Open_Water",
        lambda: auv_marl.scenarios.make("consensus_rl", max_time=1.0),
        "a user's scenario",
    )
    try:
        mine = task("Tiny_Open_Water", {"shield": True})
        env = mine.get_env_fun(1, True, 0, "cpu")()
        assert mine.scenario == "Tiny_Open_Water" and mine.max_steps(env) == 10
        assert "shield_status" in env.observation_spec["auv", "info"]
    finally:
        del auv_marl.scenarios._REGISTRY["Tiny_Open_Water"]


def test_a_task_refuses_unknown_keys_and_discrete_actions():
    with pytest.raises(ValueError, match=r"task config keys \['sheild'\] are unknown"):
        AUVTask.CONSENSUS_RL.get_task({"sheild": True})
    with pytest.raises(ValueError, match=r"EnvConfig fields \['max_tme'\] are unknown"):
        AUVTask.CONSENSUS_RL.get_task({"overrides": {"max_tme": 5.0}})
    with pytest.raises(ValueError, match=r"CommsConfig.mode = 'telepathy' is invalid"):
        AUVTask.CONSENSUS_RL.get_task({"comm_mode": "telepathy"})
    coarse = AUVTask.CONSENSUS_RL.get_task({"overrides": {"decision_interval": 20}})
    assert coarse.max_steps(None) == 100  # 20 s of 0.2 s decisions
    task = AUVTask.CONSENSUS_RL.get_task({"shield": True})
    with pytest.raises(ValueError, match="continuous_actions = False"):
        task.get_env_fun(1, False, 0, "cpu")


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.filterwarnings("ignore::DeprecationWarning")
def test_one_mappo_iteration_of_a_benchmarl_experiment(tmp_path):
    config = ExperimentConfig.get_from_yaml()
    config.max_n_iters = 1
    config.on_policy_collected_frames_per_batch = 200
    config.on_policy_n_envs_per_worker = 1
    config.on_policy_n_minibatch_iters = 1
    config.on_policy_minibatch_size = 100
    config.evaluation = False
    config.render = False
    config.loggers = []
    config.checkpoint_interval = 0
    config.create_json = False
    config.save_folder = str(tmp_path)
    config.sampling_device = config.train_device = "cpu"
    settings = {"shield": True, "comm_mode": "learned", "overrides": {"max_time": 5.0}}
    task = AUVTask.CONSENSUS_RL.get_task(settings)
    experiment = Experiment(
        task=task,
        algorithm_config=MappoConfig.get_from_yaml(),
        model_config=MlpConfig.get_from_yaml(),
        critic_model_config=MlpConfig.get_from_yaml(),
        seed=0,
        config=config,
    )
    env = experiment.test_env
    assert task.max_steps(env) == 50  # 5 s of 0.1 s decisions
    assert env.full_action_spec["auv", "action"].shape == (5, 6)
    experiment.run()
    assert experiment.n_iters_performed == 1 and experiment.total_frames == 200
    reward = experiment.replay_buffers["auv"].storage["next", "auv", "reward"]
    assert reward.shape[0] == 200 and math.isfinite(float(reward.mean()))


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.filterwarnings("ignore::DeprecationWarning")
def test_the_benchmarl_recipe_runs_on_the_batched_task(tmp_path, capsys):
    """training/benchmarl_mappo.py: a few iterations of BenchMARL's MAPPO on the batched
    task (AUVTask's ``batched``: one VectorEnv of BenchMARL's num_envs copies), evaluated
    on the PettingZoo face (the smoke run of docs/training.md's BenchMARL recipe)."""
    from auv_marl.jsonio import loads
    from auv_marl.training import benchmarl_mappo

    argv = ["--timesteps", "2000", "--envs", "2", "--steps-per-env", "50", "--hidden", "16",
            "--eval-freq", "1000", "--eval-episodes", "1",
            "--out", str(tmp_path / "run")]  # fmt: skip
    assert benchmarl_mappo.main(argv) == 0
    assert "2000 agent-steps: final team error" in capsys.readouterr().out
    history = loads((tmp_path / "run" / "evaluations.json").read_text())
    assert [row["timesteps"] for row in history] == [1000, 2000]
    assert (tmp_path / "run" / "learning_curve.png").is_file()
    batched = AUVTask.CONSENSUS_RL_V1.get_task({"batched": True, "frame": "heading"})
    env = batched.get_env_fun(3, True, 0, "cpu")()
    assert env.batch_size == (3,) and batched.state_spec(env)["state"].shape == (110,)
    with pytest.raises(ValueError, match="frame = 'heading' needs batched = True"):
        AUVTask.CONSENSUS_RL_V1.get_task({"frame": "heading"})
    with pytest.raises(ValueError, match="batched = 'yes' is invalid"):
        AUVTask.CONSENSUS_RL_V1.get_task({"batched": "yes"})
