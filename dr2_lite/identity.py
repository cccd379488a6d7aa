"""Which run a folder holds, and whether this command may resume it: what ``config.json`` records
(:func:`run_record`), what a checkpoint records (:func:`run_identity`, ``checkpoint/run.json``), how two
records differ (:func:`run_differences`), and the refusals the loop makes before it touches a folder
(:func:`check_same_run`, :func:`check_checkpoint_run`, :func:`rows_without_checkpoint`), each a
:class:`RunConflict` or a message naming what to do instead.
"""
from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

from .version import __version__
from .agents import agent_spec
from .checkpoint import checkpoint_run
from .config import HOW_NOT_WHICH, TrainConfig
from .dr2_config import DR2Config
from .results import CsvLog
from .runfolder import provenance


class RunConflict(ValueError):
    """The output folder holds a different run."""


# TrainConfig fields added after runs were written: an older config.json lacks them and means the default.
_ADDED_FIELDS = {"render_shadow_size": None}

# DR2Config fields added after runs were written whose meaning in an older config.json is fixed whatever
# the default becomes: before ``beta_mode`` existed every run's RR weight was the absolute ``beta_rr``.
DR2_FIELDS_BEFORE = {"beta_mode": "absolute"}


def _comparable(cfg: dict) -> dict:
    return {**_ADDED_FIELDS, **{k: v for k, v in cfg.items() if k not in HOW_NOT_WHICH}}


def run_record(cfg: TrainConfig, acfg) -> dict:
    """What ``config.json`` holds for the resolved run ``cfg`` with agent config ``acfg``: the TrainConfig
    (``config``), every agent and DR2 hyper-parameter in force (``agent_config``, ``dr2_config``: None
    for the base), and the code and machine that started it (``provenance``)."""
    dr2 = DR2Config.for_variant(cfg.variant, **cfg.dr2_args)
    resolved = json.loads(json.dumps({"agent_config": dataclasses.asdict(acfg),
                                      "dr2_config": dataclasses.asdict(dr2) if dr2 else None}))
    return {"dr2_lite": __version__, "config": cfg.to_dict(), **resolved, "provenance": provenance(__version__)}


def _same(a, b) -> bool:
    """``a == b``, NaN equal to NaN (at any depth): a value recorded as NaN is the same value again."""
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return a == b


def _differences(theirs: dict, mine: dict, prefix: str = "") -> list[str]:
    return [prefix + k for k in sorted(set(theirs) | set(mine)) if not _same(theirs.get(k), mine.get(k))]


def _block_defaults(record: dict) -> dict:
    """What a field of the record's agent config or of DR2's config that an older run folder lacks meant
    there: its default, or for DR2's :data:`DR2_FIELDS_BEFORE` the value it had before it existed."""
    return json.loads(json.dumps({"agent_config": dataclasses.asdict(agent_spec(record["config"]["agent"]).config()),
                                  "dr2_config": {**dataclasses.asdict(DR2Config()), **DR2_FIELDS_BEFORE}}))


def run_identity(record: dict) -> dict:
    """Which run ``record`` (:func:`run_record`) is, without the machine: what a checkpoint records
    (``checkpoint/run.json``) so that only this run's command resumes it."""
    return {k: record[k] for k in ("config", "agent_config", "dr2_config")}


def run_differences(theirs: dict, record: dict) -> list[str]:
    """The fields in which the run described by ``theirs`` (a ``config.json`` or a checkpoint's
    ``run.json``) differs from ``record``'s (:func:`run_record`), empty if it is the same run; those not
    part of a run's identity (:data:`~dr2_lite.config.HOW_NOT_WHICH`) are left out. KeyError, TypeError or
    AttributeError if ``theirs`` is not a run's record."""
    diff = _differences(_comparable(theirs["config"]), _comparable(record["config"]))
    defaults = _block_defaults(record)
    for block in ("agent_config", "dr2_config"):
        if block in theirs and not _same(theirs[block], record[block]):
            mine = record[block]
            if theirs[block] is not None and mine is not None:  # fields added since, at their defaults
                mine = {k: v for k, v in mine.items() if k in theirs[block] or v != defaults[block].get(k, v)}
            sub = _differences(theirs[block] or {}, mine or {}, f"{block}.")
            if not sub and (theirs[block] is None) != (mine is None):  # DR2 on one side only
                sub = [block]
            diff += sub
    return diff


def check_same_run(out: Path, record: dict) -> None:
    """Refuse (:class:`RunConflict`) when ``out/config.json`` describes another run than ``record``
    (:func:`run_record`): another TrainConfig, or the same one under other agent or DR2 settings (a default
    changed since the folder was written). A ``config.json`` written before the resolved configs were
    recorded is compared on its TrainConfig alone; a field added to a config since is compared only when
    this run sets it to something other than its default."""
    path = out / "config.json"
    try:
        diff = run_differences(json.loads(path.read_text()), record)
    except (ValueError, KeyError, TypeError, AttributeError) as err:
        raise RunConflict(f"{path} is not a dr2_lite run config ({type(err).__name__}: {err}); "
                          f"choose another --out") from err
    if diff:
        raise RunConflict(f"{out} holds a different run (differs in: {', '.join(diff)}); "
                          f"choose another --out, or move that folder away")


def check_checkpoint_run(out: Path, ckpt: Path, record: dict) -> None:
    """Refuse (:class:`RunConflict`) to resume checkpoint ``ckpt`` of folder ``out`` with the run ``record``
    unless the checkpoint records this very run (``run.json``), whether or not ``config.json`` is there; a
    checkpoint from before checkpoints recorded their run is taken on ``config.json``'s word, and refused
    without one (which run it is cannot be told)."""
    theirs = checkpoint_run(ckpt)
    if theirs is None:
        if not (out / "config.json").exists():
            raise RunConflict(f"{out} holds a checkpoint but no config.json, and the checkpoint (written before "
                              f"checkpoints recorded their run) cannot say which run it is: restore config.json, "
                              f"or move the folder away (e.g. mv {out} {out}.old) or choose another --out")
        return
    try:
        diff = run_differences(theirs, record)
    except (KeyError, TypeError, AttributeError) as err:
        raise RunConflict(f"{ckpt / 'run.json'} is not a dr2_lite run record ({type(err).__name__}: {err}); "
                          f"move the folder away or choose another --out") from err
    if diff:
        raise RunConflict(f"{out} holds the checkpoint of a different run (differs in: {', '.join(diff)}); "
                          f"choose another --out, or move that folder away")


def rows_without_checkpoint(out: Path, cfg: TrainConfig) -> str | None:
    """Why ``out`` cannot start from zero although it has no checkpoint, or None if it can.

    A run writes rows before its first checkpoint (at the first episode end at or after its checkpoint
    interval) only up to that point, that episode's own ``train.csv`` row included (a checkpoint that failed
    there, on a full disk, leaves it), and a rerun writes the same rows again. Rows past it belong to a
    checkpoint that is gone (deleted, or the folder copied without it): starting over would delete them."""
    late, every = [], checkpoint_every(cfg)

    def steps(name: str) -> list[int]:
        return [int(float(r["env_step"])) for r in CsvLog(out / name).rows() if r.get("env_step", "") != ""]

    train_steps, eval_steps = steps("train.csv"), steps("eval.csv")
    ends = sorted(s for s in train_steps if s >= every)  # episode ends at or past the first checkpoint's step
    if len(ends) > 1:
        late.append(f"train.csv has {len(train_steps)} rows up to env step {max(train_steps)}")
    # evaluations made by the first checkpoint: up to its episode end if that is logged, else those due by then
    limit = ends[0] if ends else -(-every // cfg.eval_every) * cfg.eval_every
    if eval_steps and max(eval_steps) > limit:
        late.insert(0, f"eval.csv has {len(eval_steps)} rows up to env step {max(eval_steps)}")
    if not late:
        return None
    return (f"{out} holds rows of a run but no checkpoint to resume them from ({'; '.join(late)}); starting "
            f"over would delete them. Move the folder away (e.g. mv {out} {out}.old) or choose another --out")


def checkpoint_every(cfg: TrainConfig) -> int:
    """Env steps between checkpoints of resolved ``cfg``: ``checkpoint_every``, else ``eval_every``."""
    return cfg.checkpoint_every or cfg.eval_every
