"""Reproduce the paper's two experiments, its figures and its numbers, side by side.

``auv-marl reproduce --out DIR`` runs (seed 0 by default, the same initial states in
every run):

1. the nominal IET controller (27)-(28), 40 s, no obstacles (scenario ``paper_nominal``);
2. the CBF-QP controller (the expert: (27) filtered by (75)-(78)), 120 s, the paper's
   five obstacles (scenario ``paper``);
3. the same expert without obstacles, 120 s: the reference against which the
   recovery of consensus after each avoidance is judged;
4. the nominal controller over the CBF-QP run's 120 s, no obstacles: the trigger over
   the whole run (:mod:`auv_marl.trigger_timeline`).

It writes the figures (``nominal/``, ``cbf/`` and ``timeline.png``), ``results.md`` (the
tables beside the paper's numbers) and ``results.json``. :func:`sensitivity` reruns both experiments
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
from auv_marl.metrics import avoidance_intervals, consensus_loss, recovery_time
from auv_marl.policies import ExpertPolicy, NominalIETPolicy
from auv_marl.policies.nominal import PAPER_GAIN
from auv_marl.rollout import Policy, Run, rollout
from auv_marl.runs import atomic_write_text
from auv_marl.topology import build_graph
from auv_marl.trigger_timeline import BroadcastBins, broadcast_bins, inter_events, reduction

__all__ = [
    "PAPER",
    "Reproduction",
    "float32_effect",
    "float32_table",
    "markdown_table",
    "results",
    "run_experiments",
    "sensitivity",
    "stability",
    "stability_table",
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
LOSS_TOLERANCE = 1.0
"""Consensus is lost while the team error is more than this many metres above the
obstacle-free run's (the 1 m of ``settling_time_1m``)."""
BIN_WIDTH = 10.0
"""Width of the trigger timeline's bins, s."""


@dataclass
class Reproduction:
    """The three runs and their configurations (see the module docstring)."""

    nominal: Run
    cbf: Run
    reference: Run
    nominal_config: EnvConfig
    cbf_config: EnvConfig
    obstacle_positions: np.ndarray
    nominal_long: Run
    """The nominal controller over the CBF-QP run's duration, no obstacles."""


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


def _long(nominal: EnvConfig, cbf: EnvConfig) -> EnvConfig:
    return dataclasses.replace(nominal, max_time=cbf.max_time)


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
    long_config = _long(nominal_config, cbf_config)
    total = (
        nominal_config.steps_per_episode
        + 2 * cbf_config.steps_per_episode
        + long_config.steps_per_episode
    )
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
        env = auv_marl.parallel_env(config=long_config)
        nominal_long = rollout(env, counted(NominalIETPolicy(env)), seed=seed)
    return Reproduction(
        nominal, cbf, reference, nominal_config, cbf_config, obstacles, nominal_long
    )


def _counts_at(run: Run, t: float, forced: bool = False) -> list[int]:
    """Broadcasts (or forced ones) over [0, t], the sample at exactly t included."""
    k = min(int(np.searchsorted(run.times, t - 1e-9)), len(run.times) - 1)
    return [int(c) for c in (run.forced_counts if forced else run.trigger_counts)[k]]


def _counts_before(run: Run, t: float) -> list[int]:
    """Broadcasts over [0, t)."""
    return [int(c) for c in run.triggered[run.times < t - 1e-9].sum(axis=0)]


def _bins_figures(bins: BroadcastBins) -> dict[str, Any]:
    span = np.diff(bins.edges)
    return {
        "edges": bins.edges.tolist(),
        "rate": bins.rate.tolist(),
        "forced_rate": (bins.forced.mean(axis=1) / span).tolist(),
        "triggered_rate": (bins.triggered.mean(axis=1) / span).tolist(),
        "forced": bins.forced.tolist(),
        "triggered": bins.triggered.tolist(),
        "at_end": (bins.at_end_forced + bins.at_end_triggered).tolist(),
        "min_gap": bins.min_gap.tolist(),
        "min_triggered_gap": bins.min_triggered_gap.tolist(),
        "min_bound": bins.min_bound.tolist(),
        "max_b": bins.max_b.tolist(),
    }


def timeline(
    run: Run, config: EnvConfig, bounded: bool, gain: tuple[float, ...] = PAPER_GAIN
) -> dict[str, Any]:
    """The trigger over ``run`` (:mod:`auv_marl.trigger_timeline`): 10 s bins, the
    reductions at 40 s and over the run, and (``bounded``: a run of the nominal (27) with
    the diagonal gain ``gain``, to which the paper's bound applies) the inter-event bound
    and how often it held (and how often it was above one physics step, so that it could
    have failed at all)."""
    events = inter_events(run, config, gain, bounded=bounded)
    bins = broadcast_bins(run, events, BIN_WIDTH)
    triggered = ~events.forced
    one_step = triggered & (events.gap <= run.dt + 1e-9)
    late = (run.times >= run.duration - 40.0 - 1e-9) & (run.times < run.duration - 1e-9)
    graph = build_graph(config.topology, config.n_agents)
    figures: dict[str, Any] = {
        "bins": _bins_figures(bins),
        "a": (1.0 + max(abs(k) for k in gain) * graph.pinning).tolist(),  # per AUV, 1/s
        "duration": run.duration,
        "reduction_40s": reduction(run, min(40.0, run.duration)),
        "reduction_all": reduction(run),
        "rate_all": float(run.trigger_counts[-1].mean() / run.duration),
        "rate_first_40s": float(
            np.mean(_counts_at(run, min(40.0, run.duration))) / min(40.0, run.duration)
        ),
        "steps_with_a_broadcast_last_40s": int(run.triggered[late].any(axis=1).sum()),
        "steps_last_40s": int(late.sum()),
        "first_one_step_gap": float(events.time[one_step].min()) if one_step.any() else None,
        "triggered_gaps": int(triggered.sum()),
    }
    if bounded:
        held = triggered & ~np.isnan(events.bound)
        figures["bound_held"] = int((events.gap[held] >= events.bound[held] - 1e-12).sum())
        figures["bound_checked"] = int(held.sum())
        # a bound below one physics step cannot fail in a sampled run
        figures["bound_above_a_step"] = int((events.bound[held] > run.dt + 1e-12).sum())
    return figures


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
    team_speed = np.linalg.norm(cbf.rates[..., :3], axis=-1).mean(axis=1)  # (T,)
    avoidances = []
    intervals = avoidance_intervals(cbf.times, cbf.obstacle_distances, cbf.safety_distances, NEAR)
    for k, (start, end, obstacles) in enumerate(intervals):
        recovery = recovery_time(cbf.times, error, free, end, RECOVERY_TOLERANCE)
        next_start = intervals[k + 1][0] if k + 1 < len(intervals) else math.inf
        lost, peak, lost_from, lost_until = consensus_loss(
            cbf.times, error, start, end, LOSS_TOLERANCE, free
        )
        during = (cbf.times >= start - 1e-9) & (cbf.times <= end + 1e-9)
        avoidances.append(
            {
                "obstacles": [o + 1 for o in obstacles],
                "start": start,
                "end": end,
                "recovery_time": recovery,
                "interrupted": bool(math.isnan(recovery) or end + recovery > next_start),
                "loss_duration": lost,
                "loss_peak": peak,
                "loss_start": lost_from,
                "loss_end": lost_until,
                "min_team_speed": float(team_speed[during].min()),
            }
        )
    comms = reproduction.nominal_config.comms
    divisor = comms.threshold_divisor or reproduction.nominal_config.n_agents
    convergence_start = max(horizon - 10.0, 0.0)
    return {
        "horizon": horizon,
        "dt": dt,
        "nominal_counts_40s": nominal_counts,
        "nominal_counts_before_40s": _counts_before(nominal, horizon),
        "nominal_forced_40s": _counts_at(nominal, horizon, forced=True),
        "cbf_counts_40s": cbf_counts,
        "cbf_counts_before_40s": _counts_before(cbf, horizon),
        "cbf_forced_40s": _counts_at(cbf, horizon, forced=True),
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
            + comms.threshold_floor
        ),
        "nominal_error_end": float(nominal.position_errors[-1].max()),
        "cbf_error_end": float(error[-1]),
        "reference_error_end": float(free[-1]),
        "nominal_min_inter_event_time": float(nominal.min_inter_event_time.min()),
        "cbf_min_inter_event_time": float(cbf.min_inter_event_time.min()),
        "timeline": {
            "nominal": timeline(
                reproduction.nominal_long,
                _long(reproduction.nominal_config, reproduction.cbf_config),
                True,
            ),
            "cbf": timeline(cbf, reproduction.cbf_config, False),
        },
    }


def _counts(values: list[int]) -> str:
    return " ".join(str(v) for v in values)


def _seconds(value: float | None) -> str:
    return "-" if value is None or math.isnan(value) else f"{value:.2f}"


def markdown_table(figures: dict[str, Any]) -> str:
    """The results table beside the paper's numbers, and the trigger over time (markdown)."""
    p = PAPER
    nominal_reduction = float(np.mean(figures["nominal_reduction"]))
    horizon = figures["horizon"]
    long, cbf_line = figures["timeline"]["nominal"], figures["timeline"]["cbf"]
    duration = long["duration"]
    rows = [
        (
            f"broadcasts per AUV over [0, {horizon:g}] s, nominal (AUV 1-5)",
            _counts(p["nominal_counts_40s"]),
            _counts(figures["nominal_counts_40s"])
            + f" (over [0, {horizon:g}) s: {_counts(figures['nominal_counts_before_40s'])})",
        ),
        (
            "of which forced window-start samples kT",
            "not stated",
            _counts(figures["nominal_forced_40s"]),
        ),
        (
            f"broadcasts per AUV over [0, {horizon:g}] s, CBF-QP",
            _counts(p["cbf_counts_40s"]),
            _counts(figures["cbf_counts_40s"])
            + f" (over [0, {horizon:g}) s: {_counts(figures['cbf_counts_before_40s'])})",
        ),
        (
            f"communication reduction vs every-step broadcast at {horizon:g} s, nominal (mean)",
            f"{100 * p['communication_reduction']:.1f} %",
            f"{100 * nominal_reduction:.1f} %",
        ),
        (
            f"the same over {duration:g} s: nominal (no obstacles) / CBF-QP",
            "not stated",
            f"{100 * long['reduction_all']:.1f} % / {100 * cbf_line['reduction_all']:.1f} %",
        ),
        (
            f"broadcasts per AUV per s over the first {horizon:g} s / over {duration:g} s: "
            "nominal; CBF-QP",
            "not stated",
            f"{long['rate_first_40s']:.2f} / {long['rate_all']:.2f}; "
            f"{cbf_line['rate_first_40s']:.2f} / {cbf_line['rate_all']:.2f}",
        ),
        (
            f"physics steps with a broadcast over the last 40 s of {duration:g}, nominal "
            "(3200 of them inside the active windows)",
            "not stated",
            f"{long['steps_with_a_broadcast_last_40s']} of {long['steps_last_40s']}",
        ),
        (
            f"increase of the counts with the QP (at {horizon:g} s)",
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
            "recovery after an avoidance (back within 0.5 m of the obstacle-free run)",
            "about 4 s (undefined)",
            ", ".join(_recovery(a) for a in figures["avoidances"]) or "no avoidance",
        ),
        (
            f"consensus lost around an avoidance (team error > {LOSS_TOLERANCE:g} m above the "
            "obstacle-free run's): time, peak error",
            "not stated",
            ", ".join(_loss(a) for a in figures["avoidances"]) or "no avoidance",
        ),
        (
            "slowest mean team speed during an avoidance",
            "not stated",
            ", ".join(
                f"obstacle {'+'.join(str(o) for o in a['obstacles'])}: "
                f"{a['min_team_speed']:.1f} m/s"
                for a in figures["avoidances"]
            )
            or "no avoidance",
        ),
        (
            f"consensus error after convergence, nominal (max over the last 10 s of {horizon:g})",
            "not stated",
            f"{figures['nominal_error_after_convergence']:.3f} m "
            f"(sqrt of the threshold at {horizon - 10:g} s: "
            f"{figures['nominal_error_bound']:.2f} m)",
        ),
        (
            f"consensus error at {duration:g} s, CBF-QP with the obstacles (its obstacle-free "
            "reference run)",
            "not stated",
            f"{figures['cbf_error_end']:.3f} m ({figures['reference_error_end']:.3f} m)",
        ),
        (
            f"shortest gap between two broadcasts of an AUV, any kind, nominal over {horizon:g} s "
            f"/ CBF-QP over {duration:g} s (the triggered ones per bin: the timeline below)",
            "> 0 (no Zeno)",
            f"{figures['nominal_min_inter_event_time']:.2f} s / "
            f"{figures['cbf_min_inter_event_time']:.2f} s",
        ),
        (
            f"the paper's inter-event lower bound, nominal over {duration:g} s",
            "positive (not evaluated)",
            f"held for {long['bound_held']} of {long['bound_checked']} triggered gaps (b "
            f"evaluated on the same run; {long['bound_above_a_step']} of the bounds were "
            f"above one physics step, so that they could fail); it falls to "
            f"{_bound(long['bins']['min_bound'][-1])} s in the last bin, and the first "
            f"one-step gap ({run_dt(figures):g} s) is at "
            f"{_seconds(long['first_one_step_gap'])} s",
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
    lines += ["", timeline_table(figures["timeline"])]
    return "\n".join(lines)


def timeline_table(timelines: dict[str, Any]) -> str:
    """The trigger over time, in bins (markdown): broadcasts per AUV per second, forced +
    triggered, the shortest gap and (nominal) the paper's bound."""
    nominal, cbf = timelines["nominal"]["bins"], timelines["cbf"]["bins"]
    lines = [
        "Broadcasts per AUV per second in each bin (forced window-start samples + triggered), "
        "the shortest gap between two broadcasts of an AUV ending in the bin (any kind), and, "
        "for the nominal controller, the shortest triggered gap beside the smallest lower "
        "bound of Theorem 1 over those gaps and the largest constant b of those bounds (a = "
        f"1 + ||K|| c_i: {_counts_a(timelines['nominal']['a'])} 1/s for AUV 1-5):",
        "",
        "| bin (s) | nominal: rate (forced + triggered) | shortest gap (s) | shortest triggered "
        "gap (s) | paper's bound (s) | its largest b (m/s) | CBF-QP: rate (forced + triggered) "
        "| shortest gap (s) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    edges = nominal["edges"]
    for k in range(len(edges) - 1):
        lines.append(
            f"| {edges[k]:g}-{edges[k + 1]:g} "
            f"| {nominal['rate'][k]:.2f} ({nominal['forced_rate'][k]:.2f} + "
            f"{nominal['triggered_rate'][k]:.2f}) | {_seconds(nominal['min_gap'][k])} "
            f"| {_seconds(nominal['min_triggered_gap'][k])} "
            f"| {_bound(nominal['min_bound'][k])} | {_b(nominal['max_b'][k])} "
            f"| {cbf['rate'][k]:.2f} ({cbf['forced_rate'][k]:.2f} + "
            f"{cbf['triggered_rate'][k]:.2f}) | {_seconds(cbf['min_gap'][k])} |"
        )
    return "\n".join(lines) + "\n"


def run_dt(figures: dict[str, Any]) -> float:
    """The runs' physics step, s."""
    return float(figures["dt"])


def _counts_a(values: list[float]) -> str:
    return " ".join(f"{v:g}" for v in values)


def _b(value: float) -> str:
    return "-" if math.isnan(value) else f"{value:.1f}"


def _bound(value: float) -> str:
    return "-" if math.isnan(value) else f"{value:.4f}"


def _loss(avoidance: dict[str, Any]) -> str:
    obstacles = "+".join(str(o) for o in avoidance["obstacles"])
    if avoidance["loss_duration"] == 0:
        return f"obstacle {obstacles}: not lost (peak {avoidance['loss_peak']:.1f} m)"
    return (
        f"obstacle {obstacles}: {avoidance['loss_duration']:.1f} s "
        f"({avoidance['loss_start']:.1f}-{avoidance['loss_end']:.1f} s), "
        f"peak {avoidance['loss_peak']:.1f} m"
    )


def _recovery(avoidance: dict[str, Any]) -> str:
    obstacles = "+".join(str(o) for o in avoidance["obstacles"])
    time = avoidance["recovery_time"]
    text = "never" if math.isnan(time) else f"{time:.1f} s"
    return f"obstacle {obstacles}: {text}" + (
        " (then the next)" if avoidance["interrupted"] else ""
    )


def write(reproduction: Reproduction, out: Path) -> list[Path]:
    """Figures, results.md and results.json into ``out``."""
    from auv_marl.plots import (
        plot_obstacle_distances,
        plot_trigger,
        plot_trigger_timeline,
        save_run_figures,
    )

    out.mkdir(parents=True, exist_ok=True)
    beta1 = reproduction.nominal_config.comms.beta1
    paths = save_run_figures(reproduction.nominal, out / "nominal")
    paths.append(plot_trigger(reproduction.nominal, beta1, out / "nominal" / "trigger.png"))
    paths += save_run_figures(reproduction.cbf, out / "cbf", reproduction.obstacle_positions)
    paths.append(plot_trigger(reproduction.cbf, beta1, out / "cbf" / "trigger.png", until=40.0))
    paths.append(plot_obstacle_distances(reproduction.cbf, out / "cbf" / "obstacle_distances.png"))
    figures = results(reproduction)
    paths.append(
        plot_trigger_timeline(figures["timeline"], reproduction.cbf.dt, out / "timeline.png")
    )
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


def float32_effect(seeds: int = 5, progress: bool = True) -> list[dict[str, Any]]:
    """The nominal controller on ``paper_nominal`` (40 s) through the env's float32
    observations and through float64 ones, seeds 0 .. seeds - 1: the broadcasts per AUV at
    40 s and the team error at the end, per seed. The float64 run swaps one observation
    builder's output type (the spaces, and so every client, are float32: a measurement,
    not a mode)."""

    def run(seed: int, dtype: type) -> Run:
        env = auv_marl.parallel_env(config=auv_marl.scenarios.make("paper_nominal"))
        env._observer.dtype = dtype  # (private: see the docstring)
        return rollout(env, NominalIETPolicy(env), seed=seed)

    rows = []
    for seed in tqdm(range(seeds), desc="float32", unit="seed", disable=not progress):
        single, double = run(seed, np.float32), run(seed, np.float64)
        rows.append(
            {
                "seed": seed,
                "counts_float32": [int(c) for c in single.trigger_counts[-1]],
                "counts_float64": [int(c) for c in double.trigger_counts[-1]],
                "error_float32": float(single.position_errors[-1].max()),
                "error_float64": float(double.position_errors[-1].max()),
            }
        )
    return rows


def float32_table(rows: list[dict[str, Any]]) -> str:
    """:func:`float32_effect` as a markdown table."""
    lines = [
        "| seed | broadcasts at 40 s, float32 | float64 | largest difference per AUV "
        "| team error at 40 s, float32 / float64 (m) |",
        "| --- | --- | --- | --- | --- |",
    ]
    for row in rows:
        difference = max(
            abs(a - b) for a, b in zip(row["counts_float32"], row["counts_float64"], strict=True)
        )
        lines.append(
            f"| {row['seed']} | {_counts(row['counts_float32'])} "
            f"| {_counts(row['counts_float64'])} | {difference} "
            f"| {row['error_float32']:.3f} / {row['error_float64']:.3f} |"
        )
    return "\n".join(lines) + "\n"


def stability(seed: int = 0, progress: bool = True) -> list[dict[str, Any]]:
    """Theorem 1's conditions (:func:`auv_marl.theory.check_stability`) beside a 40 s
    nominal run of the same configuration and gain (``paper_nominal``'s start of ``seed``):
    the paper's configuration, each topology preset, K = 2 I with every follower pinned,
    and one pinned follower with K = 2 I and no off-window (omega = T)."""
    from auv_marl.theory import check_stability

    base = auv_marl.scenarios.make("paper_nominal")
    doubled = (2.0,) * 5

    def topology(preset: str) -> EnvConfig:
        return dataclasses.replace(base, topology=TopologyConfig(preset=preset))

    single = dataclasses.replace(
        base,
        n_agents=1,
        topology=TopologyConfig(preset="custom", adjacency=((0.0,),), pinning=(1.0,)),
        comms=dataclasses.replace(base.comms, window=base.comms.period),
    )
    cases: list[tuple[str, EnvConfig, tuple[float, ...]]] = [
        ("paper (mixed_tree, K = diag(2, 2, 2, 1, 1))", base, PAPER_GAIN),
        *(
            (f"{p}, paper K", topology(p), PAPER_GAIN)
            for p in ("all_pinned", "chain", "ring_one_pin")
        ),
        ("all_pinned, K = 2 I", topology("all_pinned"), doubled),
        ("one pinned follower, K = 2 I, omega = T (no off-window)", single, doubled),
    ]
    rows = []
    for label, config, gain in tqdm(cases, desc="stability", unit="case", disable=not progress):
        report = check_stability(config, gain)
        env = auv_marl.parallel_env(config=config)
        run = rollout(env, NominalIETPolicy(env, gain=gain), seed=seed)
        comms = config.comms
        divisor = comms.threshold_divisor or config.n_agents
        q = report.quantities
        rows.append(
            {
                "configuration": label,
                "lambda_min_S": float(q["lambda_min_S"]),
                "two_rho": float(2.0 * q["rho"]),
                "condition_1": bool(report.condition_1),
                "Delta": float(q["Delta"]),
                "r": float(q["r"]),
                "gamma": float(q["gamma"]),
                "guaranteed": bool(report.condition_2),
                "error_40s": float(run.position_errors[-1].max()),
                "threshold_scale_40s": math.sqrt(
                    comms.beta2 / divisor * math.exp(-comms.sigma * run.duration)
                    + comms.threshold_floor
                ),
            }
        )
    return rows


def stability_table(rows: list[dict[str, Any]]) -> str:
    """:func:`stability` as a markdown table."""
    lines = [
        "| configuration | lambda_min(S) | 2 rho | (1) | Delta | verdict | simulation: team "
        "error at 40 s (sqrt of the threshold then) |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for row in rows:
        if not row["condition_1"]:
            delta = "-"
        elif math.isfinite(row["Delta"]):
            delta = f"{row['Delta']:.3g} (r = {row['r']:.2g}, gamma = {row['gamma']:.3g})"
        else:
            delta = "n/a"
        verdict = "guaranteed" if row["guaranteed"] else "not guaranteed"
        lines.append(
            f"| {row['configuration']} | {row['lambda_min_S']:.3f} | {row['two_rho']:.3f} "
            f"| {'holds' if row['condition_1'] else 'fails'} | {delta} | {verdict} "
            f"| {row['error_40s']:.3f} m ({row['threshold_scale_40s']:.2f} m) |"
        )
    return "\n".join(lines) + "\n"
