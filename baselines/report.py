"""The benchmark's outputs: CSV, JSON and markdown tables, and the distribution plots.

``write(out, rows, meta)`` writes, in ``out``:

- ``episodes.csv``: one row per cell (policy, scenario, seed) with every figure;
- ``summary.csv``: one row per (scenario, policy): mean, 95 % low and high per metric;
- ``results.json``: ``meta`` (suite, policies, seeds, machine, command, wall time),
  the episodes and the summary;
- ``results.md``: one markdown table per scenario;
- ``clearance.png``, ``error.png``: per scenario, the distribution over seeds of the
  minimum clearance and of the RMS consensus error, one box per policy;
- ``tradeoff.png``: per scenario, broadcasts per agent per second against the RMS
  error (mean and 95 % intervals), one point per policy.
"""

from __future__ import annotations

import csv
import math
import os
import platform
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from auv_marl import jsonio
from auv_marl.baselines.statistics import METRICS, Interval, Metric, summarise
from auv_marl.runs import atomic_path, atomic_write_text

__all__ = ["machine", "markdown", "write"]


def machine() -> dict[str, Any]:
    """What the figures were measured on."""
    return {
        "platform": platform.platform(),
        "processor": platform.machine(),
        "cpu": _cpu_model(),
        "cpus": os.cpu_count() or 1,
        "python": platform.python_version(),
        "numpy": np.__version__,
    }


def _cpu_model() -> str:
    """The CPU's model name where the OS tells it (Linux), else the platform's guess."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _number(value: float, digits: int = 3) -> str:
    if math.isnan(value):
        return "-"
    if math.isinf(value):
        return "inf" if value > 0 else "-inf"
    return f"{value:.{digits}g}"


def _cell(interval: Interval, metric: Metric) -> str:
    if interval.count == 0 or math.isnan(interval.mean):
        return "-"
    scale = 100.0 if metric.percent else 1.0
    unit = " %" if metric.percent else ""
    mean = _number(scale * interval.mean)
    if math.isnan(interval.low):
        return f"{mean}{unit}"
    if metric.binary:  # Wilson's interval is not symmetric
        low, high = _number(scale * interval.low), _number(scale * interval.high)
        return f"{mean}{unit} [{low}, {high}]"
    return f"{mean} ± {_number(scale * (interval.high - interval.mean), 2)}{unit}"


def markdown(summaries: Sequence[dict[str, Any]]) -> str:
    """One table per scenario: a row per policy, mean ± 95 % half-width (Wilson's
    [low, high] for success and collision)."""
    lines: list[str] = []
    scenarios = list(dict.fromkeys(summary["scenario"] for summary in summaries))
    for scenario in scenarios:
        rows = [s for s in summaries if s["scenario"] == scenario]
        seeds = sorted({s["seeds"] for s in rows})
        lines += [
            f"### {scenario} ({', '.join(map(str, seeds))} seed{'' if seeds == [1] else 's'})",
            "",
            "| policy | " + " | ".join(metric.label for metric in METRICS) + " |",
            "| --- |" + " --- |" * len(METRICS),
        ]
        for summary in rows:
            cells = [_cell(summary[metric.key], metric) for metric in METRICS]
            lines.append(f"| {summary['policy']} | " + " | ".join(cells) + " |")
        decisions: dict[float, list[str]] = {}
        for summary in rows:
            decisions.setdefault(summary["decision_s"], []).append(summary["policy"])
        lines += [
            "",
            "Decisions every "
            + "; ".join(f"{d:g} s: {', '.join(names)}" for d, names in sorted(decisions.items()))
            + ".",
            "",
        ]
    return "\n".join(lines)


def _summary_rows(summaries: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    flat = []
    for summary in summaries:
        row: dict[str, Any] = {
            "scenario": summary["scenario"],
            "policy": summary["policy"],
            "seeds": summary["seeds"],
            "decision_s": summary["decision_s"],
        }
        for metric in METRICS:
            interval = summary[metric.key]
            row[metric.key] = interval.mean
            row[f"{metric.key}_low"] = interval.low
            row[f"{metric.key}_high"] = interval.high
        row["worst_clearance_m"] = summary["worst_clearance_m"]
        flat.append(row)
    return flat


def _write_csv(path: Path, rows: Sequence[dict[str, Any]]) -> None:
    with atomic_path(path) as temporary, temporary.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def _plots(
    out: Path, rows: Sequence[dict[str, Any]], summaries: Sequence[dict[str, Any]]
) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")  # files only; no display needed
    import matplotlib.pyplot as plt

    scenarios = list(dict.fromkeys(row["scenario"] for row in rows))
    policies = list(dict.fromkeys(row["policy"] for row in rows))
    colours = [plt.get_cmap("tab10")(k % 10) for k in range(len(policies))]
    written = []
    for key, label, name in (
        ("min_clearance_m", "minimum clearance d - D_s (m)", "clearance.png"),
        ("rms_error_m", "RMS consensus error (m)", "error.png"),
    ):
        fig, axes = plt.subplots(
            1, len(scenarios), figsize=(4.2 * len(scenarios), 4.2), squeeze=False
        )
        for ax, scenario in zip(axes[0], scenarios, strict=True):
            data = [
                [row[key] for row in rows if row["scenario"] == scenario and row["policy"] == p]
                for p in policies
            ]
            finite = [[v for v in values if np.isfinite(v)] for values in data]
            ax.boxplot(finite, showfliers=False)
            for position, values in enumerate(finite, start=1):
                if not values:  # e.g. the clearance of a scenario without obstacles
                    continue
                jitter = np.linspace(-0.15, 0.15, len(values)) if len(values) > 1 else [0.0]
                ax.scatter(
                    position + np.asarray(jitter),
                    values,
                    s=9,
                    alpha=0.6,
                    zorder=3,
                    color=colours[position - 1],
                )
            if key == "min_clearance_m":
                ax.axhline(0.0, color="red", lw=0.8, ls="--")
                # the barrier-hugging policies sit a few cm above 0, the others metres away
                ax.set_yscale("symlog", linthresh=0.01)
            else:
                ax.set_yscale("log")
            ax.set_xticks(range(1, len(policies) + 1), policies, rotation=45, ha="right")
            ax.set_title(scenario)
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
        fig.tight_layout()
        with atomic_path(out / name) as temporary:
            fig.savefig(temporary, dpi=110)
        plt.close(fig)
        written.append(out / name)

    fig, axes = plt.subplots(1, len(scenarios), figsize=(4.2 * len(scenarios), 4.2), squeeze=False)
    for ax, scenario in zip(axes[0], scenarios, strict=True):
        for summary in summaries:
            if summary["scenario"] != scenario:
                continue
            x, y = summary["broadcasts_per_agent_per_s"], summary["rms_error_m"]
            xerr = None if math.isnan(x.low) else [[x.mean - x.low], [x.high - x.mean]]
            yerr = None if math.isnan(y.low) else [[y.mean - y.low], [y.high - y.mean]]
            colour = colours[policies.index(summary["policy"])]
            ax.errorbar(x.mean, y.mean, xerr=xerr, yerr=yerr, fmt="o", capsize=3, color=colour)
            ax.annotate(
                summary["policy"],
                (x.mean, y.mean),
                fontsize=7,
                xytext=(4, 4),
                textcoords="offset points",
            )
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("broadcasts / agent / s")
        ax.set_ylabel("RMS consensus error (m)")
        ax.set_title(scenario)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    with atomic_path(out / "tradeoff.png") as temporary:
        fig.savefig(temporary, dpi=110)
    plt.close(fig)
    written.append(out / "tradeoff.png")
    return written


def write(out: Path, rows: Sequence[dict[str, Any]], meta: dict[str, Any]) -> list[Path]:
    """Write the tables and plots of ``rows`` (episode figures) into ``out``; return the paths."""
    if not rows:
        raise ValueError("no episodes to report")
    out.mkdir(parents=True, exist_ok=True)
    summaries = summarise(rows)
    _write_csv(out / "episodes.csv", rows)
    _write_csv(out / "summary.csv", _summary_rows(summaries))
    document = {
        "meta": meta,
        "episodes": list(rows),
        "summary": [
            {
                key: asdict(value) if isinstance(value, Interval) else value
                for key, value in s.items()
            }
            for s in summaries
        ],
    }
    atomic_write_text(out / "results.json", jsonio.dumps(document, indent=1))
    atomic_write_text(out / "results.md", markdown(summaries))
    written = [out / name for name in ("episodes.csv", "summary.csv", "results.json", "results.md")]
    return written + _plots(out, rows, summaries)
