"""The ``auv-marl`` command line.

    auv-marl reproduce --out DIR   the paper's two experiments: figures, results table
    auv-marl demo --out DIR        the nominal IET controller on paper_nominal: summary + figures
    auv-marl scenarios             the registered scenarios
    auv-marl run --scenario NAME   one episode of an analytic policy, its metrics (and figures)
    auv-marl check-stability --scenario NAME   Theorem 1's sufficient conditions
    auv-marl benchmark --suite quick|full      policies x scenarios x seeds (baselines/)
    auv-marl study realism --out DIR           the expert beyond the paper (docs/realism.md)
    auv-marl study threshold-floor --out DIR   a floor under the trigger's threshold
                                               (docs/reproduction.md)

argparse (standard library) is enough for a few flat sub-commands.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

import auv_marl
from auv_marl import jsonio
from auv_marl.metrics import communication_reduction
from auv_marl.policies import NominalIETPolicy
from auv_marl.rollout import Policy, Run, rollout
from auv_marl.runs import (
    OVERWRITE_HELP,
    RunFolder,
    RunFolderError,
    atomic_write_text,
    command_line,
    interrupt_on_signals,
)
from auv_marl.scenarios import UnknownScenarioError

POLICIES = ("nominal", "expert", "zero", "random")


class HelpFormatter(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    """Every option's default in ``--help`` (unless its help already says it);
    descriptions as written. The training scripts use it too."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if "default" in (action.help or "") or action.required:  # a required one has none
            return action.help
        return super()._get_help_string(action)


def _policy(name: str, env: auv_marl.MultiAUVEnv, seed: int) -> Policy:
    if name == "nominal":
        return NominalIETPolicy(env)
    if name == "expert":  # the IET consensus + CBF-QP, from each agent's observation
        from auv_marl.policies import ExpertPolicy

        return ExpertPolicy(env)
    if name == "zero":
        return lambda obs: {a: np.zeros(env.action_dim, np.float32) for a in obs}
    rng = np.random.default_rng(seed)
    return lambda obs: {a: rng.uniform(-1, 1, env.action_dim).astype(np.float32) for a in obs}


def _summary(run: Run, name: str) -> str:
    m = run.metrics
    counts = run.trigger_counts[-1]
    n = len(counts)
    every_step = round(run.duration / run.dt)
    reduction = communication_reduction(counts, run.duration, run.dt)
    lines = [
        f"scenario {name}: {n} AUVs, {run.duration:.2f} s, h = {run.dt} s"
        + (", COLLISION" if run.collided else ""),
        f"broadcasts per AUV at t = {run.duration:g} s: "
        + " ".join(f"AUV{i + 1}={c}" for i, c in enumerate(counts)),
        f"every-step broadcasting would send {every_step} per AUV: reduction "
        + " ".join(f"{100 * r:.1f}%" for r in reduction)
        + f" (mean {100 * reduction.mean():.1f}%)",
        "consensus error (max over AUVs of ||p_i - p_0||): "
        + ", ".join(f"{t:g} s: {e:.3f} m" for t, e in m["position_error_at"].items()),
        f"final velocity error: {m['final_velocity_error']:.3f} m/s; "
        f"shortest inter-event time: {m['min_inter_event_time']:.2f} s",
    ]
    return "\n".join(lines)


def _write(run: Run, env: auv_marl.MultiAUVEnv, out: Path) -> list[Path]:
    from auv_marl.plots import save_run_figures

    obstacles = env.snapshot().obstacle_positions
    paths = save_run_figures(run, out, obstacles if len(obstacles) else None)
    metrics = atomic_write_text(out / "metrics.json", jsonio.dumps(run.metrics))
    return [*paths, metrics]


def _run(
    scenario: str, policy: str, seed: int, out: Path | None, overwrite: bool, command: str
) -> int:
    settings = {"scenario": scenario, "policy": policy}
    folder = (
        None
        if out is None
        else RunFolder(out, command, overwrite=overwrite, seeds=[seed], settings=settings)
    )
    with folder if folder is not None else contextlib.nullcontext():
        env = auv_marl.parallel_env(scenario)
        run = rollout(env, _policy(policy, env, seed), seed=seed)
        print(_summary(run, scenario))
        lost = np.flatnonzero(env.simulation.lost_control[0]).tolist()
        if lost:  # (the full vehicle model's end of an episode)
            print(
                f"the episode ended at {run.duration:.2f} s: "
                + ", ".join(env.possible_agents[i] for i in lost)
                + " lost control (pitch at 85 deg, or a state that blew up; docs/realism.md)"
            )
        if folder is not None:
            written = _write(run, env, folder.path)
            folder.record(written)
            print(f"wrote {len(written)} files to {out}/: " + ", ".join(p.name for p in written))
    return 0


def _reproduce(
    out: Path,
    seed: int,
    progress: bool,
    with_sensitivity: bool,
    overwrite: bool,
    command: str,
    with_studies: bool = False,
) -> int:
    from auv_marl import reproduction, threshold_floor

    with_sensitivity = with_sensitivity or with_studies
    settings = {"sensitivity": with_sensitivity, "all": with_studies}
    with RunFolder(out, command, overwrite=overwrite, seeds=[seed], settings=settings) as folder:
        result = reproduction.run_experiments(seed=seed, progress=progress)
        written = reproduction.write(result, out)
        folder.record(written)
        print(reproduction.markdown_table(reproduction.results(result)))
        if with_sensitivity:
            rows = reproduction.sensitivity(seed=seed, progress=progress)
            table = atomic_write_text(out / "sensitivity.md", reproduction.sensitivity_table(rows))
            data = atomic_write_text(out / "sensitivity.json", jsonio.dumps(rows))
            print(reproduction.sensitivity_table(rows))
            written += [table, data]
            folder.record([table, data])
        if with_studies:  # every other number of docs/reproduction.md
            floors = threshold_floor.run_study(progress=progress)
            (out / "threshold_floor").mkdir(exist_ok=True)
            files = threshold_floor.write(floors, out / "threshold_floor")
            print(threshold_floor.markdown(floors))
            rows32 = reproduction.float32_effect(progress=progress)
            files.append(atomic_write_text(out / "float32.md", reproduction.float32_table(rows32)))
            print(reproduction.float32_table(rows32))
            theorem = reproduction.stability(seed=seed, progress=progress)
            files.append(
                atomic_write_text(out / "stability.md", reproduction.stability_table(theorem))
            )
            files.append(atomic_write_text(out / "stability.json", jsonio.dumps(theorem)))
            print(reproduction.stability_table(theorem))
            written += files
            folder.record(files)
    print(f"wrote {len(written)} files to {out}/")
    return 0


def _study(
    name: str,
    out: Path,
    seeds: int,
    axes: list[str] | None,
    progress: bool,
    overwrite: bool,
    command: str,
) -> int:
    from auv_marl import realism, threshold_floor

    if seeds < 1:
        raise ValueError(f"--seeds {seeds} is invalid: expected an integer >= 1")
    if name == "threshold-floor":
        if axes:
            raise ValueError(f"--axes {axes}: only the realism study has axes")
        floors = {"study": name, "floors": list(threshold_floor.FLOORS)}
        with RunFolder(
            out, command, overwrite=overwrite, seeds=list(range(seeds)), settings=floors
        ) as folder:
            rows = threshold_floor.run_study(seeds=seeds, progress=progress)
            written = threshold_floor.write(rows, out)
            folder.record(written)
            print(threshold_floor.markdown(rows))
        print(f"wrote {len(written)} files to {out}/")
        return 0
    chosen = tuple(axes) if axes else realism.AXES
    unknown = sorted(set(chosen) - set(realism.AXES))
    if unknown:
        raise ValueError(f"--axes {unknown} are unknown: expected some of {list(realism.AXES)}")
    settings = {"study": "realism", "axes": list(chosen)}
    with RunFolder(
        out, command, overwrite=overwrite, seeds=list(range(seeds)), settings=settings
    ) as folder:
        rows = realism.run_study(seeds=seeds, axes=chosen, progress=progress)
        written = realism.write(rows, out)
        folder.record(written)
        print(realism.markdown(rows))
    print(f"wrote {len(written)} files to {out}/")
    return 0


def _check_stability(scenario: str, gain: list[float] | None) -> int:
    from auv_marl.theory import PAPER_GAIN, check_stability

    config = auv_marl.scenarios.make(scenario)
    if gain is not None and (len(gain) != 5 or not all(np.isfinite(gain)) or min(gain) <= 0):
        raise ValueError(f"--gain {gain}: expected 5 finite values > 0 (the diagonal of K)")
    report = check_stability(config, tuple(gain) if gain else PAPER_GAIN)
    print(f"Theorem 1 for scenario {scenario} ({config.topology.preset} topology):")
    print(report.describe())
    uncovered = []  # what the theorem's assumptions leave out (docs/realism.md)
    if config.comms.channel.kind != "ideal":
        uncovered.append("an acoustic channel (the theorem assumes every broadcast at once)")
    if not config.current.is_still:
        uncovered.append("a current (a disturbance with f(0, 0) != 0, against Assumption 2)")
    if config.dynamics.model == "full":
        uncovered.append("the full vehicle (its residual is not Assumption 2's Lipschitz f)")
    if config.comms.threshold_floor > 0:
        uncovered.append(
            "a threshold floor (epsilon > 0: the theorem's V -> 0 needs the threshold to "
            "decay; with a floor the error is only kept of order sqrt(epsilon))"
        )
    if uncovered:
        print("not covered by the theorem, so the conditions above say nothing of it: "
              + "; ".join(uncovered))  # fmt: skip
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="auv-marl", description="auv-marl command line", formatter_class=HelpFormatter
    )
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser(
        "demo",
        formatter_class=HelpFormatter,
        help="nominal IET controller on paper_nominal: summary and figures",
    )
    demo.add_argument("--out", type=Path, default=Path("demo_out"), help="folder for the figures")
    demo.add_argument("--seed", type=int, default=0, help="seed of the initial states")
    demo.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    reproduce = sub.add_parser(
        "reproduce",
        formatter_class=HelpFormatter,
        help="the paper's two experiments: figures and results beside the paper's",
    )
    reproduce.add_argument("--out", type=Path, default=Path("reproduction"), help="output folder")
    reproduce.add_argument("--seed", type=int, default=0, help="seed of the initial states")
    reproduce.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    reproduce.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    reproduce.add_argument(
        "--sensitivity",
        action="store_true",
        help="also rerun both experiments under other interpretation choices (about a minute)",
    )
    reproduce.add_argument(
        "--all",
        action="store_true",
        dest="studies",
        help="every number of docs/reproduction.md: --sensitivity, the threshold-floor study "
        "(5 seeds), the float32 comparison and Theorem 1 against simulation (about 5 minutes)",
    )
    stability = sub.add_parser(
        "check-stability", formatter_class=HelpFormatter, help="Theorem 1's sufficient conditions"
    )
    stability.add_argument("--scenario", default="paper", help="a name from `auv-marl scenarios`")
    stability.add_argument(
        "--gain",
        type=float,
        nargs=5,
        default=None,
        help="the diagonal of K (None: the paper's 2 2 2 1 1)",
    )
    sub.add_parser("scenarios", formatter_class=HelpFormatter, help="list the registered scenarios")
    study = sub.add_parser(
        "study",
        formatter_class=HelpFormatter,
        help="a study beyond the paper: realism (acoustic channel, currents, full vehicle) or "
        "threshold-floor (the trigger with a floor epsilon)",
    )
    study.add_argument(
        "name",
        choices=["realism", "threshold-floor"],
        help="the study (docs/realism.md, docs/reproduction.md)",
    )
    study.add_argument("--out", type=Path, required=True, help="output folder")
    study.add_argument("--seeds", type=int, default=5, help="seeds 0 .. N-1 per variant")
    study.add_argument(
        "--axes", nargs="+", default=None, help="some of the axes (default: all of them)"
    )
    study.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    study.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    # The benchmark suite lives in baselines/ (above this package in the dependency
    # order); the CLI, the top of the stack, only lends it a sub-command.
    from auv_marl.baselines import cli as benchmark_cli

    benchmark = sub.add_parser(
        "benchmark",
        formatter_class=HelpFormatter,
        help="registered policies over a scenario suite and seeds: tables and plots",
        description=benchmark_cli.__doc__,
    )
    benchmark_cli.add_arguments(benchmark)
    run = sub.add_parser(
        "run",
        formatter_class=HelpFormatter,
        help="one episode of an analytic policy (expert: the CBF-QP)",
    )
    run.add_argument("--scenario", default="paper_nominal", help="a name from `auv-marl scenarios`")
    run.add_argument("--policy", default="nominal", choices=POLICIES, help="the policy to run")
    run.add_argument("--seed", type=int, default=0, help="episode seed")
    run.add_argument("--out", type=Path, default=None, help="folder for figures and metrics.json")
    run.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    args = parser.parse_args(argv)
    interrupt_on_signals()
    command = command_line("auv-marl", argv)
    try:
        if args.command == "scenarios":
            for name, text in auv_marl.scenarios.describe().items():
                print(f"{name:<18} {text}")
            return 0
        if args.command == "demo":
            return _run("paper_nominal", "nominal", args.seed, args.out, args.overwrite, command)
        if args.command == "reproduce":
            return _reproduce(
                args.out,
                args.seed,
                not args.no_progress,
                args.sensitivity,
                args.overwrite,
                command,
                args.studies,
            )
        if args.command == "study":
            return _study(
                args.name,
                args.out,
                args.seeds,
                args.axes,
                not args.no_progress,
                args.overwrite,
                command,
            )
        if args.command == "check-stability":
            return _check_stability(args.scenario, args.gain)
        if args.command == "benchmark":
            return benchmark_cli.run(args, None if argv is None else list(argv)[1:])
        return _run(args.scenario, args.policy, args.seed, args.out, args.overwrite, command)
    except KeyboardInterrupt:
        out = getattr(args, "out", None)
        where = f"; {out}/manifest.json says interrupted" if out is not None else ""
        print(f"auv-marl: interrupted{where}", file=sys.stderr)
        return 130
    except (
        UnknownScenarioError,
        benchmark_cli.UnknownPolicyError,
        benchmark_cli.UnknownSuiteError,
        benchmark_cli.CellError,
        RunFolderError,
        ValueError,
    ) as err:
        print(f"auv-marl: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
