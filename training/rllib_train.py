"""Multi-agent PPO on RLlib (Ray): one policy shared by every AUV, on one machine or a cluster.

    python training/rllib_train.py --scenario consensus_rl --iterations 50 \\
        --num-env-runners 2 [--shield] [--address auto] --out runs/rllib

Each iteration collects ``--train-batch-size`` env steps (decisions of the whole team)
with ``--num-env-runners`` env-runner actors (one CPU each; 0 samples in this process)
and runs the PPO update in this process. ``--address`` joins a running Ray cluster
(``ray start --head`` on one machine, ``ray start --address HEAD:6379`` on the others;
docs/scale-out.md); without it a local Ray instance starts and stops with the run.

Writes into ``--out``:
- ``config.json``: the options (the benchmark's learned-policy loader reads them);
- ``checkpoint/``: ``Algorithm.save_to_path`` every ``--checkpoint-every`` iterations and
  at the end; ``auv-marl benchmark --checkpoint OUT/checkpoint`` and
  ``training/evaluate.py OUT/checkpoint`` run its shared policy;
- ``progress.json``: per iteration, the env steps, its duration and throughput, RLlib's
  (moving-average) sampling time, the mean episode return and the env's metrics
  (``auv_marl/*``: final and mean error, collisions, broadcasts, shield interventions).
"""

from __future__ import annotations

import argparse
import math
import os
import socket
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from auv_marl import jsonio
from auv_marl.cli import HelpFormatter
from auv_marl.observations import OBSERVATION_VERSION
from auv_marl.runs import (
    OVERWRITE_HELP,
    RunFolder,
    RunFolderError,
    atomic_write_text,
    command_line,
    interrupt_on_signals,
)
from auv_marl.training.common import add_client_arguments

CHECKPOINT = "checkpoint"
"""The checkpoint's folder inside ``--out``."""


def _get(result: dict[str, Any], *path: str, default: float = math.nan) -> Any:
    for key in path:
        if not isinstance(result, dict) or key not in result:
            return default
        result = result[key]
    return result


def _unreachable(address: str | None, timeout: float = 5.0) -> str | None:
    """Why a ``HOST:PORT`` address cannot be reached (None if it can, or if it is not of
    that form: None, ``auto``, ``local``, ``ray://...``, which Ray resolves itself)."""
    if address is None or address in ("auto", "local") or "://" in address:
        return None
    host, _, port = address.rpartition(":")
    if not host or not port.isdigit():
        return "expected HOST:PORT (the head's GCS port, 6379 by default), auto or ray://..."
    try:
        with socket.create_connection((host, int(port)), timeout=timeout):
            return None
    except OSError as err:
        return (
            f"no Ray head answers there within {timeout:g} s ({err}); start one with "
            "`ray start --head` or pass the address it printed"
        )


def summarise(
    result: dict[str, Any], iteration: int, seconds: float, wall: float
) -> dict[str, Any]:
    """One row of progress.json from an RLlib training result; ``seconds`` since the
    start, ``wall`` the iteration's own duration (s)."""
    runners = result.get("env_runners", {})
    steps = _get(runners, "num_env_steps_sampled")
    # RLlib's timers are moving averages over the iterations, not this iteration's
    sampling = _get(result, "timers", "env_runner_sampling_timer")
    row = {
        "iteration": iteration,
        "env_steps": steps,
        "env_steps_lifetime": _get(result, "num_env_steps_sampled_lifetime"),
        "seconds": seconds,
        "iteration_seconds": wall,
        "env_steps_per_s": steps / wall if wall > 0 else float("nan"),
        "rllib_sampling_timer_s": sampling,
        "episodes": _get(runners, "num_episodes"),
        "episode_return_mean": _get(runners, "episode_return_mean"),
    }
    for key, value in sorted(runners.get("auv_marl", {}).items()):
        row[f"auv_marl/{key}"] = value
    return row


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="rllib_train.py", description=__doc__.split("\n")[0], formatter_class=HelpFormatter
    )
    add_client_arguments(parser, "consensus_rl")
    parser.add_argument("--iterations", type=int, default=20, help="training iterations")
    parser.add_argument(
        "--num-env-runners", type=int, default=1, help="env-runner actors (0: this process)"
    )
    parser.add_argument(
        "--address",
        default=None,
        help="join this Ray cluster ('auto': the one started on this machine by `ray start`); "
        "default: start a local one",
    )
    parser.add_argument(
        "--train-batch-size", type=int, default=4000, help="env steps (team decisions) an update"
    )
    parser.add_argument("--minibatch-size", type=int, default=500, help="env steps a minibatch")
    parser.add_argument("--epochs", type=int, default=10, help="PPO epochs per update")
    parser.add_argument("--learning-rate", type=float, default=3e-4, help="Adam's step size")
    parser.add_argument("--seed", type=int, default=0, help="RLlib's seed (env runners, torch)")
    parser.add_argument("--checkpoint-every", type=int, default=10, help="iterations")
    parser.add_argument("--out", required=True, help="the run's folder")
    parser.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    args = parser.parse_args(argv)
    for name in ("iterations", "train_batch_size", "minibatch_size", "epochs", "checkpoint_every"):
        value = getattr(args, name)
        if value < 1:
            parser.error(f"--{name.replace('_', '-')} {value} is invalid: expected >= 1")
    if args.num_env_runners < 0:
        parser.error(f"--num-env-runners {args.num_env_runners} is invalid: expected >= 0")

    from auv_marl.integrations import rllib

    settings = rllib.env_config(args.scenario, shield=args.shield, comm_mode=args.comm_mode)
    try:
        config = rllib.ppo_config(
            settings,
            num_env_runners=args.num_env_runners,
            seed=args.seed,
            train_batch_size=args.train_batch_size,
            minibatch_size=args.minibatch_size,
            num_epochs=args.epochs,
            learning_rate=args.learning_rate,
        )
    except (ValueError, KeyError) as err:
        print(f"rllib_train.py: error: {err}", file=sys.stderr)
        return 2
    env_config = rllib.build_config(settings)
    out = Path(args.out).resolve()
    options = {
        "library": "rllib",
        "algo": "ppo",
        "scenario": args.scenario,
        "comm_mode": env_config.comms.mode,
        "decision_interval": env_config.decision_interval,
        "shield": args.shield,
        "frame": "world",
        "seed": args.seed,
        "iterations": args.iterations,
        "num_env_runners": args.num_env_runners,
        "train_batch_size": args.train_batch_size,
        "minibatch_size": args.minibatch_size,
        "epochs": args.epochs,
        "learning_rate": args.learning_rate,
        "reward": {},
    }

    import ray

    unreachable = _unreachable(args.address)
    if unreachable is not None:  # ray.init would wait for it without end
        print(f"rllib_train.py: error: --address {args.address}: {unreachable}", file=sys.stderr)
        return 2
    folder = RunFolder(
        out,
        command_line("python training/rllib_train.py", argv),
        overwrite=args.overwrite,
        seeds=[args.seed],
        settings={"scenario": args.scenario, "shield": args.shield},
    )
    os.environ.setdefault("OMP_NUM_THREADS", "1")  # one torch thread per runner process
    interrupt_on_signals()  # SIGTERM too: the manifest says interrupted
    try:
        folder.start()  # a non-empty --out is refused before Ray starts
        ray.init(address=args.address, include_dashboard=False, log_to_driver=False)
    except RunFolderError as err:
        print(f"rllib_train.py: error: {err}", file=sys.stderr)
        return 2
    except (ConnectionError, RuntimeError, ValueError) as err:
        folder.finish("failed", f"ray.init: {err}")
        print(f"rllib_train.py: error: --address {args.address}: {err}", file=sys.stderr)
        return 2
    try:
        with folder:
            _train(config, folder, args, options, env_config)
    except KeyboardInterrupt:
        print(f"rllib_train.py: interrupted; {out}/manifest.json says so", file=sys.stderr)
        return 130
    finally:
        ray.shutdown()
    print(f"wrote {out / CHECKPOINT} (benchmark it: auv-marl benchmark --checkpoint ...)")
    return 0


def _train(
    config: Any, folder: RunFolder, args: argparse.Namespace, options: dict, env_config: Any
) -> None:
    out = folder.path
    algo = config.build_algo()
    atomic_write_text(
        out / "config.json",
        jsonio.dumps(
            {
                "options": options,
                "observation_version": OBSERVATION_VERSION,
                "observation_slot_order": env_config.obstacles.slot_order,
            }
        ),
    )
    progress: list[dict[str, Any]] = []
    start = time.perf_counter()
    for iteration in range(args.iterations):
        began = time.perf_counter()
        result = algo.train()
        now = time.perf_counter()
        row = summarise(result, iteration, now - start, now - began)
        progress.append(row)
        atomic_write_text(out / "progress.json", jsonio.dumps(progress))
        agents = env_config.n_agents
        print(
            f"iteration {iteration + 1}/{args.iterations}: {row['env_steps']} env steps "
            f"in {row['iteration_seconds']:.1f} s ({row['env_steps_per_s'] * agents:.0f} "
            f"agent-steps/s with the update), return {row['episode_return_mean']:.4g}, "
            f"final error {row.get('auv_marl/final_error', math.nan):.3g} m",
            flush=True,
        )
        if (iteration + 1) % args.checkpoint_every == 0 or iteration + 1 == args.iterations:
            algo.save_to_path(str(out / CHECKPOINT))
    algo.stop()


if __name__ == "__main__":
    sys.exit(main())
