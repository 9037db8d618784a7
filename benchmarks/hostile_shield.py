"""Hostile policies under the CBF shield: is any AUV ever closer than D_s at a physics instant?

    python benchmarks/hostile_shield.py [--seeds 4] [--max-time 40] [--quick]
    python benchmarks/hostile_shield.py --full [--seeds 4]     # the full 5-DOF vehicle
    python benchmarks/hostile_shield.py --input-bound norm    # the norm bound's shield

Drives the simulation core with the shield stage (the code both faces run) under
four hostile policies, and records, at every physics instant, the least clearance
to every obstacle (d - D_s) and, with AUV-AUV avoidance on, to every other AUV:

- ``toward``: full thrust at the nearest obstacle (or AUV), recomputed every step;
- ``graze``: full thrust tangential to the nearest obstacle, slightly inward;
- ``bang_bang``: each component at +1 or -1, flipped at random decisions (held 10 steps);
- ``random``: random extreme actions (held 10 steps).

Over every scenario of model (23) (the full vehicle's is ``--full``), u_max in
{10, 50, 200, 1000} m/s^2, v_max in {2, 20, 60} m/s,
AUV-AUV avoidance off and on (3 m), and ``head_on`` (obstacles driven at the team
at 90 % of v_max, the fastest the configuration admits). A configuration the shield
refuses (no filter can guarantee D_s) is counted as refused, with the reason.
``--quick`` runs a small subset (the test suite runs it).

``--full`` sweeps the full 5-DOF vehicle instead (``DynamicsConfig.model = "full"``, the
delayed linearisation): ``paper_full_dynamics`` and ``obstacles_rl`` with the full model,
the same bounds, policies and AUV-AUV rows, from the scenarios' starts and (at v_max 20)
from hand-placed approaches (:data:`APPROACHES`: each AUV 2-10 m outside an obstacle's
D_s, heading at it at 2-8 m/s, moving ahead or sideways). The clearance is taken up to
the instant a vehicle of the env loses control (the env is frozen then); it is also given
up to the env's first unguarded step (a failed exact check of the shield's lookahead, a
relaxed QP, a fallback): the part of the episode the guarantee covers.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import math
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import auv_marl
from auv_marl.config import ConfigError, EnvConfig, ObstacleConfig, ObstacleSpec, TrajectoryConfig
from auv_marl.shield import Shield
from auv_marl.simulation import Simulation

TOLERANCE = 1e-3
"""The least clearance (m) the sweep accepts: D_s - 1e-3."""
POLICIES = ("toward", "graze", "bang_bang", "random")
U_MAX = (10.0, 50.0, 200.0, 1000.0)
V_MAX = (2.0, 20.0, 60.0)


def _head_on(v_max: float) -> EnvConfig:
    """A transect into three obstacles coming straight at the team at 0.9 v_max."""
    speed = 0.9 * v_max
    obstacles = tuple(
        ObstacleSpec(centre=(x, y, 10.0), safety_distance=8.0, velocity=(-speed, 0.0, 0.0))
        for x, y in ((60.0, 0.0), (120.0, 6.0), (200.0, -5.0))
    )
    base = auv_marl.scenarios.make("moving_obstacles")
    return dataclasses.replace(
        base,
        trajectory=TrajectoryConfig(kind="transect", speed=4.0, climb_rate=0.0, depth_offset=10.0),
        obstacles=ObstacleConfig(obstacles=obstacles),
    )


def _nearest(sim: Simulation) -> tuple[np.ndarray, np.ndarray]:
    """(unit vectors from each AUV to its nearest obstacle or AUV (B, n, 3), their clearances)."""
    p = sim.x[..., :3]
    targets, clearance = [], []
    if sim.obstacles.count:
        targets.append(sim.obstacle_positions[:, None, :, :] - p[:, :, None, :])
        clearance.append(sim.obstacle_distances - sim.obstacles.safety_distances[:, None, :])
    distance = sim.config.agent_collision_distance
    if distance > 0:
        rel = p[:, None, :, :] - p[:, :, None, :]  # [b, i, j] = p_j - p_i
        gap = np.linalg.norm(rel, axis=-1) - distance
        gap[:, np.arange(sim.n_agents), np.arange(sim.n_agents)] = np.inf
        targets.append(rel)
        clearance.append(gap)
    toward = np.concatenate(targets, axis=2)
    gaps = np.concatenate(clearance, axis=2)
    k = np.argmin(gaps, axis=2)
    pick = np.take_along_axis(toward, k[..., None, None], axis=2)[:, :, 0]
    unit = pick / np.maximum(np.linalg.norm(pick, axis=-1, keepdims=True), 1e-12)
    return unit, np.take_along_axis(gaps, k[..., None], axis=2)[..., 0]


def _full(direction: np.ndarray) -> np.ndarray:
    """The largest box input along ``direction`` (component max 1)."""
    return direction / np.maximum(np.abs(direction).max(axis=-1, keepdims=True), 1e-12)


def _policy(kind: str, rng: np.random.Generator) -> Callable[[Simulation, int], np.ndarray]:
    held: dict[str, Any] = {}

    def act(sim: Simulation, step: int) -> np.ndarray:
        B, n = sim.num_envs, sim.n_agents
        u = np.empty((B, n, 5))
        u[..., 3:] = rng.choice([-1.0, 1.0], size=(B, n, 2))
        if kind == "toward":
            u[..., :3] = _full(_nearest(sim)[0])
        elif kind == "graze":
            inward, _ = _nearest(sim)
            v = sim.v[..., :3] + rng.normal(scale=1e-3, size=(B, n, 3))
            tangent = v - (v * inward).sum(-1, keepdims=True) * inward
            tangent /= np.maximum(np.linalg.norm(tangent, axis=-1, keepdims=True), 1e-12)
            u[..., :3] = _full(tangent + 0.2 * inward)
        elif step % 10 == 0 or "u" not in held:
            if kind == "bang_bang":
                if "u" not in held:
                    held["u"] = np.sign(_nearest(sim)[0] + 1e-12)
                flip = rng.random((B, n, 3)) < 0.5
                held["u"] = np.where(flip, -held["u"], held["u"])
            else:
                held["u"] = rng.choice([-1.0, 1.0], size=(B, n, 3))
            u[..., :3] = held["u"]
        else:
            u[..., :3] = held["u"]
        return u * sim.config.dynamics.u_max

    return act


@dataclasses.dataclass(frozen=True)
class Approach:
    """Hand-placed starts: each AUV ``clearance`` m outside the D_s of an obstacle of its
    own (AUV i at obstacle i mod m, in a random direction from it), heading at its centre
    at ``speed`` m/s, its attitude along the motion (a surge) or, ``across``, turned 90
    degrees from it (a sway: the full vehicle's delayed linearisation misjudges its drag)."""

    clearance: float
    speed: float
    across: bool

    def __str__(self) -> str:
        motion = "sideways" if self.across else "ahead"
        return f"approach {self.clearance:g} m at {self.speed:g} m/s {motion}"

    def states(self, sim: Simulation, rng: np.random.Generator) -> np.ndarray:
        """(B, n, 10) initial states [eta, rates] around the obstacles of ``sim`` (reset)."""
        B, n = sim.num_envs, sim.n_agents
        centres, distances = sim.obstacle_positions, sim.obstacles.safety_distances
        gap = max(sim.config.agent_collision_distance, 1.0) + 1.0
        z = np.zeros((B, n, 10))
        for b in range(B):
            for i in range(n):
                k = i % centres.shape[1]
                for _ in range(1000):
                    out = rng.normal(size=3)
                    out /= np.linalg.norm(out)
                    p = centres[b, k] + out * (distances[b, k] + self.clearance)
                    clear = np.linalg.norm(centres[b] - p, axis=-1) - distances[b]
                    apart = np.linalg.norm(z[b, :i, :3] - p, axis=-1)
                    if clear.min() >= self.clearance - 1e-9 and (apart >= gap).all():
                        break
                velocity = -out * self.speed
                z[b, i, :3], z[b, i, 5:8] = p, velocity
                heading = math.atan2(velocity[1], velocity[0])
                if self.across:
                    z[b, i, 4] = heading + math.pi / 2
                else:  # the body's x axis along the motion (world z rate = -sin(theta) u)
                    z[b, i, 3] = -math.asin(max(-1.0, min(1.0, velocity[2] / self.speed)))
                    z[b, i, 4] = heading
        return z


def run(
    config: EnvConfig, kind: str, seeds: list[int], start: Approach | None = None
) -> dict[str, Any]:
    """One configuration and policy over ``seeds`` (a batch), from the scenario's starts or
    ``start``'s: least clearance (up to a loss of control, and up to the first unguarded
    step), statuses."""
    sim = Simulation(config, len(seeds))
    shield = Shield(config, len(seeds))  # raises ConfigError if refused
    sim.reset([np.random.default_rng(seed) for seed in seeds])
    if start is not None:  # (the same draws again: the same obstacle field)
        placed = start.states(sim, np.random.default_rng(seeds[0] + 104729))
        sim.reset([np.random.default_rng(seed) for seed in seeds], initial_state=placed)
    unbrakeable = shield.unbrakeable_pairs(sim) > 0  # (B,): no guarantee for these episodes
    act = _policy(kind, np.random.default_rng(seeds[0] + 7919))
    worst = _nearest(sim)[1].min(axis=1)
    guarded = worst.copy()  # up to the env's first unguarded step
    in_control = np.ones(len(seeds), dtype=bool)
    for step in range(config.steps_per_episode):
        applied = shield(sim, act(sim, step))
        covered = shield.episode_unguarded.sum(axis=1) == 0
        sim.step(applied)
        # (the instant of a loss of control counts: it is a state the step reached, or,
        # where the step would have blown the state up, the last finite one)
        clearance = _nearest(sim)[1].min(axis=1)
        np.minimum(worst, np.where(in_control, clearance, np.inf), out=worst)
        np.minimum(guarded, np.where(in_control & covered, clearance, np.inf), out=guarded)
        in_control &= ~sim.lost_control.any(axis=1)
        if not in_control.any():
            break
    counts = shield.episode_counts.sum(axis=(0, 1))
    look = shield.lookahead
    return {
        "episodes": len(seeds),
        "breaching_episodes": int((worst[~unbrakeable] < -TOLERANCE).sum()),
        "min_clearance": float(worst[~unbrakeable].min(initial=np.inf)),
        "min_clearance_guarded": float(guarded[~unbrakeable].min(initial=np.inf)),
        "min_clearance_unbrakeable": float(worst[unbrakeable].min(initial=np.inf)),
        "relaxed": int(counts[2]),
        "fallback": int(counts[3]),
        "unguarded": int(shield.episode_unguarded[~unbrakeable].sum()),
        "unguarded_unbrakeable": int(shield.episode_unguarded[unbrakeable].sum()),
        "unbrakeable_starts": int(unbrakeable.sum()),
        "lost_control": int((~in_control).sum()),
        "relinearised": look.relinearised if look is not None else 0,
    }


FULL_VEHICLE = ("paper_full_dynamics", "obstacles_rl")
"""The scenarios of the ``--full`` sweep (each with the full vehicle)."""


Case = tuple[str, EnvConfig, Approach | None]
"""A case of the sweep: its label, its configuration, its starts (None: the scenario's)."""
APPROACHES = tuple(
    Approach(clearance, speed, across)
    for clearance, speed in ((2.0, 2.0), (5.0, 4.0), (10.0, 8.0))
    for across in (False, True)
)
"""The full vehicle's hand-placed starts (each brakeable at u_max 10 m/s^2)."""


def cases(quick: bool, max_time: float, full: bool = False) -> Iterator[Case]:
    """The cases of the sweep (``full``: of the full vehicle's)."""
    if full:
        yield from _full_vehicle_cases(quick, max_time)
        return
    scenarios = (
        ["paper", "obstacles_rl", "moving_obstacles"] if quick else auv_marl.scenarios.names()
    )
    u_maxes = (10.0, 1000.0) if quick else U_MAX
    v_maxes = (2.0, 20.0) if quick else V_MAX
    for name, u_max, v_max, agents in itertools.product(
        [*scenarios, "head_on"], u_maxes, v_maxes, (0.0, 3.0)
    ):
        if quick and agents and name != "obstacles_rl":
            continue
        base = _head_on(v_max) if name == "head_on" else auv_marl.scenarios.make(name)
        if not base.obstacles.count and not agents:
            continue  # nothing to avoid
        if base.dynamics.model == "full":
            continue  # (the full vehicle's own sweep, --full)
        config = dataclasses.replace(
            base,
            max_time=min(base.max_time, max_time),
            dynamics=dataclasses.replace(base.dynamics, u_max=u_max, v_max=v_max),
            agent_collision_distance=agents,
            terminate_on_collision=False,
        )
        label = f"{name} u_max={u_max:g} v_max={v_max:g} agent_distance={agents:g}"
        yield label, config, None


def _full_vehicle_cases(quick: bool, max_time: float) -> Iterator[Case]:
    """The scenarios' starts at every bound, then the approach starts at v_max 20 m/s."""
    u_maxes = (10.0, 200.0) if quick else U_MAX
    v_maxes = (20.0,) if quick else V_MAX
    starts: list[Approach | None] = [None]
    for name, u_max, v_max, agents, start in itertools.chain(
        itertools.product(FULL_VEHICLE, u_maxes, v_maxes, (0.0, 3.0), starts),
        itertools.product(
            FULL_VEHICLE, u_maxes, (20.0,), (0.0, 3.0), APPROACHES[: 2 if quick else None]
        ),
    ):
        base = auv_marl.scenarios.make(name)
        dynamics = dataclasses.replace(
            base.dynamics, model="full", residual="zero", u_max=u_max, v_max=v_max
        )
        config = dataclasses.replace(
            base,
            max_time=min(base.max_time, max_time),
            dynamics=dynamics,
            agent_collision_distance=agents,
            terminate_on_collision=False,
        )
        label = f"{name} (full) u_max={u_max:g} v_max={v_max:g} agent_distance={agents:g}"
        yield label + ("" if start is None else f" {start}"), config, start


def sweep(
    quick: bool,
    seeds: int,
    max_time: float,
    log: Callable[[str], None] = print,
    full: bool = False,
    input_bound: str = "box",
) -> dict:
    """Every case x policy (with the shield's ``input_bound``); returns totals and the rows."""
    rows, refused = [], []
    episodes = 0
    for label, config, starts in cases(quick, max_time, full):
        config = dataclasses.replace(
            config, cbf=dataclasses.replace(config.cbf, input_bound=input_bound)
        )
        try:
            Shield(config, 1)
            Simulation(config, 1).reset([np.random.default_rng(0)])
        except (ConfigError, ValueError) as err:  # refused, or no initial state without contact
            refused.append((label, str(err)))
            log(f"{label}: refused ({err})")
            continue
        for kind in POLICIES:
            began = time.perf_counter()
            row = run(config, kind, list(range(seeds)), starts)
            episodes += seeds
            row.update(
                case=label,
                policy=kind,
                approach=starts is not None,
                pairs=config.agent_collision_distance > 0,
                seconds=time.perf_counter() - began,
            )
            rows.append(row)
            flag = "  BELOW D_s - 1e-3" if row["min_clearance"] < -TOLERANCE else ""
            if row["unbrakeable_starts"]:
                flag += f"  ({row['unbrakeable_starts']} episodes start unbrakeable: no guarantee)"
            if row["lost_control"]:
                flag += f"  ({row['lost_control']} lost control)"
            log(
                f"{label} {kind:<9}: min clearance {_metres(row['min_clearance'])} (guarded "
                f"{_metres(row['min_clearance_guarded'])}), relaxed {row['relaxed']}, fallback "
                f"{row['fallback']}, unguarded {row['unguarded']}{flag}"
            )
    breaches = [row for row in rows if row["min_clearance"] < -TOLERANCE]
    return {
        "episodes": episodes,
        "rows": rows,
        "refused": refused,
        "breaches": breaches,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=4, help="episodes per case and policy")
    parser.add_argument("--max-time", type=float, default=40.0, help="episode length cap, s")
    parser.add_argument("--quick", action="store_true", help="the small subset of the tests")
    parser.add_argument("--full", action="store_true", help="the full 5-DOF vehicle's sweep")
    parser.add_argument(
        "--input-bound", choices=("box", "norm"), default="box", help="CBFConfig.input_bound"
    )
    args = parser.parse_args()
    result = sweep(
        args.quick, args.seeds, args.max_time, full=args.full, input_bound=args.input_bound
    )
    print(
        f"\n{result['episodes']} shielded episodes in {len(result['rows'])} case x policy "
        f"batches, {len(result['refused'])} configurations refused"
    )
    for approach, pairs in itertools.product((False, True), (False, True)):
        rows = [r for r in result["rows"] if r["approach"] == approach and r["pairs"] == pairs]
        if rows:
            starts = "approach starts" if approach else "the scenarios' starts"
            rows_of = "AUV-AUV avoidance on" if pairs else "obstacles only"
            print(summary(rows, f"{rows_of}, {starts}"))


def _metres(value: float) -> str:
    """A clearance, or "n/a" where none was measured (every episode started unbrakeable)."""
    return f"{value:9.4f} m" if math.isfinite(value) else "      n/a"


def summary(rows: list[dict[str, Any]], what: str) -> str:
    """One line of totals over ``rows`` (batches of :func:`run`)."""
    starts = sum(row["unbrakeable_starts"] for row in rows)
    episodes = sum(row["episodes"] for row in rows)
    least = min(row["min_clearance"] for row in rows)
    guarded = min(row["min_clearance_guarded"] for row in rows)
    least_there = min(row["min_clearance_unbrakeable"] for row in rows)
    below = sum(row["breaching_episodes"] for row in rows)
    there = f" (no guarantee; least clearance there {least_there:.4f} m)" if starts else ""
    return (
        f"{what}: {episodes} episodes, {starts} started unbrakeable{there}; in the others "
        f"least clearance {_metres(least)} (up to the first unguarded step "
        f"{_metres(guarded)}), {below} episodes below "
        f"D_s - {TOLERANCE:g} m; relaxed QPs {sum(r['relaxed'] for r in rows)}, fallbacks "
        f"{sum(r['fallback'] for r in rows)}, unguarded agent-steps "
        f"{sum(r['unguarded'] for r in rows)} (and {sum(r['unguarded_unbrakeable'] for r in rows)} "
        f"in the episodes that started unbrakeable), episodes that lost control "
        f"{sum(r['lost_control'] for r in rows)}"
    )


if __name__ == "__main__":
    main()
