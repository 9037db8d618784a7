"""Adapters for the MARL libraries people already train with (docs/clients.md).

Each module imports its client library at import time and is imported only on demand,
so ``import auv_marl`` needs none of them: ``torchrl`` (TorchRL env factory and a
MAPPO-style example), ``benchmarl`` (a BenchMARL task) and ``rllib`` (RLlib on Ray).
"""
