"""Imitation of the expert (training/imitate.py): the fit reduces the action error, the
saved model starts PPO (train.py --init), bad options are clear errors."""

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO

import auv_marl
from auv_marl import jsonio
from auv_marl.baselines.networks import StructuredPolicy, latent_blocks, trigger_column
from auv_marl.observations import OBSERVATION_VERSION
from auv_marl.training.imitate import (
    ImitationOptions,
    _mean_action,
    _to_world,
    action_error,
    box_error,
    collect,
    fit,
    fit_linear,
    imitate,
    linear_regime,
    loss_weights,
    new_model,
)
from auv_marl.training.sb3_env import AUVVecEnv
from auv_marl.training.train import TrainOptions, hold_solved_parts, train, warm_up_critic

ROOT = Path(__file__).resolve().parents[1]


def _tiny_ppo(**options) -> TrainOptions:
    """64 agent-steps of PPO on consensus_rl, one copy, no progress bar."""
    tiny = dict(
        scenario="consensus_rl", total_timesteps=64, n_steps=8, batch_size=8, copies=1,
        eval_freq=10_000, eval_episodes=1, progress=False,
    )  # fmt: skip
    return TrainOptions(**{**tiny, **options})


def _weighted_error(model, samples, options) -> float:
    """The fit's own objective on held-out data (without the gate's term): the
    loss-weighted mean squared box error in the world frame."""
    with torch.no_grad():
        mean = _mean_action(model, torch.as_tensor(samples.observations))
        world = _to_world(mean, torch.as_tensor(samples.yaw))
    y = torch.as_tensor(samples.labels)
    weights = loss_weights(y, options.loss, options.relative_floor, options.absolute_share)
    return float(torch.mean(weights * box_error(world, y) ** 2))


@pytest.mark.parametrize(("loss", "policy"), [("mse", "mlp"), ("relative", "mlp"),
                                              ("relative", "structured")])  # fmt: skip
def test_a_tiny_fit_reduces_the_action_error(loss, policy):
    options = ImitationOptions(scenario="consensus_rl", epochs=20, seed=0, loss=loss, policy=policy)
    data = collect(options, None, [0, 2, 3])  # (one or two overfit the relative MLP)
    assert len(data.observations) == len(data.labels) == len(data.yaw) > 1000
    assert np.abs(data.labels).max() <= 1.0  # world actions, within the box
    assert np.abs(data.yaw).max() > 0.1  # the heading frame turns (the path heads ~1.6 rad)
    model = new_model(options)
    assert isinstance(model.policy, StructuredPolicy) == (policy == "structured")
    held_out = collect(options, None, [1])
    before = _weighted_error(model, held_out, options)
    rms_before = action_error(model, held_out)
    figures = fit(model, data, options)
    after = _weighted_error(model, held_out, options)
    # the objective it fits drops on an episode it never saw (by a quarter at least; 20
    # epochs on three episodes: the relative MLP's drop is 0.37x to 0.22x over seeds 0-2),
    # the plain RMS error too
    assert after < 0.75 * before, (before, after)
    assert action_error(model, held_out) < rms_before
    assert np.isfinite(figures["loss"])
    # the log-std is the option's (exploration near the mean when PPO starts from it)
    np.testing.assert_allclose(model.policy.log_std.detach().numpy(), -2.0)  # event mode: 5


def test_dagger_rounds_write_a_model_that_starts_ppo(tmp_path):
    out = tmp_path / "imitate"
    options = ImitationOptions(
        scenario="consensus_rl",
        comm_mode="learned",
        rounds=1,
        episodes=1,
        epochs=2,
        eval_episodes=1,
        out=str(out),
    )
    path = imitate(options)
    history = jsonio.loads((out / "imitation.json").read_text())
    assert [row["round"] for row in history] == [0, 1]
    assert history[1]["samples"] > history[0]["samples"]  # the learner's visits were added
    assert {"held_out_action_error", "eval_final_error", "eval_collided"} <= set(history[0])
    config = jsonio.loads((out / "config.json").read_text())
    assert config["options"]["comm_mode"] == "learned" and config["options"]["shield"]
    assert config["observation_version"] == OBSERVATION_VERSION
    # a run folder: its manifest lists the model, config and history; a second run into
    # it is refused (unless overwrite)
    from auv_marl.runs import RunFolderError, read_manifest

    manifest = read_manifest(out)
    assert manifest["status"] == "complete" and manifest["seeds"] == [0]
    assert {"model.zip", "config.json", "imitation.json"} <= set(manifest["files"])
    with pytest.raises(RunFolderError, match="is not empty"):
        imitate(options)
    started = train(_tiny_ppo(init=str(path), out=str(tmp_path / "ppo"), comm_mode="learned"))
    from stable_baselines3 import PPO

    imitated, tuned = PPO.load(path, device="cpu"), PPO.load(started, device="cpu")
    assert type(tuned.policy) is type(imitated.policy)  # the structured actor, kept
    tuned_config = jsonio.loads((started.parent / "config.json").read_text())
    assert tuned_config["imitation"] == config["imitation"]  # its teacher, carried over
    assert tuned.policy_kwargs["log_std_init"] == -2.0
    # 64 agent-steps of PPO move the weights only a little from the imitated ones
    for a, b in zip(imitated.policy.parameters(), tuned.policy.parameters(), strict=True):
        assert torch.allclose(a, b, atol=0.05)
    # a critic warm-up trains the value function and leaves the actor as imitated
    warmed = PPO.load(path, env=AUVVecEnv(options.env_config, frame="heading"), device="cpu")
    warmed.n_steps, warmed.batch_size = 8, 8
    warmed._setup_model()  # the rollout buffer of the smaller n_steps
    warmed.policy.load_state_dict(imitated.policy.state_dict())
    warm_up_critic(warmed, 64)
    policy, start = warmed.policy, imitated.policy
    actor = ("mlp_extractor.policy_net", "mlp_extractor.gate", "action_net")
    assert any(name.startswith("mlp_extractor.gate") for name in start.state_dict())
    for name, value in start.state_dict().items():
        if name.startswith(actor):
            assert torch.equal(value, policy.state_dict()[name]), name
    assert torch.equal(start.log_std, policy.log_std) and policy.log_std.requires_grad
    moved = [
        not torch.equal(a, b)
        for a, b in zip(start.value_net.parameters(), policy.value_net.parameters(), strict=True)
    ]
    assert all(moved)
    with pytest.raises(ValueError, match="acts in the heading frame; this run trains in the world"):
        TrainOptions(init=str(path), frame="world", comm_mode="learned")
    # the communication mode and the decision interval it was trained with
    with pytest.raises(ValueError, match="trained with --comm-mode learned; this run has"):
        TrainOptions(init=str(path), scenario="consensus_rl", comm_mode="event")
    with pytest.warns(UserWarning, match="decides every 10 physics steps; this run every 5"):
        TrainOptions(init=str(path), scenario="consensus_rl", comm_mode="learned",
                     decision_interval=5)  # fmt: skip
    with pytest.raises(ValueError, match="decides every 10 physics steps; this run every 5"):
        TrainOptions(resume=str(started), scenario="consensus_rl", comm_mode="learned",
                     decision_interval=5)  # fmt: skip
    with pytest.raises(ValueError, match="--critic-warmup needs --init"):
        TrainOptions(critic_warmup=10)
    with pytest.raises(ValueError, match="--critic-warmup -1"):
        TrainOptions(critic_warmup=-1, init=str(path), comm_mode="learned")


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"scenario": "nowhere"}, "--scenario 'nowhere' is unknown"),
        ({"comm_mode": "radio"}, "--comm-mode 'radio'"),
        ({"rounds": -1}, "--rounds -1"),
        ({"episodes": 0}, "--episodes 0"),
        ({"learning_rate": 2.0}, "--learning-rate 2.0"),
        ({"net": ()}, "--net []"),
        ({"log_std": 5.0}, "--log-std 5.0"),
        ({"seed": 10}, "--seed 10 is invalid"),
        ({"rounds": 9, "episodes": 101}, "at most 1000 episodes"),
        ({"frame": "body"}, "--frame 'body'"),
        ({"teacher": "oracle"}, "--teacher 'oracle'"),
        ({"teacher_margin": 50.0}, "--teacher-margin 50.0"),
        ({"teacher_own_share": 1.5}, "--teacher-own-share 1.5"),
        ({"teacher_own_share": True}, "--teacher-own-share True"),
        ({"teacher": "paper", "teacher_own_share": 0.5}, "with --teacher paper"),
        ({"labels": "raw"}, "--labels 'raw'"),
        ({"loss": "l1"}, "--loss 'l1'"),
        ({"relative_floor": 0.0}, "--relative-floor 0.0"),
        ({"relative_floor": True}, "--relative-floor True"),
        ({"absolute_share": 1.5}, "--absolute-share 1.5"),
        ({"scenario": "obstacles_rl,nowhere"}, "--scenario 'nowhere' is unknown"),
        ({"scenario": "obstacles_rl,paper"}, "differ in observation size, decision interval"),
    ],
)
def test_bad_imitation_options_are_clear_errors(kwargs, needle):
    with pytest.raises(ValueError, match=needle.replace("[", r"\[").replace("]", r"\]")):
        ImitationOptions(**kwargs)


def test_the_teacher_s_own_share_reaches_the_expert():
    from auv_marl.training.imitate import parse

    options = parse(["--comm-mode", "learned", "--teacher-own-share", "0.75"])
    env = auv_marl.parallel_env(config=options.env_config)
    teacher = options.make_teacher(env)
    assert teacher.extrapolate and teacher.own_share == 0.75
    assert ImitationOptions().make_teacher(env).own_share == 0.0


def test_init_must_fit_the_env(tmp_path):
    with pytest.raises(ValueError, match="--init needs --algo ppo"):
        TrainOptions(algo="sac", init=str(tmp_path / "x.zip"))
    with pytest.raises(ValueError, match="no such model file"):
        TrainOptions(init=str(tmp_path / "missing.zip"))


def test_learned_mode_explores_the_broadcast_decision_more():
    model = new_model(ImitationOptions(scenario="consensus_rl", comm_mode="learned"))
    np.testing.assert_allclose(model.policy.log_std.detach().numpy(), [-2.0] * 5 + [-0.5])


def test_soft_broadcast_labels_keep_the_decision_s_sign():
    options = ImitationOptions(scenario="consensus_rl", comm_mode="learned", broadcast_head="mlp")
    hard = collect(options, None, [0]).labels[:, 5]
    soft = collect(
        ImitationOptions(**{**options.__dict__, "soft_broadcast_labels": True}), None, [0]
    ).labels[:, 5]
    assert set(np.unique(hard)) == {-1.0, 1.0}
    np.testing.assert_array_equal(soft > 0, hard > 0)
    assert np.abs(soft).max() <= 1.0 and (np.abs(soft) < 0.9).any()


def test_teachers_and_labels():
    """The paper's teacher labels its trigger (28); the predictive one fewer broadcasts at a
    positive margin; nominal labels are the consensus before the CBF-QP."""
    base = {"scenario": "obstacles_rl", "comm_mode": "learned", "frame": "world"}
    paper = collect(ImitationOptions(**base, teacher="paper"), None, [0]).labels
    sparse = collect(ImitationOptions(**base, teacher_margin=3.0), None, [0]).labels
    assert (sparse[:, 5] > 0).sum() < (paper[:, 5] > 0).sum()
    nominal_samples = collect(ImitationOptions(**base, labels="nominal"), None, [0])
    nominal = nominal_samples.labels
    assert not nominal_samples.qp_active.any()  # nominal labels are the consensus itself
    filtered_samples = collect(ImitationOptions(**base), None, [0])
    filtered = filtered_samples.labels
    np.testing.assert_array_equal(nominal[:, 3:], filtered[:, 3:])  # the QP filters x, y, z
    assert not np.allclose(nominal[:, :3], filtered[:, :3])  # the obstacles made it act
    # qp_active marks exactly the samples whose accelerations the QP (or its box) changed
    changed = np.linalg.norm(nominal[:, :3] - filtered[:, :3], axis=1) > 1e-4
    np.testing.assert_array_equal(filtered_samples.qp_active, changed)
    np.testing.assert_array_equal(filtered_samples.yaw, 0.0)  # --frame world


def test_loss_weights_by_hand():
    """Two samples, accelerations (units of u_m) then the broadcast label."""
    labels = torch.tensor([[0.0, 0.0, 0.0, 0.0, 0.0, 1.0], [0.3, 0.0, 0.4, 0.0, 0.0, -1.0]])
    np.testing.assert_array_equal(loss_weights(labels, "mse", 0.1).numpy(), np.ones((2, 6)))
    # standardised: 1 / the component's variance (unbiased: 2 samples), floored at 1e-6
    variance = np.array([0.045, 0.0, 0.08, 0.0, 0.0, 2.0])
    standard = 1.0 / np.maximum(variance, 1e-6)
    np.testing.assert_allclose(loss_weights(labels, "standardised", 0.1).numpy(),
                               np.stack([standard, standard]), rtol=1e-5)  # fmt: skip
    # relative: the accelerations' weights also / (||a||^2 + floor^2), scaled to mean 1
    factor = 1.0 / np.array([0.0 + 0.01, 0.25 + 0.01])
    factor /= factor.mean()
    relative = loss_weights(labels, "relative", 0.1).numpy()
    np.testing.assert_allclose(relative[:, :5], factor[:, None] * standard[:5], rtol=1e-5)
    np.testing.assert_allclose(relative[:, 5], standard[5], rtol=1e-5)  # the broadcast's
    assert relative[0, 0] / relative[1, 0] == pytest.approx(26.0, rel=1e-5)  # (0.26 / 0.01)
    # a share of the absolute (standardised) weight: all of it, half of it
    standardised = loss_weights(labels, "standardised", 0.1).numpy()
    np.testing.assert_allclose(loss_weights(labels, "relative", 0.1, 1.0).numpy(), standardised)
    half = loss_weights(labels, "relative", 0.1, 0.5).numpy()
    np.testing.assert_allclose(half, (relative + standardised) / 2, rtol=1e-5)


def test_loss_weights_of_event_mode_labels_and_the_command_line():
    """Five columns (event mode: no broadcast bit) weigh the same way; the flags reach
    the options, and the relative loss's own flags are refused with another loss."""
    from auv_marl.training.imitate import parse

    labels = torch.tensor([[0.0, 0.0, 0.0, 0.01, 0.0], [0.3, 0.0, 0.4, 0.03, 0.0]])
    weights = loss_weights(labels, "relative", 0.1).numpy()
    assert weights.shape == (2, 5) and np.isfinite(weights).all()
    standard = loss_weights(labels, "standardised", 0.1).numpy()
    np.testing.assert_allclose(standard[0], 1.0 / np.maximum(labels.var(dim=0).numpy(), 1e-6))
    factor = 1.0 / np.array([0.0001 + 0.01, 0.2509 + 0.01])
    np.testing.assert_allclose(weights, standard * (factor / factor.mean())[:, None], rtol=1e-5)
    options = parse(["--loss", "relative", "--relative-floor", "0.3", "--absolute-share", "0.25"])
    assert (options.loss, options.relative_floor, options.absolute_share) == ("relative", 0.3, 0.25)
    with pytest.raises(ValueError, match="shape --loss relative only, not --loss 'mse'"):
        parse(["--loss", "mse", "--relative-floor", "0.3"])


def test_the_relative_fit_is_closer_on_small_actions():
    """Against plain MSE, the relative loss fits the small accelerations of consensus
    better (in absolute error), which sets the final team error."""
    base = ImitationOptions(
        scenario="consensus_rl", comm_mode="learned", epochs=15, seed=0, policy="mlp"
    )
    data = collect(base, None, [0])
    held = collect(base, None, [1])
    small = np.linalg.norm(held.labels[:, :5], axis=1) < 0.1
    assert small.sum() > 100
    errors = {}
    for loss in ("mse", "relative"):
        options = ImitationOptions(**{**base.__dict__, "loss": loss})
        model = new_model(options)
        fit(model, data, options)
        with torch.no_grad():
            mean = _mean_action(model, torch.as_tensor(held.observations[small]))
            world = _to_world(mean, torch.as_tensor(held.yaw[small])).numpy()
        errors[loss] = float(np.sqrt(np.mean((world[:, :5] - held.labels[small][:, :5]) ** 2)))
    assert errors["relative"] < errors["mse"], errors


def _export_cli(*args: str) -> subprocess.CompletedProcess:
    """training/export.py ARGS, run as a user would."""
    command = [sys.executable, "training/export.py", *args]
    return subprocess.run(command, capture_output=True, text=True, check=False, cwd=ROOT)


def test_export_keeps_the_policy_and_selects_on_validation_seeds(tmp_path):
    from auv_marl.training.export import VALIDATION_SEED, export, select

    first = imitate(
        ImitationOptions(
            scenario="consensus_rl", rounds=0, episodes=1, epochs=2, eval_episodes=0,
            out=str(tmp_path / "a"),
        )
    )  # fmt: skip
    tuned = train(_tiny_ppo(init=str(first), out=str(tmp_path / "ppo")))
    out = export(tuned, tmp_path / "shipped")  # (export checks the actions are the same)
    assert out.stat().st_size < 0.7 * tuned.stat().st_size  # without Adam's moments
    config = jsonio.loads((out.parent / "config.json").read_text())
    assert config["exported_from"] == str(tuned)
    assert config["observation_version"] == OBSERVATION_VERSION
    chosen, figures = select([str(out), str(tuned)], episodes=1, seed=VALIDATION_SEED)
    assert chosen == str(out)  # the same policy: the first of equals
    assert figures[0]["final_error"] == figures[1]["final_error"]
    done = _export_cli(str(first), str(tmp_path / "x"), "--validation-seed", "5")
    assert done.returncode == 2 and "--validation-seed 5 is invalid" in done.stderr
    done = _export_cli(
        str(first), str(tuned), str(tmp_path / "x"), "--validate-on", "consensus_rl,nowhere"
    )
    assert done.returncode == 2 and "unknown scenario 'nowhere'" in done.stderr
    # several validation scenarios: the mean over every episode of each
    one = select([str(out)], episodes=1, seed=VALIDATION_SEED)[1][0]
    other = select([str(out)], 1, VALIDATION_SEED, ["obstacles_rl"])[1][0]
    both = select([str(out)], 1, VALIDATION_SEED, ["consensus_rl", "obstacles_rl"])[1][0]
    assert both["final_error"] == pytest.approx((one["final_error"] + other["final_error"]) / 2)
    # at the checkpoint's decision interval, not the validation scenario's own
    from auv_marl.baselines.learned import Checkpoint
    from auv_marl.training.export import validation_config
    from auv_marl.training.train import load_options

    config = validation_config(Checkpoint(out), load_options(out), "paper")
    assert auv_marl.scenarios.make("paper").decision_interval == 1
    assert config.decision_interval == 10 and config.comms.mode == "event"
    done = _export_cli(str(first), str(tmp_path / "x"), "--validate-on", "obstacles_rl")
    assert done.returncode == 2 and "needs two or more models" in done.stderr
    done = _export_cli(
        str(first),
        str(out),
        str(tmp_path / "y"),
        "--validate-on",
        "obstacles_rl",
        "--episodes",
        "1",
    )
    assert done.returncode == 0, done.stderr
    rows = jsonio.loads((tmp_path / "y" / "selection.json").read_text())
    assert [row["validation_scenarios"] for row in rows] == [["obstacles_rl"]] * 2
    assert rows[0]["validation_episodes"] == 1


def test_box_error_by_hand():
    """No error beyond a label at the box's bound, the plain difference elsewhere."""
    labels = torch.tensor([[1.0, -1.0, 0.5, 1.0, -1.0]])
    mean = torch.tensor([[1.7, -1.2, 0.8, 0.6, -0.7]])
    expected = [[0.0, 0.0, 0.3, -0.4, 0.3]]
    np.testing.assert_allclose(box_error(mean, labels).numpy(), expected, atol=1e-6)


def test_the_structured_linear_rows_solve_the_consensus_exactly():
    """On v3 observations the predictive teacher's unclipped consensus is linear: the least
    squares rows reproduce it to float precision on a held-out episode, frame turned, and
    the blocks the split leaves out are zero; fitting keeps them so."""
    options = ImitationOptions(
        scenario="obstacles_rl", comm_mode="learned", epochs=5, seed=0, net=(16, 16),
        gate_weight=1.0,
    )  # fmt: skip
    data = collect(options, None, [0, 1])
    model = new_model(options)
    figures = fit_linear(model, data)
    assert figures["linear_samples"] > 1000 and figures["linear_rms"] < 1e-5
    assert 0 < figures["linear_rank"] <= figures["linear_columns"] == data.observations.shape[1] + 1
    held_out = collect(options, None, [2])
    keep = linear_regime(held_out)
    assert 0.3 < keep.mean() < 1.0  # obstacles and saturation leave the rest to the MLP
    net = model.policy.action_net
    x_block, gated, plain = latent_blocks(model.policy)
    weight, bias = net.weight.detach().numpy().copy(), net.bias.detach().numpy().copy()
    frame = held_out.observations[keep] @ weight[:5, x_block].T + bias[:5]
    world = _to_world(torch.as_tensor(frame), torch.as_tensor(held_out.yaw[keep])).numpy()
    np.testing.assert_allclose(world, held_out.labels[keep, :5], atol=1e-4)
    assert (weight[:5, plain] == 0).all() and (weight[5:, gated] == 0).all()
    fit(model, data, options)  # Adam on everything else
    after = net.weight.detach().numpy()
    np.testing.assert_array_equal(after[:5, x_block], weight[:5, x_block])
    assert (after[:5, plain] == 0).all() and (after[5:, gated] == 0).all()
    assert not np.array_equal(after[:5, gated], weight[:5, gated])  # the corrections train
    # the gate opens where the teacher's CBF-QP acted, more than where it did not
    with torch.no_grad():
        _mean_action(model, torch.as_tensor(held_out.observations))
        gate = torch.sigmoid(model.policy.mlp_extractor.last_gate_logit[:, 0]).numpy()
    assert gate[held_out.qp_active].mean() > gate[~held_out.qp_active].mean()


def test_structured_and_qp_weight_options_are_checked():
    for bad in ({"policy": "cnn"}, {"qp_weight": -0.1}, {"qp_weight": 200.0},
                {"gate_weight": float("nan")}, {"qp_weight": True},
                {"gate_weight": 0.5, "policy": "mlp"}, {"broadcast_head": "lstm"},
                {"broadcast_head": "mlp", "policy": "mlp"},
                {"clamp_linear": True, "policy": "mlp"},
                {"soft_broadcast_labels": True, "comm_mode": "learned"}):  # fmt: skip
        name = next(iter(bad)).replace("_", "-")
        with pytest.raises(ValueError, match=f"--{name}"):
            ImitationOptions(scenario="consensus_rl", **bad)
    assert ImitationOptions(scenario="consensus_rl", qp_weight=5.0).qp_weight == 5.0


def test_the_trigger_head_asks_where_the_teacher_does(tmp_path):
    """The structured actor's trigger head, solved by least squares on 5- and 12-AUV
    episodes, asks for a broadcast where the predictive teacher (margin -0.5) does on
    held-out episodes of both; the fit holds it and the broadcast row reads it alone; a
    saved model keeps it. Without the head (--broadcast-head mlp) the row is a fit."""
    options = ImitationOptions(
        scenario="obstacles_rl,swarm_rl", comm_mode="learned", epochs=1, seed=0, net=(8, 8),
        teacher_margin=-0.5, teacher_own_share=0.5,
    )  # fmt: skip
    data = collect(options, None, [0, 1])
    model = new_model(options)
    figures = fit(model, data, options)
    assert figures["trigger_agreement"] > 0.999
    assert figures["trigger_error_rms"] < 1e-5 and figures["trigger_consensus_rms"] < 1e-5
    held_out = collect(options, None, [2, 3])
    asks = held_out.labels[:, 5] > 0
    assert 0.01 < asks.mean() < 0.99
    obs = torch.as_tensor(held_out.observations)
    with torch.no_grad():
        mean = _mean_action(model, obs)[:, 5].numpy()
    assert ((mean > 0) == asks).mean() > 0.999
    net, column = model.policy.action_net, trigger_column(model.policy)
    row = net.weight.detach().numpy()[5]
    assert row[column] == 1.0 and np.count_nonzero(row) == 1
    assert (net.weight.detach().numpy()[:5, column] == 0).all()  # accelerations ignore q
    assert float(net.bias[5]) == pytest.approx(0.5)
    model.save(tmp_path / "model.zip")
    loaded = PPO.load(tmp_path / "model.zip", device="cpu")
    with torch.no_grad():
        np.testing.assert_allclose(_mean_action(loaded, obs)[:, 5].numpy(), mean, atol=1e-5)
    plain_options = dataclasses.replace(options, broadcast_head="mlp")
    plain = new_model(plain_options)
    assert trigger_column(plain.policy) is None
    assert "trigger_agreement" not in fit(plain, data, plain_options)


def test_the_clamped_linear_part_is_bounded_and_exact_inside_the_box(tmp_path):
    """clamp_linear: the acceleration rows' linear part is clamped to the action box
    before the gated and plain parts are added; inside the box the mean is the unclamped
    one; the broadcast row is left alone; the keyword is saved with the model."""
    assert not new_model(ImitationOptions(scenario="consensus_rl", net=(8, 8))).policy.clamp_linear
    options = ImitationOptions(
        scenario="obstacles_rl",
        comm_mode="learned",
        net=(8, 8),
        clamp_linear=True,
        barrier_layer=False,  # (the layer's own test: tests/test_barrier_layer.py)
    )
    model = new_model(options)
    policy = model.policy
    assert policy.clamp_linear
    x_block, *_ = latent_blocks(policy)
    net = policy.action_net
    generator = torch.Generator().manual_seed(0)
    obs = torch.randn(64, net.weight.shape[1] - 2 * 8 - 1, generator=generator)
    with torch.no_grad():
        net.weight[:5, x_block] = 0.1 * torch.randn(5, obs.shape[1], generator=generator)
        latent = policy.mlp_extractor.forward_actor(obs)
        linear = latent[:, x_block] @ net.weight[:5, x_block].T + net.bias[:5]
        rest = net(latent) - torch.cat([linear, torch.zeros(64, 1)], dim=1)
        mean = policy.mean(latent)
    low, high = torch.as_tensor(model.action_space.low), torch.as_tensor(model.action_space.high)
    assert (linear.abs() > high[:5]).any()  # some rows far outside the box
    expected = torch.clamp(linear, low[:5], high[:5]) + rest[:, :5]
    torch.testing.assert_close(mean[:, :5], expected)
    torch.testing.assert_close(mean[:, 5], net(latent)[:, 5])
    policy.clamp_linear = False
    with torch.no_grad():
        unclamped = policy.mean(latent)
    inside = ((linear >= low[:5]) & (linear <= high[:5])).all(dim=1)
    assert inside.any()
    torch.testing.assert_close(unclamped[inside], mean[inside])
    policy.clamp_linear = True
    model.save(tmp_path / "model.zip")
    loaded = PPO.load(tmp_path / "model.zip", device="cpu").policy
    assert loaded.clamp_linear
    with torch.no_grad():
        torch.testing.assert_close(loaded.mean(loaded.mlp_extractor.forward_actor(obs)), mean)


def test_qp_weight_scales_the_qp_samples_loss():
    """--qp-weight 0 ignores the accelerations where the QP acted: moving those labels
    changes nothing in the fit."""
    options = ImitationOptions(
        scenario="obstacles_rl", comm_mode="learned", epochs=1, seed=0, net=(8, 8),
        qp_weight=0.0, policy="mlp", loss="mse",
    )  # fmt: skip
    data = collect(options, None, [0])
    assert data.qp_active.any()
    moved = data.labels.copy()
    moved[data.qp_active, :5] = np.clip(moved[data.qp_active, :5] + 0.3, -1.0, 1.0)
    results = []
    for labels in (data.labels, moved):
        torch.manual_seed(0)
        model = new_model(options)
        fit(model, data._replace(labels=labels), options)
        results.append(model.policy.action_net.weight.detach().numpy()[:5].copy())
    np.testing.assert_allclose(results[0], results[1], atol=1e-6)


def test_hold_solved_keeps_what_imitation_solved(tmp_path):
    """train.py --init M --hold-solved: the linear consensus rows, the broadcast row and
    the trigger head come out of PPO (after a critic warm-up) as they went in; the gated
    MLP's correction trains. Without --init it is a clear error; on an MLP policy too."""
    options = ImitationOptions(
        scenario="obstacles_rl", comm_mode="learned", rounds=0, episodes=1, epochs=1,
        eval_episodes=0, net=(8, 8), barrier_layer=True, out=str(tmp_path / "imitate"),
    )  # fmt: skip
    path = imitate(options)
    tuned_path = train(
        _tiny_ppo(init=str(path), out=str(tmp_path / "ppo"), comm_mode="learned",
                  scenario="obstacles_rl", hold_solved=True, critic_warmup=16)
    )  # fmt: skip
    start, tuned = PPO.load(path, device="cpu").policy, PPO.load(tuned_path, device="cpu").policy
    _, gated, _ = latent_blocks(start)
    w0, w1 = start.action_net.weight.detach(), tuned.action_net.weight.detach()
    trained = torch.zeros_like(w0, dtype=torch.bool)
    trained[:5, gated] = True  # all that may move of the action head
    assert torch.equal(w0[~trained], w1[~trained])  # x, plain, q columns; broadcast row
    assert (w0[:5, trigger_column(start)] == 0).all()
    assert torch.equal(start.action_net.bias, tuned.action_net.bias)
    for a, b in zip(start.mlp_extractor.trigger.parameters(),
                    tuned.mlp_extractor.trigger.parameters(), strict=True):  # fmt: skip
        assert torch.equal(a, b)
    assert not torch.equal(w0[:5, gated], w1[:5, gated])  # the correction trains
    assert tuned.barrier is not None
    with pytest.raises(ValueError, match="--hold-solved needs --init"):
        _tiny_ppo(hold_solved=True)
    plain = new_model(ImitationOptions(scenario="consensus_rl", policy="mlp", net=(8, 8)))
    with pytest.raises(ValueError, match="--hold-solved: the --init policy is"):
        hold_solved_parts(plain.policy)
