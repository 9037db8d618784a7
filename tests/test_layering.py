"""Physics modules stay free of RL imports (the architecture's dependency rule)."""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "auv_marl"
PHYSICS = [
    "_jit",
    "config",
    "dynamics",
    "trajectories",
    "topology",
    "comms",
    "streams",
    "currents",
    "vehicle",
    "obstacles",
    "barrier",
    "simulation",
    "solvers",
    "filter",
    "lookahead",
    "shield",
]
FORBIDDEN = ("gymnasium", "pettingzoo", "stable_baselines3", "torch")


def _imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


@pytest.mark.parametrize("module", PHYSICS)
def test_physics_modules_do_not_import_rl_libraries(module):
    folder = PACKAGE / module
    paths = sorted(folder.glob("*.py")) if folder.is_dir() else [PACKAGE / f"{module}.py"]
    for path in paths:
        for name in _imports(path):
            assert not name.startswith(FORBIDDEN), f"{path.name} imports {name}"
            if name.startswith("auv_marl."):
                assert name.split(".")[1] in PHYSICS, f"{path.name} imports {name}"


def test_package_never_imports_stable_baselines3():
    for path in PACKAGE.rglob("*.py"):
        assert not any(n.startswith("stable_baselines3") for n in _imports(path)), path
