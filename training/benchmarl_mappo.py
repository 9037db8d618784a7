"""MAPPO from scratch with BenchMARL, on the batched auv-marl task.

    python training/benchmarl_mappo.py --scenario consensus_rl_v1 --timesteps 2000000 \
        --seed 0 --out runs/benchmarl_s0

BenchMARL's own MAPPO (``MappoConfig``: a shared actor, a critic on the global state
``env.state()``), with the settings of ``training/torchrl_mappo.py`` where BenchMARL has
them: 16 batched env copies (``AUVTask``'s ``batched`` config), 4,096 env-steps per
batch, 10 epochs of minibatches of 64, Adam at 3e-4, gamma 0.99, GAE lambda 0.95, clip
0.2, no entropy bonus, two layers of 128 tanh units, a tanh-squashed Gaussian whose
scale starts at 0.14 (``scale_mapping = "biased_softplus_0.14"``; BenchMARL's scale is
state-dependent, torchrl_mappo.py's a free parameter). The team's episode is 200
decisions. Every ``--eval-freq`` agent-steps a callback evaluates the deterministic
policy on the PettingZoo face (seeds 10000, 10001, ...; the metrics of
training/train.py), written to ``OUT/evaluations.json`` and ``OUT/learning_curve.png``;
BenchMARL's own logs (csv) go to ``OUT/benchmarl``.

It runs, but it does not learn the task yet: one seed ended at 396 m after 2 M
agent-steps (docs/training.md, "From scratch"); training/torchrl_mappo.py does.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
import torch
from benchmarl.algorithms import MappoConfig
from benchmarl.experiment import Experiment, ExperimentConfig
from benchmarl.experiment.callback import Callback
from benchmarl.models.mlp import MlpConfig
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from auv_marl import jsonio
from auv_marl.cli import HelpFormatter
from auv_marl.integrations.benchmarl import task
from auv_marl.integrations.torchrl import GROUP
from auv_marl.runs import RunFolder, atomic_write_text, command_line, interrupt_on_signals
from auv_marl.training.common import (
    add_client_arguments,
    evaluate_episodes,
    framed,
    plot_learning_curve,
    summarise_episodes,
)

EVAL_SEED = 10_000


class _Evaluations(Callback):
    """The environment's own metrics of the deterministic policy every ``freq`` agent-steps."""

    def __init__(self, freq: int, episodes: int, frame: str, out: Path | None) -> None:
        super().__init__()
        self.freq, self.episodes, self.frame, self.out = freq, episodes, frame, out
        self.history: list[dict[str, float]] = []
        self._next = freq

    def on_batch_collected(self, batch: Any) -> None:
        experiment = self.experiment
        n_agents = len(experiment.group_map[GROUP])
        timesteps = experiment.total_frames * n_agents
        if timesteps >= self._next:
            self._next += self.freq
            self.evaluate(timesteps)

    def evaluate(self, timesteps: int) -> None:
        experiment = self.experiment
        config = experiment.task.env_config
        policy = experiment.policy

        def predict(obs: np.ndarray) -> np.ndarray:
            observations = torch.as_tensor(obs, dtype=torch.float32)[None]
            td = TensorDict({GROUP: TensorDict({"observation": observations}, [1, len(obs)])}, [1])
            with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
                return policy(td).get((GROUP, "action"))[0].numpy()

        act = framed(predict, self.frame, config)
        shield = bool(experiment.task.config["shield"])
        rows = evaluate_episodes(act, config, self.episodes, EVAL_SEED, shield=shield)
        self.history.append({"timesteps": float(timesteps), **summarise_episodes(rows)})
        if self.out is not None:
            atomic_write_text(self.out / "evaluations.json", jsonio.dumps(self.history))


def build(args: argparse.Namespace, out: Path | None) -> tuple[Experiment, _Evaluations]:
    """The BenchMARL experiment of the options, and its evaluation callback."""
    settings = {"shield": args.shield, "comm_mode": args.comm_mode, "batched": True,
                "frame": args.frame}  # fmt: skip
    auv_task = task(args.scenario, settings)
    n_agents = auv_task.env_config.n_agents
    config = ExperimentConfig.get_from_yaml()
    config.sampling_device = config.train_device = config.buffer_device = "cpu"
    config.gamma, config.lr = 0.99, 3e-4
    config.on_policy_n_envs_per_worker = args.envs
    config.on_policy_collected_frames_per_batch = args.envs * args.steps_per_env
    config.on_policy_n_minibatch_iters = 10
    config.on_policy_minibatch_size = 64
    config.max_n_iters = None
    config.max_n_frames = max(1, args.timesteps // n_agents)
    config.evaluation = False  # the callback evaluates on the PettingZoo face instead
    config.render = False
    config.loggers = ["csv"] if out is not None else []
    config.create_json = False
    config.checkpoint_interval = 0
    config.checkpoint_at_end = out is not None
    # BenchMARL writes its folder even without loggers: into OUT/benchmarl, or a
    # temporary folder without --out (None would write into the working directory)
    folder = out / "benchmarl" if out is not None else Path(tempfile.mkdtemp(prefix="benchmarl_"))
    folder.mkdir(parents=True, exist_ok=True)
    config.save_folder = str(folder)
    config.clip_grad_norm, config.clip_grad_val = True, 0.5  # as torchrl_mappo.py's
    algorithm = MappoConfig.get_from_yaml()
    algorithm.lmbda = 0.95
    algorithm.scale_mapping = "biased_softplus_0.14"
    algorithm.loss_critic_type = "smooth_l1"  # TorchRL's default: returns reach -100
    algorithm.use_tanh_normal = False  # the env clips (with the tanh: NaN actions at ~230 k steps)
    model = MlpConfig.get_from_yaml()
    model.num_cells = [args.hidden, args.hidden]
    model.activation_class = torch.nn.Tanh
    evaluations = _Evaluations(args.eval_freq, args.eval_episodes, args.frame, out)
    experiment = Experiment(
        task=auv_task,
        algorithm_config=algorithm,
        model_config=model,
        critic_model_config=model,
        seed=args.seed,
        config=config,
        callbacks=[evaluations],
    )
    return experiment, evaluations


def run(args: argparse.Namespace, out: Path | None) -> list[dict[str, float]]:
    torch.set_num_threads(1)  # small networks: threads cost more than they give
    experiment, evaluations = build(args, out)
    experiment.run()
    n_agents = len(experiment.group_map[GROUP])
    timesteps = experiment.total_frames * n_agents
    if not evaluations.history or evaluations.history[-1]["timesteps"] < timesteps:
        evaluations.evaluate(timesteps)
    if out is not None:
        title = f"BenchMARL MAPPO on {args.scenario}, seed {args.seed}"
        plot_learning_curve(evaluations.history, out / "learning_curve.png", title)
    return evaluations.history


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="benchmarl_mappo.py", description=__doc__.split("\n")[0],
        formatter_class=HelpFormatter,
    )  # fmt: skip
    add_client_arguments(parser, "consensus_rl_v1")
    parser.add_argument("--timesteps", type=int, default=2_000_000, help="agent-steps")
    parser.add_argument("--envs", type=int, default=16, help="batched env copies")
    parser.add_argument("--steps-per-env", type=int, default=256, help="decisions per batch")
    parser.add_argument("--hidden", type=int, default=128, help="units per layer")
    parser.add_argument("--frame", default="heading", help="world or heading")
    parser.add_argument("--eval-freq", type=int, default=250_000, help="agent-steps")
    parser.add_argument("--eval-episodes", type=int, default=5, help="episodes per evaluation")
    parser.add_argument("--seed", type=int, default=0, help="BenchMARL's seed")
    parser.add_argument("--out", default=None, help="a run folder (auv_marl.runs)")
    parser.add_argument("--overwrite", action="store_true", help="write into a non-empty OUT")
    args = parser.parse_args(argv)
    for name in ("timesteps", "envs", "steps_per_env", "hidden", "eval_freq", "eval_episodes"):
        value = getattr(args, name)
        if value < 1:
            parser.error(f"--{name.replace('_', '-')} = {value} is invalid: expected >= 1")
    try:
        if args.out is None:
            history = run(args, None)
        else:
            interrupt_on_signals()
            folder = RunFolder(
                Path(args.out),
                command_line("python training/benchmarl_mappo.py", argv),
                overwrite=args.overwrite,
                seeds=[args.seed],
                settings={"scenario": args.scenario, "shield": args.shield},
            ).start()
            with folder:
                history = run(args, Path(args.out))
    except (ValueError, KeyError) as err:
        print(f"benchmarl_mappo.py: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("benchmarl_mappo.py: interrupted", file=sys.stderr)
        return 130
    last = history[-1]
    print(
        f"{int(last['timesteps'])} agent-steps: final team error {last['final_error']:.3g} m, "
        f"mean {last['mean_error']:.3g} m (seeds {EVAL_SEED}-{EVAL_SEED + args.eval_episodes - 1})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
