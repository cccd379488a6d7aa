"""Give every committed run under data/results the resolved configs that config.json records since issue 22.

Runs written before then recorded their TrainConfig alone, so a later change of an agent or DR2 default
would silently change what their folders claim. For each such ``config.json`` this script finds the
commit that added it, extracts ``dr2_lite/`` of that commit into a temporary folder, and asks *that*
version for the agent config and DR2 config the run was built with (the defaults of the version that
made it, not today's). It adds them as ``agent_config`` / ``dr2_config`` with a ``provenance`` block that
says they were backfilled, and from which commit. Runs that already hold ``agent_config`` are left alone.

    .venv/bin/python scripts/backfill_run_configs.py [data/results] [--check]

``--check`` writes nothing and exits 1 if a run lacks the blocks or holds other values than its commit gives.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tarfile
import tempfile
from io import BytesIO
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# Run in a fresh interpreter whose sys.path starts at the extracted old package.
PROBE = """
import dataclasses, json, sys
sys.path.insert(0, sys.argv[1])
import dr2_lite
assert dr2_lite.__file__.startswith(sys.argv[1]), dr2_lite.__file__
from dr2_lite.resolve import agent_config
from dr2_lite.plugin import DR2Config
out = []
for cfg in json.loads(sys.stdin.read()):
    acfg = agent_config(cfg["agent"], cfg["task"], cfg.get("agent_args") or {}, cfg.get("batch_size"))
    dr2 = DR2Config.for_variant(cfg["variant"], **(cfg.get("dr2_args") or {}))
    out.append({"agent_config": dataclasses.asdict(acfg), "dr2_config": dataclasses.asdict(dr2) if dr2 else None})
print(json.dumps(out))
"""


def _git(*args: str) -> bytes:
    return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, check=True).stdout


def adding_commit(path: Path) -> str:
    """The commit that first added ``path`` (relative to the repo)."""
    commits = _git("log", "--diff-filter=A", "--format=%H", "--", str(path.relative_to(ROOT))).split()
    if not commits:
        raise SystemExit(f"{path}: not committed; commit the run first")
    return commits[-1].decode()


def resolved_at(commit: str, configs: list[dict]) -> list[dict]:
    """The agent and DR2 configs that ``dr2_lite`` at ``commit`` builds for each TrainConfig dict."""
    with tempfile.TemporaryDirectory() as tmp:
        tarfile.open(fileobj=BytesIO(_git("archive", "--format=tar", commit, "dr2_lite"))).extractall(tmp, filter="data")
        probe = subprocess.run([sys.executable, "-c", PROBE, tmp], input=json.dumps(configs), capture_output=True,
                               text=True)
        if probe.returncode != 0:
            raise SystemExit(f"dr2_lite at {commit[:7]} could not resolve the configs:\n{probe.stderr}")
        return json.loads(probe.stdout)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("root", nargs="?", default=str(ROOT / "data" / "results"))
    parser.add_argument("--check", action="store_true", help="write nothing; exit 1 if a run's blocks are missing or differ")
    args = parser.parse_args(argv)
    paths = sorted(Path(args.root).resolve().rglob("config.json"))
    by_commit: dict[str, list[Path]] = {}
    for path in paths:
        by_commit.setdefault(adding_commit(path), []).append(path)
    bad = 0
    for commit, group in sorted(by_commit.items()):
        records = [json.loads(p.read_text()) for p in group]
        resolved = resolved_at(commit, [r["config"] for r in records])
        for path, record, blocks in zip(group, records, resolved):
            if "agent_config" in record:
                same = {k: record[k] for k in blocks} == blocks
                bad += not same
                print(f"{'ok' if same else 'DIFFERS'}  {path.relative_to(ROOT)}")
                continue
            if args.check:
                bad += 1
                print(f"MISSING  {path.relative_to(ROOT)}")
                continue
            record.update(blocks)
            record["provenance"] = {"backfilled": f"agent_config and dr2_config resolved by dr2_lite at {commit[:7]}, "
                                                  f"the commit that added this run (scripts/backfill_run_configs.py); "
                                                  f"the machine that ran it was not recorded",
                                    "defaults_of_commit": commit}
            path.write_text(json.dumps(record, indent=2) + "\n")
            print(f"added    {path.relative_to(ROOT)} (defaults of {commit[:7]})")
    return int(bad > 0)


if __name__ == "__main__":
    sys.exit(main())
