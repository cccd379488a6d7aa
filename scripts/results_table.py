"""Rewrite the README's results table from the committed runs (``dr2_lite.committed.results_table``).

    .venv/bin/python scripts/results_table.py            # rewrite README.md's table in place
    .venv/bin/python scripts/results_table.py --check    # exit 1 if the README's table is stale

``tests/test_compare.py`` runs the check, so a committed run that changes a row fails the suite until the
table is regenerated.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dr2_lite import committed  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="do not write; exit 1 if the table is stale")
    parser.add_argument("--readme", default=str(ROOT / "README.md"))
    args = parser.parse_args(argv)
    path = Path(args.readme)
    text = path.read_text()
    new = committed.with_results_table(text, committed.results_table())
    if args.check:
        if new != text:
            print(f"{path}: the results table is stale; run python scripts/results_table.py", file=sys.stderr)
            return 1
        return 0
    path.write_text(new)
    print(f"rewrote the results table of {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
