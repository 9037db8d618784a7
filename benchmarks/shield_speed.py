"""Speed of the shield and the expert: the batched face with and without the shield, the
filter's cost per agent, the expert's full `paper` run, and the QP backends side by side.

    python benchmarks/shield_speed.py [--rounds 5] [--seed 0]

1. ``VectorAUVEnv`` on ``obstacles_rl`` at B = 256 with random actions, shielded and
   unshielded, in interleaved rounds: physics agent-steps per second (B x n agents x
   10 physics steps per decision) and their ratio, medians over the rounds.
2. The filter's cost at B = 1024: the time of the shield stage (rows, box, QP and
   statistics for all B x n problems of a physics step) per agent, median over rounds.
3. The expert's 120 s `paper` episode through the PettingZoo face (reset and every
   ``env.step`` + policy call), real-time factor, median of the rounds; with the
   default backend (active set) and with OSQP solving every QP.
4. One batched call on 10^4 random QP scenes (tests/test_solvers.py's): microseconds
   per QP of the active-set backend, and of OSQP, on the same problems.
5. The full vehicle: 1. on ``obstacles_rl`` with ``DynamicsConfig(model="full")`` at
   B = 64, where the shield's lookahead predicts every step (docs/safety.md).

One core: every figure comes from this process alone (numba and BLAS single-threaded).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import auv_marl
from auv_marl.config import CBFConfig
from auv_marl.filter import QPFilter
from auv_marl.policies import ExpertPolicy
from auv_marl.vector import VectorAUVEnv

DECISIONS = 30
"""Decisions (0.1 s each) per timed run of the batched face."""


def vector_rate(num_envs: int, shield: bool, seed: int, full: bool = False) -> tuple[float, float]:
    """(physics agent-steps per second, seconds in the shield stage per agent-step) of
    ``obstacles_rl`` (``full``: with the full vehicle)."""
    config = auv_marl.scenarios.make("obstacles_rl")
    if full:
        dynamics = dataclasses.replace(config.dynamics, model="full", residual="zero")
        config = dataclasses.replace(config, dynamics=dynamics)
    vector = VectorAUVEnv(config, num_envs, shield=shield)
    vector.reset(list(range(seed, seed + num_envs)))
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1, 1, (DECISIONS + 1, num_envs, config.n_agents, vector.action_dim))
    vector.step(actions[0])  # warm-up
    in_shield = 0.0
    if vector.shield is not None:
        stage = vector.shield
        call = stage.__call__

        class Timed:
            def __call__(self, sim, u):  # type: ignore[no-untyped-def]
                nonlocal in_shield
                start = time.perf_counter()
                out = call(sim, u)
                in_shield += time.perf_counter() - start
                return out

            def __getattr__(self, name):  # type: ignore[no-untyped-def]
                return getattr(stage, name)

        vector.shield = Timed()  # type: ignore[assignment]
    start = time.perf_counter()
    for k in range(1, DECISIONS + 1):
        _, _, terminated, truncated = vector.step(actions[k])
        ended = terminated | truncated
        if ended.any():
            vector.reset_envs(ended)
    elapsed = time.perf_counter() - start
    agent_steps = DECISIONS * config.decision_interval * num_envs * config.n_agents
    return agent_steps / elapsed, in_shield / agent_steps


def expert_run(seed: int, solver: str) -> float:
    """Real-time factor of a full 120 s `paper` episode with the expert (reset included)."""
    config = auv_marl.scenarios.make("paper")
    closed_form = solver != "osqp"
    cbf = dataclasses.replace(config.cbf, solver=solver, closed_form=closed_form)
    env = auv_marl.parallel_env(config=dataclasses.replace(config, cbf=cbf))
    expert = ExpertPolicy(env)
    start = time.perf_counter()
    obs, _ = env.reset(seed=seed)
    while env.agents:
        obs, *_ = env.step(expert(obs))
    return config.max_time / (time.perf_counter() - start)


def qp_rates() -> dict[str, float]:
    """Microseconds per QP of each backend on the same random scenes (solver only)."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from test_solvers import _scenes

    u_nom, rows, lower, upper = _scenes(0, 10_000)
    out = {}
    for solver in ("active_set", "osqp"):
        qp = QPFilter(10.0, CBFConfig(solver=solver, closed_form=False))
        qp.filter(u_nom[:10], rows._replace(**{f: getattr(rows, f)[:10] for f in rows._fields}))
        start = time.perf_counter()
        qp.filter(u_nom, rows, lower, upper)
        out[solver] = (time.perf_counter() - start) / qp.solve_counts["solver"] * 1e6
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5, help="interleaved rounds (medians)")
    parser.add_argument("--seed", type=int, default=0, help="episode seed")
    args = parser.parse_args()
    print(
        f"machine: {platform.machine()}, {platform.processor() or 'cpu'}, "
        f"Python {platform.python_version()}, numpy {np.__version__}; {args.rounds} rounds"
    )
    vector_rate(8, True, args.seed)  # compile
    vector_rate(8, True, args.seed, full=True)
    plain, shielded, cost = [], [], []
    for _ in range(args.rounds):
        plain.append(vector_rate(256, False, args.seed)[0])
        shielded.append(vector_rate(256, True, args.seed)[0])
        cost.append(vector_rate(1024, True, args.seed)[1])
    ratios = [s / p for s, p in zip(shielded, plain, strict=True)]
    print(
        f"VectorAUVEnv obstacles_rl B=256, physics agent-steps/s: unshielded "
        f"{np.median(plain) / 1e6:.2f} M, shielded {np.median(shielded) / 1e6:.2f} M, "
        f"ratio {np.median(ratios):.0%} (rounds: {' '.join(f'{r:.0%}' for r in ratios)})"
    )
    print(
        f"shield stage at B=1024: {np.median(cost) * 1e6:.3f} us per agent per physics step "
        f"(rounds: {' '.join(f'{c * 1e6:.3f}' for c in cost)})"
    )
    for solver in ("auto", "osqp"):
        factors = [expert_run(args.seed, solver) for _ in range(args.rounds)]
        print(
            f"paper, 120 s, ExpertPolicy, solver={solver:<5}: real-time factor "
            f"{np.median(factors):.1f}x (rounds: {' '.join(f'{f:.1f}x' for f in factors)})"
        )
    plain, shielded, cost = [], [], []
    for _ in range(args.rounds):
        plain.append(vector_rate(64, False, args.seed, full=True)[0])
        rate, stage = vector_rate(64, True, args.seed, full=True)
        shielded.append(rate)
        cost.append(stage)
    ratios = [s / p for s, p in zip(shielded, plain, strict=True)]
    print(
        f"VectorAUVEnv obstacles_rl, full vehicle, B=64, physics agent-steps/s: unshielded "
        f"{np.median(plain) / 1e3:.1f} k, shielded {np.median(shielded) / 1e3:.1f} k, ratio "
        f"{np.median(ratios):.0%}; shield stage {np.median(cost) * 1e6:.2f} us per agent "
        f"per physics step (rounds: {' '.join(f'{r:.0%}' for r in ratios)})"
    )
    rates = qp_rates()
    print(
        "10^4 random QP scenes, us per QP given to the solver: "
        + ", ".join(f"{name} {value:.2f}" for name, value in rates.items())
        + f" ({rates['osqp'] / rates['active_set']:.0f}x)"
    )


if __name__ == "__main__":
    main()
