"""Every corrupted or mismatched checkpoint gives one clear error naming the file and what
is wrong, in training/evaluate.py and in the benchmark, before anything runs (before the
benchmark makes its --out): a damaged zip, wrong files inside, a config.json that is not
an object, missing or wrongly typed options, an unknown scenario, mode, algorithm or
frame, a bad decision interval, another observation layout, a scenario that is not the
one its env config was trained on, a model of another Stable-Baselines3."""

import io
import json
import shutil
import zipfile

import pytest

from auv_marl.baselines.learned import Checkpoint, CheckpointError
from auv_marl.cli import main as cli_main


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    from auv_marl.training.train import main as train_main

    out = tmp_path_factory.mktemp("base")
    argv = ["--scenario", "consensus_rl", "--total-timesteps", "200", "--copies", "1",
            "--n-steps", "40", "--batch-size", "40", "--eval-episodes", "1", "--no-progress",
            "--out", str(out)]  # fmt: skip
    assert train_main(argv) == 0
    return out


def _rezip(drop=None, replace=None):
    def change(data: bytes) -> bytes:
        source, buffer = zipfile.ZipFile(io.BytesIO(data)), io.BytesIO()
        with zipfile.ZipFile(buffer, "w") as target:
            for name in source.namelist():
                if name != drop:
                    target.writestr(name, (replace or {}).get(name, source.read(name)))
        return buffer.getvalue()

    return change


def _options(**changes):
    def change(config):
        config["options"].update(changes)
        return config

    return change


ZIP_KINDS = {
    "half a zip": (lambda data: data[: len(data) // 2], "SB3 cannot load it"),
    "an empty file": (lambda data: b"", "SB3 cannot load it"),
    "not a zip": (lambda data: b"hello", "SB3 cannot load it"),
    "no data inside": (_rezip(drop="data"), "SB3 cannot load it"),
    "no weights inside": (_rezip(drop="policy.pth"), "SB3 cannot load it"),
    "saved by an old SB3": (
        _rezip(replace={"_stable_baselines3_version": b"0.1.0"}),
        "saved by stable-baselines3 = '0.1.0', expected a release of stable-baselines3 2.x",
    ),
    "data not json": (_rezip(replace={"data": b"{oops"}), "SB3 cannot load it"),
    "garbage weights": (_rezip(replace={"policy.pth": b"garbage"}), "SB3 cannot load it"),
}
CONFIG_KINDS = {
    "no config.json": (lambda c: None, "no config.json beside it"),
    "not json": (lambda c: "{oops", "unreadable training options"),
    "a list": (lambda c: [1, 2], "unreadable training options"),
    "no options": (lambda c: {k: v for k, v in c.items() if k != "options"}, "unreadable"),
    "options a list": (lambda c: {**c, "options": [1]}, "unreadable training options"),
    "no algo": (
        lambda c: {**c, "options": {k: v for k, v in c["options"].items() if k != "algo"}},
        "KeyError('algo')",
    ),
    "unknown scenario": (_options(scenario="atlantis"), "scenario = 'atlantis' is not a"),
    "scenario a number": (_options(scenario=5), "scenario = 5 is not a registered"),
    "unknown mode": (_options(comm_mode="telepathy"), "comm_mode = 'telepathy'"),
    "unknown algorithm": (_options(algo="dqn"), "algo = 'dqn'"),
    "interval a string": (_options(decision_interval="10"), "decision_interval = '10'"),
    "interval zero": (_options(decision_interval=0), "decision_interval = 0"),
    "unknown frame": (_options(frame="polar"), "frame = 'polar'"),
    "shield a string": (_options(shield="yes"), "shield = 'yes', expected true or false"),
    "old layout": (lambda c: {**c, "observation_version": 1}, "observation layout v1"),
    "another scenario": (
        _options(scenario="obstacles_rl"),
        "options.scenario = 'obstacles_rl' does not match env_config",
    ),
    "env_config edited": (lambda c: {**c, "env_config": "EnvConfig(n_agents=-1)"}, "n_agents"),
    "env_config code": (lambda c: {**c, "env_config": "__import__('os')"}, "not part of a"),
    "an old SB3 recorded": (
        lambda c: {**c, "versions": {**c["versions"], "stable_baselines3": "0.1.0"}},
        "versions.stable_baselines3 = '0.1.0', expected a release of stable-baselines3 2.x",
    ),
    "another SB3 recorded": (
        lambda c: {**c, "versions": {**c["versions"], "stable_baselines3": "2.0.0"}},
        "but the model was saved by stable-baselines3",
    ),
    "version a string": (lambda c: {**c, "observation_version": "4"}, "expected an integer"),
}


def _corrupt(trained, tmp_path, zip_change=None, config_change=None):
    folder = tmp_path / "run"
    folder.mkdir()
    data = (trained / "model.zip").read_bytes()
    (folder / "model.zip").write_bytes(zip_change(data) if zip_change else data)
    config = json.loads((trained / "config.json").read_text())
    config = config_change(config) if config_change else config
    if config is not None:
        text = config if isinstance(config, str) else json.dumps(config)
        (folder / "config.json").write_text(text)
    return folder / "model.zip"


@pytest.mark.parametrize("kind", list(ZIP_KINDS) + list(CONFIG_KINDS))
def test_each_broken_checkpoint_is_one_clear_error_everywhere(trained, tmp_path, capsys, kind):
    from auv_marl.training import evaluate

    if kind in ZIP_KINDS:
        change, needle = ZIP_KINDS[kind]
        model = _corrupt(trained, tmp_path, zip_change=change)
    else:
        change, needle = CONFIG_KINDS[kind]
        model = _corrupt(trained, tmp_path, config_change=change)
    with pytest.raises(CheckpointError) as caught:
        _ = Checkpoint(model).model
    assert needle in str(caught.value) and str(model.parent) in str(caught.value)
    assert "\n" not in str(caught.value)  # one line
    assert evaluate.main([str(model), "--episodes", "1", "--no-progress"]) == 2
    assert needle in capsys.readouterr().err
    out = tmp_path / "bench"
    argv = ["benchmark", "--suite", "quick", "--scenarios", "paper", "--seeds", "1",
            "--policies", "learned", "--workers", "0", "--no-progress", "--checkpoint",
            str(model), "--out", str(out)]  # fmt: skip
    assert cli_main(argv) == 2
    assert needle in capsys.readouterr().err
    assert not out.exists()  # refused before the run folder is made


def test_the_intact_checkpoint_is_taken(trained):
    shutil.copytree(trained, trained.parent / "copy")
    assert Checkpoint(trained.parent / "copy" / "model.zip").model is not None
