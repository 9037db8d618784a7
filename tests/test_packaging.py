"""The wheel installs only the project's own top-level name, ``auv_marl``: the benchmark
suite and the training helpers are ``auv_marl.baselines`` and ``auv_marl.training``
(their folders stay baselines/ and training/), so a site that already holds other
distributions' ``baselines`` and ``training`` keeps both, and the old imports fail
with a message that names the new ones."""

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """A wheel of a copy of the sources (the build leaves no build/ in the checkout)."""
    tmp = tmp_path_factory.mktemp("wheel")
    source = tmp / "src"
    source.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, source / name)
    for folder in ("auv_marl", "baselines", "training"):
        shutil.copytree(
            ROOT / folder, source / folder, ignore=shutil.ignore_patterns("__pycache__", "*.nb?")
        )
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            str(source),
            "-w",
            str(tmp / "dist"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    (built,) = (tmp / "dist").glob("auv_marl-*.whl")
    return built


def test_the_wheel_has_one_top_level_package(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    tops = {name.split("/")[0] for name in names if not name.split("/")[0].endswith(".dist-info")}
    assert tops == {"auv_marl"}
    for module in ("baselines/cli.py", "baselines/learned.py", "training/train.py",
                   "training/configs/ppo.toml", "integrations/rllib.py", "py.typed"):  # fmt: skip
        assert f"auv_marl/{module}" in names, module


def test_installing_beside_other_baselines_and_training_keeps_both(wheel, tmp_path):
    site = tmp_path / "site"
    for other in ("baselines", "training"):  # e.g. OpenAI's baselines
        (site / other).mkdir(parents=True)
        (site / other / "__init__.py").write_text(f"OWNER = 'another distribution: {other}'\n")
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "-q",
            "--no-deps",
            "--target",
            str(site),
            str(wheel),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    code = (
        "import baselines, training, auv_marl, auv_marl.baselines.cli, auv_marl.training.common; "
        "print(baselines.OWNER); print(training.OWNER); print(auv_marl.__file__); "
        "print(auv_marl.baselines.cli.__file__)"
    )
    env = {"PYTHONPATH": str(site), "PATH": "/usr/bin:/bin"}
    run = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, env=env,
        timeout=300,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr
    lines = run.stdout.splitlines()
    assert lines[0] == "another distribution: baselines"
    assert lines[1] == "another distribution: training"
    assert lines[2].startswith(str(site)) and lines[3].startswith(str(site / "auv_marl"))


@pytest.mark.parametrize("old", ["baselines", "training"])
def test_the_old_import_names_the_new_one(old):
    # from the checkout (its folders are on sys.path there), the old name is refused
    done = subprocess.run(
        [sys.executable, "-c", f"import {old}"], capture_output=True, text=True, cwd=ROOT
    )
    assert done.returncode != 0
    assert f"imported as `auv_marl.{old}`" in done.stderr


def test_a_checkout_runs_without_the_editable_install():
    """After a plain `pip install .` (no editable finder), scripts put the checkout first
    on sys.path: its auv_marl must still find baselines/ and training/ beside it."""
    code = (
        "import sys; "
        "sys.meta_path = [f for f in sys.meta_path if 'editable' not in repr(f).lower()]; "
        "sys.path_hooks = [h for h in sys.path_hooks if 'editable' not in repr(h).lower()]; "
        f"sys.path.insert(0, {str(ROOT)!r}); "
        "import auv_marl.baselines.cli, auv_marl.training.common; "
        "print(auv_marl.baselines.cli.__file__); print(auv_marl.training.common.__file__)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd="/")
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == [
        str(ROOT / "baselines" / "cli.py"),
        str(ROOT / "training" / "common.py"),
    ]
