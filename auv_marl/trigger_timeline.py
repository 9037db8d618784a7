"""The trigger over time: broadcasts per time bin (forced and triggered apart), the
inter-event times and the paper's lower bound on them (Theorem 1, step 2).

Counting (docs/interpretation.md, "Counting broadcasts"): a broadcast happens at an
instant t_k = k h and samples the state at t_k; :class:`~auv_marl.rollout.Run` records
it at t_k (``Run.triggered[k]``; the reset's t = 0 sample at k = 0). A bin [a, a + W)
counts the broadcasts at a <= t_k < a + W; the run's last instant (t = 40.00 s of a 40 s
run, a window start) is counted apart, as ``at_end``, so the bins plus ``at_end`` are the
run's totals. "Forced" are the window-start samples t = kT (``force_window_start``);
"triggered" the others, where g_i > 0 of (28).

The bound. Between two samples t_s < t_{s+1} of follower i in one active window, the
paper's (70)-(71) bound Lambda = ||e_x|| + ||e_v|| by D+ Lambda <= a Lambda + b, so
Lambda(t) <= (b / a) (e^{a (t - t_s)} - 1), with a = 1 + ||K|| c_i and::

    b = ||u_i1|| + ||K|| c_i (||x~_i|| + ||v~_i||) + ||hat v_i|| + ||f_i||,
    u_i1 = K sum_j a_ij [(tx_i - tx_j) + (hat v_i - hat v_j)],

x~_i = x_i - delta_i - x_0, v~_i = v_i - v_0. At a triggered event ||e||^2 exceeds
beta_1 Theta_i + threshold, and Lambda >= ||e||, so::

    T_s >= (1 / a) ln(1 + (a / b) sqrt(beta_1 Theta_i(t_{s+1}) + threshold(t_{s+1}))),
    threshold = (beta_2 / divisor) exp(-sigma t) + epsilon.

The paper prints the last step without the square root and without beta_1 (its text
reads (1/a) ln((a/b)(Theta + beta_2/N e^{-sigma t}) + 1)); the root is what (71) and
the trigger give (a norm against a squared norm), docs/interpretation.md. The paper
bounds b by sups it proves finite (x~_M, v~_M, f_0^M) without numbers; here b is the
largest value of the recorded quantities over the interval (an a posteriori bound;
||f_i|| measured stands for the paper's Lipschitz terms and f_0). The bound is the
paper's for (27): it covers the nominal controller, not a QP that changes u.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from auv_marl.config import EnvConfig
from auv_marl.dynamics import DOF
from auv_marl.policies.nominal import PAPER_GAIN
from auv_marl.rollout import Run
from auv_marl.topology import build_graph

__all__ = ["BroadcastBins", "InterEvents", "broadcast_bins", "inter_events", "reduction"]


@dataclass(frozen=True)
class InterEvents:
    """The gaps between consecutive broadcasts of each follower, one entry per gap (E,).

    Attributes:
        agent: follower index.  time: the later broadcast's instant, s.
        gap: t_{s+1} - t_s, s.
        forced: the later broadcast is a forced window-start sample (the bound is not
            for those: nan).
        bound: the lower bound above for a triggered later broadcast, s (nan if forced,
            or if the run recorded no trigger terms, i.e. not event mode).
        a, b: the bound's constants for the gap (1/s and m/s; nan where ``bound`` is).
    """

    agent: np.ndarray
    time: np.ndarray
    gap: np.ndarray
    forced: np.ndarray
    bound: np.ndarray
    a: np.ndarray
    b: np.ndarray


@dataclass(frozen=True)
class BroadcastBins:
    """Broadcasts per time bin, K bins [edges[k], edges[k + 1]).

    Attributes:
        edges: (K + 1,) s.
        triggered, forced: (K, n) broadcasts in each bin, by kind.
        at_end_triggered, at_end_forced: (n,) at the run's last instant (after the bins).
        rate: (K,) broadcasts per AUV per second (both kinds).
        min_gap: (K,) the shortest gap ending in the bin, any kind, s (nan if none).
        min_triggered_gap: (K,) the shortest gap ending in a triggered broadcast, s.
        min_bound: (K,) the smallest bound of those gaps, s (nan if none).
        max_b: (K,) the largest constant b of those gaps, m/s (nan if none).
    """

    edges: np.ndarray
    triggered: np.ndarray
    forced: np.ndarray
    at_end_triggered: np.ndarray
    at_end_forced: np.ndarray
    rate: np.ndarray
    min_gap: np.ndarray
    min_triggered_gap: np.ndarray
    min_bound: np.ndarray
    max_b: np.ndarray


def _check_every_step(run: Run) -> None:
    steps = np.diff(run.times)
    if steps.size and not np.allclose(steps, run.dt, rtol=0.0, atol=1e-9):
        raise ValueError(
            f"the run was recorded every {steps[0]:g} s, not every physics step "
            f"(dt = {run.dt:g} s): the timeline needs decision_interval = 1"
        )


def _segment_max(values: np.ndarray, starts: np.ndarray, stops: np.ndarray) -> np.ndarray:
    """max of values[starts[e]:stops[e]] per segment (stops > starts)."""
    return np.array([values[a:b].max() for a, b in zip(starts, stops, strict=True)])


def _check_matches(run: Run, config: EnvConfig) -> None:
    """The config must be the run's: the team size, the physics step and the length (the
    run does not carry its config; these are what can be checked)."""
    n = run.triggered.shape[1]
    if n != config.n_agents or abs(run.dt - config.dynamics.dt) > 1e-12:
        raise ValueError(
            f"config (n_agents = {config.n_agents}, dt = {config.dynamics.dt}) is not the "
            f"run's ({n} followers, dt = {run.dt})"
        )
    if run.duration > config.max_time + 1e-9:
        raise ValueError(
            f"the run lasts {run.duration} s, past config.max_time = {config.max_time} s"
        )


def _check_bounded(config: EnvConfig) -> None:
    """The bound's argument holds for (23) through the ideal channel in event mode, in
    still water: refuse what it does not cover (the bound would be wrong, not loose)."""
    problems = []
    if config.comms.mode != "event":
        problems.append(f'CommsConfig.mode = {config.comms.mode!r} (expected "event")')
    if config.comms.channel.kind != "ideal":
        problems.append(  # u reads each receiver's own view, not the senders' samples
            f"ChannelConfig.kind = {config.comms.channel.kind!r} (expected 'ideal')"
        )
    if not config.current.is_still:
        problems.append("a current (x' = v + c: ||c|| is not in b)")
    if config.dynamics.model != "linearised":
        problems.append(
            f"DynamicsConfig.model = {config.dynamics.model!r} (expected 'linearised', (23))"
        )
    if problems:
        raise ValueError(
            "the inter-event bound of Theorem 1 does not cover this run's configuration: "
            + "; ".join(problems)
        )


def inter_events(
    run: Run,
    config: EnvConfig,
    gain: np.ndarray | tuple[float, ...] = PAPER_GAIN,
    bounded: bool = True,
) -> InterEvents:
    """Every gap between two broadcasts of a follower, and the bound above (module
    docstring) for those that end in a triggered broadcast.

    Args:
        run: a recorded episode of ``config`` (every physics step:
            ``decision_interval = 1``).
        config: the run's configuration (the graph, beta_1, and the checks below).
        gain: the diagonal of K of the controller that ran, (5,).
        bounded: evaluate the bound (False: the gaps only, every bound nan). The bound is
            (27)'s: the caller says whether (27) ran (pass False for the CBF-QP's run or
            a learned policy's), as the run does not record its policy.

    Raises:
        ValueError: a run not recorded at every physics step, or a configuration the
            bound does not cover: another mode than "event", the acoustic channel, a
            current, the full vehicle model.
    """
    _check_every_step(run)
    _check_matches(run, config)
    gain = np.asarray(gain, dtype=float)
    if gain.shape != (DOF,) or not np.all(np.isfinite(gain)):
        raise ValueError(f"gain = {gain.tolist()!r} is invalid: expected 5 finite numbers")
    if bounded:
        _check_bounded(config)
    graph = build_graph(config.topology, config.n_agents)
    laplacian, pinning, beta1 = graph.laplacian, graph.pinning, config.comms.beta1
    gain = np.asarray(gain, dtype=float)
    norm_k = float(np.max(np.abs(gain)))
    tx = run.broadcast_states - run.formation_offsets[None]
    tz = np.concatenate([tx, run.broadcast_rates], axis=-1)  # (T, n, 10)
    s = np.einsum("ij,tjk->tik", laplacian, tz)  # sum_j a_ij (tz_i - tz_j)
    u1 = np.linalg.norm(gain * (s[..., :DOF] + s[..., DOF:]), axis=-1)  # (T, n)
    tracking = run.states - run.formation_offsets[None] - run.leader_states[:, None]
    velocity = run.rates - run.leader_rates[:, None]
    leader_part = np.linalg.norm(tracking, axis=-1) + np.linalg.norm(velocity, axis=-1)
    # u_i1 (it changes when a neighbour broadcasts) and the own held hat v_i
    held = u1 + np.linalg.norm(run.broadcast_rates, axis=-1)
    moving = norm_k * pinning[None] * leader_part + np.linalg.norm(run.drifts, axis=-1)
    threshold = beta1 * run.trigger_theta + run.trigger_threshold  # (T, n), nan if not event
    columns: dict[str, list[np.ndarray]] = {k: [] for k in ("agent", "time", "gap", "forced")}
    bounds: list[np.ndarray] = []
    constants: dict[str, list[np.ndarray]] = {"a": [], "b": []}
    for i in range(run.triggered.shape[1]):
        instants = np.flatnonzero(run.triggered[:, i])
        if instants.size < 2:
            continue
        before, after = instants[:-1], instants[1:]
        forced = run.forced[after, i]
        a = 1.0 + norm_k * float(pinning[i])
        # the held terms over [t_s, t_{s+1}) (the sample at t_{s+1} replaces them), the
        # moving ones over [t_s, t_{s+1}]
        b = _segment_max(held[:, i], before, after) + _segment_max(moving[:, i], before, after + 1)
        with np.errstate(invalid="ignore", divide="ignore"):
            bound = np.log1p(a / b * np.sqrt(threshold[after, i])) / a
        columns["agent"].append(np.full(after.size, i))
        columns["time"].append(run.times[after])
        columns["gap"].append(run.times[after] - run.times[before])
        columns["forced"].append(forced)
        unbounded = forced | (not bounded)
        bounds.append(np.where(unbounded, np.nan, bound))
        constants["a"].append(np.where(unbounded, np.nan, a))
        constants["b"].append(np.where(unbounded, np.nan, b))
    if not bounds:
        empty = np.zeros(0)
        return InterEvents(empty.astype(int), empty, empty, empty.astype(bool), empty, empty, empty)
    return InterEvents(
        np.concatenate(columns["agent"]),
        np.concatenate(columns["time"]),
        np.concatenate(columns["gap"]),
        np.concatenate(columns["forced"]),
        np.concatenate(bounds),
        np.concatenate(constants["a"]),
        np.concatenate(constants["b"]),
    )


def _bin_min(values: np.ndarray, index: np.ndarray, bins: int) -> np.ndarray:
    out = np.full(bins, np.nan)
    for k in range(bins):
        chosen = values[index == k]
        chosen = chosen[~np.isnan(chosen)]
        if chosen.size:
            out[k] = chosen.min()
    return out


def broadcast_bins(run: Run, events: InterEvents, width: float = 10.0) -> BroadcastBins:
    """The run's broadcasts in bins of ``width`` seconds from t = 0 (module docstring).

    Args:
        run: a recorded episode (every physics step).
        events: :func:`inter_events` of the same run.
        width: s, > 0; the last bin may be shorter.

    Raises:
        ValueError: a bad width, or a run not recorded at every physics step.
    """
    if not (isinstance(width, (int, float)) and np.isfinite(width) and width > 0):
        raise ValueError(f"width = {width!r} is invalid: expected a number of seconds > 0")
    _check_every_step(run)
    duration = run.duration
    count = max(1, int(np.ceil(duration / width - 1e-9)))
    edges = np.minimum(np.arange(count + 1) * float(width), duration)
    body = run.times < duration - 1e-9  # every instant but the last
    index = np.minimum((run.times / width + 1e-9).astype(int), count - 1)
    n = run.triggered.shape[1]
    forced = np.zeros((count, n), dtype=int)
    triggered = np.zeros((count, n), dtype=int)
    kinds = ((forced, run.forced), (triggered, run.triggered & ~run.forced))
    for table, flags in kinds:
        np.add.at(table, index[body], flags[body].astype(int))
    last = ~body
    span = np.diff(edges)
    event_index = np.minimum((events.time / width + 1e-9).astype(int), count - 1)
    in_body = events.time < duration - 1e-9
    gaps = np.where(in_body, events.gap, np.nan)
    triggered_gaps = np.where(in_body & ~events.forced, events.gap, np.nan)
    return BroadcastBins(
        edges=edges,
        triggered=triggered,
        forced=forced,
        at_end_triggered=(run.triggered & ~run.forced)[last].sum(axis=0).astype(int),
        at_end_forced=run.forced[last].sum(axis=0).astype(int),
        rate=(triggered + forced).mean(axis=1) / np.where(span > 0, span, np.nan),
        min_gap=_bin_min(gaps, event_index, count),
        min_triggered_gap=_bin_min(triggered_gaps, event_index, count),
        min_bound=_bin_min(np.where(in_body, events.bound, np.nan), event_index, count),
        max_b=-_bin_min(np.where(in_body, -events.b, np.nan), event_index, count),
    )


def reduction(run: Run, until: float | None = None, include_end: bool = True) -> float:
    """1 - broadcasts / every-step broadcasting, mean over followers, over [0, until]
    (``include_end``: the sample at exactly ``until`` counts, as the paper's "at 40 s"
    does) or [0, until). ``until`` defaults to the run's end."""
    until = run.duration if until is None else float(until)
    if not 0 < until <= run.duration + 1e-9:
        raise ValueError(f"until = {until!r} is invalid: expected a time in (0, {run.duration}] s")
    cut = run.times <= until + 1e-9 if include_end else run.times < until - 1e-9
    counts = run.triggered[cut].sum(axis=0)
    return float(1.0 - np.mean(counts) / (until / run.dt))
