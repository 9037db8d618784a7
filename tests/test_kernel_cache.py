"""The compiled kernels import and run where numba finds no writable cache location (a
read-only install used by a service account, a read-only image): cached in a temporary
folder of the user, else compiled in memory, with one warning.

numba's locators are limited with NUMBA_CACHE_LOCATOR_CLASSES, since permissions cannot
make a folder read-only for root (CI may run as root): with ``ZipCacheLocator`` alone no
locator applies to the package's files, as with a read-only tree and no writable home."""

import os
import subprocess
import sys

import pytest

CODE = """
import warnings
warnings.simplefilter("always")
with warnings.catch_warnings(record=True) as caught:
    import auv_marl
    from auv_marl import _jit
    env = auv_marl.parallel_env("consensus_rl", shield=True)
    obs, _ = env.reset(seed=0)
    env.step({a: env.action_space(a).sample() * 0 for a in env.agents})
ours = [str(w.message) for w in caught if "auv_marl: no writable cache" in str(w.message)]
print(_jit.cache_mode())
print(len(ours))
print(ours[0] if ours else "")
"""


def _run(tmp_path, locators: str) -> list[str]:
    env = {key: value for key, value in os.environ.items() if not key.startswith("NUMBA_CACHE")}
    env.update({"NUMBA_CACHE_LOCATOR_CLASSES": locators, "TMPDIR": str(tmp_path)})
    env["OMP_NUM_THREADS"] = "1"
    done = subprocess.run(
        [sys.executable, "-c", CODE], capture_output=True, text=True, env=env, timeout=600
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return done.stdout.splitlines()


@pytest.mark.skipif(not hasattr(os, "getuid"), reason="the temporary folder is per user id")
def test_without_a_cache_location_the_kernels_cache_in_a_temporary_folder(tmp_path):
    mode, warned, message = _run(tmp_path, "UserProvidedCacheLocator,ZipCacheLocator")
    assert mode == "temporary" and warned == "1"  # one warning, not one per kernel
    folder = tmp_path / f"auv_marl-numba-cache-{os.getuid()}"
    assert str(folder) in message
    assert any(folder.rglob("*.nbi")), "nothing was cached there"


def test_with_no_writable_place_at_all_the_kernels_compile_in_memory(tmp_path):
    mode, warned, message = _run(tmp_path, "ZipCacheLocator")
    assert mode == "memory" and warned == "1"
    assert "compile in memory on every import" in message


def test_every_cached_kernel_is_stamped_with_the_package_s_kernel_sources():
    """numba checks only a kernel's own file before it loads the kernel's cached machine
    code, though the callees from other files are compiled into it: each stamp also
    carries the digest of every kernel module, so a changed callee compiles its callers
    anew (not their stale copies of it)."""
    import importlib
    import pkgutil

    import numba

    import auv_marl
    from auv_marl import _jit

    stamped = 0
    for info in pkgutil.iter_modules(auv_marl.__path__, "auv_marl."):
        module = importlib.import_module(info.name)
        for value in vars(module).values():
            if isinstance(value, numba.core.registry.CPUDispatcher) and value._cache is not None:
                cache_file = getattr(value._cache, "_cache_file", None)
                if cache_file is not None:  # (numba's null cache in memory mode)
                    assert cache_file._source_stamp[1] == _jit.kernel_digest()
                    stamped += 1
    assert stamped > 20 or _jit.cache_mode() == "memory"


def test_the_kernel_digest_follows_every_kernel_source_and_only_those(tmp_path):
    import shutil
    from pathlib import Path

    from auv_marl import _jit

    package = Path(_jit.__file__).parent
    tree = tmp_path / "auv_marl"
    shutil.copytree(package, tree, ignore=shutil.ignore_patterns("__pycache__"))
    assert _jit.kernel_digest(tree) == _jit.kernel_digest()
    cli = tree / "cli.py"  # no kernels
    cli.write_text(cli.read_text() + "\n# a comment\n")
    assert _jit.kernel_digest(tree) == _jit.kernel_digest()
    solver = tree / "solvers" / "active_set.py"  # a callee of the filter's and shield's kernels
    solver.write_text(solver.read_text().replace("_ADD_TOL = 1e-12", "_ADD_TOL = 2e-12"))
    assert _jit.kernel_digest(tree) != _jit.kernel_digest()
