"""The shipped reference model (docs/training/reference/) loads and acts, in every face."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

import auv_marl
from auv_marl.baselines.learned import Checkpoint
from auv_marl.baselines.networks import barrier_settings
from auv_marl.baselines.runner import run_suite
from auv_marl.baselines.suites import Case, Suite
from auv_marl.observations import OBSERVATION_VERSION
from auv_marl.wrappers import CBFShield

ROOT = Path(__file__).resolve().parents[1]
MODEL = ROOT / "docs" / "training" / "reference" / "model.zip"


def test_the_shipped_model_is_of_this_layout_and_small():
    config = json.loads((MODEL.parent / "config.json").read_text())
    assert config["observation_version"] == OBSERVATION_VERSION
    checkpoint = Checkpoint(MODEL)
    assert checkpoint.frame == "heading" and checkpoint.comm_mode == "learned"
    assert checkpoint.decision_interval == 5  # 0.05 s, as docs/training.md's pipeline
    barrier = checkpoint.model.policy.barrier  # it ends in the CBF layer, of this layout
    env = auv_marl.parallel_env(config=checkpoint.configure(auv_marl.scenarios.make("paper")))
    assert barrier is not None
    assert barrier.settings == barrier_settings(env.observation_layout, env.config)
    assert MODEL.stat().st_size < 1_000_000


def test_the_shipped_model_runs_an_episode_under_the_shield():
    checkpoint = Checkpoint(MODEL)
    config = checkpoint.configure(auv_marl.scenarios.make("obstacles_rl"))
    env = CBFShield(auv_marl.parallel_env(config=config))
    policy = checkpoint.policy(env.unwrapped)
    obs, _ = env.reset(seed=10000)
    steps = 0
    while env.agents:
        actions = policy(obs)
        assert all(np.isfinite(a).all() and a.shape == (6,) for a in actions.values())
        obs, _, _, _, infos = env.step(actions)
        steps += 1
    decisions = round(config.max_time / (config.dynamics.dt * config.decision_interval))
    assert steps == decisions  # 30 s of the checkpoint's decisions: no collision ended it
    assert not any(info["collision"] for info in infos.values())
    # it tracks: every AUV within 2 m of its slot at the end, past four obstacles
    assert max(info["position_error"] for info in infos.values()) < 2.0


def test_the_shipped_model_is_loadable_by_evaluate_and_the_benchmark(tmp_path):
    done = subprocess.run(
        [sys.executable, str(ROOT / "training" / "evaluate.py"), str(MODEL), "--episodes", "1"],
        capture_output=True,
        text=True,
        check=False,
        cwd=ROOT,
    )
    assert done.returncode == 0, done.stderr
    assert "| collision rate | 0 |" in done.stdout
    suite = Suite("t", (Case("moving_obstacles", max_time=3.0),), (0,))
    rows = run_suite(suite, ["learned_shield"], checkpoint=str(MODEL), workers=0, progress=False)
    assert len(rows) == 1 and rows[0]["collided"] == 0


def test_a_model_saved_before_the_rename_loads_through_load_sb3(tmp_path):
    """The shipped model pickled its policy class as baselines.networks.StructuredPolicy
    (before 0.2.0): SB3's own load cannot import that name any more, load_sb3 maps it."""
    import pytest
    from stable_baselines3 import PPO

    from auv_marl.baselines.learned import load_sb3
    from auv_marl.baselines.networks import StructuredPolicy

    with pytest.raises(ImportError, match=r"imported as `auv_marl\.baselines`"):
        PPO.load(MODEL, device="cpu")  # the old name reaches the refusing folder
    model = load_sb3(PPO, MODEL, device="cpu")
    assert type(model.policy) is StructuredPolicy
    saved = tmp_path / "resaved.zip"  # saved again, it names the new module
    model.save(saved)
    assert type(PPO.load(saved, device="cpu").policy) is StructuredPolicy
