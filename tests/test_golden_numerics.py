"""Numerics unchanged: every agent x DR2 variant computes what it computed when the record was made
(``tests/golden_numerics.py``; re-record only for a change meant to alter the numbers, and say so in the
commit). On the CPU kind that made the record every number must be equal to the last bit; on another kind
torch's kernels round differently, so numbers must agree to 1e-3 relative (a real change, say a reordered
random draw or a dropped term, moves them by far more)."""
import json
import math

import pytest

from dr2_lite.runfolder import cpu_name
from tests.golden_numerics import CASES, RECORD, case_id, fingerprint

RECORDED = json.loads(RECORD.read_text())
SAME_CPU = RECORDED["cpu"] == cpu_name()


def test_the_record_covers_every_case():
    assert sorted(RECORDED["cases"]) == sorted(case_id(c) for c in CASES) and len(CASES) == 36


def differences(recorded, now, path=""):
    """Where two fingerprints differ: ``[(path, recorded, now)]``."""
    if isinstance(recorded, dict) and isinstance(now, dict):
        if set(recorded) != set(now):
            return [(path + " keys", sorted(set(recorded) ^ set(now)), None)]
        return [d for k in recorded for d in differences(recorded[k], now[k], f"{path}/{k}")]
    if isinstance(recorded, list) and isinstance(now, list):
        if len(recorded) != len(now):
            return [(path + " length", len(recorded), len(now))]
        return [d for i, (r, n) in enumerate(zip(recorded, now)) for d in differences(r, n, f"{path}[{i}]")]
    same = recorded == now if SAME_CPU else math.isclose(recorded, now, rel_tol=1e-3, abs_tol=1e-6)
    return [] if same else [(path, recorded, now)]


@pytest.mark.parametrize("case", CASES, ids=case_id)
def test_numerics_match_the_record(case):
    found = differences(RECORDED["cases"][case_id(case)], fingerprint(*case))
    assert not found, f"{len(found)} numbers differ from the record (made on {RECORDED['cpu']}), first: {found[:5]}"
