"""Train an SB3 policy (parameter sharing: one policy for every AUV) on an auv-marl scenario.

    python training/train.py --algo ppo --scenario obstacles_rl --total-timesteps 200000 \\
        --seed 0 --out runs/ppo --shield --comm-mode learned [--config training/configs/ppo.toml]

``--config FILE.toml`` gives the algorithm's hyper-parameters in a file (tables
``[algo]``: keyword arguments of the SB3 algorithm, ``[policy]``: its
``policy_kwargs``, ``[reward]``: ``RewardConfig`` fields); ``training/configs/`` holds one
per algorithm. ``--n-steps`` and ``--batch-size``, when given, win over the file.

Writes OUT/model.zip, OUT/config.json (every option, so evaluate.py rebuilds the same
env), OUT/checkpoints/, OUT/tb/ (TensorBoard: `tensorboard --logdir OUT/tb`),
OUT/evaluations.json and OUT/learning_curve.png (the environment's own metrics on
fixed evaluation seeds, logged every --eval-freq agent-steps). Timesteps count
agent-steps: one decision of one AUV.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # Python 3.10: the same parser, from PyPI
    import tomli as tomllib

# run as a script (python training/train.py): make the repository's root importable
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
import torch
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback
from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

import auv_marl
from auv_marl import jsonio
from auv_marl.baselines.learned import load_sb3
from auv_marl.cli import HelpFormatter
from auv_marl.config import EnvConfig
from auv_marl.observations import OBSERVATION_VERSION
from auv_marl.runs import (
    OVERWRITE_HELP,
    RunFolder,
    atomic_path,
    atomic_write_text,
    command_line,
    interrupt_on_signals,
)
from auv_marl.training.common import (
    add_env_arguments,
    build_config,
    check_env_options,
    check_integers,
    evaluate_episodes,
    framed,
    library_versions,
    parse_curriculum,
    plot_learning_curve,
    stage_config,
    summarise_episodes,
)
from auv_marl.training.sb3_env import AUVVecEnv

ALGORITHMS: dict[str, type[BaseAlgorithm]] = {"ppo": PPO, "sac": SAC}
EVAL_SEED = 10_000
"""Evaluation episodes use seeds EVAL_SEED, EVAL_SEED + 1, ...: never the training seeds."""
SECTIONS = ("algo", "policy", "reward")
"""The tables of a training config file."""
BUILT_IN = {"ppo": {"n_steps": 512, "batch_size": 256}, "sac": {"batch_size": 256}}
"""The algorithms' settings without a config file or flags (SB3's defaults otherwise)."""


def _written_config(model: str | None) -> dict[str, Any] | None:
    """The config.json recorded beside ``model`` (or its run's, for a file in
    OUT/checkpoints/) with a dict of ``options``, None if there is none (or it cannot be
    read)."""
    if model is None or not Path(model).is_file():
        return None
    folder = Path(model).parent
    for config in (folder / "config.json", folder.parent / "config.json"):
        if config.is_file():
            try:
                data = jsonio.loads(config.read_text(), allow_constants=True)
                options = data["options"]
            except (json.JSONDecodeError, KeyError, TypeError):
                return None
            return data if isinstance(options, dict) else None
    return None


def _interval(scenario: Any, interval: Any) -> int | None:
    """A run's decision interval: its own, else its scenario's (None if unknown)."""
    if interval is not None:
        return int(interval)
    try:
        return int(auv_marl.scenarios.make(str(scenario)).decision_interval)
    except KeyError:  # an unknown scenario: it cannot be resolved
        return None


def load_settings(path: str | None) -> dict[str, dict[str, Any]]:
    """The ``[algo]``, ``[policy]`` and ``[reward]`` tables of a TOML file (empty without one).

    Raises:
        ValueError: an unreadable file, invalid TOML, an unknown table or a non-table entry.
    """
    if path is None:
        return {section: {} for section in SECTIONS}
    try:
        data = tomllib.loads(Path(path).read_text())
    except OSError as err:
        raise ValueError(f"--config {path!r}: cannot read it ({err.strerror})") from err
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"--config {path!r}: not valid TOML ({err})") from err
    unknown = sorted(set(data) - set(SECTIONS))
    if unknown:
        raise ValueError(f"--config {path!r}: unknown tables {unknown}; expected {SECTIONS}")
    for section, table in data.items():
        if not isinstance(table, dict):
            raise ValueError(f"--config {path!r}: [{section}] must be a table")
    return {section: dict(data.get(section, {})) for section in SECTIONS}


@dataclass(frozen=True)
class TrainOptions:
    """Every option of a training run (see ``--help``)."""

    algo: str = "ppo"
    scenario: str = "consensus_rl"
    total_timesteps: int = 100_000
    seed: int = 0
    out: str = "runs/train"
    shield: bool = False
    comm_mode: str = "event"
    decision_interval: int | None = None
    copies: int = 4
    eval_freq: int | None = None  # None: EVAL_POINTS evaluations over the run
    eval_episodes: int = 3
    checkpoint_freq: int = 50_000
    resume: str | None = None
    init: str | None = None
    config: str | None = None
    progress: bool = True
    overwrite: bool = False
    n_steps: int | None = None
    batch_size: int | None = None
    frame: str = "heading"
    critic_warmup: int = 0
    hold_solved: bool = False
    curriculum: str | None = None  # "SCENARIO:STEPS": the first STEPS agent-steps on SCENARIO

    def curriculum_stage(self) -> tuple[str, int] | None:
        """(scenario, agent-steps) of the first stage, or None (see ``--curriculum``)."""
        if self.curriculum is None:
            return None
        return parse_curriculum(self.curriculum, self.total_timesteps)

    def __post_init__(self) -> None:
        if self.algo not in ALGORITHMS:
            raise ValueError(f"--algo {self.algo!r} is invalid: expected one of {list(ALGORITHMS)}")
        check_env_options(self.scenario, self.comm_mode, self.decision_interval, self.frame)
        names = ("total_timesteps", "copies", "eval_freq", "eval_episodes", "checkpoint_freq")
        # n_steps and batch_size may be None: from the config file, else BUILT_IN
        check_integers(self, dict.fromkeys((*names, "n_steps", "batch_size"), 1))
        if self.resume is not None and not Path(self.resume).is_file():
            raise ValueError(f"--resume {self.resume!r}: no such checkpoint file")
        for flag, model in (("--resume", self.resume), ("--init", self.init)):
            # a model's own config.json says its frame, communication mode and decision
            # interval (a checkpoint in OUT/checkpoints/: its run's); without one they
            # cannot be checked
            recorded = _written_config(model)
            if recorded is None:
                continue
            version = recorded.get("observation_version", 1)  # none: the first layout
            if version != OBSERVATION_VERSION:
                raise ValueError(
                    f"{flag} {model!r} was trained on observation layout v{version}; this "
                    f"auv-marl builds v{OBSERVATION_VERSION} (train it again, or use the "
                    "release it was trained with)"
                )
            order = str(recorded.get("observation_slot_order", "distance"))  # none: v1's
            ours_order = auv_marl.scenarios.make(self.scenario).obstacles.slot_order
            if order != ours_order:
                raise ValueError(
                    f"{flag} {model!r} was trained with the obstacle slots ordered by {order}; "
                    f"this run orders them by {ours_order} (ObstacleConfig.slot_order)"
                )
            written = recorded["options"]
            frame = str(written.get("frame", "world"))  # (a file of before frames)
            if frame != self.frame:
                raise ValueError(
                    f"{flag} {model!r} acts in the {frame} frame; this run trains in the "
                    f"{self.frame} frame (--frame {frame})"
                )
            mode = written.get("comm_mode")
            if mode is not None and mode != self.comm_mode:
                raise ValueError(
                    f"{flag} {model!r} was trained with --comm-mode {mode}; this run has "
                    f"--comm-mode {self.comm_mode}"
                )
            theirs = _interval(written.get("scenario"), written.get("decision_interval"))
            ours = _interval(self.scenario, self.decision_interval)
            if theirs is not None and theirs != ours:
                message = (
                    f"{flag} {model!r} decides every {theirs} physics steps; this run every "
                    f"{ours} (--decision-interval {theirs} to match)"
                )
                if flag == "--resume":
                    raise ValueError(message)
                warnings.warn(message + ": fine-tuning at another rate", stacklevel=2)
        check_integers(self, {"critic_warmup": 0})
        if self.critic_warmup and self.init is None:
            raise ValueError("--critic-warmup needs --init (a policy whose critic is untrained)")
        if self.hold_solved and self.init is None:
            raise ValueError("--hold-solved needs --init (a structured policy imitate.py solved)")
        if self.init is not None:
            if self.algo != "ppo":
                raise ValueError(f"--init needs --algo ppo (got {self.algo!r})")
            if self.resume is not None:
                raise ValueError("--init and --resume exclude each other")
            if not Path(self.init).is_file():
                raise ValueError(f"--init {self.init!r}: no such model file")
        settings = load_settings(self.config)  # a bad file fails here, before any training
        if self.init is not None and settings["policy"]:
            raise ValueError("--init gives the policy's network: drop the file's [policy] table")
        config = build_config(
            self.scenario, self.comm_mode, self.decision_interval, settings["reward"]
        )
        stage = self.curriculum_stage()
        if stage is not None:
            if self.resume is not None or self.critic_warmup:
                raise ValueError("--curriculum excludes --resume and --critic-warmup")
            assert self.curriculum is not None
            stage_config(self.curriculum, stage[0], config)

    def settings(self) -> dict[str, dict[str, Any]]:
        """The algorithm's keyword arguments (built-in, then the file's, then the flags'),
        the policy_kwargs and the reward settings of this run."""
        settings = load_settings(self.config)
        algo = {**BUILT_IN[self.algo], **settings["algo"]}
        for name in ("n_steps", "batch_size"):
            value = getattr(self, name)
            if value is not None and (name != "n_steps" or self.algo == "ppo"):
                algo[name] = value
        return {"algo": algo, "policy": settings["policy"], "reward": settings["reward"]}


EVAL_POINTS = 20
"""Evaluations over a run when ``--eval-freq`` is not given (the learning curve's points)."""


def eval_every(options: TrainOptions) -> int:
    """Agent-steps between evaluations: ``--eval-freq``, else the run over EVAL_POINTS."""
    if options.eval_freq is not None:
        return options.eval_freq
    return max(options.total_timesteps // EVAL_POINTS, 1)


class EnvMetricsCallback(BaseCallback):
    """Every ``freq`` agent-steps: the env's own metrics on fixed seeds, logged and kept."""

    def __init__(self, options: TrainOptions, config: EnvConfig, freq: int, path: Path) -> None:
        super().__init__()
        self.options = options
        self.freq = freq
        self.path = path
        self.config = config
        self.history: list[dict[str, float]] = []
        self._next = freq
        # the policy in the env's frame, built once (self.model is read at each call)
        self._act = framed(self._predict, options.frame, config)

    def _predict(self, obs: np.ndarray) -> np.ndarray:
        return self.model.predict(obs, deterministic=True)[0]

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self._next += self.freq
            self.evaluate()
        return True

    def evaluate(self) -> dict[str, float]:
        rows = evaluate_episodes(
            self._act,
            self.config,
            self.options.eval_episodes,
            EVAL_SEED,
            shield=self.options.shield,
        )
        summary = {"timesteps": float(self.num_timesteps), **summarise_episodes(rows)}
        for key, value in summary.items():
            if key != "timesteps":
                self.logger.record(f"eval/{key}", value)
        self.history.append(summary)
        self.path.write_text(jsonio.dumps(self.history))
        return summary


def hold_solved_parts(policy: Any) -> list[Any]:
    """Hold what training/imitate.py solved by least squares in a structured actor
    (:class:`baselines.networks.StructuredPolicy`) while PPO trains the rest: the
    acceleration rows' linear part (their weights on x and their bias) and their zero
    weights on the plain features and on the trigger head's q, the broadcast row (it
    reads q alone, its bias minus the teacher's margin) and the trigger head's maps.
    PPO then fine-tunes the gated MLP's correction (the MLP, the gate and the
    acceleration rows' weights on the gated features), the critic and the log-std.

    Why: Adam's steps are about the learning rate whatever a weight's scale, and the
    trigger head's consensus map N is about 1e-3 per weight (sqrt(beta_1) s, beta_1 =
    1e-6): 500 k agent-steps at 3e-5 moved it by 170 % of its norm in a measured run
    (docs/training.md), where the solved maps are exact. The head's parameters stop
    requiring gradients; the action head's held blocks get their gradients zeroed by
    hooks (Adam then leaves them where they are). Returns the hooks' handles (they are
    not saved with a model: a run resumed from a checkpoint does not hold them).

    Raises:
        ValueError: ``policy`` is not a structured actor.
    """
    from auv_marl.baselines.networks import (
        StructuredExtractor,
        StructuredPolicy,
        latent_blocks,
        trigger_column,
    )

    if not isinstance(policy, StructuredPolicy):
        raise ValueError(
            f"--hold-solved: the --init policy is {type(policy).__name__}, not the "
            "structured actor imitate.py solves (--policy structured)"
        )
    extractor = policy.mlp_extractor
    assert isinstance(extractor, StructuredExtractor)
    if extractor.trigger is not None:
        for parameter in extractor.trigger.parameters():
            parameter.requires_grad_(False)
    x_block, _, plain = latent_blocks(policy)
    weight, bias = policy.action_net.weight, policy.action_net.bias
    held = torch.zeros_like(weight, dtype=torch.bool)
    held[:5, x_block] = True
    held[:5, plain] = True  # zero after the fit: the accelerations read x and g h only
    column = trigger_column(policy)
    if column is not None:
        held[5:] = True  # the broadcast row reads q alone
        held[:5, column] = True  # and the accelerations never read it (imitate.py zeroed it)

    def hold_weight(grad: torch.Tensor) -> torch.Tensor:
        return grad.masked_fill(held, 0.0)

    def hold_bias(grad: torch.Tensor) -> torch.Tensor:
        if extractor.trigger is None:
            return torch.cat([torch.zeros_like(grad[:5]), grad[5:]])
        return torch.zeros_like(grad)

    return [weight.register_hook(hold_weight), bias.register_hook(hold_bias)]


def warm_up_critic(
    model: BaseAlgorithm,
    timesteps: int,
    callbacks: list[BaseCallback] | None = None,
    progress: bool = False,
    log_name: str = "ppo",
) -> None:
    """Train a PPO model's value function for ``timesteps`` agent-steps with its actor
    frozen (every parameter but the critic's: its layers, action head, log-std and, in
    the structured actor, its gate and trigger head), then unfreeze the actor.

    An imitated actor (``--init``) comes with an untrained critic: fitting the critic to
    the actor's returns first makes the first policy updates follow real advantages.
    """
    critic = ("mlp_extractor.value_net.", "value_net.")
    actor = [
        parameter
        for name, parameter in model.policy.named_parameters()
        if not name.startswith(critic) and parameter.requires_grad
    ]  # (what --hold-solved holds stays held after the warm-up)
    for parameter in actor:
        parameter.requires_grad_(False)
    try:
        model.learn(timesteps, callback=callbacks, progress_bar=progress, tb_log_name=log_name)
    finally:
        for parameter in actor:
            parameter.requires_grad_(True)


def train(options: TrainOptions, command: str | None = None) -> Path:
    """Train and save into the run folder OUT (refused if not empty, unless
    ``options.overwrite``; auv_marl.runs); returns OUT/model.zip.

    OUT/model.zip and OUT/config.json are written together, after training; the
    periodic checkpoints in OUT/checkpoints/ have their own config.json from the start.
    """
    out = Path(options.out)
    folder = RunFolder(
        out,
        command or command_line("python training/train.py", None),
        overwrite=options.overwrite,
        seeds=[options.seed],
        settings={"algo": options.algo, "scenario": options.scenario},
    ).start()
    with folder:
        return _train(options, out)


def _train(options: TrainOptions, out: Path) -> Path:
    resolved = options.settings()
    config = build_config(
        options.scenario, options.comm_mode, options.decision_interval, resolved["reward"]
    )
    # rewards are integrated tracking errors (tens to thousands per episode): SB3 learns
    # on normalised rewards; observations are already scaled by the env's layout
    auv_env = AUVVecEnv(config, copies=options.copies, shield=options.shield, frame=options.frame)
    env = VecNormalize(
        VecMonitor(auv_env),
        norm_obs=False,
        norm_reward=True,
    )
    stage = options.curriculum_stage()
    task_env = env
    if stage is not None:  # the model learns on the first stage's env, then on the task's
        assert options.curriculum is not None
        first = stage_config(options.curriculum, stage[0], config, resolved["reward"])
        first_env = AUVVecEnv(
            first, copies=options.copies, shield=options.shield, frame=options.frame
        )
        env = VecNormalize(VecMonitor(first_env), norm_obs=False, norm_reward=True)
    algorithm = ALGORITHMS[options.algo]
    if options.resume is not None:
        model = load_sb3(algorithm, options.resume, env=env, tensorboard_log=str(out / "tb"))
        model.set_random_seed(options.seed)
    else:
        settings: dict[str, Any] = dict(resolved["algo"])
        if resolved["policy"]:
            settings["policy_kwargs"] = resolved["policy"]
        start = None
        if options.init is not None:  # e.g. training/imitate.py's policy: its network, weights
            if (Path(options.init).parent / "config.json").is_file():
                from auv_marl.baselines.learned import Checkpoint

                Checkpoint(options.init)  # refuses another observation layout
            start = load_sb3(PPO, options.init, device="cpu")
            if start.observation_space.shape != env.observation_space.shape or (
                start.action_space.shape != env.action_space.shape
            ):
                raise ValueError(
                    f"--init {options.init!r}: observations {start.observation_space.shape} "
                    f"and actions {start.action_space.shape}, but this env has "
                    f"{env.observation_space.shape} and {env.action_space.shape}"
                )
            from auv_marl.baselines.networks import check_barrier

            try:  # the env built above has the layout: no second env for it
                check_barrier(start.policy, auv_env.vector.layout, config)
            except ValueError as err:
                raise ValueError(f"--init {options.init!r}: {err}") from None
            settings["policy_kwargs"] = start.policy_kwargs
        # the imitated actor's own class (SB3's MlpPolicy or baselines.networks'
        # StructuredPolicy), so that its weights fit
        policy = "MlpPolicy" if start is None else type(start.policy)
        try:
            model = algorithm(
                policy, env, seed=options.seed, tensorboard_log=str(out / "tb"), **settings
            )
        except TypeError as err:  # an unknown key of the file's [algo] or [policy]
            raise ValueError(f"--config {options.config!r}: {err}") from err
        if start is not None:
            model.policy.load_state_dict(start.policy.state_dict())
    written: dict[str, Any] = {
        "options": dataclasses.asdict(options),
        "settings": resolved,
        "observation_version": OBSERVATION_VERSION,
        "observation_slot_order": config.obstacles.slot_order,
        "env_config": repr(config),
        "versions": library_versions(),
    }
    start_model = options.init if options.init is not None else options.resume
    init_config = None if start_model is None else Path(start_model).parent / "config.json"
    if init_config is not None and init_config.is_file():
        # an imitated start's teacher and fit settings stay with what is trained from it
        imitation = jsonio.loads(init_config.read_text(), allow_constants=True).get("imitation")
        if imitation is not None:
            written["imitation"] = imitation
    # the checkpoints' config now (for --resume from one of them); the run's own, beside
    # model.zip, once the model is saved: an interrupted run leaves no config.json that a
    # reader could take for a finished model's
    (out / "checkpoints").mkdir(exist_ok=True)
    atomic_write_text(out / "checkpoints" / "config.json", jsonio.dumps(written))
    metrics = EnvMetricsCallback(options, config, eval_every(options), out / "evaluations.json")
    checkpoints = CheckpointCallback(
        save_freq=max(options.checkpoint_freq // env.num_envs, 1),
        save_path=str(out / "checkpoints"),
        name_prefix="model",
    )
    if options.hold_solved:
        hold_solved_parts(model.policy)
    if options.critic_warmup:
        warm_up_critic(
            model, options.critic_warmup, [metrics, checkpoints], options.progress, options.algo
        )
    remaining = options.total_timesteps
    reset = options.resume is None and not options.critic_warmup
    if stage is not None:
        model.learn(
            stage[1],
            callback=[metrics, checkpoints],
            progress_bar=options.progress,
            reset_num_timesteps=reset,
            tb_log_name=options.algo,
        )
        remaining, reset = options.total_timesteps - model.num_timesteps, False
        task_env.ret_rms = env.ret_rms  # the reward scale learnt so far carries over
        task_env.seed(options.seed)
        model.set_env(task_env)
        env = task_env
    model.learn(
        remaining,
        callback=[metrics, checkpoints],
        progress_bar=options.progress,
        reset_num_timesteps=reset,
        tb_log_name=options.algo,
    )
    path = out / "model.zip"
    with atomic_path(path) as temporary:
        model.save(temporary)
    atomic_write_text(out / "config.json", jsonio.dumps(written))
    if not metrics.history or metrics.history[-1]["timesteps"] < model.num_timesteps:
        metrics.evaluate()  # the final policy's metrics
    plot_learning_curve(
        metrics.history,
        out / "learning_curve.png",
        f"{options.algo.upper()} on {options.scenario}, seed {options.seed}"
        + (", shielded" if options.shield else ""),
    )
    env.close()
    return path


def parse(argv: list[str] | None = None) -> TrainOptions:
    defaults = TrainOptions()
    parser = argparse.ArgumentParser(
        formatter_class=HelpFormatter,
        prog="train.py",
        description="Train one SB3 policy shared by every AUV of an auv-marl scenario.",
    )
    parser.add_argument("--algo", default=defaults.algo, help="ppo or sac")
    parser.add_argument(
        "--scenario", default=defaults.scenario, help="an auv-marl scenario (`auv-marl scenarios`)"
    )
    parser.add_argument(
        "--total-timesteps",
        type=int,
        default=defaults.total_timesteps,
        help="training length in agent-steps (one decision of one AUV)",
    )
    parser.add_argument("--seed", type=int, default=defaults.seed, help="seed of SB3 and the envs")
    parser.add_argument(
        "--out", default=defaults.out, help="output folder (model.zip, config.json, ...)"
    )
    parser.add_argument(
        "--shield",
        action=argparse.BooleanOptionalAction,
        default=defaults.shield,
        help="filter every action with the CBF shield (--no-shield: off)",
    )
    parser.add_argument(
        "--critic-warmup",
        type=int,
        default=defaults.critic_warmup,
        help="with --init: agent-steps of value-function training with the actor frozen "
        "before the total timesteps (0: none)",
    )
    parser.add_argument(
        "--hold-solved",
        action=argparse.BooleanOptionalAction,
        default=defaults.hold_solved,
        help="with --init of a structured actor: hold what imitate.py solved (the linear "
        "consensus rows, the trigger head and the broadcast row); PPO trains the rest",
    )
    parser.add_argument(
        "--curriculum",
        default=defaults.curriculum,
        help="SCENARIO:STEPS: the first STEPS agent-steps on SCENARIO (the same spaces, "
        "e.g. consensus_rl_v1:1000000 before obstacles_rl_v1), the rest on --scenario; "
        "--total-timesteps counts both; the evaluations are on --scenario throughout",
    )
    add_env_arguments(parser, defaults)
    parser.add_argument(
        "--copies",
        type=int,
        default=defaults.copies,
        help="env copies; the VecEnv has copies x n_agents slots",
    )
    parser.add_argument(
        "--eval-freq",
        type=int,
        default=defaults.eval_freq,
        help="agent-steps between evaluations of the env's metrics (the learning curve's "
        f"points); None: --total-timesteps / {EVAL_POINTS}, so any run's curve has "
        f"{EVAL_POINTS} points",
    )
    parser.add_argument(
        "--eval-episodes", type=int, default=defaults.eval_episodes, help="episodes per evaluation"
    )
    parser.add_argument(
        "--checkpoint-freq",
        type=int,
        default=defaults.checkpoint_freq,
        help="agent-steps between checkpoints (OUT/checkpoints/)",
    )
    parser.add_argument("--resume", default=None, help="continue from this checkpoint (.zip)")
    parser.add_argument(
        "--init",
        default=None,
        help="start PPO from this model's policy (network and weights; e.g. imitate.py's)",
    )
    parser.add_argument(
        "--config",
        default=None,
        help="a TOML file of the algorithm's settings: [algo], [policy], [reward] "
        "(training/configs/ holds one per algorithm)",
    )
    parser.add_argument(
        "--n-steps",
        type=int,
        default=None,
        help="PPO: steps per slot per rollout (a rollout is n_steps x copies x n_agents "
        "samples); default the file's, else 512",
    )
    parser.add_argument(
        "--batch-size",
        type=int,
        default=None,
        help="minibatch size (PPO, SAC); default the file's, else 256",
    )
    parser.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="SB3's progress bar (--no-progress: off)",
    )
    parser.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    args = parser.parse_args(argv)
    return TrainOptions(**{k.replace("-", "_"): v for k, v in vars(args).items()})


def interrupted_note(options: TrainOptions) -> str:
    """What an interrupted run left: its manifest, and its latest checkpoint or none yet."""
    out = Path(options.out)
    note = f"{out / 'manifest.json'} says so" if (out / "manifest.json").is_file() else ""
    saved = sorted(
        (out / "checkpoints").glob("model_*_steps.zip"),
        key=lambda path: int(path.stem.split("_")[1]),
    )
    if saved:
        where = f"its latest checkpoint is {saved[-1]} (--resume it)"
    else:
        where = (
            f"it saved no checkpoint yet (one every --checkpoint-freq = "
            f"{options.checkpoint_freq} agent-steps)"
        )
    return f"{note}, and {where}" if note else where


def main(argv: list[str] | None = None) -> int:
    interrupt_on_signals()  # SIGTERM too: the manifest says interrupted
    try:
        options = parse(argv)
    except ValueError as err:
        print(f"train.py: error: {err}", file=sys.stderr)
        return 2
    try:
        path = train(options, command_line("python training/train.py", argv))
    except ValueError as err:  # a non-empty --out; what only building the model shows
        print(f"train.py: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"train.py: interrupted; {interrupted_note(options)}", file=sys.stderr)
        return 130
    print(f"saved {path} and {path.parent / 'config.json'}")
    return 0


def load_options(model: str | Path) -> dict[str, Any]:
    """The options a saved model was trained with (from config.json beside it); its
    reward settings (a config file's ``[reward]``, empty for older runs) under
    ``"reward"``."""
    config = Path(model).parent / "config.json"
    if not config.is_file():
        raise ValueError(f"{config}: missing (it is written beside model.zip by train.py)")
    try:
        data = jsonio.loads(config.read_text(), allow_constants=True)
        options: dict[str, Any] = dict(data["options"])
        options["reward"] = dict(data.get("settings", {}).get("reward", {}))
    except (ValueError, KeyError, TypeError, AttributeError) as err:
        raise ValueError(f"{config}: unreadable training options ({err!r})") from err
    return options


if __name__ == "__main__":
    sys.exit(main())
