#!/usr/bin/env bash
# The documented walker runs of docs/pebble.md, one after another on one thread (run from the repository
# root; outputs under runs/). They were run as three chained background jobs with `nice -n 10`.
# ZOO: the 10 walker snapshots of the zoo training run (runs/zoo/walker/snapshots from datasets/zoo-train.sh).
set -euo pipefail
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 PYTHONPATH=.
PY=${PY:-python}
ZOO=${ZOO:-runs/zoo/walker/snapshots}
# 1. PEBBLE from scratch with the CPU defaults, and SAC on the true reward with the same settings.
$PY -m reward_learning.online.cli --env walker --teacher mistake --seed 0 --out runs/pebble-walker-mistake --resume --no-progress
$PY -m reward_learning.online.cli --env walker --baseline sac --seed 0 --out runs/sac-walker --resume --no-progress
# 2. An offline reward: 500 mistake-teacher pairs from a pool of the zoo's snapshots (+ random), reward-train defaults.
ZOO="$ZOO" $PY - <<'PYEOF'
import glob, os
from prefdata.generate import GenerateConfig, generate
from prefdata.rollouts import SimulatorSource
from prefdata.teachers import Annotator, parse_teacher
snaps = sorted(glob.glob(os.environ["ZOO"] + "/*.safetensors"), key=lambda p: int(p.rsplit("step", 1)[1].split(".")[0]))
source = SimulatorSource("walker", snapshots=snaps)
config = GenerateConfig(n_pairs=500, annotators=[Annotator("mistake", parse_teacher("mistake"))], n_pool_episodes=44,
                        n_heldout=22, seed=0, command="docs/pebble-runs/reproduce.sh")
print(generate(source, config, "datasets/walker-mistake-n500.h5", force=True))
PYEOF
$PY -m reward_learning.cli datasets/walker-mistake-n500.h5 --out runs/offline-walker-mistake --seed 0 --resume
# 3. Online fine-tuning from it: on the online labels only (default), then also on its own 500 labels.
$PY -m reward_learning.online.cli --env walker --reward runs/offline-walker-mistake --teacher mistake --feedback 100 --queries 20 \
  --steps 30000 --seed 0 --out runs/ft-walker-mistake --resume --no-progress
$PY -m reward_learning.online.cli --env walker --teacher mistake --mixup beta=8 --seed 0 --out runs/mcp-walker-mistake --resume --no-progress
$PY -m reward_learning.online.cli --env walker --reward runs/offline-walker-mistake --offline-labels keep --teacher mistake \
  --feedback 100 --queries 20 --steps 30000 --seed 0 --out runs/ft-keep-walker-mistake --resume --no-progress
# Figures.
$PY -m reward_learning.online.curve runs/pebble-walker-mistake=PEBBLE runs/mcp-walker-mistake="PEBBLE + MCP (beta=8)" \
  runs/sac-walker="SAC, true reward" --title "walker-walk, mistake teacher, from scratch" --out docs/pebble-runs/walker-scratch.png --force
$PY -m reward_learning.online.curve runs/ft-walker-mistake="offline reward, online labels only" \
  runs/ft-keep-walker-mistake="offline reward, offline + online labels" --title "walker-walk, from an offline reward" \
  --out docs/pebble-runs/walker-from-offline.png --force
$PY docs/pebble-runs/analyse.py pebble-walker-mistake mcp-walker-mistake ft-walker-mistake ft-keep-walker-mistake
