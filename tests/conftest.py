import os

import matplotlib
from hypothesis import settings

matplotlib.use("Agg")

# CI runs the property tests with a fixed seed, so a run is reproducible;
# locally they explore new examples each run (HYP_EXAMPLES raises the count).
settings.register_profile("ci", derandomize=True, deadline=None)
if os.environ.get("CI"):
    settings.load_profile("ci")
