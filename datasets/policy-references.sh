#!/usr/bin/env bash
# The offline policy check's reference lines on walker's quick-start pool (docs/evaluation.md):
# IQL on the true reward, on a zero reward (behaviour cloning of the pool's mix), and on a reward
# learned from 1000 oracle pairs of the same pool, over seeds 0-2 (zero: seeds 0 and 1). One run at a time on
# one thread; each is resumable (rerunning the script continues a killed run, skips finished ones).
# Cost on the 2-core Xeon: 13-16 minutes a run with the other core busy, 8 runs (about 2 hours).
#   bash datasets/policy-references.sh          (then copy runs/policy/*/summary.json etc. to docs/results/policy/)
set -euo pipefail
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
DATA=datasets/walker-mistake-n1000-seed0.h5
ORACLE=datasets/walker-oracle-n1000-seed0.h5
[ -f "$DATA" ] || prefdata generate --env walker --n 1000 --teacher mistake
[ -f "$ORACLE" ] || prefdata relabel "$DATA" --teacher oracle --out "$ORACLE"
iql() {  # out [reward-eval policy options]
  local again=()
  [ -f "runs/policy/$1/summary.json" ] && grep -q '"done": true' "runs/policy/$1/summary.json" && return 0
  [ -d "runs/policy/$1" ] && again=(--resume)
  reward-eval policy --out "runs/policy/$1" "${again[@]}" "${@:2}"
}
for seed in 0 1 2; do
  iql "walker-true-s$seed" --reward true --dataset "$DATA" --seed "$seed"
  if [ ! -f "runs/policy/rm-oracle-s$seed/summary.json" ]; then  # a killed reward run resumes
    again=()
    [ -d "runs/policy/rm-oracle-s$seed" ] && again=(--resume)
    reward-train "$ORACLE" --out "runs/policy/rm-oracle-s$seed" --seed "$seed" --threads 1 "${again[@]}"
  fi
  iql "walker-oracle-rm-s$seed" "runs/policy/rm-oracle-s$seed" --dataset "$ORACLE" --seed "$seed"
  if [ "$seed" != 2 ]; then iql "walker-zero-s$seed" --reward zero --dataset "$DATA" --seed "$seed"; fi
done
