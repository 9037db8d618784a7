import os

import matplotlib
import numpy as np
import pytest
from hypothesis import settings

matplotlib.use("Agg")

# CI runs the property tests with a fixed seed, so a run is reproducible;
# locally they explore new examples each run (HYP_EXAMPLES raises the count).
settings.register_profile("ci", derandomize=True, deadline=None)
if os.environ.get("CI"):
    settings.load_profile("ci")


@pytest.fixture
def fail_solver(monkeypatch):
    """``fail_solver(relaxed=False)``: from now on every backend reports its exact QPs
    (and, with ``relaxed``, its relaxed QPs too) as failed: the filter's fallbacks act."""
    from auv_marl.solvers import FAILED
    from auv_marl.solvers.active_set import ActiveSetSolver
    from auv_marl.solvers.osqp_solver import OSQPSolver

    def failed(self, batch, select, *rest):
        return np.full(len(select), FAILED, dtype=np.int64)

    def fail(relaxed: bool = False) -> None:
        for backend in (ActiveSetSolver, OSQPSolver):
            monkeypatch.setattr(backend, "solve", failed)
            if relaxed:
                monkeypatch.setattr(backend, "solve_relaxed", failed)

    return fail
