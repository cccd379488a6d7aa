#!/usr/bin/env bash
# The first real result (issue 4): sac vs sac --dr2 on cartpole_swingup at the `small` budget
# (40k env steps = 5k agent steps at action repeat 8, batch 128, 5 evaluation episodes every 4k env steps).
# Two one-thread jobs at a time (2 cores; more threads per job oversubscribes them). Resumable: rerun it.
#   SEEDS="1 2 3" scripts/cartpole_small_curve.sh
# then: .venv/bin/python -m dr2_lite summarize runs/cartpole_small --out data/results/cartpole_small
set -euo pipefail
cd "$(dirname "$0")/.."
SEEDS=${SEEDS:-"1 2 3"}
OUT=${OUT:-runs/cartpole_small}
for seed in $SEEDS; do
  for variant in base dr2; do
    flag=$([ "$variant" = dr2 ] && echo --dr2 || true)
    echo "--seed $seed $flag --out $OUT/sac-$variant/seed$seed"
  done
done | xargs -P 2 -L 1 sh -c '.venv/bin/python -m dr2_lite train --agent sac --task cartpole_swingup \
  --budget small --threads 1 --no-progress "$@" > /dev/null' _
