"""Issue 53: what validation let through, each case held by a test (docs/reliability.md names them).

- every agent and DR2 config field has its valid range declared beside it (``dr2_lite.ranges``), checked
  whichever way a value arrives (``--set``, ``--dr2-set``, the API, a sweep, a ``config.json`` read back);
- the batch an update samples is the one ``config.json`` records (``--set batch_size`` is refused);
- a folder's checkpoint is resumed only by its own run, with or without ``config.json``;
- non-finite actions stop a run as non-finite losses do, and every recovery message is true for its folder;
- a refused command leaves no folder behind; ``evaluate`` and ``report`` over a tree skip a broken run.

Runs are ci-sized confounder-lab runs (state vectors, no rendering: seconds each), in this process where
a fault has to be injected, through the real CLI where the one-line message is the point.
"""
import dataclasses
import errno
import json
import math
import shutil

import numpy as np
import pandas as pd
import pytest

import dr2_lite as dr2
from dr2_lite.agents import AGENTS
from dr2_lite.agents.sac import SACAgent
from dr2_lite.config import ConfigError, TrainConfig
from dr2_lite.identity import run_differences, run_record
from dr2_lite.plugin import DR2Config
from dr2_lite.ranges import field_rules, is_of_type
from dr2_lite.runfolder import FolderBusy, FolderLock

from .test_cli import cli
from .test_reliability import one_line_error

from dr2_lite import loop, resolve

TASK = "cartpole_swingup-states+noise2"
TINY = dict(budget="ci", task=TASK, env_steps=2000, eval_every=1000, eval_episodes=1, init_agent_steps=100,
            batch_size=16)
LAB = ["train", "--budget", "ci", "--task", TASK, "--env-steps", "2000", "--eval-every", "1000",
       "--batch-size", "16", "--no-progress"]


class Stop(Exception):
    """Raised from ``on_step``: the run stops there, as a killed one would (its last checkpoint kept)."""


def stop_at(step):
    def on_step(env_step):
        if env_step >= step:
            raise Stop(env_step)
    return on_step


# ---------------------------------------------------------------------------- every field's range, declared


CONFIG_CLASSES = list(dict.fromkeys([spec.config for spec in AGENTS.values()] + [DR2Config]))
FIELDS = [(cls, name) for cls in CONFIG_CLASSES for name in field_rules(cls)]


def _bad_values(hint, valid):
    """Values the field must refuse: of another type, not finite, just outside its range."""
    numeric = is_of_type(1, hint) or is_of_type(0.5, hint)
    bad = ["abc"] if numeric else [3] if is_of_type("x", hint) else ["maybe", 2]
    if is_of_type(0.5, hint):
        bad += [math.nan, math.inf, -math.inf]
    if valid is None:
        return bad
    if valid.choices is not None:
        return bad + ["bogus"]
    step = 1 if not is_of_type(0.5, hint) else 0.5
    bad += [x for x in (valid.gt, (valid.ge - step) if valid.ge is not None else None, valid.lt,
                        (valid.le + step) if valid.le is not None else None) if x is not None]
    return bad


def _good_values(cls, name, hint, valid):
    """The default, and every closed bound of the range."""
    good = [getattr(cls(), name)]
    if valid is not None and valid.choices is not None:
        good += list(valid.choices)
    elif valid is not None:
        good += [x for x in (valid.ge, valid.le) if x is not None]
    return good


@pytest.mark.parametrize("cls, name", FIELDS, ids=[f"{c.__name__}.{n}" for c, n in FIELDS])
def test_every_config_field_declares_its_range_and_refuses_values_outside_it(cls, name):
    hint, valid = field_rules(cls)[name]
    if is_of_type(1, hint) or is_of_type(0.5, hint):
        assert valid is not None and valid.choices is None, f"{cls.__name__}.{name}: a number field needs bounded()"
    elif is_of_type("x", hint) and not is_of_type(True, hint):
        assert valid is not None and valid.choices, f"{cls.__name__}.{name}: a str field needs one_of()"
    for value in _bad_values(hint, valid):
        with pytest.raises(ConfigError) as err:
            dataclasses.replace(cls(), **{name: value})
        message = str(err.value)
        assert f"{cls.__name__}.{name}" in message and repr(value) in message and "\n" not in message, message
        if valid is not None and is_of_type(value, hint):
            assert str(valid) in message, message  # the range is named
    for value in _good_values(cls, name, hint, valid):
        built = getattr(dataclasses.replace(cls(), **{name: value}), name)
        assert built == value or (value == "auto" and built in valid.choices), (value, built)  # auto: resolved


def test_cross_field_rules_are_checked_too():
    from dr2_lite.agents.der import DERConfig
    from dr2_lite.agents.svea import SVEAConfig

    with pytest.raises(ConfigError, match="v_min must be below v_max"):
        DERConfig(v_min=5.0, v_max=5.0)
    with pytest.raises(ConfigError, match="must not both be 0"):
        SVEAConfig(svea_alpha=0.0, svea_beta=0.0)


@pytest.mark.parametrize("args, phrases", [
    (["--set", "gamma=2"], ["SACConfig.gamma", "in [0, 1]", "got 2"]),
    (["--set", "hidden_dim=0"], ["SACConfig.hidden_dim", ">= 1", "got 0"]),
    (["--set", "n_step=0"], ["SACConfig.n_step", ">= 1", "got 0"]),
    (["--set", "lr=1e999"], ["SACConfig.lr", "finite", "got inf"]),
    (["--set", "augmentation=bogus"], ["SACConfig.augmentation", "one of 'shift', 'crop', 'none'", "'bogus'"]),
    (["--dr2", "--dr2-set", "lambda_offdiag=-5"], ["DR2Config.lambda_offdiag", ">= 0", "got -5"]),
    (["--dr2", "--dr2-set", "beta_rr=nan"], ["DR2Config.beta_rr", "finite", "got nan"]),
    (["--set", "batch_size=64"], ["--batch-size", "not by --set"]),
])
def test_the_cli_refuses_out_of_range_values_in_one_line_before_any_folder(tmp_path, args, phrases):
    out = tmp_path / "run"
    one_line_error(cli(*LAB, "--out", str(out), *args, check=False), *phrases)
    assert not out.exists()  # nothing written: the corrected command starts in a clean folder


def test_the_api_and_a_sweep_refuse_the_same_values():
    from dr2_lite.sweep_grid import make_grid

    with pytest.raises(ConfigError, match=r"SACConfig.gamma must be a number in \[0, 1\], got 2"):
        dr2.train(**TINY, agent_args={"gamma": 2})
    with pytest.raises(ConfigError, match="TrainConfig.env_steps takes int | None, got '1000'"):
        dr2.train(budget="ci", task=TASK, env_steps="1000")
    with pytest.raises(ConfigError, match="DR2Config.beta_rr must be a finite number"):
        make_grid(["sac"], ["base", "dr2"], [TASK], "1", "ci", overrides={"dr2_args": {"beta_rr": "nan"}})
    with pytest.raises(ConfigError, match="--batch-size"):
        make_grid(["sac"], ["base"], [TASK], "1", "small", overrides={"agent_args": {"batch_size": 64}})


def test_a_config_json_read_back_is_checked_and_named(tmp_path):
    run = tmp_path / "run"
    dr2.train(**{**TINY, "env_steps": 200, "eval_every": 200, "init_agent_steps": 10}, out=run, progress=False)
    record = json.loads((run / "config.json").read_text())
    record["config"]["agent_args"] = {"gamma": 2}
    (run / "config.json").write_text(json.dumps(record))
    with pytest.raises(ConfigError, match=r"run/config.json is not a valid run config \(SACConfig.gamma must be"):
        dr2.load_run(run)


def test_a_nan_in_a_record_is_the_same_value_on_both_sides():
    # NaN is refused at entry; a record that holds one anyway (hand-edited, older code) still equals itself
    cfg = resolve.check_config(TrainConfig(**TINY))
    record = run_record(cfg, resolve.agent_config(cfg.agent, cfg.task, {}, cfg.batch_size))
    record["agent_config"]["lr"] = math.nan
    assert run_differences(json.loads(json.dumps(record)), record) == []
    assert run_differences({**record, "agent_config": {**record["agent_config"], "lr": 1.0}},
                           record) == ["agent_config.lr"]


def test_a_folder_from_before_beta_mode_means_the_absolute_beta_whatever_the_default():
    """A ``config.json`` written before ``beta_mode`` existed ran the absolute ``beta_rr``: since the relative
    beta became the default (issue 55), a run at today's default is another run than that folder's, and the
    absolute-beta run is the same one."""
    cfg = resolve.check_config(TrainConfig(**{**TINY, "variant": "dr2"}))
    record = run_record(cfg, resolve.agent_config(cfg.agent, cfg.task, {}, cfg.batch_size))
    assert record["dr2_config"]["beta_mode"] == "relative"
    old = json.loads(json.dumps(record))
    for key in ("beta_mode", "rr_share", "rr_share_momentum"):  # as a folder from before issue 55 wrote it
        del old["dr2_config"][key]
    assert run_differences(old, record) == ["dr2_config.beta_mode"]
    absolute = {**record, "dr2_config": {**record["dr2_config"], "beta_mode": "absolute"}}
    assert run_differences(old, absolute) == []


# --------------------------------------------------------------------------------- the batch that ran


@pytest.mark.parametrize("budget, batch, agent_args", [("ci", 16, {}), ("full", None, {}), ("ci", 16, {"batch_size": 8})])
def test_config_json_records_the_batch_every_update_sampled(tmp_path, monkeypatch, budget, batch, agent_args):
    """What ``config.json`` records is what ran: the live agent's config, and the batch of every update. A
    second way to set the batch (``--set batch_size``, which the update did not read) is refused instead."""
    from dr2_lite.replay import ReplayBuffer

    sampled, built = [], []
    real_sample, real_make = ReplayBuffer.sample, resolve.make_agent
    monkeypatch.setattr(ReplayBuffer, "sample", lambda self, n, *a, **k: (sampled.append(n), real_sample(self, n, *a, **k))[1])
    monkeypatch.setattr(resolve, "make_agent", lambda *a, **k: built.append(real_make(*a, **k)) or built[-1])
    out = tmp_path / "run"
    try:
        dr2.train(**{**TINY, "budget": budget, "env_steps": 1000, "eval_every": 1000, "batch_size": batch}, out=out,
                  progress=False, agent_args=agent_args)
    except ConfigError as err:
        assert agent_args and "--batch-size" in str(err) and not out.exists()
        return
    assert not agent_args, "--set batch_size was taken"
    record = json.loads((out / "config.json").read_text())
    live = json.loads(json.dumps(dataclasses.asdict(built[0].cfg)))
    assert record["agent_config"] == live  # what config.json says is the config the agent ran with
    assert sampled and set(sampled) == {record["agent_config"]["batch_size"]}
    assert record["agent_config"]["batch_size"] == (batch or AGENTS["sac"].config().batch_size)


# ---------------------------------------------------------------------------- a folder adopting another run


def test_a_checkpoint_is_resumed_only_by_its_own_run_with_or_without_config_json(tmp_path):
    out = tmp_path / "run"
    with pytest.raises(Stop):
        loop.train_loop(TrainConfig(**TINY, seed=1), out, progress=False, on_step=stop_at(1500))
    assert (out / "checkpoint" / "run.json").is_file()
    (out / "config.json").unlink()
    rows = {name: (out / name).read_text() for name in ("eval.csv", "train.csv")}
    for args, differs in ((["--seed", "2"], "seed"), (["--dr2"], "variant"), (["--batch-size", "32"], "batch_size")):
        line = one_line_error(cli(*LAB, "--seed", "1", "--out", str(out), *args, check=False),
                              "checkpoint of a different run", differs)
        assert not (out / "config.json").exists(), line  # nothing written for a command that does not match
        assert {name: (out / name).read_text() for name in rows} == rows
    cli(*LAB, "--seed", "1", "--out", str(out))  # its own command resumes it, and writes config.json again
    assert json.loads((out / "config.json").read_text())["config"]["seed"] == 1
    assert json.loads((out / "status.json").read_text())["finished"]
    assert list(pd.read_csv(out / "eval.csv")["seed"].unique()) == [1]


def test_a_checkpoint_from_before_run_json_without_config_json_is_refused(tmp_path):
    out = tmp_path / "run"
    with pytest.raises(Stop):
        loop.train_loop(TrainConfig(**TINY), out, progress=False, on_step=stop_at(1500))
    (out / "checkpoint" / "run.json").unlink()  # as written before checkpoints recorded their run
    (out / "config.json").unlink()
    one_line_error(cli(*LAB, "--seed", "1", "--out", str(out), check=False), "no config.json", "cannot say")
    assert not (out / "config.json").exists()


# ------------------------------------------------------------------- divergence, and recovery advice that holds


def _nan_after(calls):
    real, count = SACAgent.act, [0]

    def act(self, obs, deterministic=False):  # training's actions only: evaluation's are deterministic
        action = real(self, obs, deterministic)
        count[0] += not deterministic
        return np.full_like(action, np.nan) if count[0] > calls and not deterministic else action
    return act


@pytest.mark.parametrize("after_checkpoint", [False, True])
def test_a_non_finite_action_stops_the_run_with_advice_true_for_its_folder(tmp_path, monkeypatch, after_checkpoint):
    # The policy acts from agent step 100 (env step 800); the first checkpoint is at the episode end at env step
    # 1000 (agent step 125): NaN from the 11th training action is before it, from the 61st after it.
    out = tmp_path / "run"
    monkeypatch.setattr(SACAgent, "act", _nan_after(60 if after_checkpoint else 10))
    with pytest.raises(loop.TrainingDiverged) as err:
        loop.train_loop(TrainConfig(**TINY), out, progress=False)
    message = str(err.value)
    assert "the policy's action became nan" in message and "\n" not in message
    if after_checkpoint:
        assert (out / "checkpoint").is_dir() and "The last good checkpoint" in message and "resumes" in message
    else:
        assert not (out / "checkpoint").exists() and "No checkpoint had been written yet" in message
        assert "starts the run over" in message
        monkeypatch.undo()
        loop.train_loop(TrainConfig(**TINY), out, progress=False)  # ... and so it does
        assert json.loads((out / "status.json").read_text())["finished"]


def test_a_non_finite_loss_before_the_first_checkpoint_says_there_is_none(tmp_path, monkeypatch):
    real = SACAgent.update
    monkeypatch.setattr(SACAgent, "update", lambda self, *a, **k: {**real(self, *a, **k), "critic_loss": math.inf})
    with pytest.raises(loop.TrainingDiverged, match="critic_loss became inf .* No checkpoint had been"):
        loop.train_loop(TrainConfig(**TINY), tmp_path / "run", progress=False)


def test_a_full_disk_at_the_first_checkpoint_says_so_and_the_rerun_starts_over(tmp_path, monkeypatch):
    import shutil as real_shutil

    import dr2_lite.checkpoint as ck

    def torn_save(obj, f):  # what torch.save does when the disk fills mid-write
        f.write(b"\0" * 10)
        raise RuntimeError("[enforce fail at inline_container.cc:626] . unexpected pos 64 vs 10")

    out = tmp_path / "run"
    monkeypatch.setattr(ck.torch, "save", torn_save)
    monkeypatch.setattr(ck.shutil, "disk_usage", lambda path: real_shutil._ntuple_diskusage(10**9, 10**9, 0))
    with pytest.raises(OSError) as err:
        loop.train_loop(TrainConfig(**TINY), out, progress=False)
    assert err.value.errno == errno.ENOSPC and not (out / "checkpoint").exists()
    assert "no checkpoint had been written yet" in str(err.value) and "start the run over" in str(err.value)
    assert "previous checkpoint is kept" not in str(err.value)
    monkeypatch.undo()
    loop.train_loop(TrainConfig(**TINY), out, progress=False)  # space again: the same command starts over
    assert json.loads((out / "status.json").read_text())["finished"]
    assert list(pd.read_csv(out / "eval.csv")["env_step"]) == [0, 1000, 2000]


# --------------------------------------------------------------------- checked before anything is written


def test_a_busy_folder_is_refused_before_anything_is_built(tmp_path, monkeypatch):
    out = tmp_path / "run"
    out.mkdir()

    def no_env(*args, **kwargs):
        raise AssertionError("an env was built before the folder's lock was taken")

    monkeypatch.setattr(loop, "make_env", no_env)
    with FolderLock(out / "run.lock", "training"):
        with pytest.raises(FolderBusy, match="another training process"):
            loop.train_loop(TrainConfig(**TINY), out, progress=False)
    assert [p.name for p in out.iterdir()] == ["run.lock"]


def test_a_start_that_fails_before_writing_leaves_no_folder(tmp_path, monkeypatch):
    def broken_env(*args, **kwargs):
        raise RuntimeError("no renderer here")

    monkeypatch.setattr(loop, "make_env", broken_env)
    with pytest.raises(RuntimeError, match="no renderer"):
        loop.train_loop(TrainConfig(**TINY), tmp_path / "a" / "b" / "run", progress=False)
    assert list(tmp_path.iterdir()) == []  # the folders this call created are gone again


def test_an_agent_on_the_wrong_kind_of_task_is_refused_by_the_config_check():
    from dr2_lite.agents import UnknownAgentError

    with pytest.raises(UnknownAgentError, match=r"\(discrete actions\) but task .*agents for it: sac"):
        resolve.check_config(TrainConfig(agent="der", task=TASK, budget="ci"))



@pytest.mark.parametrize("field, value", [("state_encoder", "dimwise"), ("state_hidden_dim", 64)])
def test_a_lab_only_encoder_setting_on_a_pixel_task_is_refused_not_ignored(field, value):
    """The input-site mask (``state_encoder=dimwise``) exists on the lab's state vectors only: on pixels the
    conv encoder would run and the setting be silently dropped."""
    with pytest.raises(ConfigError, match=rf"{field} set for 'cartpole_swingup', which is read from pixels.*-states"):
        resolve.check_config(TrainConfig(agent="sac", task="cartpole_swingup", budget="ci", agent_args={field: value}))
    resolve.check_config(TrainConfig(agent="sac", task="cartpole_swingup-states+heavy2", budget="ci",
                                     agent_args={field: value}))


# ------------------------------------------------------------------------------------------- the API


def test_the_api_names_what_is_valid():
    from dr2_lite.catalogue import shipped_agent

    with pytest.raises(ConfigError, match="unknown variant 'bogus'; valid variants: base, dr2, dr2_no_rr"):
        shipped_agent("bogus")
    with pytest.raises(ValueError, match="unknown agent 'nope'; valid agents: sac"):
        shipped_agent("dr2", agent="nope")
    with pytest.raises(ConfigError, match="unknown budget 'huge'"):
        shipped_agent("dr2", budget="huge")


# ------------------------------------------------------------------------- a broken run inside a tree


def _break(run):
    record = json.loads((run / "config.json").read_text())
    record["config"]["seed"] = "one"  # a wrong type, as a hand edit leaves it
    (run / "config.json").write_text(json.dumps(record))


def test_evaluate_over_a_tree_skips_a_broken_run_in_one_line(tmp_path):
    tree = tmp_path / "tree"
    cli("train", "--budget", "ci", "--task", "cartpole_swingup", "--env-steps", "200", "--eval-every", "200",
        "--init-agent-steps", "10", "--batch-size", "4", "--shadow-size", "256", "--no-progress",
        "--out", str(tree / "good"))
    shutil.copytree(tree / "good", tree / "broken")
    _break(tree / "broken")
    result = cli("evaluate", str(tree), "--distraction", "clean", "--episodes", "1", "--no-progress", check=False)
    assert result.returncode == 0 and "Traceback" not in result.stderr, result.stderr
    skipped = [line for line in result.stderr.splitlines() if line.startswith("skipped:")]
    assert len(skipped) == 1 and "broken/config.json" in skipped[0] and "TrainConfig.seed" in skipped[0], skipped
    assert (tree / "good" / "distraction_eval.csv").is_file() and not (tree / "broken" / "distraction_eval.csv").exists()


def test_report_over_a_tree_skips_a_broken_run_in_one_line(tmp_path):
    tree = tmp_path / "tree"
    for seed in (1, 2):
        dr2.train(**{**TINY, "env_steps": 200, "eval_every": 200, "init_agent_steps": 10}, seed=seed,
                  out=tree / f"seed{seed}", progress=False)
    _break(tree / "seed2")
    result = cli("report", str(tree), "--reps", "10", "--out", str(tmp_path / "report"), check=False)
    assert result.returncode == 0 and "Traceback" not in result.stderr, result.stderr
    skipped = [line for line in result.stderr.splitlines() if line.startswith("skipped:")]
    assert len(skipped) == 1 and "seed2/config.json" in skipped[0] and "TrainConfig.seed" in skipped[0], skipped
    assert "1 run folder(s)" in (tmp_path / "report" / "report.md").read_text()
