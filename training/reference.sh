#!/usr/bin/env bash
# The reference pipeline of docs/training.md:
#  1. imitation of the predictive expert (own state halfway to its prediction, margin 0)
#     into the structured actor (its broadcast row a trigger head): DAgger on
#     obstacles_rl, generalist_rl and swarm_rl (two episodes of the first to one of each
#     other), learned communication, decisions every 5 physics steps (0.05 s), heading
#     frame, the relative loss;
#  2. PPO fine-tuning of it under the shield (the critic warmed up first, actor frozen);
#  3. the final policy: of the two, the one with the lower mean final team error on
#     validation seeds 20000-20029 of obstacles_rl, exported without optimiser state to
#     OUT/final;
#  4. the evaluation of all three on seeds 10000-10009 (and of the final one unshielded).
#   training/reference.sh SEED [OUT]      (OUT defaults to runs/reference_s$SEED)
set -euo pipefail
seed=${1:?usage: training/reference.sh SEED [OUT]}
out=${2:-runs/reference_s$seed}
python=${PYTHON:-.venv/bin/python}
start=$(date +%s)
"$python" training/imitate.py --scenario obstacles_rl,obstacles_rl,generalist_rl,swarm_rl \
    --comm-mode learned --decision-interval 5 --teacher predictive --teacher-margin 0 \
    --teacher-own-share 0.5 --policy structured --barrier-layer --loss relative --relative-floor 0.1 --rounds 8 --episodes 12 \
    --epochs 30 --net 128 128 --eval-episodes 0 --seed "$seed" --out "$out/imitate"
"$python" training/train.py --algo ppo --config training/configs/ppo_reference.toml \
    --init "$out/imitate/model.zip" --scenario obstacles_rl --comm-mode learned \
    --decision-interval 5 --shield --hold-solved --critic-warmup 200000 --total-timesteps 500000 \
    --copies 16 --seed "$seed" \
    --eval-freq 100000 --eval-episodes 5 --out "$out/finetune" --no-progress
"$python" training/export.py --episodes 30 "$out/imitate/model.zip" "$out/finetune/model.zip" \
    "$out/final"
echo "pipeline wall time: $(( $(date +%s) - start )) s"
for stage in imitate finetune final; do
    "$python" training/evaluate.py "$out/$stage/model.zip" --episodes 10 \
        --json "$out/${stage}_eval.json" > "$out/${stage}_eval.md"
done
"$python" training/evaluate.py "$out/final/model.zip" --episodes 10 --no-shield \
    --json "$out/final_eval_unshielded.json" > "$out/final_eval_unshielded.md"
cat "$out/final_eval.md"
