#!/usr/bin/env bash
# The first real result (issue 4): sac vs sac --dr2 on cartpole_swingup at the `small` budget
# (40k env steps = 5k agent steps at action repeat 8, batch 128, 5 evaluation episodes every 4k env steps).
#
#   SEEDS="1 2" scripts/cartpole_small_curve.sh           # train (two 1-thread runs at a time; resumable)
#   scripts/cartpole_small_curve.sh collect               # copy every finished run's CSVs into data/results,
#                                                         # and summarize them
# More threads per run oversubscribe a 2-core machine. `python -m dr2_lite sweep` does the same on submitit.
set -euo pipefail
cd "$(dirname "$0")/.."
SEEDS=${SEEDS:-"1 2"}
OUT=${OUT:-runs/cartpole_small}
DEST=data/results/cartpole_small
PY=.venv/bin/python

if [ "${1:-train}" = train ]; then
  for seed in $SEEDS; do
    for variant in base dr2; do
      flag=$([ "$variant" = dr2 ] && echo --dr2 || true)
      echo "--seed $seed $flag --out $OUT/sac-$variant/seed$seed"
    done
  done | xargs -P 2 -L 1 sh -c "$PY"' -m dr2_lite train --agent sac --task cartpole_swingup \
    --budget small --threads 1 --no-progress "$@" > /dev/null' _
  exit 0
fi

$PY -m dr2_lite summarize "$OUT" --out "$DEST" --copy-runs \
  --title "sac vs sac+DR2, cartpole_swingup, small (40k env steps)"
ls -la "$DEST"
