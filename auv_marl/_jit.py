"""The package's one numba configuration, for the kernels that run at every physics step.

Why compiled kernels: a physics step of a 5-AUV system works on arrays of a few
dozen numbers, so with numpy the time goes to per-call overhead (a few hundred
calls a step), not arithmetic. The hot loops (dynamics, trigger, barrier rows,
observations) are therefore written once, as plain loops compiled by numba, and
the numpy-facing functions of each module call them.

``cache=True`` keeps the machine code beside the sources (or where numba finds a
writable place; with none, a temporary folder, else memory, with one warning), so only
the first import on a machine compiles; ``error_model="numpy"`` makes a division by zero give inf
or nan (checked by the callers) instead of raising inside the kernel.

numba keeps a kernel's callees inside its cached machine code but checks only the kernel's
own file for changes (numba issue 1833), so a change to ``solvers/active_set.py`` alone
would leave the filter's and the shield's cached kernels running the old solver. Every
cached kernel's stamp therefore also carries a digest of all the package's kernel sources
(:func:`kernel_digest`): any change to any of them compiles every kernel anew, once.
"""

from __future__ import annotations

import functools
import hashlib
import os
import re
import tempfile
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar, cast

import numba
import numba.core.config

__all__ = ["cache_mode", "inline_njit", "kernel_digest", "njit"]

F = TypeVar("F", bound=Callable[..., Any])

_OPTIONS: dict[str, Any] = {"nogil": True, "error_model": "numpy"}
_CACHE = {"mode": "package"}
"""Where the compiled kernels are kept: ``package`` (numba's own choice: beside the
sources, else the user's cache folder, else NUMBA_CACHE_DIR), ``temporary`` (none of
those was writable: a folder of this user under the system's temporary directory) or
``memory`` (not even that: they compile on every import)."""


def cache_mode() -> str:
    """``package``, ``temporary`` or ``memory`` (see the module's ``_CACHE``)."""
    return _CACHE["mode"]


def _temporary_cache() -> str | None:
    """A writable folder of this user for numba's cache, or None."""
    user = os.getuid() if hasattr(os, "getuid") else "user"
    folder = Path(tempfile.gettempdir()) / f"auv_marl-numba-cache-{user}"
    try:
        folder.mkdir(mode=0o700, exist_ok=True)
        probe = folder / ".write-probe"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError:
        return None
    return str(folder)


def kernel_digest(root: Path | None = None) -> str:
    """SHA-256 of the package's kernel sources (or of the tree at ``root``), in path order:
    every module that compiles kernels (it imports this one) and every module of the package
    those import, and so on (their constants are compiled into the kernels too): what each
    cached kernel's stamp carries besides its own file's."""
    if root is None:
        return _package_digest()
    sources = {path: path.read_bytes() for path in root.rglob("*.py")}
    todo = [path for path, source in sources.items() if _JIT_IMPORT.search(source)]
    todo.append(root / "_jit.py")
    kept: set[Path] = set()
    while todo:
        path = todo.pop()
        if path in kept or path not in sources:
            continue
        kept.add(path)
        source = sources[path]
        imported = [(m.group(1), m.group(2)) for m in _FROM_IMPORT.finditer(source)]
        imported += [(m.group(1), b"") for m in _IMPORT.finditer(source)]
        for module, names in imported:
            base = root.joinpath(*module.decode().split(".")[1:])
            # the module itself, or, for names that are its submodules, those alone
            # (from auv_marl import solvers: the package's solvers, not its __init__)
            own = [base.with_suffix(".py"), base / "__init__.py"]
            words = [word.decode() for word in re.findall(rb"\w+", names) if word != b"as"]
            subs = [base / f"{word}.py" for word in words] + [
                base / word / "__init__.py" for word in words
            ]
            found = [path for path in subs if path in sources]
            todo += found if found and len(found) == len(words) else own + found
    digest = hashlib.sha256()
    for path in sorted(kept):
        digest.update(path.relative_to(root).as_posix().encode() + b"\0" + sources[path])
    return digest.hexdigest()


_JIT_IMPORT = re.compile(rb"^[ \t]*(?:from auv_marl\._jit import|import auv_marl\._jit)", re.M)
_FROM_IMPORT = re.compile(
    rb"^[ \t]*from[ \t]+(auv_marl[\w.]*)[ \t]+import[ \t]+(\([^)]*\)|[^\n]*)", re.M
)
_IMPORT = re.compile(rb"^[ \t]*import[ \t]+(auv_marl[\w.]*)", re.M)


@functools.cache
def _package_digest() -> str:
    return kernel_digest(Path(__file__).resolve().parent)


def _stamp_with_package(dispatcher: Any) -> None:
    """Add :func:`kernel_digest` to the source stamp numba checks before it loads the
    kernel's cached machine code (its private index file; where a numba version keeps it
    elsewhere, the kernel keeps numba's own per-file stamp)."""
    cache_file = getattr(getattr(dispatcher, "_cache", None), "_cache_file", None)
    if cache_file is not None and hasattr(cache_file, "_source_stamp"):
        cache_file._source_stamp = (cache_file._source_stamp, kernel_digest())


def _cached(function: F, settings: dict[str, Any]) -> F | None:
    """``numba.njit(cache=True, ...)(function)``, its stamp carrying the package's digest,
    or None where numba finds no writable cache location ("no locator available")."""
    try:
        dispatcher = numba.njit(cache=True, **settings)(function)
    except RuntimeError as err:
        if "no locator available" not in str(err):
            raise
        return None
    _stamp_with_package(dispatcher)
    return cast(F, dispatcher)


def _compile(function: F, options: dict[str, Any]) -> F:
    """``numba.njit(cache=True, ...)``, or, where numba finds no writable cache location
    (a read-only install, no writable home: "no locator available"), the same kernels
    cached in a temporary folder, else compiled in memory; one warning says which."""
    settings = {**_OPTIONS, **options}
    if _CACHE["mode"] == "memory":
        return cast(F, numba.njit(cache=False, **settings)(function))
    compiled = _cached(function, settings)
    if compiled is not None:
        return compiled
    folder = _temporary_cache() if _CACHE["mode"] == "package" else None
    if folder is not None:
        # read by numba's user-provided locator when each kernel is decorated
        before = numba.core.config.CACHE_DIR  # type: ignore[attr-defined]
        setattr(numba.core.config, "CACHE_DIR", folder)  # noqa: B010
        compiled = _cached(function, settings)
        if compiled is not None:
            _CACHE["mode"] = "temporary"
            warnings.warn(
                "auv_marl: no writable cache location for the compiled kernels beside the "
                f"package or in the user's cache folder; caching them in {folder} (set "
                "NUMBA_CACHE_DIR to a writable folder to choose one)",
                RuntimeWarning,
                stacklevel=3,
            )
            return compiled
        setattr(numba.core.config, "CACHE_DIR", before)  # noqa: B010
    _CACHE["mode"] = "memory"
    warnings.warn(
        "auv_marl: no writable cache location for the compiled kernels; they compile in "
        "memory on every import (about 30 s; set NUMBA_CACHE_DIR to a writable folder "
        "to keep them)",
        RuntimeWarning,
        stacklevel=3,
    )
    return cast(F, numba.njit(cache=False, **settings)(function))


def njit(function: F) -> F:
    """Compile ``function`` in nopython mode with the package's settings."""
    return _compile(function, {})


def inline_njit(function: F) -> F:
    """:func:`njit`, inlined into its compiled callers: for the small per-pair kernels that
    run in the innermost loops, where a call costs more than their arithmetic."""
    return _compile(function, {"inline": "always"})
