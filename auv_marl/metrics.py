"""Metrics of a recorded run, as pure functions of arrays (SI units).

Conventions:
- The consensus (tracking) error of follower i is ||p_i - delta_i - p_0|| (m), its
  translational distance to its formation slot; the team's error is the maximum
  over followers.
- Communication reduction compares broadcasts with every-step broadcasting: one
  message per follower per physics step, duration / h messages (the paper's
  96.5 % at 40 s is 1 - 138.4 / 4000, its mean count).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "avoidance_intervals",
    "broadcast_rate",
    "communication_reduction",
    "consensus_loss",
    "error_at",
    "first_time_below",
    "min_clearance",
    "recovery_time",
    "rms",
    "success",
]


def error_at(times: np.ndarray, errors: np.ndarray, t: float) -> float:
    """The largest follower error at the recorded instant nearest to t.

    Args:
        times: (T,) s.  errors: (T, n).  t: s, within the recorded span.
    """
    if not times[0] - 1e-9 <= t <= times[-1] + 1e-9:
        raise ValueError(f"t = {t} is outside the recorded span [{times[0]}, {times[-1]}] s")
    k = int(np.argmin(np.abs(times - t)))
    return float(np.max(errors[k]))


def communication_reduction(counts: np.ndarray, duration: float, dt: float) -> np.ndarray:
    """1 - broadcasts / (duration / dt) per follower, against every-step broadcasting."""
    if duration <= 0 or dt <= 0:
        raise ValueError(f"duration = {duration}, dt = {dt}: both must be > 0")
    return 1.0 - np.asarray(counts, dtype=float) / (duration / dt)


def min_clearance(distances: np.ndarray, safety_distances: np.ndarray) -> float:
    """min over time, followers and obstacles of d - D_s (m); inf without obstacles.

    Args:
        distances: (T, n, m) centre distances.  safety_distances: (m,) or (T, m).
    """
    if distances.shape[-1] == 0:
        return float("inf")
    ds = np.asarray(safety_distances)
    ds = ds[None, None, :] if ds.ndim == 1 else ds[:, None, :]
    return float(np.min(distances - ds))


def rms(values: np.ndarray) -> float:
    """sqrt(mean(values^2)) over every entry, e.g. errors (T, n) sampled at equal steps (m)."""
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        raise ValueError("rms of no values: the run recorded no instants")
    return float(np.sqrt(np.mean(values**2)))


def broadcast_rate(counts: np.ndarray, duration: float) -> float:
    """Broadcasts per agent per second: the mean over agents of counts / duration (1/s)."""
    if duration <= 0:
        raise ValueError(f"duration = {duration}: must be > 0 s")
    return float(np.mean(np.asarray(counts, dtype=float)) / duration)


def success(collided: bool, final_error: float, tolerance: float) -> bool:
    """No collision and the team's consensus error at the end within ``tolerance`` (m)."""
    if not tolerance > 0:
        raise ValueError(f"tolerance = {tolerance!r} is invalid: expected > 0 m")
    return bool(not collided and final_error <= tolerance)


def first_time_below(times: np.ndarray, errors: np.ndarray, bound: float) -> float:
    """The first time after which the team error stays below ``bound`` (s); nan if never."""
    team = np.max(errors, axis=1)
    above = np.flatnonzero(team >= bound)
    if above.size == 0:
        return float(times[0])
    if above[-1] == len(times) - 1:
        return float("nan")
    return float(times[above[-1] + 1])


def avoidance_intervals(
    times: np.ndarray,
    distances: np.ndarray,
    safety_distances: np.ndarray,
    near: float = 5.0,
    merge_gap: float = 0.0,
) -> list[tuple[float, float, list[int]]]:
    """When the team avoids obstacles: (start, end, obstacles) per avoidance, in time order.

    An obstacle is being avoided while some AUV's clearance d - D_s to it is below
    ``near`` metres; spells (of any obstacles) that overlap or are less than
    ``merge_gap`` seconds apart form one avoidance (they cannot be judged apart).

    Args:
        times: (T,) s.  distances: (T, n, m) to centres.  safety_distances: (m,).
    """
    clearance = (distances - np.asarray(safety_distances)[None, None, :]).min(axis=1)  # (T, m)
    spells: list[tuple[float, float, list[int]]] = []
    for o in range(clearance.shape[1]):
        close = np.flatnonzero(clearance[:, o] < near)
        if close.size:
            # separate spells of the same obstacle (a gap of more than one sample)
            breaks = np.flatnonzero(np.diff(close) > 1)
            starts = np.concatenate([[close[0]], close[breaks + 1]])
            ends = np.concatenate([close[breaks], [close[-1]]])
            spells += [
                (float(times[a]), float(times[b]), [o]) for a, b in zip(starts, ends, strict=True)
            ]
    spells.sort()
    merged: list[tuple[float, float, list[int]]] = []
    for start, end, obstacles in spells:
        if merged and (start <= merged[-1][1] or start - merged[-1][1] < merge_gap):
            last = merged[-1]
            merged[-1] = (last[0], max(last[1], end), sorted({*last[2], *obstacles}))
        else:
            merged.append((start, end, obstacles))
    return merged


def recovery_time(
    times: np.ndarray, error: np.ndarray, reference: np.ndarray, end: float, tolerance: float
) -> float:
    """Seconds after ``end`` until the team error is back within ``tolerance`` of a reference.

    Recovery is judged against a run without obstacles (same seed and controller), so that
    the consensus transient the avoidance interrupted is not counted against it.

    Args:
        times: (T,) s.  error, reference: (T,) team errors of the run and of the reference, m.
    Returns:
        s, or nan if the error never comes back within ``tolerance``.
    """
    k = int(np.searchsorted(times, end))
    back = np.flatnonzero(error[k:] <= reference[k:] + tolerance)
    return float(times[k + back[0]] - end) if back.size else float("nan")


def consensus_loss(
    times: np.ndarray,
    error: np.ndarray,
    start: float,
    end: float,
    tolerance: float,
    reference: np.ndarray | None = None,
) -> tuple[float, float, float, float]:
    """How long and how far consensus is lost around an avoidance [start, end].

    The loss is the union of the spells with the team error more than ``tolerance``
    above ``reference`` (a run without obstacles, same seed and controller, so that the
    initial consensus transient is not counted; zero if None) that overlap [start, end].

    Args:
        times: (T,) s.  error, reference: (T,) team consensus errors, m.
        start, end: the avoidance, s.  tolerance: m, > 0.
    Returns:
        (duration s, peak m, first s, last s): the spells' total length (0 if none), the
        largest error over them (over [start, end] if none), and where they begin and
        end (nan if none).
    """
    if not tolerance > 0:
        raise ValueError(f"tolerance = {tolerance!r} is invalid: expected > 0 m")
    above = error > (0.0 if reference is None else reference) + tolerance
    inside = (times >= start - 1e-9) & (times <= end + 1e-9)
    # label the spells of consecutive samples above the tolerance
    starts = np.flatnonzero(above & ~np.concatenate([[False], above[:-1]]))
    stops = np.flatnonzero(above & ~np.concatenate([above[1:], [False]]))
    chosen = [(a, b) for a, b in zip(starts, stops, strict=True) if inside[a : b + 1].any()]
    if not chosen:
        peak = float(error[inside].max()) if inside.any() else float("nan")
        return 0.0, peak, float("nan"), float("nan")
    duration = float(sum(times[b] - times[a] for a, b in chosen))
    peak = float(max(error[a : b + 1].max() for a, b in chosen))
    return duration, peak, float(times[chosen[0][0]]), float(times[chosen[-1][1]])
