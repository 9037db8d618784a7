#!/usr/bin/env bash
# The from-scratch recipes of docs/training.md ("From scratch"): one training run and its
# evaluation on seeds 10000-10009 beside the expert. No expert data, no warm start, no
# imitation, no residual: the policy's output is the action.
#   training/scratch.sh RECIPE TASK SEED [OUT]
#     RECIPE: ppo (SB3, training/configs/ppo_scratch.toml) or mappo (TorchRL,
#             training/torchrl_mappo.py: a centralised critic on env.state())
#     TASK:   consensus (consensus_rl_v1, 2 M agent-steps) or
#             obstacles (obstacles_rl_v1 under the shield, learned communication, 4 M: a
#             curriculum of 1.5 M on consensus_rl_v1 first, the same spaces, then 2.5 M)
#     OUT defaults to runs/scratch/RECIPE_TASK_sSEED
set -euo pipefail
recipe=${1:?usage: training/scratch.sh RECIPE TASK SEED [OUT]}
task=${2:?usage: training/scratch.sh RECIPE TASK SEED [OUT]}
seed=${3:?usage: training/scratch.sh RECIPE TASK SEED [OUT]}
out=${4:-runs/scratch/${recipe}_${task}_s$seed}
python=${PYTHON:-.venv/bin/python}
case "$task" in
    consensus) env_flags=(--scenario consensus_rl_v1); steps=2000000 ;;
    obstacles) env_flags=(--scenario obstacles_rl_v1 --shield --comm-mode learned
                          --curriculum consensus_rl_v1:1500000); steps=4000000 ;;
    *) echo "scratch.sh: TASK = '$task' is invalid: expected consensus or obstacles" >&2; exit 2 ;;
esac
start=$(date +%s)
case "$recipe" in
    ppo)
        "$python" training/train.py --algo ppo --config training/configs/ppo_scratch.toml \
            "${env_flags[@]}" --total-timesteps "$steps" --copies 8 --seed "$seed" \
            --eval-freq 250000 --eval-episodes 5 --out "$out" --no-progress
        model="$out/model.zip" ;;
    mappo)
        "$python" training/torchrl_mappo.py "${env_flags[@]}" --timesteps "$steps" \
            --seed "$seed" --eval-freq 250000 --eval-episodes 5 --out "$out" --no-progress
        model="$out/policy.pt" ;;
    *) echo "scratch.sh: RECIPE = '$recipe' is invalid: expected ppo or mappo" >&2; exit 2 ;;
esac
echo "training wall time: $(( $(date +%s) - start )) s" | tee "$out/wall_time.txt"
"$python" training/evaluate.py "$model" --episodes 10 --no-progress \
    --json "$out/eval.json" > "$out/eval.md"
cat "$out/eval.md"
