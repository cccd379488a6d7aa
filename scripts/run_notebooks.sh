#!/usr/bin/env bash
# Execute the notebooks at a budget, outside git, and time each one:
#
#   scripts/run_notebooks.sh small                      # every notebook
#   scripts/run_notebooks.sh small 00_quickstart 03_redundancy_reduction_loss
#
# Executed copies go to runs/notebooks-BUDGET/ (the committed notebooks stay cleared), with
# timing.csv (notebook, budget, exit status, seconds) and summaries.md (what each notebook's summary
# cell printed: the code cell under its "## Summary" heading, else its last cell). One torch thread,
# so that it can share the machine with a sweep.
set -uo pipefail
cd "$(dirname "$0")/.."
BUDGET=${1:?usage: scripts/run_notebooks.sh BUDGET [NOTEBOOK ...]}
shift
OUT=runs/notebooks-$BUDGET
mkdir -p "$OUT"
[ -f "$OUT/timing.csv" ] || echo "notebook,budget,status,seconds" > "$OUT/timing.csv"
if [ $# -gt 0 ]; then names=("$@"); else names=($(cd notebooks && ls [0-9]*.ipynb | sed 's/\.ipynb$//')); fi
for name in "${names[@]}"; do
  start=$(date +%s)
  DR2_BUDGET=$BUDGET MPLBACKEND=Agg OMP_NUM_THREADS=1 .venv/bin/jupyter nbconvert --to notebook --execute \
    --ExecutePreprocessor.timeout=-1 --output-dir "$OUT" "notebooks/$name.ipynb" > "$OUT/$name.log" 2>&1
  status=$?
  echo "$name,$BUDGET,$status,$(( $(date +%s) - start ))" | tee -a "$OUT/timing.csv"
done
.venv/bin/python - "$OUT" <<'EOF'
import sys
from pathlib import Path

import nbformat

out = Path(sys.argv[1])
lines = []
for path in sorted(out.glob("[0-9]*.ipynb")):
    nb = nbformat.read(path, 4)
    # the code cell under the "## Summary" heading (the exercises' solutions come after it), else the last
    after = [i for i, c in enumerate(nb.cells) if c.cell_type == "markdown" and c.source.strip() == "## Summary"]
    code = [c for c in nb.cells[after[0] if after else 0:] if c.cell_type == "code"]
    last = code[0] if after else code[-1]
    text = "".join(o.get("text", "") for o in last.get("outputs", []) if o.get("output_type") == "stream")
    lines += [f"## {path.stem}", "", "```", text.rstrip(), "```", ""]
(out / "summaries.md").write_text("\n".join(lines))
print(f"wrote {out / 'summaries.md'}")
EOF
