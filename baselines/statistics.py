"""Means with 95 % confidence intervals over seeds, and the per-cell summary table.

- A continuous metric (errors, clearance, rates, wall time) gets Student's t
  interval, mean +/- t_{0.975, k-1} s / sqrt(k) over its k seeds: the standard
  interval for a mean of few independent samples.
- A yes/no metric (success, collision) gets Wilson's score interval, which stays
  inside [0, 1] and is not degenerate at 0 or k successes (the t interval of 0/10
  would be [0, 0]).

Seeds are the independent samples; NaN values (a metric that does not apply, e.g.
shield interventions of a policy without a filter) are left out of the count.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats

__all__ = ["METRICS", "Interval", "Metric", "mean_interval", "summarise", "wilson_interval"]


@dataclass(frozen=True)
class Interval:
    """An estimate over ``count`` seeds with its confidence interval [low, high]."""

    mean: float
    low: float
    high: float
    count: int


def mean_interval(values: Sequence[float], level: float = 0.95) -> Interval:
    """The mean of ``values`` with Student's t interval (NaNs dropped).

    With one value the width is unknown and with an infinite one (clearance without
    obstacles) undefined: low and high are then NaN.
    """
    if not 0 < level < 1:
        raise ValueError(f"level = {level!r} is invalid: expected 0 < level < 1")
    x = np.asarray(values, dtype=float)
    x = x[~np.isnan(x)]
    k = x.size
    if k == 0:
        return Interval(math.nan, math.nan, math.nan, 0)
    mean = float(np.mean(x))
    if k == 1 or not np.all(np.isfinite(x)):
        return Interval(mean, math.nan, math.nan, k)
    half = float(stats.t.ppf(0.5 + level / 2, k - 1) * np.std(x, ddof=1) / math.sqrt(k))
    return Interval(mean, mean - half, mean + half, k)


def wilson_interval(successes: int, count: int, level: float = 0.95) -> Interval:
    """The fraction ``successes / count`` with Wilson's score interval."""
    if count < 0 or not 0 <= successes <= count:
        raise ValueError(f"successes = {successes}, count = {count}: need 0 <= successes <= count")
    if not 0 < level < 1:
        raise ValueError(f"level = {level!r} is invalid: expected 0 < level < 1")
    if count == 0:
        return Interval(math.nan, math.nan, math.nan, 0)
    z = float(stats.norm.ppf(0.5 + level / 2))
    p = successes / count
    centre = (p + z * z / (2 * count)) / (1 + z * z / count)
    half = z / (1 + z * z / count) * math.sqrt(p * (1 - p) / count + z * z / (4 * count**2))
    return Interval(p, max(0.0, centre - half), min(1.0, centre + half), count)


@dataclass(frozen=True)
class Metric:
    """A column of the tables: an episode's value under ``key``."""

    key: str
    label: str
    binary: bool = False
    percent: bool = False


METRICS = (
    Metric("success", "success", binary=True, percent=True),
    Metric("collided", "collision", binary=True, percent=True),
    Metric("min_clearance_m", "min clearance (m)"),
    Metric("final_error_m", "final error (m)"),
    Metric("rms_error_m", "RMS error (m)"),
    Metric("broadcasts_per_agent_per_s", "broadcasts / agent / s"),
    Metric("reduction", "reduction vs every step", percent=True),
    Metric("control_effort", "effort"),
    Metric("intervention_rate", "filter interventions", percent=True),
    Metric("fallbacks", "fallbacks / episode"),
    Metric("wall_ms_per_step", "ms / step"),
)
"""The summary's metrics, in table order (see :func:`baselines.runner.run_episode`)."""


def summarise(rows: Sequence[dict[str, Any]], level: float = 0.95) -> list[dict[str, Any]]:
    """One summary per (scenario, policy), in the rows' order of first appearance.

    Each summary has ``scenario``, ``policy``, ``seeds``, ``decision_s`` and, per metric of
    :data:`METRICS`, ``{key: Interval}``; plus ``worst_clearance_m`` (the minimum
    over seeds).
    """
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for row in rows:
        groups.setdefault((row["scenario"], row["policy"]), []).append(row)
    summaries = []
    for (scenario, policy), members in groups.items():
        summary: dict[str, Any] = {
            "scenario": scenario,
            "policy": policy,
            "seeds": len(members),
            "decision_s": members[0]["decision_s"],
        }
        for metric in METRICS:
            values = [float(row[metric.key]) for row in members]
            if metric.binary:
                summary[metric.key] = wilson_interval(int(sum(values)), len(values), level)
            else:
                summary[metric.key] = mean_interval(values, level)
        summary["worst_clearance_m"] = min(float(row["min_clearance_m"]) for row in members)
        summaries.append(summary)
    return summaries
