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
from tests.golden_numerics import CASES, RECORDS, RELATIVE, case_id, fingerprint

OWN = RECORDS / f"{cpu_slug()}.json"
RECORDS_FIRST_OWN = sorted(RECORDS.glob("*.json"), key=lambda p: p != OWN)
"""Every record, this CPU kind's first: a case is checked against the first record that holds it."""
AMPLIFIED = {"playvirtual_atari", "playvirtual_atari_cpu"}
"""Agents whose numbers another CPU kind's rounding moves beyond 1e-3 (module docstring)."""
ORIGINAL_AGENTS = {"sac", "curl", "playvirtual", "svea", "der", "drq_eps", "playvirtual_atari",
                   "playvirtual_atari_cpu"}
"""The agents every record holds (both were made with them, at the absolute beta); an agent or a case added
since (the relative beta's, ``RELATIVE``) is recorded on the CPU kinds its author had
(``python -m tests.golden_numerics --add``) and checked elsewhere at 1e-3."""
ADDED_LOG_KEYS = {"dormant_ratio", "beta_rr", "grad_rr", "grad_rest", "grad_rr_share", "grad_cos"}
"""Log keys added after the first records were made, by a change that moved no other number; a record
without one is compared without it (cases recorded since hold it; ``tests/test_plasticity.py`` and
``tests/test_relative_beta.py`` check their values)."""


def test_every_record_covers_every_case_and_is_filed_under_its_cpu():
    assert RECORDS_FIRST_OWN
    ids = {case_id(c) for c in CASES}
    original = {case_id(c) for c in CASES if c[0] in ORIGINAL_AGENTS and not c[1].endswith(RELATIVE)}
    assert len(original) == 36
    held = set()
    for path in RECORDS_FIRST_OWN:
        data = json.loads(path.read_text())
        assert path.stem == cpu_slug(data["cpu"]), path
        assert original <= set(data["cases"]) <= ids, (path, sorted(set(data["cases"]) ^ ids))
        held |= set(data["cases"])
    assert held == ids, f"cases in no record: {sorted(ids - held)} (run python -m tests.golden_numerics --add)"


def record_for(case) -> dict:
    """The first record holding ``case`` (this CPU kind's if it does)."""
    for path in RECORDS_FIRST_OWN:
        data = json.loads(path.read_text())
        if case_id(case) in data["cases"]:
            return data
    raise AssertionError(f"no record holds {case_id(case)}")


def without_added_keys(recorded: dict, now: dict) -> dict:
    """``now`` without the :data:`ADDED_LOG_KEYS` that ``recorded``'s logs lack."""
    logs = [{k: v for k, v in n.items() if k in r or k not in ADDED_LOG_KEYS}
            for r, n in zip(recorded["logs"], now["logs"])] + now["logs"][len(recorded["logs"]):]
    return {**now, "logs": logs}


def differences(recorded, now, path="", rel_tol: float | None = 1e-3, same_cpu: bool = True):
    """Where two fingerprints differ: ``[(path, recorded, now)]``; numbers equal to the last bit when
    ``same_cpu`` (the record's CPU kind is this one), else within ``rel_tol`` (None: any finite number)."""
    if isinstance(recorded, dict) and isinstance(now, dict):
        if set(recorded) != set(now):
            return [(path + " keys", sorted(set(recorded) ^ set(now)), None)]
        return [d for k in recorded for d in differences(recorded[k], now[k], f"{path}/{k}", rel_tol, same_cpu)]
    if isinstance(recorded, list) and isinstance(now, list):
        if len(recorded) != len(now):
            return [(path + " length", len(recorded), len(now))]
        return [d for i, (r, n) in enumerate(zip(recorded, now))
                for d in differences(r, n, f"{path}[{i}]", rel_tol, same_cpu)]
    if same_cpu:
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


def test_an_added_log_key_is_compared_only_where_recorded():
    recorded = {"logs": [{"critic_loss": 1.0}], "state": {}}
    now = {"logs": [{"critic_loss": 1.0, "dormant_ratio": 0.1}], "state": {}}
    assert differences(recorded, without_added_keys(recorded, now)) == []
    other = {"logs": [{"critic_loss": 1.0, "other": 0.1}], "state": {}}
    assert differences(recorded, without_added_keys(recorded, other)) == [("/logs[0] keys", ["other"], None)]
    assert without_added_keys(now, now) == now


@pytest.mark.parametrize("case", CASES, ids=case_id)
def test_numerics_match_the_record(case):
    data = record_for(case)
    recorded = data["cases"][case_id(case)]
    tolerance = None if case[0] in AMPLIFIED else 1e-3
    found = differences(recorded, without_added_keys(recorded, fingerprint(*case)), rel_tol=tolerance,
                        same_cpu=data["cpu"] == cpu_name())
    assert not found, f"{len(found)} numbers differ from the record (made on {data['cpu']}), first: {found[:5]}"
