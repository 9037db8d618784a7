"""Run folders that cannot lose or mix results.

Every tool that writes a folder of results (``auv-marl run``, ``reproduce``,
``benchmark``) writes it through a :class:`RunFolder`:

- a non-empty folder is refused unless the user asks to ``overwrite`` it (the files a
  previous run's manifest lists are removed first, so old and new results never mix);
- ``manifest.json`` is written first, with status ``running``, and completed last:
  ``complete`` with the files written, ``interrupted`` (Ctrl-C, SIGTERM) or ``failed``
  (an error), with the command, the seeds, the package version, the git revision when
  the package runs from a checkout, and the start and end times;
- every file is written atomically (a temporary file in the same folder, then
  ``os.replace``): a reader sees the old file or the new one, never half of one.

:func:`read_manifest` is the readers' check.
"""

from __future__ import annotations

import contextlib
import datetime as _datetime
import os
import shutil
import signal
import subprocess
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

from auv_marl import jsonio

__all__ = [
    "MANIFEST",
    "OVERWRITE_HELP",
    "RunFolder",
    "RunFolderError",
    "atomic_path",
    "atomic_write_text",
    "command_line",
    "interrupt_on_signals",
    "read_manifest",
]

MANIFEST = "manifest.json"
OVERWRITE_HELP = "replace the run in a non-empty --out (else it is refused)"
"""The ``--overwrite`` flag's help, the same in every tool that writes a run folder."""
STATUSES = ("running", "complete", "interrupted", "failed")


class RunFolderError(ValueError):
    """A run folder that cannot be written (not empty) or read (not complete)."""


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path`` to write to; moved onto ``path`` on success,
    removed on failure. The temporary name keeps the suffix (matplotlib reads the format
    from it)."""
    target = Path(path)
    temporary = target.with_name(f".{target.stem}.{os.getpid()}.tmp{target.suffix}")
    try:
        yield temporary
        os.replace(temporary, target)
    finally:
        if temporary.exists():
            temporary.unlink()


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically; returns the path."""
    with atomic_path(path) as temporary:
        temporary.write_text(text)
    return Path(path)


def command_line(program: str, argv: Sequence[str] | None, skip: int = 1) -> str:
    """The command as typed, for a manifest: ``program`` and ``argv``, or, when ``argv``
    is None, the process's arguments after the first ``skip`` (the script, and a
    subcommand that ``program`` already names)."""
    return " ".join([program, *(argv if argv is not None else sys.argv[skip:])])


def interrupt_on_signals() -> None:
    """Make SIGTERM and SIGINT (a supervisor's stop) end a run as Ctrl-C does, with a
    KeyboardInterrupt: the run folder's manifest says interrupted and the tools exit with
    status 130. SIGINT is taken even when the shell started the run as a background job
    (which leaves it ignored). Every tool that writes a run folder calls it first."""

    def interrupt(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    with contextlib.suppress(ValueError):  # not the main thread: an embedding app's loop
        signal.signal(signal.SIGTERM, interrupt)
        signal.signal(signal.SIGINT, signal.default_int_handler)


def _git_revision() -> str | None:
    """The checkout's commit when the package runs from one (None otherwise)."""
    root = Path(__file__).resolve().parent.parent
    if not (root / ".git").exists():
        return None
    try:
        done = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() or None if done.returncode == 0 else None


def _now() -> str:
    return _datetime.datetime.now(_datetime.timezone.utc).isoformat(timespec="seconds")


class RunFolder:
    """One run's output folder (a context manager: the manifest is completed on exit).

    Args:
        path: the folder (created if missing).
        command: the command line, as the user would type it again.
        overwrite: replace a previous run in a non-empty folder (else it is refused).
        resume: continue the run in the folder, which must hold a manifest of a run that
            did not complete (``previous`` is that manifest; its files are kept).
        seeds: the run's seeds, recorded.
        settings: anything else worth recording (plain data).

    Raises:
        RunFolderError: the folder is not empty and neither ``overwrite`` nor ``resume``
            is given, the path is a file, or there is nothing to resume.
    """

    def __init__(
        self,
        path: str | Path,
        command: str,
        *,
        overwrite: bool = False,
        resume: bool = False,
        seeds: Sequence[int] | None = None,
        settings: dict[str, Any] | None = None,
    ) -> None:
        if overwrite and resume:
            raise RunFolderError("--overwrite and --resume exclude each other: pick one")
        self.path = Path(path)
        self.overwrite = overwrite
        self.resume = resume
        self.previous: dict[str, Any] | None = None
        self.written: list[str] = []
        self.started = False
        self._before: set[str] = set()
        from auv_marl import __version__

        self.manifest: dict[str, Any] = {
            "status": "running",
            "command": command,
            "seeds": list(seeds) if seeds is not None else None,
            "settings": settings or {},
            "auv_marl_version": __version__,
            "git_revision": _git_revision(),
            "python": sys.version.split()[0],
            "started": _now(),
            "ended": None,
            "files": [],
        }

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> RunFolder:
        """Check the folder, clear a previous run when overwriting, write the manifest
        (once: a second call does nothing)."""
        if self.started:
            return self
        if self.path.exists() and not self.path.is_dir():
            raise RunFolderError(f"--out {self.path}: a file, not a folder")
        if self.resume:
            return self._resume()
        entries = sorted(p.name for p in self.path.iterdir()) if self.path.is_dir() else []
        if entries and not self.overwrite:
            shown = ", ".join(entries[:5]) + (", ..." if len(entries) > 5 else "")
            raise RunFolderError(
                f"--out {self.path} is not empty ({len(entries)} entries: {shown}): pass "
                "--overwrite to replace the run in it, or choose another folder"
            )
        if entries:
            self._clear_previous()
        self.path.mkdir(parents=True, exist_ok=True)
        self._before = {p.name for p in self.path.iterdir()}  # the user's, left alone
        self._write_manifest()
        self.started = True
        return self

    def _resume(self) -> RunFolder:
        manifest = self.path / MANIFEST
        if not manifest.is_file():
            raise RunFolderError(f"--resume: {self.path} holds no {MANIFEST}: nothing to resume")
        try:
            previous = jsonio.loads(manifest.read_text())
            status = previous["status"]
        except (ValueError, KeyError, TypeError) as err:
            raise RunFolderError(f"--resume: {manifest} is unreadable ({err})") from err
        if status == "complete":
            raise RunFolderError(
                f"--resume: the run in {self.path} is complete: nothing to resume "
                "(--overwrite runs it again)"
            )
        # the same run or none: checked before the manifest is touched, so a refused
        # --resume leaves the interrupted run's record as it was
        asked = jsonio.loads(jsonio.dumps(self.manifest["settings"]))
        seeds = self.manifest["seeds"]
        if previous.get("settings") != asked or previous.get("seeds") != seeds:
            raise RunFolderError(
                f"--resume: {self.path} holds a run of {previous.get('settings')} with seeds "
                f"{previous.get('seeds')}; this command asks {asked} with seeds {seeds}"
            )
        self.previous = dict(previous)
        self.written = [str(name) for name in previous.get("files", [])]
        self._before = set()  # what the interrupted run left is this run's too
        self.manifest["resumed"] = {"started": previous.get("started"), "status": status}
        self._write_manifest()
        self.started = True
        return self

    def _clear_previous(self) -> None:
        """Remove what the previous run's manifest lists (and the manifest). Files no
        manifest lists (a folder from before manifests, the user's own) are left."""
        manifest = self.path / MANIFEST
        if not manifest.is_file():
            return
        try:
            previous = jsonio.loads(manifest.read_text())
            files = [str(name) for name in previous.get("files", [])]
        except (ValueError, AttributeError):
            files = []
        for name in files:
            target = (self.path / name).resolve()
            if self.path.resolve() not in target.parents:
                continue  # only inside the folder
            if target.is_dir():
                shutil.rmtree(target)
            elif target.exists():
                target.unlink()
        manifest.unlink()

    def _write_manifest(self) -> None:
        # (only what exists: a file recorded before it is written, such as the benchmark's
        # cells.jsonl, is not there when the run stops before writing it)
        self.manifest["files"] = sorted(
            name for name in set(self.written) if (self.path / name).exists()
        )
        atomic_write_text(self.path / MANIFEST, jsonio.dumps(self.manifest, indent=1) + "\n")

    def record(self, paths: Sequence[str | Path]) -> None:
        """Note files written into the folder: paths as the writers return them (absolute,
        or relative to the working directory, such as ``out / "results.md"``), or names
        relative to the folder.

        Raises:
            RunFolderError: a path outside the folder.
        """
        root = self.path.resolve()
        for path in paths:
            as_given = Path(path).resolve()  # (relative: to the working directory)
            inside = as_given if root in as_given.parents else (self.path / path).resolve()
            if root not in inside.parents:
                raise RunFolderError(f"{path}: not inside the run folder {self.path}")
            self.written.append(str(inside.relative_to(root)))

    def finish(self, status: str, error: str | None = None) -> None:
        """Complete the manifest with ``status`` (``complete``/``interrupted``/``failed``)."""
        if status not in STATUSES[1:]:
            raise ValueError(f"status = {status!r} is invalid: expected one of {STATUSES[1:]}")
        self.manifest["status"] = status
        self.manifest["ended"] = _now()
        # everything the run put into the folder, whether or not it was recorded: an
        # interrupted run's files are listed too, so that --overwrite can remove them
        if self.path.is_dir():
            self.written += [
                p.name
                for p in self.path.iterdir()
                if p.name not in self._before and p.name != MANIFEST and not p.name.startswith(".")
            ]
        if error is not None:
            self.manifest["error"] = error
        self._write_manifest()

    def __enter__(self) -> RunFolder:
        return self.start()

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        trace: TracebackType | None,
    ) -> None:
        if kind is None:
            self.finish("complete")
        elif issubclass(kind, KeyboardInterrupt):
            self.finish("interrupted")
        else:
            self.finish("failed", f"{kind.__name__}: {error}")


def read_manifest(folder: str | Path, *, require: bool = False) -> dict[str, Any] | None:
    """The manifest of a run folder, checked: a run that did not complete is refused.

    Args:
        folder: the run folder.
        require: refuse a folder without a manifest (else None: a folder written before
            manifests existed, or by hand).

    Raises:
        RunFolderError: no manifest (with ``require``), an unreadable one, or a status
            other than ``complete`` (the run is still going, was interrupted or failed).
    """
    path = Path(folder) / MANIFEST
    if not path.is_file():
        if require:
            raise RunFolderError(f"{folder}: no {MANIFEST} (not a run folder of auv-marl)")
        return None
    try:
        manifest = jsonio.loads(path.read_text())
        status = manifest["status"]
    except (ValueError, KeyError, TypeError) as err:
        raise RunFolderError(f"{path}: unreadable manifest ({err})") from err
    if status != "complete":
        raise RunFolderError(
            f"{folder}: its run is {status} ({MANIFEST}: started {manifest.get('started')}, "
            f"command {manifest.get('command')!r}); its files may be partial or mixed"
        )
    return dict(manifest)
