#!/usr/bin/env bash
# Trains the embedded policy zoo, one task after another on one thread (the order others need first).
# Each run is resumable: rerunning this script continues where a killed run stopped.
# Usage: bash datasets/zoo-train.sh [python]   (runs go to runs/zoo/ENV; EXPERT=1: the expert runs at the end)
set -euo pipefail
PY=${1:-python}
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
train() {  # env steps [extra train-policy options]
  "$PY" -m prefdata.cli train-policy --env "$1" --steps "$2" --sac small --seed 0 \
    --snapshots 10 --eval-episodes 5 --checkpoint-every 5000 --out "runs/zoo/$1" "${@:3}"
}
# The expert zoo (issue: pools that span bad to expert): the fast agent, 256x256 (--sac cpu), 10
# evaluation episodes per snapshot, 41 snapshots per run so that the card can keep at least eight
# evenly spread returns. Long: it runs for hours; a stopped run resumes with --resume (same machine)
# or, where only the committed agent.safetensors travelled, --resume --warm-start.
long_run() {  # kind env steps snapshots [extra train-policy options]; the run folder is runs/zoo/ENV-KIND
  local out="runs/zoo/$2-$1" again=() committed="datasets/zoo-runs/$2-$1"
  # A new checkout has no runs/: the run's committed state stands in for it (a finished run is
  # skipped; an unfinished one is copied, marker included, and continued with --warm-start below).
  if [ ! -e "$out" ] && [ -f "$committed/config.json" ]; then
    [ -f "$committed/summary.json" ] && [ ! -f "$committed/INCOMPLETE" ] && return 0
    mkdir -p runs/zoo && cp -r "$committed" "$out"
  fi
  # A finished run (its committed copy included) is left as it is: --resume without its checkpoint
  # would train it again from step 0.
  [ -f "$out/summary.json" ] && [ ! -f "$out/INCOMPLETE" ] && return 0
  [ -f "$out/config.json" ] && again=(--resume)
  # --warm-start only where the agent state travelled without the checkpoint (a run killed before its
  # first checkpoint has neither, and --resume alone starts it over).
  [ -f "$out/agent.safetensors" ] && [ ! -f "$out/checkpoint.safetensors" ] && again+=(--warm-start)
  "$PY" -m prefdata.cli train-policy --env "$2" --steps "$3" --sac cpu --seed 0 --snapshots "$4" \
    --eval-episodes 10 --checkpoint-every 10000 --out "$out" "${again[@]}" "${@:5}"
}
expert() { long_run expert "$1" "$2" 41 "${@:3}"; }  # env steps [extra train-policy options]
# Dense reruns (snapshots every 5k steps, so that consecutive zoo returns are at most 15% of the best
# apart). walker: the fast agent, 200k steps, a new run (the first zoo's was --sac small).
dense() { long_run dense "$@"; }  # env steps snapshots [extra train-policy options]
# Replays (runs/zoo/ENV-fine): the expert run's snapshots every 25k-50k steps left jumps of 26-30%
# where a curve climbs fast (cheetah 150k -> 175k, quadruped 500k -> 550k). A replay is the same seed
# and settings trained again only to just past the jump, with a snapshot every 5k steps; train-policy
# is deterministic and the buffer never wraps, so it follows the expert run's path, and build_zoo.py
# fills the expert run's curve with the replay's snapshots after checking the steps both evaluated.
# (quadruped's expert run was stopped at 160k and resumed exactly, from its checkpoint with the
# replay buffer, which equals the uninterrupted run.)
fine() { long_run fine "$@"; }  # env steps snapshots
if [ "${DENSE:-0}" = 1 ]; then
  dense walker 200000 41
  fine cheetah 180000 37
  fine quadruped 560000 113
  exit 0
fi
# EXPERT=1 bash datasets/zoo-train.sh   (one task per process: EXPERT_ONLY=cheetah, side by side)
if [ "${EXPERT:-0}" = 1 ] && [ -n "${EXPERT_ONLY:-}" ]; then
  case "$EXPERT_ONLY" in
    cheetah) expert cheetah 1000000 ;;
    quadruped) expert quadruped 2000000 ;;
    # Meta-world: 2 x 256, batch 256 (the cpu preset), the largest that fits the budget. The paper's
    # 3 x 256 with batch 512 ran at 45 steps a second on the 2-core Xeon (the other core busy), 3 x 256
    # with batch 256 at about 42 once past the random steps, 2 x 256 at about 100: 300k steps a task
    # are 50 minutes instead of 2 hours. door-open second: the robustness benchmark's Meta-world task, whose
    # pools must come from the new zoo before its grid runs.
    metaworld)
      for task in drawer-open door-open button-press window-open door-unlock sweep-into; do
        expert "$task" 300000
      done ;;
  esac
  exit 0
fi
if [ "${EXPERT:-0}" = 1 ]; then
  expert cheetah 1000000
  expert quadruped 2000000
  exit 0
fi

# The first zoo (5 snapshots per task, kept in prefdata/zoo/ until the expert runs replace them):
# Steps and sizes after walker were cut to what one core shared with several other jobs could do in
# the time the project had (walker ran at ~250 steps/s alone, cheetah and door-open at ~40-100).
train walker 120000 --checkpoint-every 10000
train cheetah 60000
train door-open 40000
SMALLER=(--hidden 64,64 --batch-size 128)
train window-open 40000 "${SMALLER[@]}"
train door-unlock 40000 "${SMALLER[@]}"
train button-press 40000 "${SMALLER[@]}"
train drawer-open 40000 "${SMALLER[@]}"
train sweep-into 40000 "${SMALLER[@]}"
# quadruped at 64x64 (120k steps) had not clearly beaten the random policy: retrained at 128x128,
# 200k steps first, then the same run resumed to 360k.
train quadruped 200000
train quadruped 360000
# sweep-into had not clearly beaten the random policy at 40k steps either: resumed to 80k.
train sweep-into 80000 "${SMALLER[@]}"

