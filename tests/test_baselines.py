"""The benchmark suite: registry, statistics, episode figures on hand-made cases, the CLI."""

import csv
import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

import auv_marl
from auv_marl import jsonio
from auv_marl.baselines import policies, suites
from auv_marl.baselines.learned import Checkpoint, CheckpointError
from auv_marl.baselines.runner import Cell, CellError, run_episode, run_suite
from auv_marl.baselines.statistics import mean_interval, summarise, wilson_interval
from auv_marl.baselines.suites import Case, Suite
from auv_marl.cli import main as cli_main
from auv_marl.config import ObstacleConfig
from auv_marl.metrics import broadcast_rate, rms, success
from auv_marl.observations import OBSERVATION_VERSION
from auv_marl.rollout import rollout
from tests import benchmark_plugins  # noqa: F401 - registers the hand-made scenarios, policy

ANALYTIC = [
    "expert",
    "nominal",
    "continuous_cbf",
    "periodic_cbf",
    "predictive_cbf",
    "apf",
    "random",
]
TINY_TRAINING = [
    "--copies", "1", "--n-steps", "40", "--batch-size", "40", "--eval-episodes", "1",
    "--eval-freq", "200", "--total-timesteps", "200", "--no-progress",
]  # fmt: skip


# ---------------------------------------------------------------- statistics
def test_mean_interval_by_hand():
    result = mean_interval([1.0, 2.0, 3.0])
    half = 4.302652729911275 / math.sqrt(3)  # t_{0.975, 2} s / sqrt(3), s = 1
    assert result.mean == 2.0 and result.count == 3
    assert result.low == pytest.approx(2 - half) and result.high == pytest.approx(2 + half)
    constant = mean_interval([5.0, 5.0])
    assert (constant.low, constant.high) == (5.0, 5.0)
    one = mean_interval([4.0, math.nan])  # NaN left out: one value, width unknown
    assert one.count == 1 and one.mean == 4.0 and math.isnan(one.low)
    assert mean_interval([math.nan]).count == 0
    assert math.isinf(mean_interval([1.0, math.inf]).mean)
    with pytest.raises(ValueError, match="level"):
        mean_interval([1.0, 2.0], level=1.5)


def test_wilson_interval_by_hand():
    # Wilson's 95 % interval: 0/10 -> [0, 0.2775], 5/10 -> [0.2366, 0.7634], 10/10 -> [0.7225, 1]
    none = wilson_interval(0, 10)
    assert none.mean == 0 and none.low == 0 and none.high == pytest.approx(0.27754, abs=1e-5)
    half = wilson_interval(5, 10)
    assert half.low == pytest.approx(0.23659, abs=1e-5)
    assert half.high == pytest.approx(0.76341, abs=1e-5)
    assert wilson_interval(10, 10).low == pytest.approx(0.72246, abs=1e-5)
    with pytest.raises(ValueError, match="successes"):
        wilson_interval(3, 2)


def test_summarise_groups_by_scenario_and_policy():
    rows = []
    for seed, (collided, clearance) in enumerate([(0.0, 2.0), (1.0, -0.5), (0.0, 1.0)]):
        row = {key: 1.0 for key in _metric_keys()}
        row.update(scenario="s", policy="p", seed=seed, collided=collided, decision_s=0.01)
        row.update(min_clearance_m=clearance, success=1.0 - collided, intervention_rate=math.nan)
        rows.append(row)
    (summary,) = summarise(rows)
    assert summary["seeds"] == 3 and summary["worst_clearance_m"] == -0.5
    assert summary["collided"].mean == pytest.approx(1 / 3)
    assert summary["min_clearance_m"].mean == pytest.approx(2.5 / 3)
    assert summary["intervention_rate"].count == 0


def _metric_keys():
    from auv_marl.baselines.statistics import METRICS

    return [metric.key for metric in METRICS]


# ---------------------------------------------------------------- episode metrics
def test_metric_functions_by_hand():
    assert rms(np.array([[3.0, 4.0], [0.0, 0.0]])) == pytest.approx(math.sqrt(25 / 4))
    assert broadcast_rate(np.array([10, 30]), 4.0) == 5.0
    assert success(False, 1.9, 2.0) and not success(True, 0.0, 2.0)
    assert not success(False, 2.1, 2.0)
    with pytest.raises(ValueError, match="duration"):
        broadcast_rate(np.array([1]), 0.0)
    with pytest.raises(ValueError, match="tolerance"):
        success(False, 1.0, 0.0)


def test_continuous_broadcasts_are_the_window_fraction():
    # Every active follower broadcasts at every instant of a window: 80 of each 1 s
    # (kT .. kT + 0.79 s), twice in 2 s, plus the window start at t = 2 s that ends the run.
    row = run_episode(Cell("continuous_cbf", Case("test_open_water"), 0))
    assert row["broadcasts_per_agent_per_s"] == pytest.approx(161 / 2)
    assert row["reduction"] == pytest.approx(1 - 161 / 200)
    assert math.isinf(row["min_clearance_m"]) and row["collided"] == 0.0
    assert row["intervention_rate"] == 0.0 and row["fallbacks"] == 0.0  # nothing to avoid


def test_control_effort_of_a_constant_input():
    # ||u / u_m||^2 = 5 * 0.5^2 = 1.25 while the window is on (80 % of the time), 0 off it.
    row = run_episode(Cell("test_half", Case("test_open_water"), 0))
    assert row["control_effort"] == pytest.approx(1.25 * 0.8)
    assert math.isnan(row["intervention_rate"]) and math.isnan(row["fallbacks"])


def test_episode_figures_agree_with_a_recorded_rollout():
    # With decisions at the physics rate, the rollout records the instants the runner samples.
    case = Case("test_blocked")
    row = run_episode(Cell("expert", case, 3))
    env = auv_marl.parallel_env(config=case.config())
    run = rollout(env, auv_marl.policies.ExpertPolicy(env), seed=3)
    assert row["collided"] == 0.0 and not run.collided
    assert row["min_clearance_m"] == pytest.approx(run.metrics["min_clearance"], abs=1e-12)
    assert 0 <= row["min_clearance_m"] < 1.0  # the obstacle sits on the path: it is met
    assert row["rms_error_m"] == pytest.approx(rms(run.position_errors), rel=1e-12)
    assert row["final_error_m"] == pytest.approx(run.metrics["final_position_error"])
    counts = run.trigger_counts[-1]
    assert row["broadcasts_per_agent_per_s"] == pytest.approx(counts.mean() / run.duration)
    assert row["duration_s"] == pytest.approx(8.0) and row["env_steps"] == 800
    assert 0 < row["intervention_rate"] < 1 and row["wall_ms_per_step"] > 0
    assert row["success"] == float(row["final_error_m"] <= case.tolerance)


def test_a_policy_without_avoidance_collides_and_fails():
    row = run_episode(Cell("nominal", Case("test_blocked"), 3))
    assert row["collided"] == 1.0 and row["success"] == 0.0
    assert row["min_clearance_m"] < 0 and row["duration_s"] < 8.0  # the episode ended there


def test_solver_failures_are_counted_and_the_episode_completes(fail_solver):
    fail_solver(relaxed=True)
    row = run_episode(Cell("expert", Case("test_blocked_osqp"), 3))
    assert row["fallbacks"] > 0 and row["env_steps"] > 0


def test_a_broken_policy_is_an_error_that_names_its_cell(capsys, tmp_path):
    suite = Suite("t", (Case("test_open_water"),), (4,))
    with pytest.raises(CellError, match=r"'test_nan' on 'test_open_water' with seed 4.*NaN"):
        run_suite(suite, ["test_nan"], workers=0, progress=False)
    # the spawned worker knows test_nan only through --import
    out = tmp_path / "bench"
    code = cli_main(
        ["benchmark", "--policies", "test_nan", "--scenarios", "test_open_water", "--workers",
         "1", "--no-progress", "--import", "tests.benchmark_plugins", "--out", str(out)]
    )  # fmt: skip
    assert code == 2 and "'test_nan' on 'test_open_water'" in capsys.readouterr().err
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["status"] == "failed" and "test_nan" in manifest["error"]


def test_random_policy_is_seeded():
    a = run_episode(Cell("random", Case("test_open_water"), 5))
    b = run_episode(Cell("random", Case("test_open_water"), 5))
    c = run_episode(Cell("random", Case("test_open_water"), 6))
    assert a["rms_error_m"] == b["rms_error_m"] != c["rms_error_m"]


# ---------------------------------------------------------------- registry and errors
def test_registry_has_the_baselines_and_rejects_bad_entries():
    assert {*ANALYTIC, "learned", "learned_shield"} <= set(policies.names())
    with pytest.raises(policies.UnknownPolicyError, match=r"unknown policy 'nope'.*expert"):
        policies.get("nope")
    with pytest.raises(ValueError, match="already registered"):
        policies.register("expert", lambda env, _: None, "again")
    with pytest.raises(ValueError, match="comm_mode"):
        policies.register("radio", lambda env, _: None, "x", comm_mode="radio")
    with pytest.raises(ValueError, match="policy name"):
        policies.register("a,b", lambda env, _: None, "x")


def test_a_row_at_another_decision_interval():
    """NAME@K: the entry deciding every K physics steps (like-for-like with learned rows)."""
    entry = policies.get("expert@10")
    assert entry.name == "expert@10" and entry.decision_interval == 10
    case = Case("test_open_water", max_time=2.0)
    slow, fast = run_episode(Cell("expert@10", case, 0)), run_episode(Cell("expert", case, 0))
    assert (slow["decision_s"], slow["env_steps"]) == (pytest.approx(0.1), 20)
    assert (fast["decision_s"], fast["env_steps"]) == (pytest.approx(0.01), 200)
    assert slow["policy"] == "expert@10"
    assert policies.get("expert@010").name == "expert@10"  # one name per interval
    for bad, needle in (
        ("expert@0", "integer >= 1"),
        ("expert@x", "integer >= 1"),
        ("expert@\u00b2", "integer >= 1"),
    ):
        with pytest.raises(ValueError, match=needle):
            policies.get(bad)
    with pytest.raises(ValueError, match="acts at its checkpoint's decision interval"):
        policies.get("learned@10")
    with pytest.raises(policies.UnknownPolicyError):
        policies.get("nobody@10")
    with pytest.raises(ValueError, match="no ',' or '@'"):
        policies.register("a@b", lambda env, _: None, "no")


def test_like_learned_needs_a_checkpoint(capsys):
    assert cli_main(["benchmark", "--like-learned", "--out", "/tmp/never"]) == 2
    assert "--like-learned needs --checkpoint" in capsys.readouterr().err


def test_suites_and_their_errors():
    assert suites.names() == ["quick", "full", "tasks"]
    full = suites.get("full")
    assert len(full.seeds) >= 10
    assert {"paper", "random_field", "moving_obstacles", "dense_swarm"} == {
        case.scenario for case in full.cases
    }
    assert auv_marl.scenarios.make("dense_swarm").n_agents >= 10
    with pytest.raises(suites.UnknownSuiteError, match="unknown suite 'huge'"):
        suites.get("huge")
    with pytest.raises(auv_marl.scenarios.UnknownScenarioError, match="'atlantis'"):
        full.select(["atlantis"])
    with pytest.raises(ValueError, match="seeds = 0"):
        full.select(seeds=0)
    picked = full.select(["paper", "test_open_water"], seeds=3)
    assert [c.scenario for c in picked.cases] == ["paper", "test_open_water"]
    assert picked.seeds == (0, 1, 2)


def test_learned_policies_need_a_good_checkpoint(tmp_path):
    suite = Suite("t", (Case("test_open_water"),), (0,))
    with pytest.raises(ValueError, match="need a checkpoint"):
        run_suite(suite, ["learned"], workers=0, progress=False)
    with pytest.raises(CheckpointError, match="no such file"):
        Checkpoint(tmp_path / "missing.zip")
    lonely = tmp_path / "lonely" / "model.zip"
    lonely.parent.mkdir()
    lonely.write_bytes(b"not a zip")
    with pytest.raises(CheckpointError, match=r"no config\.json"):
        Checkpoint(lonely)
    (lonely.parent / "config.json").write_text(json.dumps({"options": {"algo": "dqn"}}))
    with pytest.raises(CheckpointError, match="unreadable"):
        Checkpoint(lonely)
    options = {"algo": "ppo", "comm_mode": "event", "decision_interval": 10}
    (lonely.parent / "config.json").write_text(
        json.dumps({"options": options, "observation_version": OBSERVATION_VERSION})
    )
    with pytest.raises(CheckpointError, match="cannot load it as ppo"):
        _ = Checkpoint(lonely).model
    # a checkpoint of another observation layout is refused before anything loads: a file
    # without a version is of the first layout (v1, with the episode clock), and so on
    for written, version in (
        ({}, 1),
        ({"observation_version": 2}, 2),
        ({"observation_version": 99}, 99),
    ):
        (lonely.parent / "config.json").write_text(json.dumps({"options": options, **written}))
        with pytest.raises(
            CheckpointError,
            match=rf"layout v{version}, but this auv-marl builds v{OBSERVATION_VERSION}",
        ):
            Checkpoint(lonely)
    # an unknown frame is named
    bad_frame = {**options, "frame": "body"}
    (lonely.parent / "config.json").write_text(
        json.dumps({"options": bad_frame, "observation_version": OBSERVATION_VERSION})
    )
    with pytest.raises(CheckpointError, match="frame = 'body'"):
        Checkpoint(lonely)


# ---------------------------------------------------------------- learned rows and the CLI
@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory):
    """A PPO policy trained for 200 agent-steps (learned communication, shield)."""
    from auv_marl.training.train import main as train_main

    out = tmp_path_factory.mktemp("tiny")
    args = ["--algo", "ppo", "--scenario", "obstacles_rl", "--comm-mode", "learned", "--shield"]
    assert train_main([*args, *TINY_TRAINING, "--out", str(out)]) == 0
    return out / "model.zip"


def test_checkpoint_of_another_layout_is_a_clear_error(tiny_checkpoint):
    # The learned policy was trained with 3 observed obstacles; a case that observes 5 differs.
    checkpoint = Checkpoint(tiny_checkpoint)
    config = checkpoint.configure(
        dataclasses.replace(
            auv_marl.scenarios.make("paper"), obstacles=ObstacleConfig(max_observed=5)
        )
    )
    with pytest.raises(CheckpointError, match="takes observations"):
        checkpoint.policy(auv_marl.parallel_env(config=config))
    assert config.comms.mode == "learned" and config.decision_interval == 10
    # the same sizes, other meanings: slots ordered by distance
    reordered = checkpoint.configure(
        auv_marl.scenarios.make("paper", obstacles=ObstacleConfig(slot_order="distance"))
    )
    with pytest.raises(CheckpointError, match="ordered by barrier; this environment"):
        checkpoint.policy(auv_marl.parallel_env(config=reordered))


def test_cells_are_reproducible_across_processes(tiny_checkpoint):
    suite = Suite("t", (Case("paper", max_time=3.0),), (0, 1))
    names = ["random", "learned", "learned_shield", "apf"]
    here = run_suite(suite, names, str(tiny_checkpoint), workers=0, progress=False)
    spread = run_suite(suite, names, str(tiny_checkpoint), workers=2, progress=False)
    assert [(r["policy"], r["seed"]) for r in here] == [(p, s) for p in names for s in (0, 1)]
    for a, b in zip(here, spread, strict=True):
        a.pop("wall_ms_per_step"), b.pop("wall_ms_per_step")
        differ = {
            k: (a[k], b[k])
            for k in a
            if not (a[k] == b[k] or (math.isnan(a[k]) and math.isnan(b[k])))
        }
        assert not differ, (a["policy"], a["seed"], differ)


def test_quick_suite_with_every_policy_writes_the_tables(tiny_checkpoint, tmp_path, capsys):
    out = tmp_path / "bench"
    # every row but the shipped scratch models (tests/test_scratch_models.py runs those)
    every = [
        name
        for name in policies.names()
        if not name.startswith("test_") and policies.get(name).checkpoint is None
    ]
    assert set(every) == {*ANALYTIC, "learned", "learned_shield"}
    code = cli_main(
        ["benchmark", "--suite", "quick", "--policies", ",".join(every), "--checkpoint",
         str(tiny_checkpoint), "--out", str(out), "--workers", "2", "--no-progress"]
    )  # fmt: skip
    assert code == 0
    printed = capsys.readouterr().out
    quick = suites.get("quick")
    with (out / "episodes.csv").open() as handle:
        episodes = list(csv.DictReader(handle))
    assert len(episodes) == len(every) * len(quick.cases) * len(quick.seeds)
    with (out / "summary.csv").open() as handle:
        summary = list(csv.DictReader(handle))
    assert {(r["scenario"], r["policy"]) for r in summary} == {
        (c.scenario, p) for c in quick.cases for p in every
    }
    document = jsonio.loads((out / "results.json").read_text())  # strict JSON: no NaN
    assert document["meta"]["suite"] == "quick" and document["meta"]["machine"]["cpus"] >= 1
    table = (out / "results.md").read_text()
    for case in quick.cases:
        assert f"### {case.scenario}" in table and f"### {case.scenario}" in printed
    for name in every:
        assert table.count(f"| {name} |") == len(quick.cases)
    for name in ("clearance.png", "error.png", "tradeoff.png"):
        assert (out / name).stat().st_size > 10_000
    by = {(r["scenario"], r["policy"]): r for r in summary}
    for case in quick.cases:  # the expert never collides; the shield keeps any policy safe
        assert float(by[(case.scenario, "expert")]["collided"]) == 0.0
        assert float(by[(case.scenario, "learned_shield")]["collided"]) == 0.0
        assert float(by[(case.scenario, "expert")]["min_clearance_m"]) >= 0.0
    assert float(by[("paper", "nominal")]["collided"]) == 1.0  # no avoidance: it hits obstacle 1


def test_list_shows_policies_and_suites(capsys):
    assert cli_main(["benchmark", "--list"]) == 0
    printed = capsys.readouterr().out
    assert all(name in printed for name in policies.names())
    assert "full             20 seeds: paper 120 s" in printed


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--policies", "expert,nope"], "unknown policy 'nope'"),
        (["--suite", "huge"], "unknown suite 'huge'"),
        (["--scenarios", "atlantis"], "unknown scenario 'atlantis'"),
        (["--policies", "learned"], "need a checkpoint"),
        (["--policies", "learned", "--checkpoint", "/nowhere/model.zip"], "no such file"),
        (["--seeds", "0"], "seeds = 0"),
        (["--workers", "-1"], "workers = -1"),
        (["--import", "no_such_module_xyz"], "cannot import"),
    ],
)
def test_bad_benchmark_options_are_clear_errors(tmp_path, capsys, args, needle):
    code = cli_main(["benchmark", *args, "--out", str(tmp_path), "--no-progress"])
    assert code == 2
    assert needle in capsys.readouterr().err


def test_the_analytic_benchmark_needs_no_rl_library():
    import subprocess
    import sys

    code = (
        "import sys, auv_marl.cli, auv_marl.baselines.cli, auv_marl.baselines.runner, "
        "auv_marl.baselines.report; "
        "loaded = [m for m in ('stable_baselines3', 'torch') if m in sys.modules]; "
        "assert not loaded, loaded"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


def test_like_learned_adds_the_analytic_rows_at_the_checkpoints_interval(tiny_checkpoint, tmp_path):
    out = tmp_path / "like"
    code = cli_main(
        ["benchmark", "--suite", "quick", "--scenarios", "paper", "--seeds", "1", "--policies",
         "expert,learned_shield", "--checkpoint", str(tiny_checkpoint), "--like-learned",
         "--out", str(out), "--workers", "0", "--no-progress"]
    )  # fmt: skip
    assert code == 0
    rows = list(csv.DictReader((out / "episodes.csv").open()))
    assert [row["policy"] for row in rows] == ["expert", "expert@10", "learned_shield"]
    assert [float(row["decision_s"]) for row in rows] == pytest.approx([0.01, 0.1, 0.1])


def test_decision_rates_runs_the_seeds_it_names(monkeypatch, capsys):
    from benchmarks import decision_rates

    seen: list[int] = []

    def fake_run(case, seed, *rest):
        seen.append(seed)
        return True, False, 1.0, 0.1

    monkeypatch.setattr(decision_rates, "run", fake_run)
    decision_rates.main(["--scenario", "obstacles_rl", "--first-seed", "7", "--seeds", "2"])
    assert seen == [7, 8] * len(decision_rates.ROWS)
    out = capsys.readouterr().out
    assert "seeds 7..8" in out and "under the shield" not in out


def test_decision_rates_runs_the_experts_under_the_shield_when_asked(monkeypatch, capsys):
    from benchmarks import decision_rates

    shielded: list[bool] = []

    def fake_run(case, seed, extrapolate, margin, mode, interval, shield=False):
        shielded.append(shield)
        return True, False, 1.0, 0.1

    monkeypatch.setattr(decision_rates, "run", fake_run)
    decision_rates.main(["--scenario", "obstacles_rl", "--seeds", "1", "--shield"])
    assert shielded == [True] * len(decision_rates.ROWS)
    assert "under the shield" in capsys.readouterr().out


def test_decision_rates_and_swarm_diagnosis_print_their_tables(capsys, monkeypatch):
    """benchmarks/decision_rates.py and swarm_diagnosis.py on one short episode: a row
    per setting, and every agent-decision of the learned runs in the error table."""
    from benchmarks import decision_rates, swarm_diagnosis

    decision_rates.main(["--max-time", "1", "--seeds", "1"])
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| ")]
    assert len(rows) == 2 + len(decision_rates.ROWS)
    rates = [float(row.split("|")[-2]) for row in rows[2:]]
    assert all(rate > 0 for rate in rates)  # the t = 0 sample at least
    assert rates[3] == max(rates)  # asking at every decision broadcasts the most
    steps = []

    class CountingShield(decision_rates.CBFShield):
        def step(self, actions):
            steps.append(len(actions))
            return super().step(actions)

    case = dataclasses.replace(suites.get("full").cases[-1], max_time=1.0)
    monkeypatch.setattr(decision_rates, "CBFShield", CountingShield)
    _, collided, rate, final = decision_rates.run(case, 0, 0.75, 0.0, "learned", 10, True)
    decision_rates.run(case, 0, 0.75, 0.0, "learned", 10, False)
    assert steps == [12] * 10  # 1 s of 0.1 s decisions through the shield, and only once
    assert not collided and rate > 0 and math.isfinite(final)
    model = str(Path(__file__).resolve().parents[1] / "docs/training/reference/model.zip")
    swarm_diagnosis.main([model, "--max-time", "1", "--seeds", "0"])
    out = capsys.readouterr().out
    assert all(f"| {mix} |" in out for mix in swarm_diagnosis.MIXES)
    table = [
        line for line in out.split("mean \\|a*\\| |")[1].splitlines() if line.startswith("| [")
    ]
    interval = Checkpoint(model).decision_interval  # the shipped model's: 5 steps, 0.05 s
    assert sum(int(line.split("|")[2]) for line in table) == 12 * round(1.0 / (0.01 * interval))
    # the teacher is the one the shipped model's config.json names (its imitation's)
    imitation = jsonio.loads(Path(model).with_name("config.json").read_text())["imitation"]
    assert swarm_diagnosis.teacher_of(model) == {
        "extrapolate": True,
        "broadcast_margin": imitation["teacher_margin"],
        "own_share": imitation["teacher_own_share"],
    }
    assert f"own_share': {imitation['teacher_own_share']}" in out
    with pytest.raises(SystemExit):
        decision_rates.main(["--scenario", "nowhere"])


def _predicted_observations(obs: np.ndarray, layout, period: float, own_share: float) -> np.ndarray:
    """Observations (n, size) in which each neighbour's held broadcast is replaced by its
    constant-velocity prediction hat x_j + hat v_j a_j (a_j: its age, s), the
    measurement error by the own prediction's error hat x_i + hat v_i a_i - x_i (what
    the trigger then measures), and the own state in the leader-relative and neighbour
    slots by the true state moved ``own_share`` of the way to the own prediction
    hat x_i + hat v_i a_i: 0 is the predictive expert's (``extrapolate=True``: its own
    true state), 1 the symmetric one (the neighbours' prediction of it). Velocities of
    the held broadcasts stay as held; for the paper's expert (``extrapolate=False``)."""
    out = obs.copy()
    n = len(out)
    p, s = layout.position_scale, layout.velocity_scale
    error = obs[:, layout["measurement_error"].slice].reshape(n, 10)  # hat z_i - z_i
    hat_v = out[:, layout["own_velocity"].slice] * s + error[:, 5:] * s
    own_shift = hat_v * (out[:, layout["window"].start + 2] * period)[:, None] / p
    # the own held state -> the true one, then own_share of the way to the prediction
    own = -(1.0 - own_share) * error  # (1 - share) (z_i - hat z_i) ...
    own[:, :5] += own_share * own_shift  # ... + share (hat v_i a_i), positions only
    measured = error.copy()
    measured[:, :5] += own_shift
    out[:, layout["measurement_error"].slice] = measured.reshape(n, -1)
    leader = out[:, layout["leader_relative"].slice].reshape(n, 10)
    pinned = out[:, layout["pinned"].start] > 0
    leader[pinned] += own[pinned]
    out[:, layout["leader_relative"].slice] = leader.reshape(n, -1)
    slots = out[:, layout["neighbour_relative"].slice].reshape(n, -1, 10)
    real = out[:, layout["neighbour_mask"].slice] > 0
    ages = out[:, layout["neighbour_age"].slice] * period
    for slot in range(slots.shape[1]):
        neighbour_v = hat_v - slots[:, slot, 5:] * s  # hat v_j
        shifted = slots[:, slot] + own
        shifted[:, :5] -= neighbour_v * ages[:, slot, None] / p
        slots[real[:, slot], slot] = shifted[real[:, slot]]
    out[:, layout["neighbour_relative"].slice] = slots.reshape(n, -1)
    return out


@pytest.mark.parametrize("share", [0.0, 0.5, 1.0])
def test_own_share_acts_as_the_paper_s_expert_on_predicted_observations(share):
    """ExpertPolicy(extrapolate=True, own_share=s) does, decision by decision, what the
    paper's expert does on observations transformed in numpy (_predicted_observations)."""
    from auv_marl.env import MultiAUVEnv
    from auv_marl.policies import PREDICTIVE_MARGIN, ExpertPolicy

    config = auv_marl.scenarios.make("obstacles_rl")
    config = dataclasses.replace(config, comms=dataclasses.replace(config.comms, mode="learned"))
    env = MultiAUVEnv(config)
    predictive = ExpertPolicy(
        env, extrapolate=True, broadcast_margin=PREDICTIVE_MARGIN, own_share=share
    )
    paper = ExpertPolicy(env, broadcast_margin=PREDICTIVE_MARGIN)
    observations, _ = env.reset(seed=3)
    agents = env.possible_agents
    moved = 0.0
    layout, period = env.observation_layout, config.comms.period
    for _ in range(60):
        stacked = np.stack([observations[a] for a in agents])
        expected = predictive.act(stacked)
        seen = _predicted_observations(stacked, layout, period, share)
        np.testing.assert_allclose(paper.act(seen), expected, atol=1e-6)
        true_own = _predicted_observations(stacked, layout, period, 0.0)
        moved = max(moved, float(np.abs(seen - true_own).max()))
        observations, *_ = env.step(dict(zip(agents, expected, strict=True)))
    assert (moved > 1e-3) == (share > 0)  # the share moved the own state, where it is not 0
