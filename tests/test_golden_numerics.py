"""Numerics unchanged: every agent x DR2 variant computes what it computed when the record was made
(``tests/golden_numerics.py``; re-record only for a change meant to alter the numbers, and say so in the
commit).

Records are kept per CPU kind (``tests/data/golden_numerics/<cpu slug>.json``). On a kind that has one, every
number must be equal to the last bit. On a kind without one, torch's kernels round differently, so numbers
are compared with the first record at 1e-3 relative (a real change, say a reordered random draw or a dropped
term, moves them by far more), except in :data:`AMPLIFIED`, where that is not a test: PlayVirtual on Atari
rolls its transition model K steps forward and back through normalisation layers and clips a gradient of
norm ~100-250 to 10, so that the rounding of one kind moves the full ``playvirtual_atari``'s (K=9) first
update's ``grad_norm`` and ``vc_loss`` by up to 2 % and its parameter sums after three Adam steps by up to 5x,
and ``playvirtual_atari_cpu``'s (K=5) numbers by up to 2.5 %, between
the AMD EPYC Zen 4 (AVX-512) and an AVX2-only EPYC, with the same code (the Zen 4 record was made at 92852a1
and matched bit for bit up to 534b6d1; the AVX2 one was made from 534b6d1). Those cases are checked there for their structure (every key, every length) and for finite numbers.
"""
import json
import math

import pytest

from dr2_lite.runfolder import cpu_name, cpu_slug
from tests.golden_numerics import CASES, RECORDS, case_id, fingerprint

OWN = RECORDS / f"{cpu_slug()}.json"
RECORDED = json.loads((OWN if OWN.exists() else sorted(RECORDS.glob("*.json"))[0]).read_text())
SAME_CPU = RECORDED["cpu"] == cpu_name()
AMPLIFIED = {"playvirtual_atari", "playvirtual_atari_cpu"}
"""Agents whose numbers another CPU kind's rounding moves beyond 1e-3 (module docstring)."""


def test_every_record_covers_every_case_and_is_filed_under_its_cpu():
    records = sorted(RECORDS.glob("*.json"))
    assert records
    for path in records:
        data = json.loads(path.read_text())
        assert path.stem == cpu_slug(data["cpu"]), path
        assert sorted(data["cases"]) == sorted(case_id(c) for c in CASES) and len(CASES) == 36, path


def differences(recorded, now, path="", rel_tol: float | None = 1e-3):
    """Where two fingerprints differ: ``[(path, recorded, now)]``; numbers equal to the last bit on the
    recording CPU kind, else within ``rel_tol`` (None: any finite number)."""
    if isinstance(recorded, dict) and isinstance(now, dict):
        if set(recorded) != set(now):
            return [(path + " keys", sorted(set(recorded) ^ set(now)), None)]
        return [d for k in recorded for d in differences(recorded[k], now[k], f"{path}/{k}", rel_tol)]
    if isinstance(recorded, list) and isinstance(now, list):
        if len(recorded) != len(now):
            return [(path + " length", len(recorded), len(now))]
        return [d for i, (r, n) in enumerate(zip(recorded, now)) for d in differences(r, n, f"{path}[{i}]", rel_tol)]
    if SAME_CPU:
        same = recorded == now
    elif rel_tol is None:
        same = math.isfinite(now)
    else:
        same = math.isclose(recorded, now, rel_tol=rel_tol, abs_tol=1e-6)
    return [] if same else [(path, recorded, now)]


def test_a_changed_number_is_found():
    recorded = {"logs": [{"critic_loss": 1.0}], "state": {"w": [2.0, 4.0]}}
    assert differences(recorded, recorded) == []
    moved = {"logs": [{"critic_loss": 1.0}], "state": {"w": [2.0, 4.01]}}
    assert differences(recorded, moved) == [("/state/w[1]", 4.0, 4.01)]
    assert differences(recorded, {"logs": [{}], "state": {"w": [2.0, 4.0]}}) == [("/logs[0] keys", ["critic_loss"], None)]


@pytest.mark.parametrize("case", CASES, ids=case_id)
def test_numerics_match_the_record(case):
    tolerance = None if case[0] in AMPLIFIED else 1e-3
    found = differences(RECORDED["cases"][case_id(case)], fingerprint(*case), rel_tol=tolerance)
    assert not found, f"{len(found)} numbers differ from the record (made on {RECORDED['cpu']}), first: {found[:5]}"
