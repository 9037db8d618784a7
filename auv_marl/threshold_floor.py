"""The threshold floor study: ``auv-marl study threshold-floor --out DIR``.

The paper's threshold (beta_2 / n) exp(-sigma t) decays by e^{-12} over the 120 s run,
so its trigger returns to nearly every step late in a run (docs/reproduction.md, "The
trigger over time"). ``CommsConfig.threshold_floor`` = epsilon adds a floor, the mixed
trigger of the event-triggered literature: g_i = ||e||^2 - beta_1 Theta_i - (beta_2 / n)
exp(-sigma t) - epsilon. For each epsilon and seed this runs the nominal controller (27)
on ``paper_nominal`` stretched to 120 s (no obstacles) and the expert on ``paper``, and
reports, as mean and 95 % t-interval over the seeds:

- the long-run broadcast rate (per AUV per second over the last 40 s) and the rate over
  the whole run;
- the rate ceiling the paper's inter-event bound gives: (omega / T) / (the smallest
  bound over the last 40 s) + 1 / T (triggered broadcasts only in the active part of
  each period, then the forced window-start samples), for the nominal run
  (:mod:`auv_marl.trigger_timeline`; evaluated on the same run, so a check of
  consistency, not a prediction; above 80 per second it says nothing);
- the consensus error: the largest team error over [80, 120) s of the nominal run beside
  sqrt((beta_2 / n) exp(-sigma 80) + epsilon), the trigger's scale for the measurement
  error at 80 s (not a bound on the consensus error), and the expert's final error,
  clearance and collisions.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

import auv_marl
from auv_marl import jsonio
from auv_marl.baselines.statistics import mean_interval
from auv_marl.config import EnvConfig
from auv_marl.policies import ExpertPolicy, NominalIETPolicy
from auv_marl.policies.nominal import PAPER_GAIN
from auv_marl.rollout import rollout
from auv_marl.runs import atomic_path, atomic_write_text
from auv_marl.trigger_timeline import inter_events

__all__ = ["FLOORS", "LATE", "markdown", "run_seed", "run_study", "write"]

FLOORS = (0.0, 0.01, 0.1, 1.0, 10.0)
"""epsilon values of the study, (m^2 + (m/s)^2)."""
LATE = 40.0
"""The long run: the last this many seconds of the 120 s run."""

METRICS = (
    "late_rate",
    "rate",
    "rate_ceiling",
    "late_error",
    "error_bound",
    "shortest_gap",
    "expert_late_rate",
    "expert_final_error",
    "expert_min_clearance",
    "expert_collided",
)


def _with_floor(config: EnvConfig, floor: float) -> EnvConfig:
    return dataclasses.replace(
        config, comms=dataclasses.replace(config.comms, threshold_floor=float(floor))
    )


def run_seed(floor: float, seed: int) -> dict[str, float]:
    """The study's figures (module docstring) for one epsilon and one seed."""
    expert_config = _with_floor(auv_marl.scenarios.make("paper"), floor)
    nominal_config = dataclasses.replace(
        _with_floor(auv_marl.scenarios.make("paper_nominal"), floor),
        max_time=expert_config.max_time,
    )
    env = auv_marl.parallel_env(config=nominal_config)
    nominal = rollout(env, NominalIETPolicy(env), seed=seed)
    env = auv_marl.parallel_env(config=expert_config)
    expert = rollout(env, ExpertPolicy(env), seed=seed)
    duration = nominal.duration
    start = duration - LATE
    comms = nominal_config.comms
    events = inter_events(nominal, nominal_config, PAPER_GAIN)
    late_events = (events.time >= start - 1e-9) & ~events.forced
    smallest = float(np.nanmin(events.bound[late_events])) if late_events.any() else math.nan

    def late_rate(run: Any) -> float:
        late = (run.times >= start - 1e-9) & (run.times < duration - 1e-9)
        return float(run.triggered[late].sum(axis=0).mean() / LATE)

    late = (nominal.times >= start - 1e-9) & (nominal.times < duration - 1e-9)
    divisor = comms.threshold_divisor or nominal_config.n_agents
    return {
        "late_rate": late_rate(nominal),
        "rate": float(nominal.trigger_counts[-1].mean() / duration),
        # triggered events only inside the active part omega of each period (no obstacle
        # suppresses an off-window here), each at least the smallest bound apart
        "rate_ceiling": comms.window / comms.period / smallest + 1.0 / comms.period,
        "late_error": float(nominal.position_errors[late].max()),
        "error_bound": math.sqrt(
            comms.beta2 / divisor * math.exp(-comms.sigma * start) + comms.threshold_floor
        ),
        "shortest_gap": float(events.gap[late_events].min()) if late_events.any() else math.nan,
        "expert_late_rate": late_rate(expert),
        "expert_final_error": float(expert.position_errors[-1].max()),
        "expert_min_clearance": float(expert.metrics["min_clearance"]),
        "expert_collided": float(expert.collided),
    }


def run_study(
    seeds: int = 5, floors: tuple[float, ...] = FLOORS, progress: bool = True
) -> list[dict[str, Any]]:
    """Every epsilon of ``floors`` over seeds 0 .. seeds - 1; one row per epsilon with
    each metric as (mean, 95 % half-width) and the seeds' own figures under ``runs``."""
    if seeds < 1:
        raise ValueError(f"seeds = {seeds!r} is invalid: expected an integer >= 1")
    rows = []
    total = len(floors) * seeds
    with tqdm(total=total, disable=not progress, desc="threshold floor", unit="run") as bar:
        for floor in floors:
            runs = []
            for seed in range(seeds):
                runs.append(run_seed(floor, seed))
                bar.update(1)
            row: dict[str, Any] = {"floor": float(floor), "seeds": seeds, "runs": runs}
            for metric in METRICS:
                interval = mean_interval([run[metric] for run in runs])
                row[metric] = (interval.mean, interval.high - interval.mean)
            rows.append(row)
    return rows


def _cell(interval: tuple[float, float], digits: int = 2) -> str:
    mean, half = interval
    if math.isnan(half):
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} +/- {half:.{digits}f}"


def markdown(rows: list[dict[str, Any]]) -> str:
    """The study's table (markdown)."""
    lines = [
        f"Mean +/- the 95 % t-interval's half-width over {rows[0]['seeds']} seeds. The last "
        f"{LATE:g} s: [80, 120) s.",
        "",
        "| epsilon | broadcasts / AUV / s, last 40 s (nominal) | the bound's ceiling | over "
        "120 s | shortest triggered gap, last 40 s (s) | max team error, last 40 s (m) | "
        "sqrt(threshold at 80 s) (m) | expert: broadcasts / AUV / s, last 40 s | expert: final "
        "error (m) | expert: min clearance (m) | collided |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for row in rows:
        collided = round(row["expert_collided"][0] * row["seeds"])
        lines.append(
            f"| {row['floor']:g} | {_cell(row['late_rate'])} | {_cell(row['rate_ceiling'])} "
            f"| {_cell(row['rate'])} | {_cell(row['shortest_gap'], 3)} "
            f"| {_cell(row['late_error'], 3)} | {_cell(row['error_bound'], 3)} "
            f"| {_cell(row['expert_late_rate'])} | {_cell(row['expert_final_error'], 3)} "
            f"| {_cell(row['expert_min_clearance'], 3)} | {collided}/{row['seeds']} |"
        )
    return "\n".join(lines) + "\n"


def _panel(
    ax: Any,
    rows: list[dict[str, Any]],
    floors: list[float],
    series: tuple[tuple[str, str], ...],
    ylabel: str,
) -> None:
    """One log-log panel: each metric's mean and 95 % half-width against epsilon."""
    for key, label in series:
        means = [row[key][0] for row in rows]
        halves = [0.0 if math.isnan(row[key][1]) else row[key][1] for row in rows]
        ax.errorbar(floors, means, yerr=halves, marker="o", capsize=3, label=label)
    ax.set(xscale="log", yscale="log", xlabel="epsilon (0 drawn at 1e-3)", ylabel=ylabel)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")


def _figure(rows: list[dict[str, Any]], path: Path) -> Path:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    floors = [max(row["floor"], 1e-3) for row in rows]  # epsilon = 0 drawn at 1e-3
    figure = Figure(figsize=(10, 4))
    left, right = figure.subplots(1, 2)
    series = (
        ("late_rate", "nominal"),
        ("rate_ceiling", "nominal: the bound's ceiling"),
        ("expert_late_rate", "expert"),
    )
    _panel(left, rows, floors, series, "broadcasts / AUV / s over [80, 120) s")
    series = (
        ("late_error", "max team error, nominal"),
        ("error_bound", "sqrt(threshold at 80 s)"),
        ("expert_final_error", "expert's final error"),
    )
    _panel(right, rows, floors, series, "m")
    figure.suptitle("A floor under the trigger's threshold (28)")
    figure.tight_layout()
    FigureCanvasAgg(figure)
    with atomic_path(path) as temporary:
        figure.savefig(temporary, dpi=110)
    return path


def write(rows: list[dict[str, Any]], out: Path) -> list[Path]:
    """results.json, threshold_floor.md and threshold_floor.png into ``out``."""
    return [
        atomic_write_text(out / "results.json", jsonio.dumps(rows)),
        atomic_write_text(out / "threshold_floor.md", markdown(rows)),
        _figure(rows, out / "threshold_floor.png"),
    ]
