"""Mean and spread over seeds of the reference pipeline's evaluations (training/reference.sh).

    python training/summarise_study.py runs/reference_s0 runs/reference_s1 runs/reference_s2

Prints one Markdown table per stage (imitate, finetune, final, final unshielded): per
metric the mean over the runs, their sample standard deviation and range, and the
expert's figure on the same seeds (evaluate.py runs it beside each model).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from auv_marl import jsonio
from auv_marl.runs import RunFolderError, read_manifest

STAGES = ("imitate", "finetune", "final", "final_eval_unshielded")
METRICS = (
    ("final_error", "final team error (m)"),
    ("mean_error", "mean team error (m)"),
    ("collided", "collision rate"),
    ("optional_broadcasts_per_agent_per_s", "optional broadcasts / agent / s"),
    ("broadcasts_per_agent_per_s", "broadcasts / agent / s"),
    ("shield_intervention_rate", "shield intervention rate"),
    ("min_clearance", "min clearance d - D_s (m)"),
)


def main(argv: list[str]) -> int:
    runs = [Path(arg) for arg in argv]
    if not runs:
        print("usage: summarise_study.py RUN_DIR [RUN_DIR ...]", file=sys.stderr)
        return 2
    for run in runs:  # figures of a run that did not complete are not summarised
        for stage in ("imitate", "finetune"):
            try:
                read_manifest(run / stage)
            except RunFolderError as err:
                print(f"summarise_study.py: error: {err}", file=sys.stderr)
                return 2
    missing_any = False
    for stage in STAGES:
        name = stage if stage.endswith("unshielded") else f"{stage}_eval"
        files = [run / f"{name}.json" for run in runs]
        missing = [str(f) for f in files if not f.is_file()]
        if missing:
            print(f"{stage}: missing {missing}", file=sys.stderr)
            missing_any = True
            continue
        results = [jsonio.loads(f.read_text(), allow_constants=True) for f in files]
        print(f"\n{stage} ({len(runs)} runs: {', '.join(r.name for r in runs)})\n")
        print("| metric | mean | std | per run | expert |")
        print("| --- | --- | --- | --- | --- |")
        for key, label in METRICS:
            # dtype float: a metric written as null (NaN) is NaN again, not an object
            values = np.array([r["learned"][key] for r in results], dtype=float)
            expert = np.mean(np.array([r["expert"][key] for r in results], dtype=float))
            spread = float(np.std(values, ddof=1)) if len(values) > 1 else 0.0
            per_run = ", ".join(f"{v:.3g}" for v in values)
            print(f"| {label} | {values.mean():.3g} | {spread:.2g} | {per_run} | {expert:.3g} |")
    return 1 if missing_any else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
