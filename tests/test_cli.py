"""The command line, run as a user would."""

import subprocess
import sys
from pathlib import Path

import numpy as np
from matplotlib.image import imread

from auv_marl import jsonio

ROOT = Path(__file__).resolve().parents[1]


def _cli(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "auv_marl.cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=300,
    )


def test_demo_prints_the_summary_and_writes_figures(tmp_path):
    out = tmp_path / "demo"
    result = _cli("demo", "--out", str(out))
    assert result.returncode == 0, result.stderr
    text = result.stdout
    assert "AUV1=" in text and "reduction" in text and "40 s:" in text
    for name in ("trajectories_3d.png", "positions.png", "rates.png"):
        image = imread(out / name)
        assert image.shape[0] > 300 and np.std(image) > 0.01  # written and not blank
    metrics = jsonio.loads((out / "metrics.json").read_text())
    assert len(metrics["trigger_counts"]) == 5


def test_scenarios_lists_the_registry():
    result = _cli("scenarios")
    assert result.returncode == 0
    assert "paper " in result.stdout and "paper_nominal" in result.stdout


def test_unknown_scenario_is_a_clear_error():
    result = _cli("run", "--scenario", "atlantis")
    assert result.returncode == 2
    assert "unknown scenario 'atlantis'" in result.stderr
    assert "paper_nominal" in result.stderr


def test_console_script_is_installed():
    import shutil

    assert (
        shutil.which("auv-marl")
        or (__import__("pathlib").Path(sys.executable).parent / "auv-marl").exists()
    )


def test_run_takes_the_expert_and_writes_strict_metrics(tmp_path):
    """`auv-marl run --policy expert`: the IET consensus + CBF-QP passes the obstacles
    of obstacles_rl without a collision; its metrics.json is strict JSON."""
    out = tmp_path / "run"
    result = _cli("run", "--scenario", "obstacles_rl", "--policy", "expert", "--out", str(out))
    assert result.returncode == 0, result.stderr
    text = (out / "metrics.json").read_text()
    assert "NaN" not in text and "Infinity" not in text
    metrics = jsonio.loads(text)
    assert metrics["collided"] is False and metrics["min_clearance"] > 0


def test_every_help_shows_the_defaults():
    """`--help` of each sub-command and training script names its options' defaults."""
    for args in (["run"], ["reproduce"], ["benchmark"], ["check-stability"]):
        result = _cli(*args, "--help")
        assert result.returncode == 0 and "(default:" in result.stdout, args
    for script in ("train", "evaluate", "export", "imitate"):
        done = subprocess.run(
            [sys.executable, str(ROOT / "training" / f"{script}.py"), "--help"],
            capture_output=True, text=True, timeout=120, check=False,
        )  # fmt: skip
        assert done.returncode == 0 and "(default:" in done.stdout, script
