"""``auv-marl benchmark``: registered policies over a scenario suite, tables and plots.

    auv-marl benchmark --suite quick --out bench_out
    auv-marl benchmark --suite full --policies all --checkpoint runs/ppo/model.zip --out DIR

``--policies`` takes names (comma- or space-separated) or ``all``; the default is
every analytic policy, plus the two learned rows when ``--checkpoint`` is given.
"""

from __future__ import annotations

import argparse
import math
import os
import time
from pathlib import Path
from typing import Any

from auv_marl import jsonio
from auv_marl.baselines import policies, suites
from auv_marl.baselines.policies import UnknownPolicyError
from auv_marl.baselines.runner import CellError
from auv_marl.baselines.suites import UnknownSuiteError
from auv_marl.runs import OVERWRITE_HELP, RunFolder, command_line

__all__ = ["CellError", "UnknownPolicyError", "UnknownSuiteError", "add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The benchmark's options (the ``auv-marl benchmark`` sub-command's parser)."""
    parser.add_argument("--suite", default="quick", help=f"one of {suites.names()} (default quick)")
    parser.add_argument(
        "--policies",
        nargs="+",
        default=None,
        help=f"names from {policies.names()}, or all (default: the analytic ones, "
        "plus learned and learned_shield with --checkpoint); NAME@K: NAME deciding every "
        "K physics steps",
    )
    parser.add_argument(
        "--like-learned",
        action="store_true",
        help="with --checkpoint: also run every analytic row at the checkpoint's decision "
        "interval (NAME@K rows), so the tables compare like with like",
    )
    parser.add_argument(
        "--checkpoint",
        default=None,
        help="the learned policies: train.py's OUT/model.zip or rllib_train.py's OUT/checkpoint",
    )
    parser.add_argument(
        "--scenarios",
        nargs="+",
        default=None,
        help="run only these scenarios (any from `auv-marl scenarios`)",
    )
    parser.add_argument("--seeds", type=int, default=None, help="use seeds 0 .. N-1 instead")
    parser.add_argument(
        "--workers", type=int, default=None, help="processes (default: CPUs; 0 = this process)"
    )
    parser.add_argument("--out", type=Path, default=Path("bench_out"), help="output folder")
    parser.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    parser.add_argument(
        "--resume",
        action="store_true",
        help="finish the interrupted run in --out: the cells it completed are not run again "
        "(the same suite, policies, seeds and checkpoint)",
    )
    parser.add_argument(
        "--import",
        dest="imports",
        action="append",
        default=[],
        metavar="MODULE",
        help="import MODULE first (it registers your own policies or scenarios); repeatable",
    )
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    parser.add_argument(
        "--list", action="store_true", help="list the registered policies and the suites, and stop"
    )


def _names(values: list[str] | None) -> list[str] | None:
    if values is None:
        return None
    return [name for value in values for name in value.split(",") if name]


def _policy_names(requested: list[str] | None, checkpoint: str | None) -> list[str]:
    if requested == ["all"]:
        return policies.names()
    if requested is not None:
        for name in requested:
            policies.get(name)  # an unknown name fails here, listing the known ones
        return requested
    # by default the analytic rows, and the two learned rows with --checkpoint (the
    # shipped scratch models only when named)
    return [
        name
        for name in policies.names()
        if not policies.get(name).learned
        or (checkpoint is not None and policies.get(name).checkpoint is None)
    ]


def _like_learned(names: list[str], checkpoint: str | None, suite: suites.Suite) -> list[str]:
    """``names`` with, after each analytic row, its twin at the checkpoint's interval.

    Raises:
        ValueError: no ``--checkpoint``.
    """
    if checkpoint is None:
        raise ValueError("--like-learned needs --checkpoint (the interval is the checkpoint's)")
    from auv_marl.baselines.learned import Checkpoint

    interval = Checkpoint(checkpoint).decision_interval
    if interval is None:  # the scenario's: the same for every case of the suite?
        intervals = {case.config().decision_interval for case in suite.cases}
        if len(intervals) != 1:
            raise ValueError(
                "--like-learned: the checkpoint keeps each scenario's decision interval, "
                f"which differ in this suite ({sorted(intervals)}); name NAME@K rows instead"
            )
        interval = intervals.pop()
    if all(case.config().decision_interval == interval for case in suite.cases):
        return names  # the analytic rows already decide at the learned rows' rate
    canonical = [policies.get(name).name for name in names]  # expert@05 is expert@5
    out = []
    for name in canonical:
        out.append(name)
        entry = policies.get(name)
        if not entry.learned and entry.decision_interval is None:
            twin = f"{name}@{interval}"
            if twin not in canonical:
                out.append(twin)
    return out


def run(args: argparse.Namespace, argv: list[str] | None = None) -> int:
    """Run the benchmark the options describe; print the tables; write the files."""
    from auv_marl.baselines import runner

    runner.import_modules(args.imports)
    if args.list:
        print("policies:")
        for name, text in policies.describe().items():
            print(f"  {name:<16} {text}")
        print("suites:")
        for suite_name in suites.names():
            listed = suites.get(suite_name)
            cases = ", ".join(f"{c.scenario} {c.config().max_time:g} s" for c in listed.cases)
            print(f"  {suite_name:<16} {len(listed.seeds)} seeds: {cases}")
        return 0
    suite = suites.get(args.suite).select(_names(args.scenarios), args.seeds)
    names = _policy_names(_names(args.policies), args.checkpoint)
    if args.like_learned:
        names = _like_learned(names, args.checkpoint, suite)
    command = command_line("auv-marl benchmark", argv, skip=2)
    settings = {
        "suite": suite.name,
        "policies": names,
        "scenarios": [case.scenario for case in suite.cases],
        # resolved: --resume from another folder names the same checkpoint otherwise
        "checkpoint": None if args.checkpoint is None else str(Path(args.checkpoint).resolve()),
    }
    from auv_marl.baselines import runner

    learned = {policies.get(n).checkpoint_path(args.checkpoint) for n in names}
    learned -= {None}
    needing = [n for n in names if policies.get(n).learned]
    if (
        needing
        and args.checkpoint is None
        and any(policies.get(n).checkpoint is None for n in needing)
    ):
        raise ValueError(
            f"policies {[n for n in needing if policies.get(n).checkpoint is None]} need a "
            "checkpoint (--checkpoint PATH)"
        )
    for path in sorted(str(p) for p in learned):
        _ = runner._checkpoint(path).model  # a bad checkpoint: refused before --out
    folder = RunFolder(
        args.out,
        command,
        overwrite=args.overwrite,
        resume=args.resume,
        seeds=list(suite.seeds),
        settings=settings,
    ).start()  # before the episodes: a non-empty --out is refused at once
    done: list[dict[str, Any]] = []
    if folder.previous is not None:
        done = _resumable(folder)
    with folder:
        return _run_into(folder, args, suite, names, command, done)


CELLS = "cells.jsonl"
"""The run folder's record of the cells done so far, one JSON row a line (--resume)."""


def _resumable(folder: RunFolder) -> list[dict]:
    """The rows an interrupted run completed (RunFolder checked that it ran what this one
    asks: the same settings and seeds)."""
    path = folder.path / CELLS
    rows = []
    if path.is_file():
        for line in path.read_text().splitlines():
            try:
                row = jsonio.loads(line)
            except ValueError:
                continue  # a line cut by the interruption: that cell runs again
            # NaN was written as null (strict JSON); the figures are numbers or NaN
            rows.append({k: math.nan if v is None else v for k, v in row.items()})
    return rows


def _run_into(
    folder: RunFolder,
    args: argparse.Namespace,
    suite: Any,
    names: list[str],
    command: str,
    done: list[dict[str, Any]],
) -> int:
    from auv_marl.baselines import report, runner

    record = folder.path / CELLS
    folder.record([record])

    def keep(row: dict[str, Any]) -> None:  # each cell as it completes, for --resume
        with record.open("a") as handle:
            handle.write(jsonio.dumps(row, indent=None) + "\n")
            handle.flush()
            os.fsync(handle.fileno())

    started = time.perf_counter()
    rows = runner.run_suite(
        suite,
        names,
        checkpoint=args.checkpoint,
        workers=args.workers,
        progress=not args.no_progress,
        on_result=keep,
        imports=args.imports,
        done=done,
    )
    elapsed = time.perf_counter() - started
    meta: dict[str, Any] = {
        "suite": suite.name,
        "policies": names,
        "scenarios": [case.scenario for case in suite.cases],
        "max_time_s": {case.scenario: case.max_time for case in suite.cases},
        "seeds": list(suite.seeds),
        "checkpoint": args.checkpoint,
        "workers": args.workers if args.workers is not None else (os.cpu_count() or 1),
        "wall_time_s": elapsed,
        "command": command,
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
        "machine": report.machine(),
    }
    written = report.write(args.out, rows, meta)
    folder.record(written)
    print((args.out / "results.md").read_text())
    ran = f"{len(rows) - len(done)} episodes in {elapsed:.1f} s"
    if done:  # a resumed run: the interrupted one's episodes are in the rows too
        ran += f" ({len(done)} more from the interrupted run)"
    print(
        f"{ran}; wrote {len(written)} files to {args.out}/: "
        + ", ".join(path.name for path in written)
    )
    return 0
