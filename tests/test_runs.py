"""Run folders: a non-empty --out is refused unless --overwrite (which removes only what
the previous run's manifest lists), every file is written atomically, and the manifest
says what ran, and whether it completed, was interrupted or failed."""

import json

import pytest

from auv_marl import __version__
from auv_marl.cli import main as cli_main
from auv_marl.runs import (
    MANIFEST,
    RunFolder,
    RunFolderError,
    atomic_path,
    atomic_write_text,
    read_manifest,
)

RUN = ["run", "--scenario", "paper_nominal", "--policy", "zero", "--seed", "3"]


def test_a_run_folder_records_what_ran_and_what_it_wrote(tmp_path):
    out = tmp_path / "run"
    assert cli_main([*RUN, "--out", str(out)]) == 0
    manifest = json.loads((out / MANIFEST).read_text())  # strict JSON
    assert manifest["status"] == "complete" and manifest["seeds"] == [3]
    assert manifest["command"].startswith("auv-marl run --scenario paper_nominal")
    assert manifest["auv_marl_version"] == __version__
    assert manifest["started"] <= manifest["ended"]
    assert set(manifest["files"]) == {
        "trajectories_3d.png", "positions.png", "rates.png", "metrics.json"
    }  # fmt: skip
    assert read_manifest(out)["status"] == "complete"


def test_a_non_empty_out_is_refused_and_overwrite_replaces_the_previous_run(tmp_path, capsys):
    out = tmp_path / "run"
    assert cli_main([*RUN, "--out", str(out)]) == 0
    (out / "my_notes.txt").write_text("mine")
    (out / "positions.png").write_bytes(b"stale")  # as if from an older run
    capsys.readouterr()
    assert cli_main([*RUN, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"--out {out} is not empty" in err and "--overwrite" in err
    assert (out / "positions.png").read_bytes() == b"stale"  # nothing touched
    assert cli_main([*RUN, "--out", str(out), "--overwrite"]) == 0
    assert (out / "my_notes.txt").read_text() == "mine"  # not the previous run's: kept
    assert (out / "positions.png").read_bytes()[:4] == b"\x89PNG"
    assert read_manifest(out)["status"] == "complete"


def test_an_interrupted_run_says_so_and_readers_refuse_it(tmp_path, monkeypatch, capsys):
    import auv_marl.cli

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(auv_marl.cli, "rollout", interrupted)
    out = tmp_path / "run"
    assert cli_main([*RUN, "--out", str(out)]) == 130
    assert "auv-marl: interrupted" in capsys.readouterr().err
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["status"] == "interrupted" and manifest["ended"] is not None
    with pytest.raises(RunFolderError, match="its run is interrupted"):
        read_manifest(out)


def test_a_failed_run_records_the_error(tmp_path):
    out = tmp_path / "run"
    with pytest.raises(RuntimeError), RunFolder(out, "test"):
        raise RuntimeError("the solver ran away")
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["status"] == "failed"
    assert manifest["error"] == "RuntimeError: the solver ran away"


def test_atomic_writes_leave_the_old_file_or_the_new_one(tmp_path):
    target = tmp_path / "results.json"
    atomic_write_text(target, "old")
    with pytest.raises(OSError), atomic_path(target) as temporary:
        temporary.write_text("half of the new")
        raise OSError("disk full")
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results.json"]  # no temporary left


def test_the_benchmark_refuses_a_non_empty_out_before_running_anything(tmp_path, capsys):
    out = tmp_path / "bench"
    out.mkdir()
    (out / "results.md").write_text("an earlier benchmark")
    argv = ["benchmark", "--suite", "quick", "--scenarios", "paper", "--seeds", "1",
            "--policies", "nominal", "--no-progress", "--out", str(out)]  # fmt: skip
    assert cli_main(argv) == 2
    assert "is not empty" in capsys.readouterr().err
    assert not (out / MANIFEST).exists()


def test_a_file_as_out_is_refused(tmp_path):
    path = tmp_path / "file"
    path.write_text("x")
    with pytest.raises(RunFolderError, match="a file, not a folder"):
        RunFolder(path, "test").start()


BENCH = ["benchmark", "--suite", "quick", "--scenarios", "random_field", "--seeds", "2",
         "--policies", "nominal,apf,expert", "--no-progress"]  # fmt: skip


def _episodes(out):
    rows = json.loads((out / "results.json").read_text())["episodes"]
    return [{k: v for k, v in row.items() if k != "wall_ms_per_step"} for row in rows]


SLOW = [*BENCH[:6], "8", *BENCH[7:]]  # 24 cells: seconds of work after the first one


def test_sigint_to_the_benchmark_stops_it_at_once_and_resume_finishes_it(tmp_path):
    """SIGINT to the main process only (as a supervisor sends it): the workers are
    terminated within seconds, the completed cells are kept, the manifest says
    interrupted; --resume runs only the rest, and the rows equal an uninterrupted run's."""
    import os
    import signal
    import subprocess
    import sys
    import time

    reference = tmp_path / "reference"
    assert cli_main([*SLOW, "--workers", "0", "--out", str(reference)]) == 0
    out = tmp_path / "interrupted"
    command = [sys.executable, "-m", "auv_marl.cli", *SLOW, "--workers", "2", "--out", str(out)]
    slow = dict(os.environ, OMP_NUM_THREADS="1")
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=slow)
    cells = out / "cells.jsonl"
    deadline = time.monotonic() + 120
    while not (cells.is_file() and cells.read_text().count("\n") >= 1):
        assert process.poll() is None and time.monotonic() < deadline, process.stderr.read()
        time.sleep(0.05)
    os.kill(process.pid, signal.SIGINT)
    sent = time.monotonic()
    _, err = process.communicate(timeout=30)
    assert time.monotonic() - sent < 5.0
    if process.returncode == 0:  # a machine so fast that the run outpaced the signal
        pytest.skip("every cell finished before SIGINT arrived")
    assert process.returncode == 130 and b"auv-marl: interrupted" in err
    assert json.loads((out / MANIFEST).read_text())["status"] == "interrupted"
    kept = [line for line in cells.read_text().splitlines() if line.strip()]
    assert 1 <= len(kept) < 24
    assert cli_main([*SLOW, "--workers", "1", "--out", str(out), "--resume"]) == 0
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["status"] == "complete" and manifest["resumed"]["status"] == "interrupted"
    assert _episodes(out) == _episodes(reference)


def test_resume_refuses_a_complete_run_and_another_command(tmp_path, capsys):
    out = tmp_path / "bench"
    assert cli_main([*BENCH, "--workers", "0", "--out", str(out)]) == 0
    capsys.readouterr()
    assert cli_main([*BENCH, "--workers", "0", "--out", str(out), "--resume"]) == 2
    assert "is complete: nothing to resume" in capsys.readouterr().err
    manifest = json.loads((out / MANIFEST).read_text())
    manifest["status"] = "interrupted"
    (out / MANIFEST).write_text(json.dumps(manifest))
    (out / MANIFEST).write_text(json.dumps(manifest))
    record = (out / MANIFEST).read_text()
    other = [*BENCH[:-2], "nominal", "--no-progress"]
    for _ in range(2):  # refused again: the refusal left the interrupted run's record alone
        assert cli_main([*other, "--workers", "0", "--out", str(out), "--resume"]) == 2
        assert "this command asks" in capsys.readouterr().err
        assert (out / MANIFEST).read_text() == record
    assert cli_main([*BENCH, "--out", str(out), "--resume", "--overwrite"]) == 2
    assert "exclude each other" in capsys.readouterr().err


def test_an_interrupted_reproduce_of_another_seed_never_mixes_with_the_previous_run(
    tmp_path, monkeypatch, capsys
):
    """The adversarial pass's case: `reproduce --seed 1` interrupted in a folder holding a
    seed-0 run left seed-1 figures beside seed-0 results.md. Now the seed-1 run is refused
    without --overwrite; with it, the seed-0 files go first, and the interrupted run's
    manifest names seed 1, lists what it left, and readers refuse the folder."""
    from auv_marl import reproduction

    out = tmp_path / "reproduction"
    assert cli_main(["reproduce", "--no-progress", "--seed", "0", "--out", str(out)]) == 0
    seed0_results = (out / "results.json").read_text()
    capsys.readouterr()
    assert cli_main(["reproduce", "--no-progress", "--seed", "1", "--out", str(out)]) == 2
    assert "is not empty" in capsys.readouterr().err
    assert (out / "results.json").read_text() == seed0_results  # untouched

    write = reproduction.write

    def interrupted_after_the_figures(result, folder):
        # the figures of seed 1 are written, then Ctrl-C before results.md/results.json
        monkeypatch.setattr(reproduction, "markdown_table", _interrupt)
        return write(result, folder)

    monkeypatch.setattr(reproduction, "write", interrupted_after_the_figures)
    argv = ["reproduce", "--no-progress", "--seed", "1", "--out", str(out), "--overwrite"]
    assert cli_main(argv) == 130
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["status"] == "interrupted" and manifest["seeds"] == [1]
    assert not (out / "results.json").exists() and not (out / "results.md").exists()
    assert set(manifest["files"]) == {"nominal", "cbf", "timeline.png"}  # all in the folder
    assert {p.name for p in out.iterdir()} == {"nominal", "cbf", "timeline.png", MANIFEST}
    with pytest.raises(RunFolderError, match="interrupted"):
        read_manifest(out)


def _interrupt(*args, **kwargs):
    raise KeyboardInterrupt


def test_sigterm_ends_a_run_as_ctrl_c_does_in_every_tool_that_calls_interrupt_on_signals(tmp_path):
    """train.py, imitate.py, rllib_train.py and the CLI call interrupt_on_signals() first:
    SIGTERM (a supervisor's stop) then marks the manifest interrupted instead of killing
    the process with the manifest left 'running'."""
    import os
    import signal
    import time

    from auv_marl.runs import interrupt_on_signals

    saved = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    try:
        interrupt_on_signals()
        out = tmp_path / "run"
        with pytest.raises(KeyboardInterrupt), RunFolder(out, "test"):
            (out / "partial.txt").write_text("half")
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(10)  # (the handler raises at once; the test would fail after 10 s)
    finally:
        signal.signal(signal.SIGTERM, saved[0])
        signal.signal(signal.SIGINT, saved[1])
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["status"] == "interrupted" and manifest["files"] == ["partial.txt"]


def test_a_relative_out_lists_the_files_relative_to_the_folder(tmp_path, monkeypatch):
    """Writers return paths relative to the working directory (``out / "x"``): the
    manifest lists them relative to the folder, so --overwrite removes those and no
    others (a user's rel/rel/metrics.json is not the run's rel/metrics.json)."""
    monkeypatch.chdir(tmp_path)
    assert cli_main([*RUN, "--out", "rel"]) == 0
    files = json.loads((tmp_path / "rel" / MANIFEST).read_text())["files"]
    assert set(files) == {"trajectories_3d.png", "positions.png", "rates.png", "metrics.json"}
    (tmp_path / "rel" / "rel").mkdir()
    (tmp_path / "rel" / "rel" / "metrics.json").write_text("mine")
    assert cli_main([*RUN, "--out", "rel", "--overwrite"]) == 0
    assert (tmp_path / "rel" / "rel" / "metrics.json").read_text() == "mine"
    with pytest.raises(RunFolderError, match="not inside the run folder"):
        RunFolder(tmp_path / "other", "test").start().record([tmp_path / "rel" / "rates.png"])


def test_a_benchmark_stopped_before_its_first_cell_lists_only_files_that_exist(
    tmp_path, monkeypatch, capsys
):
    """The benchmark notes cells.jsonl before any cell runs; interrupted before the first,
    its manifest lists nothing that is not there (a reader or --overwrite trusts it)."""
    from auv_marl.baselines import runner

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(runner, "run_suite", interrupted)
    out = tmp_path / "bench"
    assert cli_main([*BENCH, "--out", str(out)]) == 130
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["status"] == "interrupted"
    assert "cells.jsonl" not in manifest["files"]
    assert all((out / name).exists() for name in manifest["files"])
