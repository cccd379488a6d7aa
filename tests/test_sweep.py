"""Sweeps through submitit: a tiny local sweep run three times, bad input, the Slurm script, a real Slurm."""
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from dr2_lite import local_jobs
from dr2_lite import sweep as sw
from dr2_lite import sweep_grid as sg
from dr2_lite import sweep_cli as swcli
from dr2_lite import sweep_slurm as sws
from dr2_lite.results import load_results

from .failing_job import FailingJob

ROOT = Path(__file__).resolve().parents[1]

# The cheapest real runs: cartpole (action repeat 8) and reacher (4) render the fewest frames per
# evaluation episode; 400 env steps with updates after 40 agent steps; evaluations at 0 and 400.
TINY = dict(env_steps=400, eval_every=400, eval_episodes=1, init_agent_steps=40, batch_size=16)
GRID = dict(agents="sac", variants="base,dr2", tasks="cartpole_swingup,reacher_easy", seeds="1-2", budget_name="ci")
BROKEN = "sac-dr2/cartpole_swingup/seed2"


def _processes_naming(path):
    """Live processes whose command line names ``path`` (a sweep's submitit processes name its logs)."""
    found = []
    for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
        try:
            if str(path).encode() in cmdline.read_bytes() and local_jobs.is_live_job(cmdline.parent.name):
                found.append(cmdline.parent.name)
        except OSError:
            pass
    return found


def _sigint_as_in_a_terminal():
    """preexec_fn of stand-in tasks: SIGINT at its default, as under a terminal. A suite started with
    ``&`` from a script inherits SIGINT ignored, and the stand-in would then outlive Ctrl-C's signal."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _mtimes(root):
    return {p: p.stat().st_mtime_ns for p in sorted(root.rglob("*")) if p.is_file() and "logs" not in p.parts
            and p.name not in ("jobs.json", "sweep.json", "sweep.lock")}


def test_local_sweep_is_idempotent_and_survives_a_failing_run(tmp_path, monkeypatch):
    out = tmp_path / "sweep"
    jobs = min(2, sw.cpu_count())
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]))
    failing = FailingJob(BROKEN)  # the submitit children import it from tests/failing_job.py
    first = sw.sweep(out, **GRID, overrides=TINY, jobs=jobs, poll_s=0.2, job=failing).set_index("run")
    assert len(first) == 8
    assert first.loc[BROKEN, "state"] == "failed"
    assert "asked to fail" in first.loc[BROKEN, "detail"] and "asked to fail" in first.loc[BROKEN, "log_tail"]
    assert (first.drop(BROKEN)["state"] == "done").all()
    assert (first.drop(BROKEN)["progress"] == "400/400").all()
    assert sw.sweep_status(out).equals(first.reset_index())  # the status of a finished sweep is stable

    # Rerun, still broken: the seven finished runs are not touched, the failed one is tried once more.
    before = _mtimes(out)
    second = sw.sweep(out, **GRID, overrides=TINY, jobs=jobs, poll_s=0.2, job=failing).set_index("run")
    assert _mtimes(out) == before
    assert second["attempts"].to_dict() == {k: 2 if k == BROKEN else 1 for k in first.index}
    assert second.loc[BROKEN, "state"] == "failed"

    # Fixed: only the failed run trains; every eval.csv is there for load_results.
    third = sw.sweep(out, **GRID, overrides=TINY, jobs=jobs, poll_s=0.2).set_index("run")
    assert (third["state"] == "done").all()
    assert {p: t for p, t in _mtimes(out).items() if BROKEN not in str(p)} == before
    evals = load_results(out)
    assert len(evals) == 16 and set(evals["env_step"]) == {0, 400}
    assert evals.groupby(["variant", "task", "seed"]).size().eq(2).all()


def test_bad_input_names_the_valid_values(tmp_path):
    for kwargs, words in [(dict(agents="sac,nope"), "valid agents: sac"),
                          (dict(variants="dr3"), "valid variants: base, dr2, dr2_no_rr, dr2_no_mask"),
                          (dict(tasks="pong"), "valid tasks: cartpole_swingup"),
                          (dict(tasks="cartpole_swingup,Pong"), r"for DMC tasks \(continuous actions\) but task 'Pong'.*agents for it: der"),
                          (dict(seeds="3-1"), "use e.g. 1-5"), (dict(seeds="a"), "use e.g. 1-5"),
                          (dict(budget_name="huge"), "valid budgets: ci, small, full"),
                          (dict(executor="k8s"), "valid executors: local, slurm"),
                          (dict(overrides={"seed": 3}), "set by the sweep grid"),
                          (dict(overrides={"steps": 3}), "valid: env_steps, eval_every"),
                          (dict(overrides={"agent_args": {"no_field": 1}}), "no_field"),
                          (dict(jobs=sw.cpu_count() + 1), "oversubscribe")]:
        with pytest.raises(ValueError, match=words) as err:
            sw.sweep(tmp_path / "bad", **{**dict(budget_name="ci"), **kwargs})
        assert "\n" not in str(err.value)
    assert sg.parse_seeds("1-3,10") == [1, 2, 3, 10] and sg.parse_seeds("0") == [0]


def test_a_rerun_may_grow_the_grid_but_not_change_it(tmp_path, capsys):
    out = tmp_path / "s"
    sw._claim(out, sg.make_grid("sac", "base", "cartpole_swingup", "1", "ci"), {})
    for grid, words in [(("sac", "dr2", "cartpole_swingup", "1", "ci"), "differs in: variants"),  # base dropped
                        (("sac", "base", "cartpole_swingup", "2", "ci"), "differs in: seeds"),
                        (("sac", "base", "cartpole_swingup", "1", "small"), "differs in: budget"),
                        (("sac", "base", "cartpole_swingup", "1", "ci", {"env_steps": 400}), "overrides")]:
        with pytest.raises(ValueError, match=words):
            sw._claim(out, sg.make_grid(*grid), {})
    assert sw.sweep_status(out)["state"].tolist() == ["pending"]
    grown = sw._claim(out, sg.make_grid("sac", "dr2,base", "cartpole_swingup", "2,1", "ci"), {})
    assert (grown["variants"], grown["seeds"]) == (["base", "dr2"], [1, 2])  # the folder's order first
    assert "adding variants dr2; seeds 2" in capsys.readouterr().out
    assert sw.sweep_status(out)["run"].tolist() == [sg.run_key("sac", v, "cartpole_swingup", s)
                                                    for s in (1, 2) for v in ("base", "dr2")]


def test_a_job_left_by_a_killed_driver_is_waited_for_not_resubmitted(tmp_path):
    # A sweep driver killed with SIGTERM leaves its local jobs running; the next driver must count them
    # against --jobs, wait for them and not start the same run twice. A sleeping process stands in for
    # the job (its command line names submitit, as a real local job's does).
    out, key = tmp_path / "s", sg.run_key("sac", "base", "cartpole_swingup", 1)
    grid = dict(agents="sac", variants="base", tasks="cartpole_swingup", seeds="1", budget_name="ci")
    sw._claim(out, sg.make_grid(*grid.values()), {})
    job = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(2)", "submitit"])
    sw._record(out, {}, key, {"executor": "local", "job_id": str(job.pid), "folder": f"logs/{key}"})
    assert sw.sweep_status(out)["state"].tolist() == ["running"]
    started = time.time()
    status = sw.sweep(out, **grid, jobs=1, poll_s=0.1).set_index("run")
    assert time.time() - started >= 1.5 and job.poll() is not None  # it waited for the job to end
    assert status.loc[key, "attempts"] == 1  # and did not submit the run again
    assert status.loc[key, "state"] == "failed" and "killed" in status.loc[key, "detail"]  # no result left
    # A live process that is not a submitit job (a reused pid) does not pass for one.
    history = sw.read_json(out / "jobs.json", {})
    sw._record(out, history, key, {"executor": "local", "job_id": str(os.getpid()), "folder": f"logs/{key}"})
    assert sw.sweep_status(out)["state"].tolist() == ["failed"]


def test_ctrl_c_stops_the_sweeps_jobs_and_none_escapes_jobs_json(tmp_path, monkeypatch):
    # Ctrl-C the moment a job has started, before the driver has written jobs.json: the job must still be
    # recorded (else a rerun would start the run twice) and its processes, training included, must end.
    out, key = tmp_path / "s", sg.run_key("sac", "base", "cartpole_swingup", 1)
    submit = sw._local_submit

    def submit_then_ctrl_c(*args):
        started = submit(*args)
        os.kill(os.getpid(), signal.SIGINT)
        return started

    monkeypatch.setattr(sw, "_local_submit", submit_then_ctrl_c)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)  # as in a terminal, even if CI ignores it
    try:
        with pytest.raises(KeyboardInterrupt):
            sw.sweep(out, agents="sac", variants="base", tasks="cartpole_swingup", seeds="1", budget_name="ci",
                     overrides=TINY, jobs=1, poll_s=0.1)
    finally:
        signal.signal(signal.SIGINT, previous)
    (job,) = sw.read_json(out / "jobs.json", {})[key]
    deadline = time.time() + 60
    while _processes_naming(out) and time.time() < deadline:
        time.sleep(0.2)
    assert not _processes_naming(out)
    assert sw.sweep_status(out)["state"].tolist() == ["failed"] and not local_jobs.is_live_job(job["job_id"])


def test_stopping_a_job_reaches_a_reparented_task_and_spares_its_neighbours(tmp_path):
    # Stand-ins for two runs' training tasks whose controllers are gone (the job's pid is dead): only the
    # process given exactly the stopped job's folder is stopped, not the one of seed10 beside seed1.
    folders = [tmp_path / "logs" / "sac-base" / "cartpole_swingup" / s for s in ("seed1", "seed10")]
    tasks = [subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)", "submitit", str(f)],
                              preexec_fn=_sigint_as_in_a_terminal) for f in folders]
    try:
        deadline = time.time() + 10
        while not all(local_jobs.processes_of(f) for f in folders) and time.time() < deadline:
            time.sleep(0.05)
        assert [local_jobs.processes_of(f) for f in folders] == [[t.pid] for t in tasks]
        dead = subprocess.Popen(["true"])
        dead.wait()
        local_jobs.stop_jobs([(str(dead.pid), folders[0])], grace_s=5)
        # stopped by Ctrl-C's signal, not SIGKILL: -SIGINT, or 1 where Python was still starting up
        assert tasks[0].wait(timeout=5) in (-signal.SIGINT, 1)
        assert tasks[1].poll() is None and local_jobs.processes_of(folders[1]) == [tasks[1].pid]
    finally:
        for t in tasks:
            t.kill()
            t.wait()


def test_cli_flags_fall_back_to_sweep_json(tmp_path):
    import argparse

    root = argparse.ArgumentParser()
    swcli.add_parsers(root.add_subparsers(dest="command"))
    out = tmp_path / "s"
    sw._claim(out, sg.make_grid("sac", "dr2", "reacher_easy", "4-5", "ci", {"env_steps": 400}), {})
    args = root.parse_args(["sweep", "--out", str(out), "--executor", "slurm", "--time", "1:30",
                            "--slurm", "qos=high"])
    assert args.handler is swcli.main_sweep
    kwargs = swcli._sweep_kwargs(args)
    assert (kwargs["agents"], kwargs["tasks"], kwargs["seeds"], kwargs["overrides"]) == (
        ["sac"], ["reacher_easy"], [4, 5], {"env_steps": 400})
    assert kwargs["slurm"] == {"time_min": 90, "extra": {"qos": "high"}}
    assert root.parse_args(["sweep-status", str(out)]).handler is swcli.main_status


def test_slurm_script_carries_the_options(tmp_path, monkeypatch):
    """What sbatch would receive, rendered by submitit itself (no Slurm needed)."""
    from submitit.slurm import slurm

    monkeypatch.setattr(slurm.SlurmExecutor, "affinity", classmethod(lambda cls: 2))  # pretend srun exists
    executor = sws.slurm_executor(tmp_path / "%j", "small", threads_per_job=2, partition="cpu", time_min=90,
                                 mem_gb=4, array_parallelism=3,
                                 extra={"qos": "high", "account": "lab", "mail-type": "END"})
    text = slurm._make_sbatch_string(command="python -m x", folder=executor.folder, map_count=8,
                                     **executor._executor.parameters)
    for line in ("#SBATCH --partition=cpu", "#SBATCH --time=90", "#SBATCH --cpus-per-task=2", "#SBATCH --mem=4GB",
                 "#SBATCH --array=0-7%3", "#SBATCH --qos=high", "#SBATCH --account=lab",
                 "#SBATCH --mail-type=END", "#SBATCH --job-name=dr2_lite", "export OMP_NUM_THREADS=2"):
        assert line in text, line
    default = sws.slurm_executor(tmp_path / "%j", "small")._executor.parameters
    assert default["time"] == sws.SLURM_TIME_MIN["small"] and default["cpus_per_task"] == 1


def _slurm_up() -> bool:
    if shutil.which("sbatch") is None or shutil.which("sinfo") is None:
        return False
    result = subprocess.run(["sinfo", "-h", "-o", "%T"], capture_output=True, text=True, timeout=30)
    return result.returncode == 0 and any(s in result.stdout for s in ("idle", "mixed", "allocated"))


@pytest.mark.skipif(not _slurm_up(), reason="no Slurm here (no sbatch, or no idle node): run "
                    "`sudo scripts/slurm_ci.sh` for a one-node test cluster")
def test_slurm_sweep(tmp_path):
    out = tmp_path / "slurm"
    grid = dict(GRID, variants="base", tasks="cartpole_swingup")
    table = sw.sweep(out, **grid, overrides=TINY, executor="slurm", slurm=dict(time_min=20, mem_gb=2), poll_s=2)
    assert (table["state"] == "done").all(), table.to_string()
    assert table["job"].str.match(r"^\d+_\d$").all()  # one array, one task per run
    history = sw.read_json(out / "jobs.json", {})
    assert {h[-1]["executor"] for h in history.values()} == {"slurm"}
    again = sw.sweep(out, **grid, overrides=TINY, executor="slurm", poll_s=2)
    assert again["attempts"].eq(1).all()  # nothing resubmitted
    assert len(load_results(out)) == 4


def test_runs_compared_with_each_other_are_submitted_together():
    grid = sg.make_grid("sac,curl", "base,dr2", "cartpole_swingup,reacher_easy", "1-2", "ci")
    keys = list(sg.grid_runs(grid))
    assert len(keys) == 16 and len(set(keys)) == 16
    # the four (agent, variant) runs of one task and seed come first, then the next seed, then the next task
    assert keys[:4] == [sg.run_key(a, v, "cartpole_swingup", 1) for a in ("sac", "curl") for v in ("base", "dr2")]
    assert keys[4] == sg.run_key("sac", "base", "cartpole_swingup", 2)
    assert keys[8] == sg.run_key("sac", "base", "reacher_easy", 1)


ONE = dict(agents="sac", variants="base", tasks="cartpole_swingup", seeds="1", budget_name="ci")
ONE_KEY = sg.run_key("sac", "base", "cartpole_swingup", 1)


class _EndedJob:
    """A local job that has already ended without a result (its pid is no live process)."""
    job_id, paths = "999999999", type("Paths", (), {"stderr": "job.err"})

    def done(self):
        return True


def test_an_empty_status_json_is_an_unfinished_run(tmp_path, monkeypatch, capsys):
    # A crash while status.json was written leaves it empty: the run is not done, so sweep-status says
    # pending and the sweep submits it again (here to a stand-in job that ends at once, leaving it failed).
    out = tmp_path / "s"
    sw._claim(out, sg.make_grid(*ONE.values()), {})
    (out / ONE_KEY).mkdir(parents=True)
    (out / ONE_KEY / "status.json").write_text("")
    assert sw.sweep_status(out)["state"].tolist() == ["pending"]
    monkeypatch.setattr(sw, "_local_submit", lambda out, key, cfg, threads, job_fn: (
        _EndedJob(), {"executor": "local", "job_id": _EndedJob.job_id, "folder": f"logs/{key}"}))
    status = sw.sweep(out, **ONE, jobs=1, poll_s=0.01)
    assert f"FAILED   {ONE_KEY}" in capsys.readouterr().out
    assert status["state"].tolist() == ["failed"] and status["attempts"].tolist() == [1]


def test_progress_follows_the_training_log_between_evaluations(tmp_path):
    # An Atari small run evaluates at 0, 50k and 100k frames only: its progress is its last training
    # episode's env step, not its last evaluation's; a corrupt log reads "?" without hiding the others.
    out = tmp_path / "s"
    sw._claim(out, sg.make_grid(*{**ONE, "seeds": "1,2"}.values()), {})
    run, other = out / ONE_KEY, out / sg.run_key("sac", "base", "cartpole_swingup", 2)
    run.mkdir(parents=True)
    assert sw.sweep_status(out)["progress"].tolist() == ["0/2000", "0/2000"]
    (run / "eval.csv").write_text("env_step,episode_return\n0,1.0\n")
    (run / "train.csv").write_text("env_step,episode_return\n1000,2.0\n1250,3.0\n")
    other.mkdir()
    (other / "eval.csv").write_text("env_step,episode_return\n0,1.0\n1500,2.0\n")
    (other / "train.csv").write_text("env_step,episode_return\n1000,2.0\n")
    assert sw.sweep_status(out)["progress"].tolist() == ["1250/2000", "1500/2000"]
    (run / "train.csv").write_text('env_step,episode_return\n"1000,2.0\n')
    assert sw.sweep_status(out)["progress"].tolist() == ["?/2000", "1500/2000"]


def test_a_corrupt_sweep_or_jobs_json_is_one_line_naming_it(tmp_path):
    out = tmp_path / "s"
    sw._claim(out, sg.make_grid(*ONE.values()), {})
    (out / "jobs.json").write_text('{"sac-base')  # torn
    for name in ("jobs.json", "sweep.json"):
        with pytest.raises(ValueError, match=f"{name} is not valid JSON") as err:
            sw.sweep_status(out)
        assert "\n" not in str(err.value) and str(out) in str(err.value)
        (out / "sweep.json").write_text("")
    with pytest.raises(ValueError, match="sweep.json is not valid JSON"):
        sw.sweep(out, **ONE, jobs=1)


def test_a_descending_seed_range_is_an_error_naming_it():
    with pytest.raises(ValueError, match="'5-4' counts down") as err:
        sg.parse_seeds("1-2,5-4")
    assert "\n" not in str(err.value)
    assert sg.parse_seeds("1-2,4-5") == [1, 2, 4, 5] and sg.parse_seeds("3-3") == [3]


def test_grown_seeds_lists_the_held_seeds_first_then_the_new_ones(tmp_path):
    assert sg.grown_seeds(tmp_path, [3, 1]) == [3, 1]  # nothing held yet
    (tmp_path / "sweep.json").write_text('{"seeds": [1, 2]}')
    assert sg.grown_seeds(tmp_path, [3, 1]) == [1, 2, 3]
    (tmp_path / "sweep.json").write_text("{not json")
    assert sg.grown_seeds(tmp_path, [2]) == [2]


@pytest.mark.parametrize("flag", ["--jobs", "--threads-per-job"])
@pytest.mark.parametrize("value", ["0", "-1", "x"])
def test_jobs_and_threads_per_job_must_be_positive(tmp_path, capsys, flag, value):
    from dr2_lite import cli

    with pytest.raises(SystemExit) as exit_:
        cli.main(["sweep", "--out", str(tmp_path / "s"), flag, value])
    err = capsys.readouterr().err.strip().splitlines()
    assert exit_.value.code == 2 and f"{flag}: must be a positive integer, got {value!r}" in err[-1]
    assert not (tmp_path / "s").exists()
    if flag == "--jobs" and value != "x":
        with pytest.raises(ValueError, match=f"jobs must be >= 1, got {value}"):
            sw.sweep(tmp_path / "s", **ONE, jobs=int(value))
        assert not (tmp_path / "s").exists()


def test_slurm_without_sbatch_is_one_line_and_writes_nothing(tmp_path, monkeypatch):
    out, bare = tmp_path / "s", tmp_path / "bin"
    bare.mkdir()
    cli = subprocess.run([sys.executable, "-m", "dr2_lite", "sweep", "--out", str(out), "--executor", "slurm",
                          "--budget", "ci"], capture_output=True, text=True, timeout=300,
                         env={**os.environ, "PATH": str(bare)})
    assert cli.returncode == 1 and cli.stderr.count("\n") == 1, cli.stderr
    assert cli.stderr.startswith("dr2_lite: error: --executor slurm needs Slurm's sbatch on PATH")
    assert "use --executor local" in cli.stderr and not out.exists()
    monkeypatch.setenv("PATH", str(bare))
    with pytest.raises(ValueError, match="sbatch, squeue, srun missing"):
        sw.sweep(out, **ONE, executor="slurm")
    assert not out.exists()


def test_a_failed_slurm_submission_removes_what_it_wrote(tmp_path, monkeypatch):
    # sbatch that refuses the job (a bad partition, an account over its limit): the folder this call
    # claimed is removed again; a folder that held a sweep before keeps its sweep.json.
    bin_ = tmp_path / "bin"
    bin_.mkdir()
    for tool, body in (("sbatch", "echo 'sbatch: error: invalid partition specified' >&2; exit 1"),
                       ("squeue", "exit 0"), ("srun", "exit 0")):
        (bin_ / tool).write_text(f"#!/bin/sh\n{body}\n")
        (bin_ / tool).chmod(0o755)
    monkeypatch.setenv("PATH", f"{bin_}{os.pathsep}{os.environ['PATH']}")
    out = tmp_path / "s"
    with pytest.raises(Exception, match="invalid partition"):
        sw.sweep(out, **ONE, executor="slurm", wait=False)
    assert not out.exists()
    sw._claim(out, sg.make_grid(*ONE.values()), {})
    with pytest.raises(Exception, match="invalid partition"):
        sw.sweep(out, **ONE, executor="slurm", wait=False)
    assert (out / "sweep.json").is_file()


def test_the_lock_names_its_holder_and_a_killed_holders_lock_is_taken_over(tmp_path):
    out = tmp_path / "s"
    out.mkdir()
    hold = ("import sys, time; from pathlib import Path; from dr2_lite.sweep import sweep_lock; "
            "lock = sweep_lock(Path(sys.argv[1])).__enter__(); print('locked', flush=True); time.sleep(60)")
    holder = subprocess.Popen([sys.executable, "-c", hold, str(out)], stdout=subprocess.PIPE, text=True,
                              env={**os.environ, "PYTHONPATH": str(Path(__file__).parents[1])})
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(ValueError, match=rf"another sweep process \(pid {holder.pid}\) is working in {out}"):
            with sw.sweep_lock(out):
                pass
    finally:
        holder.kill()  # SIGKILL: no cleanup runs, the OS drops the flock
        holder.wait()
    with sw.sweep_lock(out):
        assert (out / "sweep.lock").read_text() == str(os.getpid())


def test_base_runs_get_no_dr2_args():
    # --dr2-set configures DR2; a base run has none, and train refuses dr2_args on it.
    grid = sg.make_grid("sac", "base,dr2", "cartpole_swingup", "1-2", "ci",
                        {"dr2_args": {"meta_every": 4}, "env_steps": 400})
    runs = sg.grid_runs(grid)
    assert {k: (c.dr2_args, c.env_steps) for k, c in runs.items()} == {
        sg.run_key("sac", v, "cartpole_swingup", s): ({"meta_every": 4} if v == "dr2" else {}, 400)
        for s in (1, 2) for v in ("base", "dr2")}
    assert grid["overrides"]["dr2_args"] == {"meta_every": 4}  # sweep.json keeps what was asked
