"""How fast and how closely the expert tracks on the RL tasks (docs/tasks.md's horizon).

    python benchmarks/expert_settling.py            # about 20 s

The team error max_i ||p_i - delta_i - p_0|| averaged over seeds 10000-10009 of each
task: its value at the start, when it first falls by 1/e and below 2 m, and at 5, 10 and
20 s; and the followers' mean position and velocity errors after 10 s (the expert's
steady state, its chatter between broadcasts).
"""

from __future__ import annotations

import numpy as np

import auv_marl
from auv_marl.policies import ExpertPolicy

SEEDS = range(10_000, 10_010)


def main() -> int:
    for task in ("consensus_rl_v1", "obstacles_rl_v1"):
        curves, position, velocity = [], [], []
        for seed in SEEDS:
            env = auv_marl.parallel_env(task)
            observations, _ = env.reset(seed=seed)
            policy = ExpertPolicy(env)
            errors = env.unwrapped.simulation.tracking_error_array()[:, 0]
            team = [float(errors[0].max())]
            step = 0
            while env.agents:
                observations, *_, infos = env.step(policy(observations))
                step += 1
                team.append(max(infos[a]["position_error"] for a in infos))
                if step * env.unwrapped.config.decision_time > 10.0:
                    position += [infos[a]["position_error"] for a in infos]
                    velocity += [infos[a]["velocity_error"] for a in infos]
            curves.append(team)
        length = min(len(c) for c in curves)
        mean = np.mean([c[:length] for c in curves], axis=0)
        dt = auv_marl.scenarios.make(task).decision_time
        below_e = np.flatnonzero(mean < mean[0] / np.e)
        below_2 = np.flatnonzero(mean < 2.0)
        first = {"1/e": below_e, "2 m": below_2}
        times = {k: f"{v[0] * dt:.1f} s" if v.size else "never" for k, v in first.items()}
        at = {t: float(mean[min(int(t / dt), length - 1)]) for t in (5.0, 10.0, 20.0)}
        print(
            f"{task}: team error {mean[0]:.1f} m at 0 s; below 1/e of it at {times['1/e']}, "
            f"below 2 m at {times['2 m']}; "
            + ", ".join(f"{v:.2f} m at {t:g} s" for t, v in at.items())
            + f"; after 10 s, mean follower errors {np.mean(position):.2f} m and "
            f"{np.mean(velocity):.2f} m/s"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
