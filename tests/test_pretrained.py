"""Shipped agents (``data/agents``): the loader's one-line errors, a ci run exported, shipped, loaded and
replayed end to end, and every committed agent replaying the final evaluation recorded when it was shipped.

Tolerances of the replays (first 2 episodes of the run's final evaluation, same eval env and seeds):

- fp16 policy against the fp16 returns recorded at shipping, on the CPU kind that recorded them (its
  ``final_evaluation.cpu``, else the run's ``status.json``): ``REPLAY_ATOL`` = 0.01 return per episode, with
  the shipping thread count. There the replay is exact; the slack is 1e-5 of the 0-1000 return range.
- the same on another CPU kind: ``FP16_ATOL`` (below). Another vector unit sums floats in another order, and
  1000 steps of a swing-up carry the rounding into the trajectory: on the AMD EPYC (AVX2) of 2026-12-17 the
  two shipped agents' Intel-recorded (AVX-512) episodes replayed 0.8-23.3 return apart.
- fp16 policy against the fp32 checkpoint's returns: ``FP16_ATOL`` = 50 per episode, 5 % of the return
  range. fp16 keeps ~3 significant digits of each weight, so actions move by ~1e-3 and a swing-up can
  be a step early or late; on a `small` sac checkpoint at 16k env steps the 5 episodes differed by at
  most 1.0 (``docs/implementation-details.md``). A policy off by more is not the agent it claims to be.
"""
import dataclasses
import json
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from dr2_lite import catalogue, cli, experiments, pretrained, ship
from dr2_lite.config import TrainConfig
from dr2_lite.catalogue import shipped_agent
from dr2_lite.pretrained import KEEP, PolicyFileError, load_policy
from dr2_lite.runfolder import cpu_name
from dr2_lite.loop import train_loop
from dr2_lite.plugin import DR2Config
from dr2_lite.resolve import check_config

REPLAY_EPISODES, REPLAY_ATOL, FP16_ATOL = 2, 0.01, 50.0


def one_line(err) -> str:
    text = str(err.value)
    shown = err.value.__cause__ or (None if err.value.__suppress_context__ else err.value.__context__)
    assert "\n" not in text and shown is None, text  # no library traceback printed above it
    return text


@pytest.fixture(scope="module")
def policy_file(tmp_path_factory):
    """An untrained sac policy file in export_policy's format at the shipped seed (no training: the loader's checks only)."""
    cfg = TrainConfig(budget="small", seed=catalogue.SHIPPED_SEED, threads=1).resolved()  # the shipped seed
    agent, _ = pretrained._build(cfg)
    path = tmp_path_factory.mktemp("policy") / "policy.pt"
    state = {k: v.half() for k, v in agent.state_dict().items() if k.startswith(KEEP)}
    torch.save({"config": cfg.to_dict(), "state": state}, path)
    return path


def save(path, blob):
    torch.save(blob, path)
    return path


def test_a_policy_file_loads(policy_file):
    agent = load_policy(policy_file)
    assert agent.train_config.variant == "base" and not agent.training and agent.provenance == {}
    assert agent.policy_has_projector is False  # a file written without one (as those shipped before it) loads


@pytest.mark.parametrize("damage", ["truncated", "garbage", "empty"])
def test_an_unreadable_policy_file_is_one_line_naming_it(policy_file, tmp_path, damage):
    data = policy_file.read_bytes()
    broken = tmp_path / "policy.pt"
    broken.write_bytes({"truncated": data[: len(data) // 2], "garbage": b"not a torch file" * 64, "empty": b""}[damage])
    with pytest.raises(PolicyFileError) as err:
        load_policy(broken)
    assert one_line(err).startswith(f"{broken} is not a readable policy file (")


def test_a_policy_that_does_not_fit_its_agent_is_one_line(policy_file, tmp_path):
    blob = torch.load(policy_file, weights_only=True)
    state, cfg = blob["state"], blob["config"]
    wrong_keys = {**{k: v for k, v in state.items() if not k.startswith("actor.")}, "bogus.weight": torch.zeros(1)}
    with pytest.raises(PolicyFileError) as err:
        load_policy(save(tmp_path / "keys.pt", {"config": cfg, "state": wrong_keys}))
    assert "does not match agent 'sac'/'base': missing ['actor." in one_line(err) and "'bogus.weight'" in str(err.value)
    first = next(iter(state))
    with pytest.raises(PolicyFileError) as err:
        load_policy(save(tmp_path / "shape.pt", {"config": cfg, "state": {**state, first: torch.zeros(3, 3)}}))
    assert one_line(err).startswith(f"{tmp_path / 'shape.pt'} does not match agent 'sac'/'base' (RuntimeError")
    with pytest.raises(PolicyFileError) as err:  # a DR2 config over a base agent's weights: no mask
        load_policy(save(tmp_path / "dr2.pt", {"config": {**cfg, "variant": "dr2"}, "state": state}))
    assert "missing ['dr2.mask.logits']" in one_line(err)
    with pytest.raises(PolicyFileError) as err:  # a training checkpoint is not a policy file
        load_policy(save(tmp_path / "agent.pt", {"agent": state, "optimizers": {}}))
    assert ("not a policy file of export_policy (wanted keys config and state, found ['agent', 'optimizers'])"
            in one_line(err))
    with pytest.raises(PolicyFileError) as err:
        load_policy(save(tmp_path / "cfg.pt", {"config": {**cfg, "colour": "red"}, "state": state}))
    assert "holds a config no agent can be built from (ConfigError: unknown config keys: colour)" in one_line(err)


SMALL_DR2 = ("python -m dr2_lite train --agent sac --dr2 --task cartpole_swingup --seed 10 --budget small --threads 1 "
             "--out runs/trained/small/sac-dr2/cartpole_swingup/seed10")  # the shipped seed, catalogue.SHIPPED_SEED
SHIP_DR2 = "python scripts/ship_agents.py runs/trained/small/sac-dr2/cartpole_swingup/seed10"


def test_a_missing_shipped_agent_names_the_file_and_the_commands_that_make_it(tmp_path):
    with pytest.raises(FileNotFoundError) as err:
        shipped_agent("dr2", root=tmp_path)
    text = str(err.value)
    assert "\n" not in text
    assert f"policy.pt, policy.pt.json, eval.csv, train.csv, config.json not found in {tmp_path}/sac-dr2" in text
    assert f"`{SMALL_DR2}`, then `{SHIP_DR2}`" in text


def fake_shipped(policy_file, root, variant="base", **provenance):
    folder = catalogue.shipped_dir(variant, root=root)
    folder.mkdir(parents=True)
    shutil.copy(policy_file, folder / "policy.pt")
    cfg = torch.load(policy_file, weights_only=True)["config"]
    meta = {"config": cfg, "policy_sha256": pretrained.file_sha256(policy_file), "command": "TRAIN-CMD",
            "ship_command": "SHIP-CMD", **provenance}
    (folder / "policy.pt.json").write_text(json.dumps(meta))
    for name in ("eval.csv", "train.csv", "config.json"):
        (folder / name).write_text("")
    return folder


def test_a_shipped_file_that_does_not_match_its_provenance_is_one_line_with_the_commands(policy_file, tmp_path):
    folder = fake_shipped(policy_file, tmp_path)
    agent = shipped_agent("base", root=tmp_path)
    assert agent.run_dir == folder and agent.provenance["command"] == "TRAIN-CMD"
    data = (folder / "policy.pt").read_bytes()
    (folder / "policy.pt").write_bytes(data[: len(data) // 2])
    with pytest.raises(PolicyFileError) as err:
        shipped_agent("base", root=tmp_path)
    assert one_line(err) == (f"{folder / 'policy.pt'} is not the file its provenance policy.pt.json recorded "
                             f"(sha256 differs); recreate it (from the repo root): `TRAIN-CMD`, then `SHIP-CMD`")
    meta = json.loads((folder / "policy.pt.json").read_text())
    meta["policy_sha256"] = pretrained.file_sha256(folder / "policy.pt")
    (folder / "policy.pt.json").write_text(json.dumps(meta))
    with pytest.raises(PolicyFileError) as err:  # the truncated file, now with its own sha256
        shipped_agent("base", root=tmp_path)
    assert one_line(err).startswith(f"{folder / 'policy.pt'} is not a readable policy file (")
    (folder / "policy.pt.json").write_text("{not json")
    with pytest.raises(PolicyFileError) as err:
        shipped_agent("base", root=tmp_path)
    assert one_line(err).startswith(f"{folder / 'policy.pt.json'} is not a readable provenance file (")
    assert "`python -m dr2_lite train --agent sac --task cartpole_swingup --seed 10 --budget small" in str(err.value)


def test_a_shipped_agent_in_another_runs_folder_is_refused(policy_file, tmp_path):
    folder = fake_shipped(policy_file, tmp_path, variant="dr2")  # a base policy in sac-dr2/
    with pytest.raises(PolicyFileError) as err:
        shipped_agent("dr2", root=tmp_path)
    assert f"{folder / 'policy.pt.json'} describes another run: variant 'base' (wanted 'dr2')" in one_line(err)


@pytest.mark.parametrize("cfg", [
    TrainConfig(variant="dr2", budget="small", threads=1),
    TrainConfig(agent="curl", variant="dr2_no_rr", task="finger_spin", seed=3, budget="ci", env_steps=1000,
                eval_episodes=2, agent_args={"lr": 5e-4, "tanh_feature": False}, dr2_args={"meta_every": 4},
                render_shadow_size=256),
])
def test_the_recorded_train_command_parses_back_to_the_run(cfg):
    words = shlex.split(catalogue.train_command(cfg, "runs/x"))
    assert words[:3] == ["python", "-m", "dr2_lite"]
    args = cli.build_parser().parse_args(words[3:])
    assert args.out == "runs/x" and check_config(cli._train_config(args)) == check_config(cfg)


def test_notebooks_train_where_nothing_is_shipped(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(catalogue, "AGENTS_DIR", tmp_path)
    assert not experiments.use_shipped("ci") and not experiments.use_shipped("small", train=True)
    assert capsys.readouterr().err == ""
    assert not experiments.use_shipped("small")
    note = capsys.readouterr().err
    assert f"{tmp_path}/sac-base/cartpole_swingup/seed{catalogue.SHIPPED_SEED}/policy.pt" in note and "trained here" in note


# ------------------------------------------------------------------ replaying a final evaluation
def check_replay(agent) -> None:
    """``agent`` (shipped) replays the first episodes of the final evaluation its provenance recorded: exactly
    on the CPU kind that recorded it, within ``FP16_ATOL`` on another (module docstring)."""
    ev = agent.provenance["final_evaluation"]
    status = json.loads((Path(agent.run_dir) / "status.json").read_text())
    same_cpu = ev.get("cpu", status["provenance"].get("cpu")) == cpu_name()
    threads = torch.get_num_threads()
    torch.set_num_threads(agent.provenance.get("threads", threads))
    try:
        replay = ship.final_evaluation(agent, agent.train_config, ev["env_step"], episodes=REPLAY_EPISODES)
    finally:
        torch.set_num_threads(threads)
    np.testing.assert_allclose(replay, ev["fp16_returns"][:REPLAY_EPISODES], rtol=0,
                               atol=REPLAY_ATOL if same_cpu else FP16_ATOL)
    np.testing.assert_allclose(replay, ev["fp32_returns"][:REPLAY_EPISODES], rtol=0, atol=FP16_ATOL)


@pytest.fixture(scope="module")
def ci_run(tmp_path_factory):
    """A throwaway sac+DR2 run: ci budget, 1000 env steps, 2 episodes per evaluation (at 0 and 1000), rendered
    with a 256 shadow map (twice as fast; training and every evaluation alike, so the replays still hold)."""
    cfg = TrainConfig(agent="sac", variant="dr2", budget="ci", env_steps=1000, eval_every=1000, eval_episodes=2,
                      threads=1, render_shadow_size=256)
    return train_loop(cfg, tmp_path_factory.mktemp("runs") / "sac-dr2", progress=False)


def test_a_ci_run_ships_loads_and_replays_its_final_evaluation(ci_run, tmp_path):
    root = tmp_path / "agents"
    dest = ship.ship_run(ci_run, root, log=lambda *a: None)
    assert dest == root / "sac-dr2" / "cartpole_swingup" / "seed1"
    assert sorted(p.name for p in dest.iterdir()) == sorted(["policy.pt", "policy.pt.json", "eval.csv", "train.csv",
                                                             "config.json", "status.json", "mask.csv"])
    meta = json.loads((dest / "policy.pt.json").read_text())
    ev, last = meta["final_evaluation"], (ci_run / "eval.csv").read_text().splitlines()[-1].split(",")
    assert ev["env_step"] == 1000 and ev["seed"] == 100_000 + 1000 and len(ev["fp32_returns"]) == 2
    assert ev["fp32_mean"] == pytest.approx(float(last[5]), rel=ship.FP32_RTOL) == ev["eval_csv_mean"]
    assert meta["command"] == ("python -m dr2_lite train --agent sac --dr2 --task cartpole_swingup --seed 1 "
                               "--budget ci --env-steps 1000 --eval-episodes 2 --threads 1 --shadow-size 256 "
                               "--out runs/trained/ci/sac-dr2/cartpole_swingup/seed1")
    readme = (root / "README.md").read_text()
    row = next(line for line in readme.splitlines() if line.startswith("| `sac-dr2/cartpole_swingup/seed1/`"))
    assert f"`{meta['command']}`" in row and f"{ev['eval_csv_mean']:.1f} (mean of 2 episodes)" in row
    assert f"{meta['policy_bytes'] / 2**20:.2f} MiB" in row
    agent = shipped_agent("dr2", seed=1, budget="ci", root=root)  # the ci run's seed
    assert agent.run_dir == dest and agent.train_config.budget == "ci"
    # the online projector travels with the policy (notebook 01's h vs z), fp16-rounded; its target does not
    trained = torch.load(ci_run / "checkpoint" / "agent.pt", map_location="cpu", weights_only=True)["agent"]
    stored = torch.load(dest / "policy.pt", map_location="cpu", weights_only=True)["state"]
    projector = [k for k in trained if k.startswith("dr2.projector.")]
    assert projector and set(projector) <= set(stored) and not any(k.startswith("dr2.target_projector.") for k in stored)
    for k in projector:
        torch.testing.assert_close(agent.state_dict()[k], trained[k].half().float())
    assert agent.policy_has_projector and "projector" in meta["stored"]
    check_replay(agent)


def test_a_run_that_does_not_reproduce_or_did_not_finish_is_not_shipped(ci_run, tmp_path, monkeypatch):
    root = tmp_path / "agents"
    recorded = float((ci_run / "eval.csv").read_text().splitlines()[-1].split(",")[5])
    monkeypatch.setattr(ship, "final_evaluation", lambda *a, **k: np.array([recorded, recorded + 1e-3]))
    with pytest.raises(ship.ShipError, match="not shipped"):
        ship.ship_run(ci_run, root, log=lambda *a: None)
    assert not root.exists()
    unfinished = tmp_path / "unfinished"
    shutil.copytree(ci_run, unfinished)
    (unfinished / "status.json").unlink()
    with pytest.raises(ship.ShipError, match="not a finished run"):
        ship.ship_run(unfinished, root, log=lambda *a: None)
    assert not root.exists()


SHIPPED = catalogue.shipped_table()


@pytest.mark.parametrize("folder", list(SHIPPED["folder"]) or [
    pytest.param(None, marks=pytest.mark.skip(reason="data/agents holds no shipped agent yet: train the runs, then "
                                                     "`python scripts/ship_agents.py RUN_DIR...`"))])
def test_each_shipped_agent_replays_its_recorded_final_evaluation(folder):
    row = SHIPPED[SHIPPED["folder"] == folder].iloc[0]
    agent = shipped_agent(row.variant, row.task, int(row.seed), row.agent, row.budget)
    assert agent.provenance["final_evaluation"]["fp32_mean"] == pytest.approx(row.final_return, rel=ship.FP32_RTOL)
    check_replay(agent)


@pytest.mark.parametrize("folder", list(SHIPPED["folder"]) or [
    pytest.param(None, marks=pytest.mark.skip(reason="data/agents holds no shipped agent yet"))])
def test_each_shipped_agents_command_trains_its_dr2_settings_under_todays_defaults(folder):
    """The recorded ``train`` line makes the shipped run today, not just when it was trained: a DR2 default
    changed since (the relative beta, issue 55) must be spelt out in the command (``--dr2-set``)."""
    words = shlex.split(SHIPPED[SHIPPED["folder"] == folder].iloc[0].command)
    cfg = check_config(cli._train_config(cli.build_parser().parse_args(words[3:])))
    dr2 = DR2Config.for_variant(cfg.variant, **cfg.dr2_args)
    recorded = json.loads((catalogue.AGENTS_DIR / folder / "config.json").read_text())["dr2_config"]
    assert (dataclasses.asdict(dr2) if dr2 else None) == recorded


@pytest.mark.skipif(not {"base", "dr2"} <= set(SHIPPED["variant"]), reason="sac and sac+DR2 are not shipped yet")
def test_notebooks_load_the_shipped_agents_at_small_without_training():
    assert experiments.use_shipped("small")
    agents = experiments.trained_agents("small")
    assert {v: a.run_dir for v, a in agents.items()} == {v: catalogue.shipped_dir(v) for v in ("base", "dr2")}


def test_a_changed_knob_trains_into_its_own_folder(tmp_path):
    """Notebook 05's DR2_ARGS: the default run and a run with another beta_rr live side by side (no
    RunConflict), the recorded configs say what each used, and a shipped agent is never taken for them."""
    assert experiments.run_label("dr2") == "sac-dr2"
    assert experiments.run_label("dr2", {"beta_rr": 0.5}, {"env_steps": 200}) == "sac-dr2@beta_rr=0.5,env_steps=200"
    assert experiments.run_label("base", {"beta_rr": 0.5}) == "sac-base"  # the base has no DR2 knob
    tiny = dict(env_steps=80, eval_every=80, eval_episodes=1, init_agent_steps=4, batch_size=4)
    runs = {}
    for beta in (None, 0.5):
        agent = experiments.trained_agents("small", variants=("dr2",), runs=tmp_path, seed=2,
                                           dr2_args=None if beta is None else {"beta_rr": beta}, **tiny)["dr2"]
        runs[beta] = agent.run_dir
        assert agent.train_config.dr2_args == ({} if beta is None else {"beta_rr": 0.5})
        assert agent.train_config.seed == 2 and not agent.shipped
    assert runs[None] != runs[0.5] and runs[0.5].parent.parent.name == "sac-dr2@batch_size=4,beta_rr=0.5," \
        "env_steps=80,eval_episodes=1,eval_every=80,init_agent_steps=4"
    with pytest.raises(ValueError, match="not a TrainConfig field trained_agents can change: lr, variant"):
        experiments.trained_agents("ci", runs=tmp_path, lr=1e-3, variant="dr2")


def test_a_run_another_process_is_training_is_waited_for_not_refused(tmp_path, monkeypatch, capfd):
    """Two notebooks sharing ``runs/trained`` (or two test workers): the second waits, says so once, and
    trains (or loads) when the first lets go; the CLI's ``train`` still refuses at once (test_reliability)."""
    tiny = dict(env_steps=80, eval_every=80, eval_episodes=1, init_agent_steps=4, batch_size=4)
    run = tmp_path / "ci" / experiments.run_label("dr2", None, tiny) / "cartpole_swingup" / f"seed{catalogue.SHIPPED_SEED}"
    run.mkdir(parents=True)
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time; from dr2_lite.runfolder import FolderLock\n"
                               "with FolderLock(sys.argv[1], 'training'):\n print('held', flush=True); time.sleep(2)",
                               str(run / "run.lock")], stdout=subprocess.PIPE, text=True)
    assert holder.stdout.readline().strip() == "held"
    monkeypatch.setattr(experiments, "WAIT_POLL_S", 0.2)
    agent = experiments.trained_agents("ci", variants=("dr2",), runs=tmp_path, **tiny)["dr2"]
    assert holder.poll() == 0, "trained_agents returned while the other process still held the run"
    assert agent.run_dir == run and (run / "policy.pt").exists()
    waits = [line for line in capfd.readouterr().err.splitlines() if line.startswith("waiting:")]
    assert waits == [f"waiting: another training process (pid {holder.pid}) is working in {run}; "
                     "this goes on when it lets go"]


@pytest.mark.skipif(SHIPPED.empty, reason="data/agents holds no shipped agent yet")
def test_the_committed_agents_readme_is_what_write_readme_writes_from_the_provenance_files(tmp_path):
    """``data/agents/README.md`` is generated, never typed: a hand edit, a re-ship without it, or a change to
    ``write_readme`` left unapplied fails here. Its rows name the seed-10 pair where it was trained."""
    for folder in SHIPPED["folder"]:
        shutil.copytree(catalogue.AGENTS_DIR / folder, tmp_path / folder)
    regenerated = catalogue.write_readme(tmp_path).read_text()
    committed = (catalogue.AGENTS_DIR / "README.md").read_text()
    assert committed == regenerated
    assert "its provenance `policy.pt.json`" in committed  # the prose lines are joined with spaces, not glued
    for row in SHIPPED.itertuples():
        assert f"| `{row.folder}/` | `{row.command}` | `{row.trained_in}/` on {row.cpu} |" in committed
