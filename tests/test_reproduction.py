"""The reproduction (`auv-marl reproduce`): both experiments, figures, table, invariants."""

import math
import subprocess
import sys

import numpy as np
import pytest
from matplotlib.image import imread

from auv_marl import jsonio, reproduction
from auv_marl.metrics import avoidance_intervals, recovery_time


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduction")
    result = reproduction.run_experiments(seed=0, progress=False)
    written = reproduction.write(result, out)
    return result, reproduction.results(result), written, out


def test_nominal_experiment_reduces_communication(reproduced):
    _, figures, _, _ = reproduced
    assert all(0.95 <= r <= 0.99 for r in figures["nominal_reduction"])
    assert figures["horizon"] == 40.0


def test_cbf_experiment_keeps_15_m_from_every_obstacle(reproduced):
    _, figures, _, _ = reproduced
    assert not figures["collided"]
    assert min(min(row) for row in figures["min_distance"]) >= 15.0 - 1e-3
    assert np.asarray(figures["min_distance"]).shape == (5, 5)
    assert figures["cbf_increase"] > 0  # suppressed off-windows near obstacles add events


def test_consensus_error_after_convergence_is_within_the_trigger_bound(reproduced):
    """After convergence the error is set by the sampling error, which the trigger keeps
    below sqrt(beta_2 / n exp(-sigma t)) (beta_1 Theta is negligible at beta_1 = 1e-6):
    2.0 m at t = 30 s, the start of the last 10 s of the 40 s run."""
    _, figures, _, _ = reproduced
    assert figures["nominal_error_bound"] == pytest.approx(math.sqrt(80 * math.exp(-3.0)))
    assert figures["nominal_error_after_convergence"] < figures["nominal_error_bound"]
    assert abs(figures["cbf_error_end"] - figures["reference_error_end"]) < 0.1


def test_every_avoidance_is_judged_and_recovered(reproduced):
    _, figures, _, _ = reproduced
    avoided = sorted(o for a in figures["avoidances"] for o in a["obstacles"])
    assert avoided == [1, 2, 3, 4, 5]
    assert all(a["recovery_time"] <= 5.0 for a in figures["avoidances"])


def test_figures_and_tables_are_written_and_not_blank(reproduced):
    _, figures, written, out = reproduced
    pngs = [p for p in written if p.suffix == ".png"]
    names = {f"{p.parent.name}/{p.name}" for p in pngs}
    assert {
        "nominal/trajectories_3d.png",
        "nominal/positions.png",
        "nominal/rates.png",
        "nominal/trigger.png",
        "cbf/trajectories_3d.png",
        "cbf/positions.png",
        "cbf/rates.png",
        "cbf/trigger.png",
        "cbf/obstacle_distances.png",
    } <= names
    for path in pngs:
        image = imread(path)
        assert image.shape[0] > 300 and image.shape[1] > 300
        assert image[..., :3].std() > 0.02, f"{path.name} looks blank"
    table = (out / "results.md").read_text()
    assert "137 133 149 138 135" in table and "96.5 %" in table
    assert " ".join(str(c) for c in figures["nominal_counts_40s"]) in table
    data = jsonio.loads((out / "results.json").read_text())
    assert data["auv_marl"]["nominal_counts_40s"] == figures["nominal_counts_40s"]
    assert data["paper"]["cbf_counts_40s"] == [165, 161, 159, 164, 165]


def test_avoidance_intervals_on_a_hand_made_case():
    times = np.arange(10.0)
    distances = np.full((10, 2, 2), 100.0)
    distances[2:4, 1, 0] = 17.0  # AUV 2 near obstacle 1 at t = 2, 3
    distances[3:6, 0, 1] = 16.0  # AUV 1 near obstacle 2 at t = 3..5: overlaps, merged
    distances[8, 0, 0] = 18.0  # obstacle 1 again at t = 8
    intervals = avoidance_intervals(times, distances, np.array([15.0, 15.0]), near=5.0)
    assert intervals == [(2.0, 5.0, [0, 1]), (8.0, 8.0, [0])]
    error = np.array([0, 0, 3, 3, 3, 2, 1.4, 1.0, 1.0, 1.0])
    reference = np.ones(10)
    assert recovery_time(times, error, reference, 5.0, 0.5) == 1.0  # 1.4 <= 1.5 at t = 6
    assert math.isnan(recovery_time(times, error + 5, reference, 5.0, 0.5))


def test_cli_reproduce_writes_the_results(tmp_path):
    out = tmp_path / "repro"
    done = subprocess.run(
        [sys.executable, "-m", "auv_marl.cli", "reproduce", "--out", str(out), "--no-progress"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    assert "| broadcasts per AUV over [0, 40] s, nominal" in done.stdout
    assert "| 110-120 |" in done.stdout  # the timeline table
    assert (out / "results.md").exists() and (out / "cbf" / "obstacle_distances.png").exists()
    assert (out / "timeline.png").exists()


def test_cli_check_stability_reports_each_quantity():
    done = subprocess.run(
        [sys.executable, "-m", "auv_marl.cli", "check-stability", "--scenario", "paper"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    for name in ("lambda_min_S", "rho", "Delta", "condition (1)", "verdict"):
        assert name in done.stdout
    bad = subprocess.run(
        [sys.executable, "-m", "auv_marl.cli", "check-stability", "--scenario", "nope"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert bad.returncode == 2 and "unknown scenario 'nope'" in bad.stderr
    gain = subprocess.run(
        [
            sys.executable,
            "-m",
            "auv_marl.cli",
            "check-stability",
            "--gain",
            "1",
            "1",
            "1",
            "1",
            "-1",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert gain.returncode == 2 and "--gain" in gain.stderr


def test_the_progress_bar_starts_after_the_kernels_compile(capsys):
    """With progress on, a message says the kernels compile first (outside the bar, whose
    ETA the first slow steps would make hours long); the bar follows it."""
    import dataclasses

    import auv_marl

    short = {"max_time": 0.5}
    nominal = dataclasses.replace(auv_marl.scenarios.make("paper_nominal"), **short)
    cbf = dataclasses.replace(auv_marl.scenarios.make("paper"), **short)
    reproduction.run_experiments(nominal_config=nominal, cbf_config=cbf, progress=True)
    err = capsys.readouterr().err
    message = err.index("compiling the numerical kernels")
    assert message < err.index("reproduce:")


def test_the_float32_comparison_runs_both_types_on_the_same_start():
    (row,) = reproduction.float32_effect(seeds=1, progress=False)
    assert row["counts_float32"] == [92, 89, 87, 98, 97]  # the reproduction's seed 0
    assert len(row["counts_float64"]) == 5
    assert abs(row["error_float32"] - row["error_float64"]) < 0.05
    table = reproduction.float32_table([row])
    assert table.splitlines()[2].startswith("| 0 | 92 89 87 98 97 |")


def test_theorem_1_beside_simulation_says_which_configuration_it_guarantees():
    rows = reproduction.stability(progress=False)
    verdicts = {row["configuration"].split(",")[0]: row["guaranteed"] for row in rows}
    assert verdicts["one pinned follower"] and not verdicts["paper (mixed_tree"]
    assert not any(row["condition_1"] for row in rows[:4])  # the paper's K: (1) fails
    assert all(row["error_40s"] < row["threshold_scale_40s"] for row in rows)
    assert reproduction.stability_table(rows).count("\n") == len(rows) + 2
