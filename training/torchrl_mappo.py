"""MAPPO on auv-marl with TorchRL: a shared actor and a centralised critic on env.state().

    python training/torchrl_mappo.py --scenario consensus_rl_v1 --timesteps 2000000 \
        --seed 0 --out runs/mappo_s0

The recipe of TorchRL's multi-agent PPO tutorial on auv-marl's batched TorchRL env
(:class:`auv_marl.integrations.torchrl.VectorEnv`, ``--envs`` copies on one core): every
AUV is in one group (``auv``); one actor (:class:`~auv_marl.training.mappo_model.SharedActor`,
a tanh-squashed Gaussian with a state-independent scale) acts for all of them
(parameter sharing); the critic sees the global state ``env.state()``
(:func:`auv_marl.observations.build_state`) and gives one value per AUV, which makes it
MAPPO (``--ippo``: each AUV's value from its own observation instead). Per-agent rewards
go through GAE per agent and a clipped PPO loss. From scratch: no expert data, no warm
start; the policy's output is the action.

Writes the run folder OUT (auv_marl.runs: a non-empty one is refused unless
``--overwrite``; a manifest says whether the run completed):

- ``OUT/policy.pt``: the actor's state dict, and ``OUT/config.json`` (options, the env
  config, versions): the benchmark loads the pair as a learned policy
  (``auv-marl benchmark --policies learned --checkpoint OUT/policy.pt``);
- ``OUT/metrics.json``: one row per iteration (reward per agent-step, the PPO losses,
  approximate KL, clip fraction, entropy, the critic's explained variance);
- ``OUT/evaluations.json`` and ``OUT/learning_curve.png``: the environment's own metrics
  on evaluation seeds 10000, 10001, ... (``--eval-episodes``) every ``--eval-freq``
  agent-steps, as training/train.py logs them.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
import torch
from tensordict.nn import AddStateIndependentNormalScale, TensorDictModule
from torch import nn
from torchrl.collectors import Collector
from torchrl.data.replay_buffers import ReplayBuffer
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
from torchrl.data.replay_buffers.storages import LazyTensorStorage
from torchrl.modules import ProbabilisticActor, TanhNormal
from torchrl.objectives import ClipPPOLoss, ValueEstimators
from tqdm import tqdm

from auv_marl import jsonio
from auv_marl.cli import HelpFormatter
from auv_marl.integrations.torchrl import GROUP, VectorEnv
from auv_marl.observations import FRAMES, OBSERVATION_VERSION, state_size
from auv_marl.runs import (
    OVERWRITE_HELP,
    RunFolder,
    atomic_path,
    atomic_write_text,
    command_line,
    interrupt_on_signals,
)
from auv_marl.training.common import (
    add_client_arguments,
    build_config,
    evaluate_episodes,
    framed,
    library_versions,
    parse_curriculum,
    plot_learning_curve,
    stage_config,
    summarise_episodes,
)
from auv_marl.training.mappo_model import SharedActor

EVAL_SEED = 10_000


@dataclass(frozen=True)
class MappoOptions:
    """The recipe's settings (the CLI's flags). Sizes count agent-steps (one decision of
    one AUV), as training/train.py's do, so the two recipes' budgets compare directly."""

    scenario: str = "consensus_rl_v1"
    shield: bool = False
    comm_mode: str | None = None
    frame: str = "heading"
    timesteps: int = 2_000_000
    envs: int = 16
    steps_per_env: int = 256
    epochs: int = 10
    minibatch_size: int = 64
    learning_rate: float = 3e-4
    gamma: float = 0.99
    lmbda: float = 0.95
    clip_epsilon: float = 0.2
    entropy_coef: float = 0.0
    log_std_init: float = -2.0
    reward_scale: float | None = None  # None: 1 - gamma
    hidden: int = 128
    centralised_critic: bool = True
    eval_freq: int = 250_000
    eval_episodes: int = 5
    seed: int = 0
    curriculum: str | None = None  # "SCENARIO:STEPS": the first STEPS agent-steps on SCENARIO

    def curriculum_stage(self) -> tuple[str, int] | None:
        """(scenario, agent-steps) of the first stage, or None (``--curriculum``)."""
        if self.curriculum is None:
            return None
        return parse_curriculum(self.curriculum, self.timesteps)

    def __post_init__(self) -> None:
        for name in (
            "timesteps",
            "envs",
            "steps_per_env",
            "epochs",
            "minibatch_size",
            "hidden",
            "eval_freq",
            "eval_episodes",
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} = {value!r} is invalid: expected an integer >= 1")
        if self.frame not in FRAMES:
            raise ValueError(f"frame = {self.frame!r} is invalid: expected one of {FRAMES}")
        if self.minibatch_size > self.envs * self.steps_per_env:
            raise ValueError(
                f"minibatch_size = {self.minibatch_size} is invalid: expected <= envs x "
                f"steps_per_env = {self.envs * self.steps_per_env} (env-steps per batch)"
            )
        for name, low, high in (("gamma", 0.0, 1.0), ("lmbda", 0.0, 1.0)):
            value = getattr(self, name)
            if not low <= value <= high:
                raise ValueError(f"{name} = {value!r} is invalid: expected in [{low}, {high}]")
        if not self.learning_rate > 0 or not self.clip_epsilon > 0:
            raise ValueError(
                f"learning_rate = {self.learning_rate!r}, clip_epsilon = {self.clip_epsilon!r}:"
                " expected both > 0"
            )
        if self.reward_scale is not None and not self.reward_scale > 0:
            raise ValueError(f"reward_scale = {self.reward_scale!r} is invalid: expected > 0")
        if self.entropy_coef < 0:
            raise ValueError(f"entropy_coef = {self.entropy_coef!r} is invalid: expected >= 0")
        stage = self.curriculum_stage()  # a bad --curriculum fails here, before any run
        if stage is not None:
            _check_stages(self, stage)


def stage_iterations(options: MappoOptions, n_agents: int) -> tuple[int, int]:
    """(iterations in all, of them the curriculum's first stage: rounded up, as SB3's
    rollouts are; 0 without a curriculum)."""
    per_iteration = options.envs * options.steps_per_env * n_agents
    total = max(1, -(-options.timesteps // per_iteration))
    stage = options.curriculum_stage()
    return total, 0 if stage is None else -(-stage[1] // per_iteration)


def _check_stages(options: MappoOptions, stage: tuple[str, int]) -> None:
    """The curriculum's first stage: the task's spaces (but for obstacles it lacks), and at
    least one iteration but fewer than the run's."""
    assert options.curriculum is not None
    task = build_config(options.scenario, options.comm_mode or _mode(options), None)
    stage_config(options.curriculum, stage[0], task, shares_state=True)
    total, first_iterations = stage_iterations(options, task.n_agents)
    if not 1 <= first_iterations < total:
        raise ValueError(
            f"--curriculum {options.curriculum!r}: the first stage is {first_iterations} of the "
            f"run's {total} iterations: expected at least 1 and fewer than {total}"
        )


class _Critic(nn.Module):
    """MAPPO's critic: the global state (B, S) -> one value per AUV (B, n, 1); IPPO's: each
    AUV's observation (B, n, size) -> its value (B, n, 1), one MLP for all."""

    def __init__(self, inputs: int, n_agents: int, hidden: int, centralised: bool) -> None:
        super().__init__()
        outputs = n_agents if centralised else 1
        self.centralised = centralised
        self.n_agents = n_agents
        self.net = nn.Sequential(
            nn.Linear(inputs, hidden),
            nn.Tanh(),
            nn.Linear(hidden, hidden),
            nn.Tanh(),
            nn.Linear(hidden, outputs),
        )

    def forward(self, inputs: torch.Tensor) -> torch.Tensor:
        values = self.net(inputs)
        return values.unsqueeze(-1) if self.centralised else values


def build(options: MappoOptions) -> tuple[VectorEnv, Any, Any, Any]:
    """The batched env, the actor (TorchRL's), its plain network and the critic."""
    config = build_config(options.scenario, options.comm_mode or _mode(options), None)
    env = VectorEnv(
        config, options.envs, shield=options.shield, frame=options.frame, seed=options.seed
    )
    action = env.full_action_spec[GROUP, "action"]
    n_agents, size = env.n_agents, env.vector.layout.size
    width = action.shape[-1]
    network = SharedActor(size, width, options.hidden)
    actor = ProbabilisticActor(
        module=TensorDictModule(
            nn.Sequential(
                network, AddStateIndependentNormalScale(width, init_value=options.log_std_init)
            ),
            in_keys=[(GROUP, "observation")],
            out_keys=[(GROUP, "loc"), (GROUP, "scale")],
        ),
        spec=action,
        in_keys=[(GROUP, "loc"), (GROUP, "scale")],
        out_keys=[(GROUP, "action")],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": action.space.low[0, 0], "high": action.space.high[0, 0]},
        return_log_prob=True,
        log_prob_key=(GROUP, "sample_log_prob"),
    )
    critic_in: list[Any]
    if options.centralised_critic:
        critic_net = _Critic(state_size(config), n_agents, options.hidden, True)
        critic_in = ["state"]
    else:
        critic_net = _Critic(size, n_agents, options.hidden, False)
        critic_in = [(GROUP, "observation")]
    critic = TensorDictModule(critic_net, in_keys=critic_in, out_keys=[(GROUP, "state_value")])
    return env, actor, network, critic


def _mode(options: MappoOptions) -> str:
    import auv_marl

    return auv_marl.scenarios.make(options.scenario).comms.mode


def _explained_variance(values: torch.Tensor, targets: torch.Tensor) -> float:
    variance = float(targets.var())
    return float("nan") if variance == 0 else 1.0 - float((targets - values).var()) / variance


def _written(options: MappoOptions, env: VectorEnv) -> dict[str, Any]:
    config = env.config
    bound = env.full_action_spec[GROUP, "action"].space.high[0, 0]
    return {
        "options": {
            **dataclasses.asdict(options),
            "library": "torchrl",
            "algo": "mappo",
            "comm_mode": config.comms.mode,
            "decision_interval": config.decision_interval,
            "observation_size": env.vector.layout.size,
            "action_bound": [float(b) for b in bound],
        },
        "observation_version": OBSERVATION_VERSION,
        "observation_slot_order": config.obstacles.slot_order,
        "env_config": repr(config),
        "versions": library_versions(),
    }


def _evaluate(options: MappoOptions, env: VectorEnv, network: SharedActor) -> dict[str, float]:
    bound = env.full_action_spec[GROUP, "action"].space.high[0, 0].numpy()

    def predict(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            mean = network(torch.as_tensor(obs, dtype=torch.float32)).numpy()
        return np.tanh(mean) * bound

    act = framed(predict, options.frame, env.config)
    rows = evaluate_episodes(act, env.config, options.eval_episodes, EVAL_SEED, options.shield)
    return summarise_episodes(rows)


def train(options: MappoOptions, out: Path | None = None, progress: bool = True) -> list[dict]:
    """Train for ``options.timesteps`` agent-steps; returns the evaluations (and writes
    the run folder's files into ``out``, if given, as it goes)."""
    torch.manual_seed(options.seed)
    # one thread: the networks are small and called once per decision, so intra-op threads
    # cost more than they give (15x slower per call on a 2-core machine under load)
    torch.set_num_threads(1)
    env, actor, network, critic = build(options)
    n_agents = env.n_agents
    frames_per_batch = options.envs * options.steps_per_env  # env-steps of one env copy
    iterations, first_iterations = stage_iterations(options, n_agents)
    phases: list[tuple[VectorEnv, int]] = [(env, iterations)]
    stage = options.curriculum_stage()
    if stage is not None:  # the first iterations on the stage's scenario, the rest on the task's
        assert options.curriculum is not None  # (its spaces: checked by MappoOptions)
        first = stage_config(options.curriculum, stage[0], env.config, shares_state=True)
        missing = env.config.obstacles.count - first.obstacles.count
        first_env = VectorEnv(
            first, options.envs, shield=options.shield, frame=options.frame,
            seed=options.seed, pad_state_obstacles=missing,
        )  # fmt: skip
        phases = [(first_env, first_iterations), (env, iterations - first_iterations)]
    current: list[Any] = []

    def collect() -> Any:
        """The batches of every phase in turn (one collector each)."""
        for phase_env, count in phases:
            collector = Collector(
                phase_env,
                actor,
                frames_per_batch=frames_per_batch,
                total_frames=frames_per_batch * count,
                device="cpu",
            )
            current[:] = [collector]
            yield from collector
            collector.shutdown()

    buffer = ReplayBuffer(
        storage=LazyTensorStorage(frames_per_batch),
        sampler=SamplerWithoutReplacement(),
        batch_size=options.minibatch_size,
    )
    loss = ClipPPOLoss(
        actor_network=actor,
        critic_network=critic,
        clip_epsilon=options.clip_epsilon,
        entropy_coeff=options.entropy_coef,
        normalize_advantage=True,
        normalize_advantage_exclude_dims=(-2,),  # per agent: not across the agents' axis
    )
    loss.set_keys(
        reward=(GROUP, "reward"),
        action=(GROUP, "action"),
        sample_log_prob=(GROUP, "sample_log_prob"),
        value=(GROUP, "state_value"),
        done=(GROUP, "done"),
        terminated=(GROUP, "terminated"),
    )
    loss.make_value_estimator(ValueEstimators.GAE, gamma=options.gamma, lmbda=options.lmbda)
    if options.reward_scale is not None:
        scale = options.reward_scale
    else:  # (gamma = 1: the returns are sums, left as they are)
        scale = 1.0 - options.gamma if options.gamma < 1 else 1.0
    optimiser = torch.optim.Adam(loss.parameters(), options.learning_rate)
    metrics: list[dict] = []
    evaluations: list[dict] = []
    written = _written(options, env)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    next_eval = options.eval_freq
    bar = tqdm(total=iterations * frames_per_batch * n_agents, desc="MAPPO", unit="agent-step",
               unit_scale=True, disable=not progress)  # fmt: skip

    def record_evaluation(timesteps: int) -> None:
        summary = {"timesteps": float(timesteps), **_evaluate(options, env, network)}
        evaluations.append(summary)
        if out is not None:
            atomic_write_text(out / "evaluations.json", jsonio.dumps(evaluations))

    for iteration, batch in enumerate(collect()):
        # the team's episode ends together: the root flags, per agent for the loss
        shape = batch.get(("next", GROUP, "reward")).shape
        reward = batch.get(("next", GROUP, "reward"))
        # returns of the bounded rewards (in [-1, 0] per decision) in [-1, 0]: the critic's
        # gradients then do not swamp the actor's in the shared gradient-norm clip
        batch.set(("next", GROUP, "reward"), reward * scale)
        for key in ("done", "terminated"):
            batch.set(("next", GROUP, key), batch.get(("next", key)).unsqueeze(-1).expand(shape))
        with torch.no_grad():
            loss.value_estimator(
                batch,
                params=loss.critic_network_params,
                target_params=loss.target_critic_network_params,
            )
        explained = _explained_variance(
            batch.get((GROUP, "state_value")), batch.get("value_target")
        )
        buffer.extend(batch.reshape(-1))
        keys = ("loss_objective", "loss_critic", "kl_approx", "clip_fraction", "entropy")
        totals = dict.fromkeys(keys, 0.0)
        updates = 0
        for _ in range(options.epochs):
            for _ in range(frames_per_batch // options.minibatch_size):
                terms = loss(buffer.sample())
                total = terms["loss_objective"] + terms["loss_critic"]
                if "loss_entropy" in terms:
                    total = total + terms["loss_entropy"]
                optimiser.zero_grad()
                total.backward()
                nn.utils.clip_grad_norm_(loss.parameters(), 0.5)
                optimiser.step()
                for key in keys:
                    if key in terms:
                        totals[key] += float(terms[key].detach().mean())
                updates += 1
        current[0].update_policy_weights_()
        timesteps = (iteration + 1) * frames_per_batch * n_agents
        metrics.append(
            {
                "iteration": iteration,
                "timesteps": timesteps,
                "reward_per_agent_step": float(reward.mean()),
                "explained_variance": explained,
                **{key: value / updates for key, value in totals.items()},
            }
        )
        bar.update(frames_per_batch * n_agents)
        bar.set_postfix(reward=f"{metrics[-1]['reward_per_agent_step']:.3g}")
        if timesteps >= next_eval or iteration + 1 == iterations:
            next_eval += options.eval_freq
            record_evaluation(timesteps)
            bar.set_postfix(final_error=f"{evaluations[-1]['final_error']:.3g} m")
        if out is not None:  # every iteration, so an interrupted run keeps what it did
            atomic_write_text(out / "metrics.json", jsonio.dumps(metrics))
            with atomic_path(out / "policy.pt") as temporary:
                torch.save(network.state_dict(), temporary)
    bar.close()
    if out is not None:
        atomic_write_text(out / "config.json", jsonio.dumps(written))
        title = f"MAPPO on {options.scenario}, seed {options.seed}"
        plot_learning_curve(evaluations, out / "learning_curve.png", title)
    return evaluations


def main(argv: list[str] | None = None) -> int:
    defaults = MappoOptions()
    parser = argparse.ArgumentParser(
        prog="torchrl_mappo.py", description=__doc__.split("\n")[0], formatter_class=HelpFormatter
    )
    add_client_arguments(parser, defaults.scenario)
    parser.add_argument(
        "--timesteps", type=int, default=defaults.timesteps, help="agent-steps to train for"
    )
    parser.add_argument("--envs", type=int, default=defaults.envs, help="env copies, batched")
    parser.add_argument(
        "--steps-per-env", type=int, default=defaults.steps_per_env,
        help="decisions collected per env copy per iteration",
    )  # fmt: skip
    parser.add_argument(
        "--epochs", type=int, default=defaults.epochs, help="PPO epochs per iteration"
    )
    parser.add_argument(
        "--minibatch-size", type=int, default=defaults.minibatch_size, help="env-steps"
    )
    parser.add_argument(
        "--learning-rate", type=float, default=defaults.learning_rate, help="Adam's step size"
    )
    parser.add_argument("--hidden", type=int, default=defaults.hidden, help="units per layer")
    parser.add_argument(
        "--frame", default=defaults.frame, help=f"one of {FRAMES}: the policy's frame"
    )
    parser.add_argument("--ippo", action="store_true", help="a decentralised critic (IPPO)")
    parser.add_argument(
        "--curriculum",
        default=None,
        help="SCENARIO:STEPS: the first STEPS agent-steps on SCENARIO (the same spaces), the "
        "rest on --scenario; --timesteps counts both; evaluations are on --scenario",
    )
    parser.add_argument(
        "--eval-freq", type=int, default=defaults.eval_freq, help="agent-steps between evaluations"
    )
    parser.add_argument(
        "--eval-episodes", type=int, default=defaults.eval_episodes,
        help="episodes per evaluation (seeds 10000, 10001, ...)",
    )  # fmt: skip
    parser.add_argument(
        "--seed", type=int, default=defaults.seed, help="torch's and the envs' first seed"
    )
    parser.add_argument(
        "--out", default=None, help="a run folder for the policy and metrics (auv_marl.runs)"
    )
    parser.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    try:
        options = MappoOptions(
            scenario=args.scenario,
            shield=args.shield,
            comm_mode=args.comm_mode,
            frame=args.frame,
            timesteps=args.timesteps,
            envs=args.envs,
            steps_per_env=args.steps_per_env,
            epochs=args.epochs,
            minibatch_size=args.minibatch_size,
            learning_rate=args.learning_rate,
            hidden=args.hidden,
            centralised_critic=not args.ippo,
            eval_freq=args.eval_freq,
            eval_episodes=args.eval_episodes,
            seed=args.seed,
            curriculum=args.curriculum,
        )
        if args.out is None:
            evaluations = train(options, None, not args.no_progress)
        else:
            interrupt_on_signals()  # SIGTERM too: the manifest says interrupted
            folder = RunFolder(
                Path(args.out),
                command_line("python training/torchrl_mappo.py", argv),
                overwrite=args.overwrite,
                seeds=[args.seed],
                settings={"scenario": args.scenario, "shield": args.shield},
            ).start()  # a non-empty --out is refused before anything runs
            with folder:
                evaluations = train(options, Path(args.out), not args.no_progress)
    except (ValueError, KeyError) as err:  # RunFolderError is a ValueError
        print(f"torchrl_mappo.py: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        said = f"; {args.out}/manifest.json says so" if args.out is not None else ""
        print(f"torchrl_mappo.py: interrupted{said}", file=sys.stderr)
        return 130
    last = evaluations[-1]
    print(
        f"{int(last['timesteps'])} agent-steps: final team error {last['final_error']:.3g} m, "
        f"mean {last['mean_error']:.3g} m, collided {last['collided']:.2g} "
        f"(seeds {EVAL_SEED}-{EVAL_SEED + options.eval_episodes - 1})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
