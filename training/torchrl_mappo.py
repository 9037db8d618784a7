"""MAPPO on auv-marl with TorchRL: a shared actor and a centralised critic.

    python training/torchrl_mappo.py --scenario consensus_rl --iterations 50 --out runs/mappo

The recipe of TorchRL's multi-agent PPO tutorial, on auv-marl's PettingZoo face
(docs/clients.md): every AUV is in one group (``auv``), one actor acts for all of them
(``share_params=True``, parameter sharing), and the critic sees every AUV's observation
(``centralised=True``, which makes it MAPPO; ``--ippo`` gives each AUV its own view).
The per-agent rewards go through GAE per agent and a clipped PPO loss.

Writes the run folder OUT (auv_marl.runs: a non-empty one is refused unless
``--overwrite``; a manifest says whether the run completed): ``OUT/metrics.json`` (one
row per iteration: mean reward per agent-step, the mean return of the episodes that
ended, the env's position error averaged over the batch, and the PPO losses) and
``OUT/policy.pt`` (the actor's state dict). This is an example to start from, not a tuned trainer:
``training/train.py`` (SB3) is the path the project's figures come from.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.collectors import Collector
from torchrl.data.replay_buffers import ReplayBuffer
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
from torchrl.data.replay_buffers.storages import LazyTensorStorage
from torchrl.envs import RewardSum, TransformedEnv
from torchrl.modules import MultiAgentMLP, ProbabilisticActor, TanhNormal
from torchrl.objectives import ClipPPOLoss, ValueEstimators
from tqdm import tqdm

from auv_marl import jsonio
from auv_marl.cli import HelpFormatter
from auv_marl.integrations.torchrl import GROUP, make_env
from auv_marl.runs import (
    OVERWRITE_HELP,
    RunFolder,
    atomic_path,
    atomic_write_text,
    command_line,
    interrupt_on_signals,
)
from auv_marl.training.common import add_client_arguments


@dataclass(frozen=True)
class MappoOptions:
    """The example's settings (the CLI's flags)."""

    scenario: str = "consensus_rl"
    shield: bool = False
    comm_mode: str | None = None
    iterations: int = 20
    frames_per_batch: int = 2000
    epochs: int = 4
    minibatch_size: int = 400
    learning_rate: float = 3e-4
    gamma: float = 0.99
    lmbda: float = 0.95
    clip_epsilon: float = 0.2
    entropy_coef: float = 1e-4
    hidden: int = 128
    centralised_critic: bool = True
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("iterations", "frames_per_batch", "epochs", "minibatch_size", "hidden"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} = {value!r} is invalid: expected an integer >= 1")
        if self.minibatch_size > self.frames_per_batch:
            raise ValueError(
                f"minibatch_size = {self.minibatch_size} is invalid: expected <= "
                f"frames_per_batch = {self.frames_per_batch}"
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


def build(options: MappoOptions) -> tuple[Any, Any, Any]:
    """The env (with a per-episode return), the shared actor and the critic."""
    env = make_env(
        options.scenario, shield=options.shield, comm_mode=options.comm_mode, seed=options.seed
    )
    env = TransformedEnv(env, RewardSum(in_keys=[env.reward_key], out_keys=[(GROUP, "return")]))
    observation = env.observation_spec[GROUP, "observation"]
    action = env.full_action_spec[GROUP, "action"]
    n_agents, width = observation.shape[-2], observation.shape[-1]
    actor_net = nn.Sequential(
        MultiAgentMLP(
            n_agent_inputs=width,
            n_agent_outputs=2 * action.shape[-1],
            n_agents=n_agents,
            centralised=False,
            share_params=True,  # one policy for the whole team
            depth=2,
            num_cells=options.hidden,
            activation_class=nn.Tanh,
        ),
        NormalParamExtractor(),
    )
    actor = ProbabilisticActor(
        module=TensorDictModule(
            actor_net, in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "loc"), (GROUP, "scale")]
        ),
        spec=action,
        in_keys=[(GROUP, "loc"), (GROUP, "scale")],
        out_keys=[(GROUP, "action")],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": action.space.low, "high": action.space.high},
        return_log_prob=True,
        log_prob_key=(GROUP, "sample_log_prob"),
    )
    critic = TensorDictModule(
        MultiAgentMLP(
            n_agent_inputs=width,
            n_agent_outputs=1,
            n_agents=n_agents,
            centralised=options.centralised_critic,  # MAPPO: the critic sees the team
            share_params=True,
            depth=2,
            num_cells=options.hidden,
            activation_class=nn.Tanh,
        ),
        in_keys=[(GROUP, "observation")],
        out_keys=[(GROUP, "state_value")],
    )
    return env, actor, critic


def train(options: MappoOptions, out: Path | None = None, progress: bool = True) -> list[dict]:
    """Run ``options.iterations`` collect-and-update iterations; returns their metrics."""
    torch.manual_seed(options.seed)
    env, actor, critic = build(options)
    collector = Collector(
        env,
        actor,
        frames_per_batch=options.frames_per_batch,
        total_frames=options.frames_per_batch * options.iterations,
        device="cpu",
    )
    buffer = ReplayBuffer(
        storage=LazyTensorStorage(options.frames_per_batch),
        sampler=SamplerWithoutReplacement(),
        batch_size=options.minibatch_size,
    )
    loss = ClipPPOLoss(
        actor_network=actor,
        critic_network=critic,
        clip_epsilon=options.clip_epsilon,
        entropy_coeff=options.entropy_coef,
        normalize_advantage=True,  # the rewards are O(10) per step
        normalize_advantage_exclude_dims=(-2,),  # per agent: not across the agents' axis
    )
    loss.set_keys(
        reward=env.reward_key,
        action=env.action_key,
        sample_log_prob=(GROUP, "sample_log_prob"),
        value=(GROUP, "state_value"),
        done=(GROUP, "done"),
        terminated=(GROUP, "terminated"),
    )
    loss.make_value_estimator(ValueEstimators.GAE, gamma=options.gamma, lmbda=options.lmbda)
    optimiser = torch.optim.Adam(loss.parameters(), options.learning_rate)
    history: list[dict] = []
    bar = tqdm(total=options.iterations, desc="MAPPO", unit="it", disable=not progress)
    for iteration, batch in enumerate(collector):
        with torch.no_grad():
            loss.value_estimator(
                batch,
                params=loss.critic_network_params,
                target_params=loss.target_critic_network_params,
            )
        buffer.extend(batch.reshape(-1))
        totals = {"loss_objective": 0.0, "loss_critic": 0.0, "loss_entropy": 0.0}
        updates = 0
        for _ in range(options.epochs):
            for _ in range(options.frames_per_batch // options.minibatch_size):
                terms = loss(buffer.sample())
                total = terms["loss_objective"] + terms["loss_critic"] + terms["loss_entropy"]
                optimiser.zero_grad()
                total.backward()
                nn.utils.clip_grad_norm_(loss.parameters(), 1.0)
                optimiser.step()
                for key in totals:
                    totals[key] += float(terms[key].detach())
                updates += 1
        collector.update_policy_weights_()
        done = batch["next", GROUP, "done"].squeeze(-1).any(-1)
        finished = batch["next", GROUP, "return"][done]
        row = {
            "iteration": iteration,
            "frames": (iteration + 1) * options.frames_per_batch,
            "reward_per_agent_step": float(batch["next", GROUP, "reward"].mean()),
            "episode_return": float(finished.mean()) if finished.numel() else float("nan"),
            "position_error": float(batch["next", GROUP, "info", "position_error"].mean()),
            **{key: value / updates for key, value in totals.items()},
        }
        history.append(row)
        bar.update()
        bar.set_postfix(reward=f"{row['reward_per_agent_step']:.3g}")
        if out is not None:  # every iteration, so an interrupted run keeps what it did
            out.mkdir(parents=True, exist_ok=True)
            atomic_write_text(out / "metrics.json", jsonio.dumps(history))
            with atomic_path(out / "policy.pt") as temporary:
                torch.save(actor.state_dict(), temporary)
    bar.close()
    collector.shutdown()
    env.close()
    return history


def main(argv: list[str] | None = None) -> int:
    defaults = MappoOptions()
    parser = argparse.ArgumentParser(
        prog="torchrl_mappo.py", description=__doc__.split("\n")[0], formatter_class=HelpFormatter
    )
    add_client_arguments(parser, defaults.scenario)
    parser.add_argument(
        "--iterations", type=int, default=defaults.iterations, help="collect-and-update rounds"
    )
    parser.add_argument(
        "--frames-per-batch",
        type=int,
        default=defaults.frames_per_batch,
        help="env steps (team decisions) collected per iteration",
    )
    parser.add_argument(
        "--epochs", type=int, default=defaults.epochs, help="PPO epochs per iteration"
    )
    parser.add_argument(
        "--minibatch-size", type=int, default=defaults.minibatch_size, help="env steps"
    )
    parser.add_argument(
        "--learning-rate", type=float, default=defaults.learning_rate, help="Adam's step size"
    )
    parser.add_argument("--hidden", type=int, default=defaults.hidden, help="units per layer")
    parser.add_argument("--ippo", action="store_true", help="a decentralised critic (IPPO)")
    parser.add_argument(
        "--seed", type=int, default=defaults.seed, help="torch's and the env's first seed"
    )
    parser.add_argument(
        "--out", default=None, help="a run folder for metrics.json and policy.pt (auv_marl.runs)"
    )
    parser.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    try:
        options = MappoOptions(
            scenario=args.scenario,
            shield=args.shield,
            comm_mode=args.comm_mode,
            iterations=args.iterations,
            frames_per_batch=args.frames_per_batch,
            epochs=args.epochs,
            minibatch_size=args.minibatch_size,
            learning_rate=args.learning_rate,
            hidden=args.hidden,
            centralised_critic=not args.ippo,
            seed=args.seed,
        )
        if args.out is None:
            history = train(options, None, not args.no_progress)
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
                history = train(options, Path(args.out), not args.no_progress)
    except (ValueError, KeyError) as err:  # RunFolderError is a ValueError
        print(f"torchrl_mappo.py: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        said = f"; {args.out}/manifest.json says so" if args.out is not None else ""
        print(f"torchrl_mappo.py: interrupted{said}", file=sys.stderr)
        return 130
    last = history[-1]
    print(
        f"{len(history)} iterations, {last['frames']} frames: reward per agent-step "
        f"{last['reward_per_agent_step']:.4g}, position error {last['position_error']:.3g} m"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
