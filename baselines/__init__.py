"""The auv-marl benchmark suite: registered policies over scenario suites and seeds.

    auv-marl benchmark --suite quick|full --policies ... [--checkpoint model.zip] --out DIR

- :mod:`baselines.policies`: the policy registry (expert, nominal, continuous_cbf,
  periodic_cbf, apf, random, learned, learned_shield; add your own);
- :mod:`baselines.suites`: the ``quick`` and ``full`` suites (cases and seeds);
- :mod:`baselines.runner`: one episode's figures; a suite over processes;
- :mod:`baselines.statistics`: means with 95 % intervals over seeds;
- :mod:`baselines.report`: CSV, JSON, markdown and plots;
- :mod:`baselines.learned`: SB3 checkpoints (stable-baselines3 is imported only there,
  and only when a learned policy runs).
"""
