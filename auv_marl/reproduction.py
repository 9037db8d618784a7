"""Reproduce the paper's two experiments, its figures and its numbers, side by side.

``auv-marl reproduce --out DIR`` runs (seed 0 by default, the same initial states in
every run):

1. the nominal IET controller (27)-(28), 40 s, no obstacles (scenario ``paper_nominal``);
2. the CBF-QP controller (the expert: (27) filtered by (75)-(78)), 120 s, the paper's
   five obstacles (scenario ``paper``);
3. the same expert without obstacles, 120 s: the reference against which the
   recovery of consensus after each avoidance is judged.

It writes the figures (``nominal/`` and ``cbf/``), ``results.md`` (the table beside the
paper's numbers) and ``results.json``. :func:`sensitivity` reruns both experiments
under other interpretation choices (topology, trigger threshold, residual f,
saturation before the filter) for ``docs/reproduction.md``.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

import auv_marl
from auv_marl import jsonio
from auv_marl.config import EnvConfig, ObstacleConfig, TopologyConfig
from auv_marl.env import MultiAUVEnv
from auv_marl.metrics import avoidance_intervals, recovery_time
from auv_marl.policies import ExpertPolicy, NominalIETPolicy
from auv_marl.rollout import Policy, Run, rollout
from auv_marl.runs import atomic_write_text

__all__ = [
    "PAPER",
    "Reproduction",
    "markdown_table",
    "results",
    "run_experiments",
    "sensitivity",
    "write",
]

PAPER: dict[str, Any] = {
    "nominal_counts_40s": [137, 133, 149, 138, 135],
    "cbf_counts_40s": [165, 161, 159, 164, 165],
    "communication_reduction": 0.965,
    "cbf_increase_stated": 0.191,
    "cbf_increase_from_counts": 814 / 692 - 1.0,  # its own counts: 165+161+... / 137+133+...
    "safety_distance": 15.0,
    "recovery_time": 4.0,
}
"""The paper's reported figures (Section 4)."""

NEAR = 5.0
"""An avoidance lasts while some AUV is within this many metres of an obstacle's D_s."""
RECOVERY_TOLERANCE = 0.5
"""Recovered: the team error is back within this many metres of the obstacle-free run's."""


@dataclass
class Reproduction:
    """The three runs and their configurations (see the module docstring)."""

    nominal: Run
    cbf: Run
    reference: Run
    nominal_config: EnvConfig
    cbf_config: EnvConfig
    obstacle_positions: np.ndarray


@contextmanager
def _progress(total: int, enabled: bool) -> Iterator[Callable[[Policy], Policy]]:
    """A progress bar over env steps; yields a wrapper that counts a policy's calls."""
    with tqdm(total=total, unit="step", disable=not enabled, desc="reproduce") as bar:

        def counted(policy: Policy) -> Policy:
            def call(obs: dict[str, np.ndarray]) -> dict[str, Any]:
                bar.update(1)
                return policy(obs)

            return call

        yield counted


def _expert_free(config: EnvConfig) -> EnvConfig:
    return dataclasses.replace(config, obstacles=ObstacleConfig())


def _warm_up(config: EnvConfig, make_policy: Callable[[MultiAUVEnv], Policy], shield: bool) -> None:
    """One step of the nominal and of the CBF-QP experiment's env and policy (what the
    first call of each compiled kernel compiles), outside the progress bar."""
    for env in (
        auv_marl.parallel_env(config=dataclasses.replace(config, obstacles=ObstacleConfig())),
        auv_marl.parallel_env(config=config, shield=shield),
    ):
        for policy in (NominalIETPolicy(env), make_policy(env)):
            obs, _ = env.reset(seed=0)
            env.step(policy(obs))


def run_experiments(
    seed: int = 0,
    progress: bool = True,
    nominal_config: EnvConfig | None = None,
    cbf_config: EnvConfig | None = None,
    cbf_policy: Callable[[MultiAUVEnv], Policy] = ExpertPolicy,
    shield: bool = False,
) -> Reproduction:
    """Run the nominal experiment, the CBF-QP experiment and its obstacle-free reference.

    Args:
        seed: episode seed (the initial states; the same in the three runs).
        progress: show a progress bar (on stderr).
        nominal_config, cbf_config: default ``paper_nominal`` and ``paper``.
        cbf_policy: builds the CBF-QP experiment's policy from its env (default the expert).
        shield: run the CBF-QP experiment and its reference in shielded envs.
    """
    nominal_config = nominal_config or auv_marl.scenarios.make("paper_nominal")
    cbf_config = cbf_config or auv_marl.scenarios.make("paper")
    total = nominal_config.steps_per_episode + 2 * cbf_config.steps_per_episode
    if progress:  # the first steps compile the kernels: no bar (its ETA would be hours)
        print(
            "compiling the numerical kernels (the first use on a machine takes 10-30 s; "
            "cached after)...",
            file=sys.stderr,
            flush=True,
        )
        _warm_up(cbf_config, cbf_policy, shield)
    with _progress(total, progress) as counted:
        env = auv_marl.parallel_env(config=nominal_config)
        nominal = rollout(env, counted(NominalIETPolicy(env)), seed=seed)
        env = auv_marl.parallel_env(config=cbf_config, shield=shield)
        obstacles = env.snapshot().obstacle_positions
        cbf = rollout(env, counted(cbf_policy(env)), seed=seed)
        env = auv_marl.parallel_env(config=_expert_free(cbf_config), shield=shield)
        reference = rollout(env, counted(cbf_policy(env)), seed=seed)
    return Reproduction(nominal, cbf, reference, nominal_config, cbf_config, obstacles)


def _counts_at(run: Run, t: float) -> list[int]:
    k = min(int(np.searchsorted(run.times, t - 1e-9)), len(run.times) - 1)
    return [int(c) for c in run.trigger_counts[k]]


def _window_max(run: Run, start: float, end: float) -> float:
    inside = (run.times >= start - 1e-9) & (run.times <= end + 1e-9)
    return float(run.position_errors[inside].max())


def results(reproduction: Reproduction) -> dict[str, Any]:
    """The figures of the results table (SI units; counts and fractions)."""
    nominal, cbf, reference = reproduction.nominal, reproduction.cbf, reproduction.reference
    dt = nominal.dt
    horizon = min(40.0, nominal.duration, cbf.duration)
    nominal_counts = _counts_at(nominal, horizon)
    cbf_counts = _counts_at(cbf, horizon)
    every_step = horizon / dt
    error = cbf.position_errors.max(axis=1)
    free = reference.position_errors.max(axis=1)
    avoidances = []
    intervals = avoidance_intervals(cbf.times, cbf.obstacle_distances, cbf.safety_distances, NEAR)
    for k, (start, end, obstacles) in enumerate(intervals):
        recovery = recovery_time(cbf.times, error, free, end, RECOVERY_TOLERANCE)
        next_start = intervals[k + 1][0] if k + 1 < len(intervals) else math.inf
        avoidances.append(
            {
                "obstacles": [o + 1 for o in obstacles],
                "start": start,
                "end": end,
                "recovery_time": recovery,
                "interrupted": bool(math.isnan(recovery) or end + recovery > next_start),
            }
        )
    comms = reproduction.nominal_config.comms
    divisor = comms.threshold_divisor or reproduction.nominal_config.n_agents
    convergence_start = max(horizon - 10.0, 0.0)
    return {
        "horizon": horizon,
        "nominal_counts_40s": nominal_counts,
        "cbf_counts_40s": cbf_counts,
        "cbf_counts_end": [int(c) for c in cbf.trigger_counts[-1]],
        "nominal_reduction": [1.0 - c / every_step for c in nominal_counts],
        "cbf_reduction_40s": [1.0 - c / every_step for c in cbf_counts],
        "cbf_increase": sum(cbf_counts) / sum(nominal_counts) - 1.0,
        "min_distance": cbf.obstacle_distances.min(axis=0).tolist(),  # (n, m)
        "min_clearance": float((cbf.obstacle_distances - cbf.safety_distances).min()),
        "collided": bool(cbf.collided),
        "avoidances": avoidances,
        "nominal_error_after_convergence": _window_max(nominal, convergence_start, horizon),
        "nominal_error_bound": math.sqrt(
            comms.beta2 / divisor * math.exp(-comms.sigma * convergence_start)
        ),
        "nominal_error_end": float(nominal.position_errors[-1].max()),
        "cbf_error_end": float(error[-1]),
        "reference_error_end": float(free[-1]),
        "nominal_min_inter_event_time": float(nominal.min_inter_event_time.min()),
        "cbf_min_inter_event_time": float(cbf.min_inter_event_time.min()),
    }


def _counts(values: list[int]) -> str:
    return " ".join(str(v) for v in values)


def markdown_table(figures: dict[str, Any]) -> str:
    """The results table beside the paper's numbers (markdown)."""
    p = PAPER
    nominal_reduction = float(np.mean(figures["nominal_reduction"]))
    rows = [
        (
            "trigger counts at 40 s, nominal (AUV 1-5)",
            _counts(p["nominal_counts_40s"]),
            _counts(figures["nominal_counts_40s"]),
        ),
        (
            "trigger counts at 40 s, CBF-QP",
            _counts(p["cbf_counts_40s"]),
            _counts(figures["cbf_counts_40s"]),
        ),
        (
            "communication reduction vs every-step broadcast, nominal (mean)",
            f"{100 * p['communication_reduction']:.1f} %",
            f"{100 * nominal_reduction:.1f} %",
        ),
        (
            "increase of the counts with the QP (at 40 s)",
            f"+{100 * p['cbf_increase_stated']:.1f} % stated (+"
            f"{100 * p['cbf_increase_from_counts']:.1f} % from its counts)",
            f"{100 * figures['cbf_increase']:+.1f} %",
        ),
        (
            "minimum AUV-obstacle centre distance",
            ">= 15 m",
            f"{min(min(row) for row in figures['min_distance']):.3f} m"
            + (" (COLLISION)" if figures["collided"] else ""),
        ),
        (
            "recovery of consensus after an avoidance",
            "about 4 s",
            ", ".join(_recovery(a) for a in figures["avoidances"]) or "no avoidance",
        ),
        (
            "consensus error after convergence, nominal (max over the last 10 s)",
            "not stated",
            f"{figures['nominal_error_after_convergence']:.3f} m "
            f"(bound {figures['nominal_error_bound']:.2f} m)",
        ),
        (
            "consensus error at 120 s, CBF-QP (obstacle-free run)",
            "not stated",
            f"{figures['cbf_error_end']:.3f} m ({figures['reference_error_end']:.3f} m)",
        ),
        (
            "shortest inter-event time, nominal / CBF-QP",
            "> 0 (no Zeno)",
            f"{figures['nominal_min_inter_event_time']:.2f} s / "
            f"{figures['cbf_min_inter_event_time']:.2f} s",
        ),
    ]
    lines = ["| quantity | paper | auv-marl |", "| --- | --- | --- |"]
    lines += [f"| {a} | {b} | {c} |" for a, b, c in rows]
    distances = figures["min_distance"]
    lines += ["", "Minimum distance (m) of each AUV to each obstacle centre (D_s = 15 m):", ""]
    lines.append(
        "| AUV | " + " | ".join(f"obstacle {o + 1}" for o in range(len(distances[0]))) + " |"
    )
    lines.append("| --- |" + " --- |" * len(distances[0]))
    lines += [
        f"| {i + 1} | " + " | ".join(f"{d:.3f}" for d in row) + " |"
        for i, row in enumerate(distances)
    ]
    return "\n".join(lines) + "\n"


def _recovery(avoidance: dict[str, Any]) -> str:
    obstacles = "+".join(str(o) for o in avoidance["obstacles"])
    time = avoidance["recovery_time"]
    text = "never" if math.isnan(time) else f"{time:.1f} s"
    return f"obstacle {obstacles}: {text}" + (
        " (then the next)" if avoidance["interrupted"] else ""
    )


def write(reproduction: Reproduction, out: Path) -> list[Path]:
    """Figures, results.md and results.json into ``out``."""
    from auv_marl.plots import plot_obstacle_distances, plot_trigger, save_run_figures

    out.mkdir(parents=True, exist_ok=True)
    beta1 = reproduction.nominal_config.comms.beta1
    paths = save_run_figures(reproduction.nominal, out / "nominal")
    paths.append(plot_trigger(reproduction.nominal, beta1, out / "nominal" / "trigger.png"))
    paths += save_run_figures(reproduction.cbf, out / "cbf", reproduction.obstacle_positions)
    paths.append(plot_trigger(reproduction.cbf, beta1, out / "cbf" / "trigger.png", until=40.0))
    paths.append(plot_obstacle_distances(reproduction.cbf, out / "cbf" / "obstacle_distances.png"))
    figures = results(reproduction)
    table = out / "results.md"
    atomic_write_text(
        table, "# Reproduction: the paper's numbers beside auv-marl's\n\n" + markdown_table(figures)
    )
    data = out / "results.json"
    atomic_write_text(data, jsonio.dumps({"paper": PAPER, "auv_marl": figures}))
    return [*paths, table, data]


def sensitivity(seed: int = 0, progress: bool = True) -> list[dict[str, Any]]:
    """Both experiments under other readings of the paper; one row per variant.

    Variants: the topology (each preset), the trigger threshold's divisor (1 and n^2
    besides the literal n), the residual f (damping, nonlinear) and saturation before
    the filter (the shield around the saturated nominal controller instead of the QP
    on the unsaturated u).
    """
    nominal, cbf = auv_marl.scenarios.make("paper_nominal"), auv_marl.scenarios.make("paper")
    n = nominal.n_agents

    def comms(divisor: float) -> dict[str, EnvConfig]:
        return {
            name: dataclasses.replace(
                config, comms=dataclasses.replace(config.comms, threshold_divisor=divisor)
            )
            for name, config in (("nominal", nominal), ("cbf", cbf))
        }

    def dynamics(residual: str) -> dict[str, EnvConfig]:
        return {
            name: dataclasses.replace(
                config, dynamics=dataclasses.replace(config.dynamics, residual=residual)
            )
            for name, config in (("nominal", nominal), ("cbf", cbf))
        }

    def topology(preset: str) -> dict[str, EnvConfig]:
        return {
            name: dataclasses.replace(config, topology=TopologyConfig(preset=preset))
            for name, config in (("nominal", nominal), ("cbf", cbf))
        }

    variants: list[tuple[str, dict[str, EnvConfig], Callable[[MultiAUVEnv], Policy] | None]] = [
        ("paper defaults (mixed_tree, beta_2 / n, f = 0, QP on unsaturated u)", {}, None),
        *((f"topology {p}", topology(p), None) for p in ("all_pinned", "chain", "ring_one_pin")),
        ("threshold beta_2 (divisor 1)", comms(1.0), None),
        (f"threshold beta_2 / n^2 (divisor {n * n})", comms(float(n * n)), None),
        ("f = damping -0.1 v(t - tau)", dynamics("damping"), None),
        ("f = nonlinear (damping, drag, pitch restoring)", dynamics("nonlinear"), None),
        ("saturated u, then the shield (instead of the expert)", {}, NominalIETPolicy),
    ]
    rows = []
    for name, configs, policy in variants:
        reproduction = run_experiments(
            seed,
            progress,
            configs.get("nominal", nominal),
            configs.get("cbf", cbf),
            policy or ExpertPolicy,
            shield=policy is NominalIETPolicy,
        )
        figures = results(reproduction)
        rows.append({"variant": name, **figures})
    return rows


def sensitivity_table(rows: list[dict[str, Any]]) -> str:
    """The sensitivity rows as a markdown table."""
    lines = [
        "| variant | nominal counts at 40 s | reduction | CBF-QP counts at 40 s | increase "
        "| min distance (m) | recoveries (s) | error at 40 s / 120 s (m) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for row in rows:
        recoveries = " ".join(
            "-" if math.isnan(a["recovery_time"]) else f"{a['recovery_time']:.1f}"
            for a in row["avoidances"]
        )
        lines.append(
            f"| {row['variant']} | {_counts(row['nominal_counts_40s'])} "
            f"| {100 * np.mean(row['nominal_reduction']):.1f} % "
            f"| {_counts(row['cbf_counts_40s'])} | {100 * row['cbf_increase']:+.1f} % "
            f"| {min(min(r) for r in row['min_distance']):.3f}"
            + (" COLLISION" if row["collided"] else "")
            + f" | {recoveries} | {row['nominal_error_end']:.3f} / {row['cbf_error_end']:.3f} |"
        )
    return "\n".join(lines) + "\n"
