"""Run the cells of a suite (policy x scenario x seed), spread over processes.

Every cell is self-contained: it builds its environment from the case, resets it
with the cell's seed, and builds its policy with that seed (the random policy
draws from it), so a cell's figures do not depend on which process ran it, in
which order, or how many processes there were (only ``wall_ms_per_step`` does).
Workers are started with ``spawn`` (a clean interpreter: no inherited torch or
numba thread state) and use one BLAS/torch thread each.

Episode figures (:func:`run_episode`, through :func:`auv_marl.episodes.run_episode`, whose
definitions training's evaluation and :func:`auv_marl.rollout.rollout` share), all from
the privileged state:

============================  ==========================================================
success                       no collision and final_error_m <= the case's tolerance
collided                      an AUV came closer than D_s to an obstacle centre
min_clearance_m               min over physics steps, AUVs, obstacles of d - D_s, m
final_error_m                 the team's consensus error at the end: max_i ||p_i - d_i - p_0||
rms_error_m                   sqrt of the mean of ||p_i - d_i - p_0||^2 over physics steps, AUVs
broadcasts_per_agent_per_s    broadcasts / n / duration
reduction                     1 - broadcasts per agent / (duration / h): against every step
control_effort                mean over time and AUVs of ||u_applied / u_m||^2 (the reward's)
intervention_rate             fraction of agent-steps the CBF filter changed the action
                              (the shield's, or the expert's own QP; NaN without a filter)
fallbacks                     agent-steps at which the filter fell back (NaN without one)
wall_ms_per_step              wall time of the policy and env.step per env step, ms
============================  ==========================================================
"""

from __future__ import annotations

import contextlib
import functools
import importlib
import multiprocessing
import os
import signal
import sys
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from auv_marl import episodes
from auv_marl.baselines import policies
from auv_marl.baselines.learned import Checkpoint
from auv_marl.baselines.suites import Case, Suite
from auv_marl.env import MultiAUVEnv
from auv_marl.metrics import success
from auv_marl.wrappers import CBFShield

__all__ = [
    "Cell",
    "CellError",
    "cell_key",
    "cells",
    "import_modules",
    "run_episode",
    "run_suite",
]


class CellError(RuntimeError):
    """A cell's episode raised: the message names the cell and the cause."""


@dataclass(frozen=True)
class Cell:
    """One episode of the benchmark."""

    policy: str
    case: Case
    seed: int


def cells(suite: Suite, policy_names: Sequence[str]) -> list[Cell]:
    """The suite's cells in table order: case, then policy, then seed."""
    return [
        Cell(policy, case, seed)
        for case in suite.cases
        for policy in policy_names
        for seed in suite.seeds
    ]


@functools.lru_cache(maxsize=4)
def _checkpoint(path: str) -> Checkpoint:
    """One loaded checkpoint per process and path."""
    return Checkpoint(path)


def run_episode(cell: Cell, checkpoint: str | None = None) -> dict[str, Any]:
    """Run one cell through :func:`auv_marl.episodes.run_episode` and return its figures
    (see the module docstring) with its keys: ``policy``, ``scenario``, ``seed``,
    ``n_agents``, ``duration_s``, ``env_steps``, ``decision_s``.

    Raises:
        baselines.policies.UnknownPolicyError, baselines.learned.CheckpointError, ValueError.
    """
    entry = policies.get(cell.policy)
    path = entry.checkpoint_path(checkpoint)
    loaded = _checkpoint(path) if path is not None and entry.learned else None
    config = entry.configure(cell.case.config(), loaded)
    base = MultiAUVEnv(config)
    env: Any = CBFShield(base) if entry.shield else base
    policy = entry.make(base, policies.PolicyContext(cell.seed, loaded))
    figures = episodes.run_episode(env, policy, seed=cell.seed)
    return {
        "policy": cell.policy,
        "scenario": cell.case.scenario,
        "seed": cell.seed,
        "n_agents": config.n_agents,
        **{key: figures[key] for key in ("duration_s", "env_steps")},
        "decision_s": config.decision_time,
        "success": float(
            success(bool(figures["collided"]), figures["final_error_m"], cell.case.tolerance)
        ),
        **{key: figures[key] for key in ROW_METRICS},
    }


ROW_METRICS = (
    "collided",
    "min_clearance_m",
    "final_error_m",
    "rms_error_m",
    "broadcasts_per_agent_per_s",
    "reduction",
    "control_effort",
    "intervention_rate",
    "fallbacks",
    "wall_ms_per_step",
)
"""The runner's metrics a benchmark row keeps (:data:`auv_marl.episodes.METRICS`)."""


@contextlib.contextmanager
def _one_torch_thread() -> Iterator[None]:
    """torch's intra-op threads at 1 for the block (restored after), as in every worker:
    a learned policy's inference is bit for bit the same only at the same thread count."""
    torch = sys.modules.get("torch")
    if torch is None:  # no learned policy was loaded: nothing to pin
        yield
        return
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _init_worker(imports: Sequence[str]) -> None:
    # Ctrl-C and a supervisor's SIGINT are the main process's to handle: it terminates
    # the workers (a worker of the terminal's process group would otherwise print a
    # traceback of its own)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # One thread per worker: the workers already fill the cores, and a fixed thread
    # count keeps torch's inference bit for bit the same in every process.
    os.environ["OMP_NUM_THREADS"] = "1"
    os.environ["MKL_NUM_THREADS"] = "1"
    for module in imports:  # user modules that register policies or scenarios
        importlib.import_module(module)


def import_modules(imports: Sequence[str]) -> None:
    """Import the user's modules that register policies or scenarios (here and in workers).

    Raises:
        ValueError: a module that cannot be imported, named.
    """
    for module in imports:
        try:
            importlib.import_module(module)
        except ImportError as err:
            raise ValueError(f"import = {module!r}: cannot import it ({err})") from err


def _run_cell(cell: Cell, checkpoint: str | None) -> dict[str, Any]:
    try:
        return run_episode(cell, checkpoint)
    except Exception as err:
        raise CellError(
            f"policy {cell.policy!r} on {cell.case.scenario!r} with seed {cell.seed} failed: "
            f"{type(err).__name__}: {err}"
        ) from err


def _run_indexed(task: tuple[int, Cell, str | None]) -> tuple[int, dict[str, Any]]:
    index, cell, checkpoint = task
    return index, _run_cell(cell, checkpoint)


def cell_key(row: dict[str, Any]) -> tuple[str, str, int]:
    """A cell's identity in a row of figures: (policy, scenario, seed)."""
    return str(row["policy"]), str(row["scenario"]), int(row["seed"])


def run_suite(
    suite: Suite,
    policy_names: Sequence[str],
    checkpoint: str | None = None,
    workers: int | None = None,
    progress: bool = True,
    on_result: Callable[[dict[str, Any]], None] | None = None,
    imports: Sequence[str] = (),
    done: Sequence[dict[str, Any]] = (),
) -> list[dict[str, Any]]:
    """Every cell of ``suite`` for ``policy_names``, in table order (see :func:`cells`).

    Args:
        suite: the cases and seeds.  policy_names: registered policy names.
        checkpoint: the model.zip of the learned entries (validated here, once).
        workers: processes (default: the number of CPUs; 0 runs in this process).
        progress: show a tqdm progress bar.
        on_result: called with each episode's figures as it completes.
        imports: modules that register the user's own policies or scenarios; they are
            imported here and in every worker (spawned workers do not inherit what the
            calling script registered at run time).
        done: rows of cells already run (a resumed run): those cells are not run again.

    Ctrl-C or SIGINT stops it within a second or two: the workers are terminated (the
    running cells are lost, the finished ones were given to ``on_result``) and the
    KeyboardInterrupt propagates.

    Raises:
        baselines.policies.UnknownPolicyError: an unknown policy name.
        baselines.learned.CheckpointError: a learned policy without a usable checkpoint.
        CellError: an episode raised (e.g. a policy gave NaN actions); names the cell.
    """
    from tqdm import tqdm

    import_modules(imports)
    entries = [policies.get(name) for name in policy_names]
    if not entries:
        raise ValueError("policies = []: expected at least one policy name")
    needing = [e.name for e in entries if e.learned and e.checkpoint_path(checkpoint) is None]
    if needing:
        raise ValueError(f"policies {needing} need a checkpoint (--checkpoint PATH)")
    for path in {e.checkpoint_path(checkpoint) for e in entries if e.learned}:
        _ = _checkpoint(str(path)).model  # fail here, not in every worker (and reuse it here)
    if workers is None:
        workers = os.cpu_count() or 1
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 0:
        raise ValueError(f"workers = {workers!r} is invalid: expected an integer >= 0")
    todo = cells(suite, policy_names)
    results: list[dict[str, Any] | None] = [None] * len(todo)
    finished = {cell_key(row): row for row in done}
    for index, cell in enumerate(todo):
        results[index] = finished.get((cell.policy, cell.case.scenario, cell.seed))
    tasks = [(i, cell, checkpoint) for i, cell in enumerate(todo) if results[i] is None]
    bar = tqdm(
        total=len(todo),
        initial=len(todo) - len(tasks),
        desc=f"benchmark {suite.name}",
        unit="ep",
        disable=not progress,
    )
    try:
        if workers == 0 or not tasks:
            with _one_torch_thread():  # as in a worker: the figures do not depend on where
                for task in tasks:
                    index, row = _run_indexed(task)
                    results[index] = row
                    _done(bar, row, on_result)
        else:
            context = multiprocessing.get_context("spawn")
            # a multiprocessing Pool, not a ProcessPoolExecutor: leaving its block
            # terminates the workers at once, so an interrupt does not wait for the cells
            # already queued (26-41 s in the full suite)
            with context.Pool(
                min(workers, len(tasks)), initializer=_init_worker, initargs=(tuple(imports),)
            ) as pool:
                for index, row in pool.imap_unordered(_run_indexed, tasks):
                    results[index] = row
                    _done(bar, row, on_result)
    finally:
        bar.close()
    return [row for row in results if row is not None]


def _done(bar: Any, row: Any, on_result: Callable[[dict[str, Any]], None] | None) -> None:
    bar.set_postfix_str(f"{row['policy']} {row['scenario']} seed {row['seed']}", refresh=False)
    bar.update()
    if on_result is not None:
        on_result(row)
