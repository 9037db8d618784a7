"""The float32 observations' effect on the paper's controller: the nominal IET policy on
`paper_nominal` (40 s) through the env's float32 observations and through float64 ones,
per seed: the broadcasts per AUV at 40 s and the team error at the end
(:func:`auv_marl.reproduction.float32_effect`; `auv-marl reproduce --all` writes the same
table as float32.md).

    python benchmarks/float32_effect.py [--seeds 5]
"""

from __future__ import annotations

import argparse

from auv_marl.reproduction import float32_effect, float32_table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5, help="seeds 0 .. N-1")
    seeds = parser.parse_args().seeds
    print(float32_table(float32_effect(seeds, progress=False)), end="")


if __name__ == "__main__":
    main()
