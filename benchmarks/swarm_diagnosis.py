"""Where a learned policy loses the 12-AUV swarm: its accelerations or its broadcasts.

    python benchmarks/swarm_diagnosis.py CHECKPOINT [--scenario dense_swarm] [--seeds 0 1 ...]

On the full suite's episodes of a scenario (under the CBF shield, as ``learned_shield``
runs), at every decision both the checkpoint's policy and its teacher (the one its
config.json's ``imitation`` names: training/imitate.py's ``--teacher-own-share`` and
``--teacher-margin``; the predictive expert at ``PREDICTIVE_MARGIN`` where it names
none) act on the same observations, and the episode runs

- ``learned``: the policy's action;
- ``learned motion, teacher broadcasts``: its accelerations, the teacher's broadcast bit;
- ``teacher motion, learned broadcasts``: the teacher's accelerations, its bit;
- ``teacher``: the teacher alone.

It prints each mix's success rate and, for the ``learned`` runs, the mean norm of the
difference of the two translational accelerations (units of u_m) beside the teacher's,
by the AUV's tracking error at that decision, and the median relative difference where
the teacher's acceleration is its unclipped consensus (docs/training.md, "The 12-AUV
swarm").
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from auv_marl import jsonio
from auv_marl.baselines import policies, suites
from auv_marl.baselines.learned import Checkpoint
from auv_marl.env import MultiAUVEnv
from auv_marl.metrics import success
from auv_marl.policies import PREDICTIVE_MARGIN, ExpertPolicy
from auv_marl.wrappers import CBFShield

MIXES = (
    "learned",
    "learned motion, teacher broadcasts",
    "teacher motion, learned broadcasts",
    "teacher",
)
BINS = (0.0, 0.5, 1.0, 2.0, 5.0, 10.0, np.inf)
"""Tracking-error bins (m) of the action-difference table."""


def teacher_of(checkpoint_path: str) -> dict[str, float]:
    """``ExpertPolicy`` keywords of the teacher a checkpoint was imitated from (its
    config.json's ``imitation``: share and margin), the pipeline's default teacher (the
    predictive expert at ``PREDICTIVE_MARGIN``) where it names none."""
    config = jsonio.loads(
        (Path(checkpoint_path).parent / "config.json").read_text(), allow_constants=True
    )
    imitation = config.get("imitation") or {}
    if not imitation:
        print(
            f"{checkpoint_path}: its config.json names no imitation teacher; comparing with "
            f"the predictive expert at margin {PREDICTIVE_MARGIN}",
            file=sys.stderr,
        )
    if imitation.get("teacher", "predictive") == "paper":
        return {"extrapolate": False, "broadcast_margin": 0.0, "own_share": 0.0}
    return {
        "extrapolate": True,
        "broadcast_margin": float(imitation.get("teacher_margin", PREDICTIVE_MARGIN)),
        "own_share": float(imitation.get("teacher_own_share", 0.0)),
    }


def run(
    checkpoint: Checkpoint,
    teacher_settings: dict[str, float],
    case: suites.Case,
    seed: int,
    mix: str,
    record: list[tuple[float, float, float, bool]],
) -> bool:
    """One shielded episode of ``mix``: its success. For ``learned`` it appends a row per
    agent and decision: (the AUV's tracking error (m), ||a - a*|| and ||a*|| of the
    translational accelerations (units of u_m), and whether a* is the teacher's consensus
    itself: its CBF-QP inactive, no component clipped)."""
    config = policies.get("learned_shield").configure(case.config(), checkpoint)
    base = MultiAUVEnv(config)
    env = CBFShield(base)
    learned = checkpoint.policy(base)
    teacher = ExpertPolicy(base, **teacher_settings)
    observations, _ = env.reset(seed=seed)
    sim = base.simulation
    collided, infos = False, {}
    while env.agents:
        mine, theirs = learned(observations), teacher(observations)
        if mix == MIXES[0]:
            errors = sim.tracking_error_array()[0, 0]
            nominal = teacher.nominal_action
            for index, agent in enumerate(mine):
                gap = np.linalg.norm(mine[agent][:3] - theirs[agent][:3])
                linear = bool(
                    np.abs(theirs[agent][:3] - nominal[index, :3]).max() <= 1e-4
                    and np.abs(nominal[index]).max() < 1.0 - 1e-6
                )
                record.append((errors[index], gap, np.linalg.norm(theirs[agent][:3]), linear))
            actions = mine
        elif mix == MIXES[3]:
            actions = theirs
        else:
            motion, bit = (mine, theirs) if mix == MIXES[1] else (theirs, mine)
            actions = {a: np.concatenate([motion[a][:5], bit[a][5:]]) for a in mine}
        observations, _, _, _, infos = env.step(actions)
        collided = collided or any(info["collision"] for info in infos.values())
    final = max(float(info["position_error"]) for info in infos.values())
    return success(collided, final, case.tolerance)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    parser.add_argument("checkpoint", help="a learned-communication model.zip")
    parser.add_argument("--scenario", default="dense_swarm", help="a scenario of the full suite")
    parser.add_argument("--seeds", type=int, nargs="+", default=list(range(20)), help="seeds")
    parser.add_argument(
        "--max-time", type=float, default=None, help="episode length, s (default: the suite's)"
    )
    args = parser.parse_args(argv)
    cases = {case.scenario: case for case in suites.get("full").cases}
    if args.scenario not in cases:
        parser.error(f"--scenario {args.scenario!r} is invalid: expected one of {list(cases)}")
    checkpoint = Checkpoint(args.checkpoint)
    teacher_settings = teacher_of(args.checkpoint)
    if checkpoint.comm_mode != "learned":
        parser.error(f"{args.checkpoint}: comm_mode {checkpoint.comm_mode!r}, expected learned")
    case = cases[args.scenario]
    if args.max_time is not None:
        if not args.max_time > 0:
            parser.error(f"--max-time {args.max_time} is invalid: expected a value > 0 s")
        case = dataclasses.replace(case, max_time=args.max_time)
    print(f"{args.scenario}, the full suite's episodes, seeds {args.seeds}, under the shield;")
    print(f"the teacher: ExpertPolicy({teacher_settings})")
    print("| actions | success |\n| --- | --- |")
    record: list[tuple[float, float, float, bool]] = []
    for mix in MIXES:
        wins = [run(checkpoint, teacher_settings, case, seed, mix, record) for seed in args.seeds]
        print(f"| {mix} | {np.mean(wins):.0%} |", flush=True)
    rows = np.array(record)
    print("\n| tracking error (m) | decisions | mean \\|a - a*\\| | mean \\|a*\\| |")
    print("| --- | --- | --- | --- |")
    for low, high in itertools.pairwise(BINS):
        inside = (rows[:, 0] >= low) & (rows[:, 0] < high)
        if inside.any():
            gap, size = rows[inside, 1].mean(), rows[inside, 2].mean()
            print(f"| [{low:g}, {high:g}) | {inside.sum()} | {gap:.3f} | {size:.3f} |")
    small = (rows[:, 3] > 0.5) & (rows[:, 2] > 1e-9) & (rows[:, 2] < 0.1)
    if small.any():
        relative = np.median(rows[small, 1] / rows[small, 2])
        print(
            f"\nwhere the teacher's action is its unclipped consensus (its QP inactive) and "
            f"under 0.1 u_m ({small.sum()} decisions): median ||a - a*|| / ||a*|| = "
            f"{relative:.2g}"
        )


if __name__ == "__main__":
    main()
