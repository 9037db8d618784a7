"""Speed of the CBF-QP: per QP solve, per shielded step, and a full `paper` run with the expert.

    python benchmarks/shield_speed.py [--seed 0]

1. QP solves with constraints active: every agent-QP the expert solves (status
   "solved") during a 120 s `paper` run is recorded and solved again by a one-agent
   filter, with the default settings (closed form where its KKT conditions hold, else
   OSQP) and with OSQP only; median and p90 (fast-path check + solve + checks).
2. Shielded steps (5 AUVs) with constraints active: CBFShield(paper) under a hostile
   policy (full thrust at the nearest obstacle) for 15 s; median and p90 of the
   filter alone and of the whole env.step, over the steps where the shield acted.
3. The real-time factor of a full 120 s `paper` run with ExpertPolicy (reset and
   every env.step + policy call through PettingZoo; nothing recorded), on one core:
   the median of ``--repeats`` runs (the runs are listed: shared machines vary), with
   the default filter and with OSQP solving every QP.
4. With ``--breakdown``: the same run driven on the core directly (no PettingZoo
   dicts), with the time per physics step of each part (where to optimise).
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import time

import numpy as np

import auv_marl
from auv_marl import cbf
from auv_marl.policies import ExpertPolicy
from auv_marl.wrappers import CBFShield


def _quantiles(seconds: list[float]) -> str:
    us = np.array(seconds) * 1e6
    return f"median {np.median(us):7.1f} us   p90 {np.percentile(us, 90):7.1f} us   (n = {len(us)})"


def qp_solves(seed: int) -> dict[str, list[float]]:
    """Seconds per QP with constraints active, each solved again by a one-agent filter.

    Every agent-QP the expert met (status "solved") in a 120 s `paper` run is replayed
    through ``QPFilter.filter`` (fast-path check, solve, checks) twice: with the default
    settings (closed form where its KKT conditions hold, else OSQP) and with OSQP only.
    """
    recorded: list[tuple[np.ndarray, cbf.BarrierRows]] = []
    original = cbf.QPFilter.filter

    def record(self, u_nom, rows):  # type: ignore[no-untyped-def]
        result = original(self, u_nom, rows)
        for i in np.flatnonzero(result.status == cbf.SOLVED).tolist():
            one = cbf.BarrierRows(*(np.array(field[i : i + 1]) for field in rows))
            recorded.append((np.array(u_nom[i : i + 1]), one))
        return result

    cbf.QPFilter.filter = record  # type: ignore[method-assign]
    try:
        env = auv_marl.parallel_env("paper")
        expert = ExpertPolicy(env)
        obs, _ = env.reset(seed=seed)
        while env.agents:
            obs, *_ = env.step(expert(obs))
    finally:
        cbf.QPFilter.filter = original  # type: ignore[method-assign]
    rows = env.config.obstacles.max_observed
    times: dict[str, list[float]] = {}
    for name, closed_form in (("default", True), ("osqp", False)):
        config = dataclasses.replace(expert.cbf, closed_form=closed_form)
        qp = cbf.QPFilter(1, rows, env.config.dynamics.u_max, config)
        times[name] = []
        for u_nom, one in recorded:
            start = time.perf_counter()
            qp.filter(u_nom, one)
            times[name].append(time.perf_counter() - start)
        times[f"{name}_counts"] = [float(v) for v in qp.solve_counts.values()]
    return times


def shielded_steps(seed: int) -> tuple[list[float], list[float]]:
    env = CBFShield(auv_marl.parallel_env(config=auv_marl.scenarios.make("paper", max_time=15.0)))
    sim = env.unwrapped.simulation
    filter_times: list[float] = []
    inner = env._filter

    def timed(simulation, u):  # type: ignore[no-untyped-def]
        start = time.perf_counter()
        out = inner(simulation, u)
        filter_times.append(time.perf_counter() - start)
        return out

    env.unwrapped._action_filters = [timed]
    env.reset(seed=seed)
    step_times, active_filter = [], []
    while env.agents:
        actions = {}
        for i, agent in enumerate(env.agents):
            k = int(np.argmin(sim.obstacle_distances[0, i]))
            d = sim.obstacle_positions[0, k] - sim.x[0, i, :3]
            actions[agent] = np.concatenate([d / np.abs(d).max(), [0.0, 0.0]]).astype(np.float32)
        start = time.perf_counter()
        _obs, _, _, _, infos = env.step(actions)
        elapsed = time.perf_counter() - start
        if any(info["shield_active"] for info in infos.values()):
            step_times.append(elapsed)
            active_filter.append(filter_times[-1])
    return active_filter, step_times


def full_run(seed: int, closed_form: bool = True) -> float:
    """Wall seconds of a full 120 s `paper` episode with the expert (reset included)."""
    config = auv_marl.scenarios.make("paper")
    config = dataclasses.replace(
        config, cbf=dataclasses.replace(config.cbf, closed_form=closed_form)
    )
    env = auv_marl.parallel_env(config=config)
    expert = ExpertPolicy(env)
    start = time.perf_counter()
    obs, _ = env.reset(seed=seed)
    while env.agents:
        obs, *_ = env.step(expert(obs))
    return time.perf_counter() - start


def breakdown(seed: int) -> tuple[dict[str, float], float]:
    """Microseconds per physics step of each part of the expert's loop on the core."""
    from auv_marl.policies.expert import rows_from_values

    env = auv_marl.parallel_env("paper")
    expert = ExpertPolicy(env)
    sim, builder = env.simulation, env._observer
    u_max, alpha = env.config.dynamics.u_max, expert.cbf.alpha
    parts = dict.fromkeys(("observation", "si", "nominal", "rows", "filter", "action", "step"), 0.0)
    clock = time.perf_counter
    env.reset(seed=seed)
    steps = env.config.steps_per_episode
    for _ in range(steps):
        t0 = clock()
        obs = builder.build()[0]
        t1 = clock()
        values = expert.layout.si(obs)
        t2 = clock()
        u, fire = expert.nominal.control_and_trigger_values(values)
        t3 = clock()
        rows = rows_from_values(expert.layout, values, u_max, alpha)
        t4 = clock()
        result = expert.qp.filter(u[:, :3], rows)
        t5 = clock()
        u = u.copy()
        u[:, :3] = result.u
        action = expert.nominal.to_action(u, fire)
        t6 = clock()
        sim.step(action[None, :, :5] * u_max)
        t7 = clock()
        for name, a, b in zip(
            parts, (t0, t1, t2, t3, t4, t5, t6), (t1, t2, t3, t4, t5, t6, t7), strict=True
        ):
            parts[name] += b - a
    total = sum(parts.values())
    return {name: value / steps * 1e6 for name, value in parts.items()}, 120.0 / total


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0, help="episode seed")
    parser.add_argument("--repeats", type=int, default=5, help="full runs per setting")
    parser.add_argument("--breakdown", action="store_true", help="also time each part on the core")
    args = parser.parse_args()
    print(
        f"machine: {platform.machine()}, Python {platform.python_version()}, numpy {np.__version__}"
    )
    qp = qp_solves(args.seed)
    closed, osqp_count = qp["default_counts"]
    print(
        "QP solve, constraints active      :",
        _quantiles(qp["default"]),
        f"[{closed / (closed + osqp_count):.0%} in closed form]",
    )
    print("QP solve, constraints active, OSQP:", _quantiles(qp["osqp"]))
    filters, steps = shielded_steps(args.seed)
    print("shield filter, 5 AUVs, active     :", _quantiles(filters))
    print("shielded env.step, 5 AUVs, active :", _quantiles(steps))
    for label, closed_form in (("", True), (", OSQP only", False)):
        walls = sorted(full_run(args.seed, closed_form) for _ in range(args.repeats))
        factors = " ".join(f"{120.0 / w:.1f}x" for w in walls)
        print(
            f"paper, 120 s, ExpertPolicy{label:<11}: median {np.median(walls):.2f} s wall, "
            f"real-time factor {120.0 / np.median(walls):.1f}x (runs: {factors})"
        )
    if args.breakdown:
        parts, factor = breakdown(args.seed)
        print(
            "core path, us per physics step    : "
            + ", ".join(f"{name} {value:.0f}" for name, value in parts.items())
            + f"; total {sum(parts.values()):.0f}, real-time factor {factor:.1f}x"
        )


if __name__ == "__main__":
    main()
