#!/usr/bin/env bash
# Trains the embedded policy zoo, one task after another on one thread (the order others need first).
# Each run is resumable: rerunning this script continues where a killed run stopped.
# Usage: bash datasets/zoo-train.sh [python]   (runs go to runs/zoo/ENV)
set -euo pipefail
PY=${1:-python}
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
train() {  # env steps
  "$PY" -m prefdata.cli train-policy --env "$1" --steps "$2" --sac small --seed 0 \
    --snapshots 10 --eval-episodes 5 --checkpoint-every 10000 --out "runs/zoo/$1"
}
train walker 120000
train cheetah 120000
train door-open 80000
train quadruped 120000
train window-open 60000
train door-unlock 60000
train button-press 60000
train drawer-open 60000
train sweep-into 60000
