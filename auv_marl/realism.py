"""The realism study (docs/realism.md): the paper's controller as the world leaves the paper.

``auv-marl study realism --out DIR`` runs the expert (the paper's IET consensus and its
CBF-QP, :class:`~auv_marl.policies.ExpertPolicy`) on the ``paper`` scenario (120 s, the
five obstacles, Table 2's random starts) over several seeds, one axis at a time:

- ``packet_loss``: ``paper_acoustic``'s channel (:data:`~auv_marl.scenarios.MICROMODEM_TDMA`)
  with a range-independent loss of 0 to 50 %;
- ``sound_speed``: the acoustic channel with delays only (no loss, no bit rate), the
  sound slowed from 1500 m/s to 15 m/s, so the delay over the team's starting distances
  (about 10 to 60 m) goes from 0.01-0.04 s to 0.7-4 s (the followers then converge much
  closer); the ideal channel first;
- ``medium_access``: the ideal channel; delays only; the Micromodem's 5400 bit/s without
  medium access (collisions); with TDMA (``paper_acoustic``); a 640 bit/s modem with a
  512-bit message and TDMA slots of 0.9 s;
- ``current``: a uniform current of 0 to 2 m/s across the helix, and ``currents``'s
  Gauss-Markov one;
- ``dynamics``: model (23); the full REMUS-100 (7)-(22) under the perfect linearisation;
  under the paper's linearisation from the state tau = 0.01, 0.02 and 0.03 s old.

Per run, through the one episode runner (:func:`auv_marl.episodes.run_episode`, whose
definitions the benchmark and training share): the team's consensus error (max over the
followers of ||p_i - delta_i - p_0||, m) at the end and averaged over the physics
instants, the broadcasts per AUV per second, the minimum clearance to the obstacles
(distance to the centre minus D_s, m, at every physics instant), collisions,
a vehicle's loss of control, the episode's length, the translational residual ||f_T||
(its median and 99th percentile over physics steps and followers, and how often it
passed the bound the CBF assumes) and the age of the messages the followers hold.
Reported: the mean over the seeds and a 95 % t-interval, how many seeds collided or lost
control, and when the episodes ended: a run that ended early (a collision, a loss of
control) gives its values at its end, so its errors and rates are over a shorter time
than the others' (the "ended at" column says how much shorter).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from tqdm import tqdm

import auv_marl
from auv_marl import episodes, jsonio
from auv_marl.baselines.statistics import mean_interval
from auv_marl.config import ChannelConfig, CurrentConfig, EnvConfig, VehicleConfig
from auv_marl.policies import ExpertPolicy
from auv_marl.runs import atomic_path, atomic_write_text
from auv_marl.scenarios import COASTAL_CURRENT, MICROMODEM_TDMA

__all__ = ["AXES", "METRICS", "Variant", "markdown", "run_study", "variants", "write"]


@dataclass(frozen=True)
class Variant:
    """One point of an axis: its label, its number on the axis (for the plot), what the
    paper's analysis no longer covers there, and the change it makes to ``paper``."""

    axis: str
    label: str
    value: float
    beyond: str
    change: Callable[[EnvConfig], EnvConfig]


def _channel(channel: ChannelConfig) -> Callable[[EnvConfig], EnvConfig]:
    def change(config: EnvConfig) -> EnvConfig:
        return dataclasses.replace(config, comms=dataclasses.replace(config.comms, channel=channel))

    return change


def _current(current: CurrentConfig) -> Callable[[EnvConfig], EnvConfig]:
    return lambda config: dataclasses.replace(config, current=current)


def _dynamics(
    model: str, delay: float, linearisation: str = "delayed"
) -> Callable[[EnvConfig], EnvConfig]:
    def change(config: EnvConfig) -> EnvConfig:
        vehicle = VehicleConfig(linearisation=linearisation) if model == "full" else VehicleConfig()
        dynamics = dataclasses.replace(config.dynamics, model=model, delay=delay, vehicle=vehicle)
        return dataclasses.replace(config, dynamics=dynamics)

    return change


IDEAL = "none: the paper's setting"
DELAYS_ONLY = ChannelConfig(kind="acoustic")


def variants() -> list[Variant]:
    """Every variant of the study, axis by axis."""
    out: list[Variant] = []
    for loss in (0.0, 0.1, 0.2, 0.3, 0.4, 0.5):
        channel = dataclasses.replace(MICROMODEM_TDMA, loss_probability=loss, loss_range=None)
        out.append(
            Variant(
                "packet_loss",
                f"{100 * loss:.0f} %",
                loss,
                "Theorem 1 assumes every broadcast arrives at once",
                _channel(channel),
            )
        )
    out.append(Variant("sound_speed", "ideal", math.inf, IDEAL, _channel(ChannelConfig())))
    for speed in (1500.0, 150.0, 50.0, 15.0):
        channel = dataclasses.replace(DELAYS_ONLY, sound_speed=speed)
        out.append(
            Variant(
                "sound_speed",
                f"{speed:g} m/s",
                speed,
                "delayed broadcasts: (28) compares stale states",
                _channel(channel),
            )
        )
    access = [
        ("ideal", ChannelConfig(), IDEAL),
        ("delays only", DELAYS_ONLY, "delayed broadcasts"),
        (
            "5400 bit/s, no access rule",
            dataclasses.replace(
                MICROMODEM_TDMA, access="none", loss_probability=0.0, loss_range=None
            ),
            "collisions: the synchronised window-start samples collide",
        ),
        ("5400 bit/s, TDMA", MICROMODEM_TDMA, "at most one broadcast a 0.5 s frame, 5 % loss"),
        (
            "640 bit/s, TDMA 0.9 s",
            dataclasses.replace(MICROMODEM_TDMA, bit_rate=640.0, message_bits=512, tdma_slot=0.9),
            "at most one broadcast a 4.5 s frame",
        ),
    ]
    for k, (label, channel, beyond) in enumerate(access):
        out.append(Variant("medium_access", label, float(k), beyond, _channel(channel)))
    for speed in (0.0, 0.25, 0.5, 1.0, 2.0):
        beyond = IDEAL if speed == 0 else "an unmodelled disturbance: f(0, 0) != 0 (Assumption 2)"
        out.append(
            Variant(
                "current",
                f"{speed:g} m/s uniform",
                speed,
                beyond,
                _current(CurrentConfig(mean=(speed, 0.0, 0.0))),
            )
        )
    out.append(
        Variant(
            "current",
            "coastal (0.36 m/s + Gauss-Markov)",
            0.36,
            "an unmodelled, varying disturbance",
            _current(COASTAL_CURRENT),
        )
    )
    out.append(Variant("dynamics", "model (23)", 0.0, IDEAL, _dynamics("linearised", 0.03)))
    out.append(
        Variant(
            "dynamics",
            "full, perfect linearisation",
            0.001,
            "none: (23) to the integrator's error",
            _dynamics("full", 0.03, "continuous"),
        )
    )
    for delay in (0.01, 0.02, 0.03):
        out.append(
            Variant(
                "dynamics",
                f"full, linearised {delay:g} s late",
                delay,
                "the residual f is not Assumption 2's (bounded by the state)",
                _dynamics("full", delay),
            )
        )
    return out


AXES = ("packet_loss", "sound_speed", "medium_access", "current", "dynamics")
METRICS = (
    "final_error",
    "mean_error",
    "broadcast_rate",
    "min_clearance",
    "collided",
    "lost_control",
    "duration",
    "residual_median",
    "residual_p99",
    "residual_over_bound",
    "message_age",
)
"""Per run: the team's consensus error at the end and over the run (m), broadcasts per AUV
per second, the minimum clearance (m), whether it collided or lost control (0/1), the
episode's length (s), the median and 99th percentile of ||f_T|| (m/s^2), the share of
physics steps and followers whose ||f_T|| passed the bound the shield and the expert's
braking assume (``DynamicsConfig.translational_drift_bound``), and the mean age of the
oldest in-neighbour message a follower holds (s, ``infos["message_age"]``)."""


def run_episode(config: EnvConfig, seed: int) -> dict[str, float]:
    """One expert episode of ``config`` from ``seed``, measured at every physics instant
    (:func:`auv_marl.episodes.run_episode`, plus the residual and the message ages)."""
    env = auv_marl.parallel_env(config=config)
    expert = ExpertPolicy(env)
    sim = env.simulation
    residuals: list[np.ndarray] = []
    ages: list[float] = []

    def observe(base: Any, rewards: Any, infos: dict[str, Any] | None) -> None:
        if infos is not None:
            ages.append(float(np.mean([info["message_age"] for info in infos.values()])))
            residuals.append(np.linalg.norm(sim.drift[0, :, :3], axis=-1))

    figures = episodes.run_episode(env, expert, seed=seed, on_step=observe)
    flat = np.concatenate(residuals)
    bound = config.dynamics.translational_drift_bound
    return {
        "final_error": figures["final_error_m"],
        "mean_error": figures["mean_error_m"],
        "broadcast_rate": figures["broadcasts_per_agent_per_s"],
        "min_clearance": figures["min_clearance_m"],
        "collided": figures["collided"],
        "lost_control": figures["lost_control"],
        "duration": figures["duration_s"],
        "residual_median": float(np.median(flat)),
        "residual_p99": float(np.percentile(flat, 99)),
        "residual_over_bound": float(np.mean(flat > bound + 1e-9)),
        "message_age": float(np.mean(ages)),
    }


def _interval(values: list[float]) -> tuple[float, float]:
    """Mean and the half-width of the 95 % t-interval
    (:func:`auv_marl.baselines.statistics.mean_interval`; NaN with one seed or a value
    that is not finite)."""
    interval = mean_interval(values)
    return interval.mean, interval.high - interval.mean


def run_study(
    seeds: int = 5, axes: tuple[str, ...] = AXES, progress: bool = True
) -> list[dict[str, Any]]:
    """Every variant of ``axes`` over seeds 0 .. seeds - 1; one row per variant."""
    base = auv_marl.scenarios.make("paper")
    chosen = [v for v in variants() if v.axis in axes]
    rows = []
    with tqdm(total=len(chosen) * seeds, disable=not progress, desc="realism", unit="run") as bar:
        for variant in chosen:
            config = variant.change(base)
            runs = []
            for seed in range(seeds):
                runs.append(run_episode(config, seed))
                bar.update(1)
            row: dict[str, Any] = {
                "axis": variant.axis,
                "label": variant.label,
                "value": variant.value,
                "beyond": variant.beyond,
                "seeds": seeds,
                "runs": runs,
            }
            for metric in METRICS:
                row[metric] = _interval([run[metric] for run in runs])
            rows.append(row)
    return rows


def _cell(interval: tuple[float, float], digits: int = 2) -> str:
    mean, half = interval
    if math.isnan(half):
        return f"{mean:.{digits}f} (no interval)"
    return f"{mean:.{digits}f} +/- {half:.{digits}f}"


def markdown(rows: list[dict[str, Any]]) -> str:
    """One table per axis."""
    lines: list[str] = []
    for axis in AXES:
        chosen = [row for row in rows if row["axis"] == axis]
        if not chosen:
            continue
        lines += [
            f"### {axis.replace('_', ' ')}",
            "",
            "| variant | final error (m) | mean error (m) | broadcasts / AUV / s "
            "| message age (s) | min clearance (m) | collided | lost control | ended at (s) "
            "| ||f_T|| median / p99 (m/s^2) | ||f_T|| > bound | beyond the paper |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for row in chosen:
            seeds = row["seeds"]
            collided = round(row["collided"][0] * seeds)
            lost = round(row["lost_control"][0] * seeds)
            lines.append(
                f"| {row['label']} | {_cell(row['final_error'])} | {_cell(row['mean_error'])} "
                f"| {_cell(row['broadcast_rate'], 1)} | {_cell(row['message_age'])} "
                f"| {_cell(row['min_clearance'])} | {collided}/{seeds} | {lost}/{seeds} "
                f"| {_cell(row['duration'], 1)} "
                f"| {row['residual_median'][0]:.2g} / {row['residual_p99'][0]:.2g} "
                f"| {100 * row['residual_over_bound'][0]:.0f} % | {row['beyond']} |"
            )
        lines.append("")
    return "\n".join(lines)


def _figure(rows: list[dict[str, Any]], axis: str, path: Path) -> Path:
    chosen = [row for row in rows if row["axis"] == axis]
    figure = Figure(figsize=(11, 3.4))
    FigureCanvasAgg(figure)
    positions = np.arange(len(chosen))
    labels = [row["label"] for row in chosen]
    for k, (metric, title) in enumerate(
        [("final_error", "final consensus error (m)"), ("broadcast_rate", "broadcasts / AUV / s"),
         ("min_clearance", "min clearance (m)")]
    ):  # fmt: skip
        ax = figure.add_subplot(1, 3, k + 1)
        means = [row[metric][0] for row in chosen]
        halves = [row[metric][1] for row in chosen]
        ax.errorbar(positions, means, yerr=halves, fmt="o-", capsize=3)
        ax.set_xticks(positions, labels, rotation=30, ha="right", fontsize=7)
        ax.set_title(title, fontsize=9)
        if metric == "min_clearance":
            ax.axhline(0.0, color="red", lw=0.8)  # D_s
        if metric == "final_error" and max(means) > 0:
            ax.set_yscale("symlog", linthresh=1.0)
            ax.set_ylim(bottom=0.0)
    figure.suptitle(f"the expert on paper: {axis.replace('_', ' ')} (mean, 95 % interval)")
    figure.tight_layout()
    with atomic_path(path) as temporary:
        figure.savefig(temporary, dpi=110)
    return path


def write(rows: list[dict[str, Any]], out: Path) -> list[Path]:
    """results.json, realism.md and one figure per axis into ``out``."""
    written = [
        atomic_write_text(out / "results.json", jsonio.dumps(rows)),
        atomic_write_text(out / "realism.md", markdown(rows)),
    ]
    for axis in AXES:
        if any(row["axis"] == axis for row in rows):
            written.append(_figure(rows, axis, out / f"realism_{axis}.png"))
    return written
