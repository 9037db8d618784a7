"""The auv-marl benchmark suite: registered policies over scenario suites and seeds.

Installed as ``auv_marl.baselines`` (the folder is ``baselines/`` in the repository).

    auv-marl benchmark --suite quick|full --policies ... [--checkpoint model.zip] --out DIR

- :mod:`auv_marl.baselines.policies`: the policy registry (expert, nominal, continuous_cbf,
  periodic_cbf, apf, random, learned, learned_shield; add your own);
- :mod:`auv_marl.baselines.suites`: the ``quick`` and ``full`` suites (cases and seeds);
- :mod:`auv_marl.baselines.runner`: one episode's figures; a suite over processes;
- :mod:`auv_marl.baselines.statistics`: means with 95 % intervals over seeds;
- :mod:`auv_marl.baselines.report`: CSV, JSON, markdown and plots;
- :mod:`auv_marl.baselines.learned`: SB3 checkpoints (stable-baselines3 is imported only there,
  and only when a learned policy runs).
"""

# The folder is top-level in the repository but installs as auv_marl.baselines; a top-level
# `baselines` is another distribution's name (OpenAI's baselines), so the old import fails here
# with the new name rather than shadowing or being shadowed by it.
if __name__ != "auv_marl.baselines":
    raise ImportError(
        f"auv-marl's benchmark suite is imported as `auv_marl.baselines` since 0.2.0, not as "
        f"`{__name__}` (a top-level `baselines` is a name other distributions use; if you meant "
        f"that one, you imported this folder because the auv-marl checkout is on sys.path)"
    )
