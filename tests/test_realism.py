"""Beyond the paper: the expert and the shield in the acoustic and current scenarios, over
20 seeds (issue 15's acceptance; docs/realism.md has the study)."""

from __future__ import annotations

import numpy as np
import pytest

import auv_marl
from auv_marl.policies import ExpertPolicy
from auv_marl.vector import VectorAUVEnv

SEEDS = range(20)


@pytest.mark.parametrize("scenario", ["paper_acoustic", "currents"])
def test_the_expert_never_collides_over_20_seeds(scenario):
    for seed in SEEDS:
        env = auv_marl.parallel_env(scenario)
        observations, _ = env.reset(seed=seed)
        expert = ExpertPolicy(env)
        closest = np.inf
        while env.agents:
            observations, _, _, _, infos = env.step(expert(observations))
            assert not any(info["collision"] for info in infos.values()), (scenario, seed)
            closest = min(closest, min(i["min_obstacle_distance"] for i in infos.values()))
        assert env.simulation.time[0] == pytest.approx(120.0)
        assert closest < 30.0  # it met the obstacles (D_s = 15 m)


@pytest.mark.parametrize("scenario", ["paper_acoustic", "currents"])
def test_the_shield_keeps_random_actions_clear_over_20_seeds(scenario):
    config = auv_marl.scenarios.make(scenario)
    vector = VectorAUVEnv(config, len(SEEDS), shield=True)
    vector.reset(seeds=list(SEEDS))
    rng = np.random.default_rng(0)
    sim = vector.sim
    for _ in range(config.steps_per_episode // config.decision_interval):
        actions = rng.uniform(-1, 1, size=(len(SEEDS), config.n_agents, vector.action_dim))
        _, _, terminated, truncated = vector.step(actions.astype(np.float32))
        assert not terminated.any()
        gaps = sim.obstacle_distances - sim.obstacles.safety_distances[:, None, :]
        assert gaps.min() >= -1e-6
        if truncated.any():
            break
    assert truncated.all()


def test_the_study_measures_the_current_s_lag(tmp_path):
    """The realism study's current axis, one seed: the expert treats the current as
    unknown, so the consensus lags the leader by the current's speed (docs/realism.md)."""
    from auv_marl import realism

    rows = realism.run_study(seeds=1, axes=("current",), progress=False)
    assert [row["label"] for row in rows][:2] == ["0 m/s uniform", "0.25 m/s uniform"]
    for row in rows[1:5]:  # the uniform currents
        assert row["final_error"][0] == pytest.approx(row["value"], rel=0.15, abs=0.05)
        assert row["collided"][0] == 0.0 and row["min_clearance"][0] >= 0.0
    written = realism.write(rows, tmp_path)
    assert {p.name for p in written} == {"results.json", "realism.md", "realism_current.png"}
    assert "| 2 m/s uniform |" in (tmp_path / "realism.md").read_text()


def test_the_study_command_refuses_unknown_axes(tmp_path):
    import subprocess
    import sys

    result = subprocess.run(
        [sys.executable, "-m", "auv_marl.cli", "study", "realism", "--out", str(tmp_path / "s"),
         "--axes", "weather"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert result.returncode == 2
    assert "--axes ['weather'] are unknown" in result.stderr
