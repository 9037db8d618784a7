"""The shipped from-scratch models (docs/training/scratch/, docs/training.md "From
scratch"): trained without a teacher, an imitation or an init, each loads and runs an
episode of its task, and the benchmark's scratch rows act from them."""

from pathlib import Path

import numpy as np
import pytest

import auv_marl
from auv_marl import jsonio

pytest.importorskip("stable_baselines3", reason="the train extra: pip install '.[train]'")
pytest.importorskip("torch", reason="the train extra: pip install '.[train]'")

from auv_marl.baselines import policies
from auv_marl.baselines.learned import Checkpoint
from auv_marl.baselines.runner import Cell, run_episode
from auv_marl.baselines.suites import Case
from auv_marl.episodes import run_episode as run_env_episode
from auv_marl.wrappers import CBFShield

SCRATCH = Path(__file__).resolve().parents[1] / "docs" / "training" / "scratch"
MODELS = {
    "ppo_consensus/model.zip": "consensus_rl_v1",
    "mappo_consensus/policy.pt": "consensus_rl_v1",
    "ppo_obstacles/model.zip": "obstacles_rl_v1",
    "mappo_obstacles/policy.pt": "obstacles_rl_v1",
}


@pytest.mark.parametrize("model", sorted(MODELS))
def test_a_shipped_scratch_model_was_trained_from_scratch_and_runs_an_episode(model):
    path = SCRATCH / model
    written = jsonio.loads((path.parent / "config.json").read_text())
    options = written["options"]
    # from scratch: no teacher, no imitation, no warm start, no residual
    assert "imitation" not in written and "teacher" not in options
    assert options.get("init") is None and options.get("resume") is None
    assert options["scenario"] == MODELS[model] and "scratch" in str(path)
    checkpoint = Checkpoint(path)
    config = checkpoint.configure(auv_marl.scenarios.make(MODELS[model], max_time=5.0))
    base = auv_marl.parallel_env(config=config)
    env = CBFShield(base) if checkpoint.shield else base
    figures = run_env_episode(env, checkpoint.policy(base), seed=10_000)
    assert figures["env_steps"] == 50 and np.isfinite(figures["final_error_m"])
    if checkpoint.shield:
        assert figures["collided"] == 0.0


@pytest.mark.parametrize("name", ["ppo_scratch", "mappo_scratch"])
def test_the_benchmark_scratch_rows_act_from_the_shipped_models(name):
    entry = policies.get(name)
    assert entry.learned and entry.shield and Path(entry.checkpoint_path(None)).is_file()
    row = run_episode(Cell(name, Case("obstacles_rl_v1", max_time=3.0), 10_000))
    assert row["policy"] == name and row["collided"] == 0.0
    assert row["decision_s"] == pytest.approx(0.1)
