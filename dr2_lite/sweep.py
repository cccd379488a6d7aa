"""Sweeps: agents x variants x tasks x seeds at one budget, one submitit job per run, here or on Slurm.

A sweep is given by CLI flags (no sweep file: ``sweep.json`` records the flags, and rerunning with
only ``--out`` continues the sweep it describes; rerunning with lists that hold the folder's and more,
e.g. ``--seeds 1-5`` on a ``1-3`` sweep, grows it)::

    python -m dr2_lite sweep --agents sac,playvirtual --variants base,dr2,dr2_no_rr,dr2_no_mask \\
        --tasks cartpole_swingup,finger_spin --seeds 1-5 --budget small --out runs/NAME \\
        [--executor local --jobs N --threads-per-job N]                       # this machine
        [--executor slurm --partition P --time MIN --cpus-per-task N --mem-gb G \\
         --array-parallelism N --slurm KEY=VALUE ... --wait]                  # a Slurm cluster
        [--env-steps N --eval-every N --checkpoint-every N --eval-episodes N --init-agent-steps N \\
         --batch-size N \\
         --set KEY=VALUE --dr2-set KEY=VALUE]                                 # as for `train`, every run
    python -m dr2_lite sweep-status runs/NAME

``--seeds`` takes ``1-5``, ``1,3,7`` or ``1-3,10``. ``--slurm KEY=VALUE`` sets any other submitit Slurm
parameter (``qos=high``, ``account=lab``) or, if submitit has none of that name, a raw
``#SBATCH --KEY=VALUE`` line (``mail-type=END``).

The sweep folder ``runs/NAME`` holds::

    sweep.json                              the grid, budget, overrides; executor of the last launch
    jobs.json                               every submission of every run: job id, executor, log folder
    sweep.lock                              held while a sweep process works here (one at a time)
    <agent>-<variant>/<task>/seed<N>/       the run folders train() writes (load_results reads them)
    logs/<agent>-<variant>/<task>/seed<N>/  submitit's files of that run's local jobs
    logs/slurm/<array>_<index>/             submitit's files of Slurm array tasks (jobs.json maps them)

Rerunning a sweep is idempotent: finished runs (a ``status.json`` that says so) are skipped, runs whose
job still runs or queues are left alone, and every other run (never started, interrupted, failed) is submitted
again; the training loop resumes an interrupted run from its checkpoint. A failing run never stops
the others. Slurm jobs are submitit ``Checkpointable``: a job that hits its time limit is requeued
and resumes. The local executor keeps ``jobs x threads_per_job <= CPUs``: submitit's LocalExecutor
starts every submitted job at once (it has no array parallelism), so this module submits a new job
only when one of at most ``jobs`` running ones ends. Ctrl-C on a local sweep stops its jobs
(:mod:`dr2_lite.local_jobs`); killing its process leaves them running, and the next sweep in the
folder waits for them. The grid and its runs are :mod:`dr2_lite.sweep_grid`; the Slurm side (executor, job array, ``squeue``) is
:mod:`dr2_lite.sweep_slurm`.
"""
from __future__ import annotations

import os
import time
from pathlib import Path

import pandas as pd
import submitit
from submitit.core.utils import JobPaths, pickle_load

from .version import __version__
from .config import TrainConfig, budget
from .local_jobs import holding_ctrl_c, is_live_job, stop_jobs
from .runfolder import FolderLock
from .results import read_csv, read_json, run_finished, write_json_atomic
from .sweep_grid import FIXED, GRID, grid_runs, make_grid
from .sweep_slurm import require_slurm, squeue_states, submit_array, thread_setup

LOCAL_TIMEOUT_MIN = 30 * 24 * 60  # submitit's local default is 2 minutes; a run must never time out here
STATES = ("done", "running", "failed", "pending")


def cpu_count() -> int:
    """CPUs this process may use (the affinity mask, which containers and taskset shrink)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


class TrainJob(submitit.helpers.Checkpointable):
    """What one submitit job runs: train, resume or skip one run (:func:`dr2_lite.loop.train_loop`).

    Checkpointable: on a time limit submitit requeues the same call, and the loop resumes.
    """

    def __call__(self, config: dict, run_dir: str, key: str) -> str:
        from .loop import train_loop

        train_loop(TrainConfig.from_dict(config), run_dir, progress=False)
        return run_dir


# ---------------------------------------------------------------------------------------- files


def _claim(out: Path, grid: dict, launch: dict) -> dict:
    """Write ``sweep.json``, or check the grid against the one there; record the launch; return the grid.

    A rerun may grow the sweep: agents, variants, tasks and seeds that list everything the folder has
    plus more add the new runs (the folder's order first). Anything else (a dropped name or seed, another
    budget or overrides) is refused: the folder's runs would no longer be one comparison.
    """
    path = out / "sweep.json"
    old = read_json(path, None)
    if old is not None:
        diff = [k for k in FIXED if old.get(k) != grid[k]] + [k for k in GRID if not set(old[k]) <= set(grid[k])]
        if diff:
            raise ValueError(f"{out} holds a different sweep (differs in: {', '.join(diff)}); choose another "
                             f"--out, rerun with only --out to continue it, or list all of its "
                             f"{'/'.join(GRID)} and more to grow it")
        grown = {k: old[k] + [x for x in grid[k] if x not in old[k]] for k in GRID}
        added = [f"{k} {', '.join(map(str, grown[k][len(old[k]):]))}" for k in GRID if grown[k] != old[k]]
        if added:
            _say(f"sweep {out}: adding {'; '.join(added)}")
        grid = {**grid, **grown}
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(path, {"dr2_lite": __version__, **grid, **launch})
    return grid


def sweep_lock(out: Path) -> FolderLock:
    """The lock on ``out/sweep.lock``: one sweep process per folder; a killed one's lock is simply taken."""
    return FolderLock(out / "sweep.lock", "sweep", f"wait for it (see `sweep-status {out}`)")


# ---------------------------------------------------------------------------------------- state


def _tail(path: Path, lines: int = 8) -> str:
    if not path.exists():
        return ""
    text = [line for line in path.read_text(errors="replace").splitlines() if line.strip()]
    return "\n".join(text[-lines:])


def _job_paths(out: Path, job: dict) -> JobPaths:
    """submitit's file names of a recorded job (``jobs.json`` keeps folders relative to the sweep)."""
    return JobPaths(out / job["folder"], job_id=job["job_id"], task_id=0)


def _state(out: Path, key: str, job: dict | None, queue: dict | None) -> tuple[str, str]:
    """``(state, detail)`` of one run from its folder and its latest submission."""
    if run_finished(out / key):
        return "done", ""
    if job is None:
        return "pending", "not submitted yet"
    paths = _job_paths(out, job)
    if paths.result_pickle.exists():
        try:
            outcome, value = pickle_load(paths.result_pickle)
        except Exception as err:  # a torn pickle: the job died while writing it
            outcome, value = "error", f"unreadable result pickle: {err}"
        if outcome == "error":
            return "failed", str(value).strip().splitlines()[-1]
        return "failed", "job returned but the run has no status.json"
    if job["executor"] == "local":
        if is_live_job(job["job_id"]):
            return "running", ""
    elif queue is None:
        return "running", "cannot check: squeue not found"
    elif job["job_id"] in queue:
        slurm_state = queue[job["job_id"]]
        return ("pending" if slurm_state == "PENDING" else "running"), f"slurm {slurm_state.lower()}"
    return "failed", "job ended without a result (killed, out of memory, timed out or cancelled)"


def _progress(run_dir: Path, cfg: TrainConfig) -> str:
    """``"done/total"`` env steps: the furthest of the last evaluation and the last training episode
    logged (an Atari ``small`` run evaluates only at 0, 50k and 100k frames; its ``train.csv`` moves every
    episode, and a resumed run's is cut back to its checkpoint)."""
    total = cfg.resolved().env_steps
    done = 0
    for name in ("eval.csv", "train.csv"):
        path = run_dir / name
        try:
            rows = read_csv(path) if path.exists() else pd.DataFrame()
        except ValueError:  # a corrupt CSV: the status table still shows every other run; report names it
            return f"?/{total}"
        if "env_step" in rows and rows["env_step"].notna().any():
            done = max(done, int(rows["env_step"].max()))
    return f"{done}/{total}"


def sweep_status(out: str | Path) -> pd.DataFrame:
    """One row per run of the sweep in ``out``: ``run, agent, variant, task, seed, state, progress
    (env steps trained / total), attempts, job, detail, log, log_tail``. ``state`` is one of
    :data:`STATES`; ``log_tail`` holds a failed run's last log lines."""
    out = Path(out)
    manifest = read_json(out / "sweep.json", None)
    if manifest is None:
        raise FileNotFoundError(f"{out / 'sweep.json'} does not exist; is {out} a sweep folder?")
    runs = grid_runs(manifest)
    history = read_json(out / "jobs.json", {})
    slurm_ids = [h[-1]["job_id"] for h in history.values() if h and h[-1]["executor"] == "slurm"]
    queue = squeue_states(slurm_ids) if slurm_ids else {}
    rows = []
    for key, cfg in runs.items():
        job = history.get(key, [None])[-1]
        state, detail = _state(out, key, job, queue)
        log = _job_paths(out, job).stderr if job else None
        rows.append(dict(run=key, agent=cfg.agent, variant=cfg.variant, task=cfg.task, seed=cfg.seed,
                         state=state, progress=_progress(out / key, cfg), attempts=len(history.get(key, [])),
                         job=job["job_id"] if job else "", detail=detail,
                         log=str(log) if log else "", log_tail=_tail(log) if state == "failed" else ""))
    return pd.DataFrame(rows)


# ---------------------------------------------------------------------------------------- launch


def _local_submit(out: Path, key: str, cfg: TrainConfig, threads: int, job_fn: TrainJob):
    executor = submitit.AutoExecutor(folder=out / "logs" / key, cluster="local")
    executor.update_parameters(timeout_min=LOCAL_TIMEOUT_MIN, local_setup=thread_setup(threads))
    job = executor.submit(job_fn, cfg.to_dict(), str((out / key).resolve()), key)
    return job, {"executor": "local", "job_id": job.job_id, "folder": f"logs/{key}"}


def _record(out: Path, history: dict, key: str, job: dict) -> None:
    history.setdefault(key, []).append({**job, "submitted": time.strftime("%Y-%m-%d %H:%M:%S")})
    write_json_atomic(out / "jobs.json", history)


def _say(text: str) -> None:
    print(text, flush=True)


def sweep(out: str | Path, agents="sac", variants="base,dr2", tasks="cartpole_swingup", seeds="1-3",
          budget_name: str | None = None, overrides: dict | None = None, executor: str = "local",
          jobs: int | None = None, threads_per_job: int = 1, slurm: dict | None = None, wait: bool = True,
          poll_s: float = 1.0, job: TrainJob | None = None) -> pd.DataFrame:
    """Run, continue or grow the sweep in ``out`` (see :func:`_claim`); returns :func:`sweep_status` at the end.

    ``agents``/``variants``/``tasks`` are lists or comma-separated names, ``seeds`` a list or ``"1-5"``;
    ``overrides`` are TrainConfig fields for every run (``env_steps``, ``agent_args``, ...).
    ``executor="local"``: at most ``jobs`` runs at a time (default CPUs // threads_per_job), waits for all.
    ``executor="slurm"``: one job array of the runs to do, options in ``slurm`` (keyword arguments of
    :func:`dr2_lite.sweep_slurm.slurm_executor`); waits only if ``wait``. ``job``: what each job calls, ``TrainJob()`` unless
    given (the tests hand in one that fails on purpose).
    """
    out = Path(out)
    if executor not in ("local", "slurm"):
        raise ValueError(f"unknown executor {executor!r}; valid executors: local, slurm")
    if threads_per_job < 1:
        raise ValueError(f"threads_per_job must be >= 1, got {threads_per_job}")
    if executor == "slurm":  # before anything is written: a folder claimed for a sweep that cannot start
        require_slurm()
    if jobs is not None and jobs < 1:  # 0 is no default: a sweep of no job slots would wait forever
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    cpus = cpu_count()
    jobs = max(1, cpus // threads_per_job) if jobs is None else jobs
    if executor == "local" and jobs * threads_per_job > cpus:
        raise ValueError(f"{jobs} jobs x {threads_per_job} threads would oversubscribe this machine's {cpus} "
                         f"CPUs (which slows torch several-fold); use --jobs {max(1, cpus // threads_per_job)}")
    grid = make_grid(agents, variants, tasks, seeds, budget_name or budget(), overrides)
    launch = dict(executor=executor, jobs=jobs, threads_per_job=threads_per_job, slurm=slurm or {})
    out.mkdir(parents=True, exist_ok=True)
    with sweep_lock(out):
        claimed = not (out / "sweep.json").exists()
        grid = _claim(out, grid, launch)
        try:
            _launch(out, grid, executor, jobs, threads_per_job, slurm or {}, poll_s, job or TrainJob())
        except BaseException:
            if claimed and executor == "slurm" and not (out / "jobs.json").exists():  # none submitted
                _unclaim(out)
            raise
    if executor == "slurm" and wait:
        while sweep_status(out)["state"].isin(["running", "pending"]).any():
            time.sleep(max(poll_s, 2.0))
    return sweep_status(out)


def _launch(out: Path, grid: dict, executor: str, jobs: int, threads_per_job: int, slurm: dict,
            poll_s: float, job_fn: TrainJob) -> None:
    """Submit what the sweep in ``out`` still needs (the caller holds its lock)."""
    status = sweep_status(out)
    state, tried = status["state"], status["attempts"] > 0
    todo = list(status.loc[(state == "failed") | ((state == "pending") & ~tried), "run"])
    busy = list(status.loc[state.isin(["running", "pending"]) & tried, "run"])  # a live or queued job
    _say(f"sweep {out}: {len(status)} runs, {int((status['state'] == 'done').sum())} done, "
         f"{len(busy)} still running or queued, {len(todo)} to submit ({executor})")
    runs = grid_runs(grid, threads=threads_per_job)
    if executor == "local":
        _run_local(out, runs, todo, busy, jobs, threads_per_job, poll_s, job_fn)
    elif todo:
        _submit_slurm(out, runs, todo, grid["budget"], threads_per_job, slurm, job_fn)


def _unclaim(out: Path) -> None:
    """Undo :func:`_claim` and a failed Slurm submission on a folder this call claimed: ``sweep.json``,
    ``sweep.lock``, submitit's submission script and pickles, then empty folders under ``logs/`` and
    ``out`` itself if then empty. Never a run folder or a log of a job that ran."""
    staged = [*(out / "logs" / "slurm").glob(".submission_file_*.sh"), *(out / "logs" / "slurm").glob("*.pkl")]
    for path in [out / "sweep.json", out / "sweep.lock", *staged]:
        path.unlink(missing_ok=True)
    logs = out / "logs"
    for folder in sorted((p for p in [logs, *logs.rglob("*")] if p.is_dir()), key=lambda p: -len(p.parts)):
        if not any(folder.iterdir()):
            folder.rmdir()
    if out.is_dir() and not any(out.iterdir()):
        out.rmdir()


def _run_local(out: Path, runs: dict, todo: list[str], busy: list[str], jobs: int, threads: int,
               poll_s: float, job_fn: TrainJob) -> None:
    """Keep at most ``jobs`` local submitit jobs alive (jobs left by a killed sweep process count)."""
    history = read_json(out / "jobs.json", {})
    orphans = {k: history[k][-1]["job_id"] for k in busy if history[k][-1]["executor"] == "local"}
    active, queue, n_done = {}, list(todo), 0
    try:
        while queue or active or orphans:
            orphans = {k: pid for k, pid in orphans.items() if is_live_job(pid)}
            while queue and len(active) + len(orphans) < jobs:
                key = queue.pop(0)
                with holding_ctrl_c():
                    job, record = _local_submit(out, key, runs[key], threads, job_fn)
                    _record(out, history, key, record)
                    active[key] = (job, time.time())
                _say(f"  started  {key} (job {job.job_id})")
            for key, (job, started) in list(active.items()):
                if job.done():
                    del active[key]
                    n_done += 1
                    ok = run_finished(out / key)
                    _say(f"  {'finished' if ok else 'FAILED  '} {key} in {time.time() - started:.0f} s "
                         f"[{n_done}/{len(todo)}]" + ("" if ok else f"; log: {job.paths.stderr}"))
            time.sleep(poll_s)
    except KeyboardInterrupt:  # stop this sweep's jobs; their runs keep their checkpoints for a rerun
        pids = {**{key: job.job_id for key, (job, _) in active.items()}, **orphans}
        if pids:
            _say(f"  stopping {len(pids)} job(s); rerun the sweep to resume their runs from their checkpoints")
        stop_jobs([(pid, out / "logs" / key) for key, pid in pids.items()])
        raise


def _submit_slurm(out: Path, runs: dict, todo: list[str], budget_name: str, threads: int, options: dict,
                  job_fn: TrainJob) -> None:
    calls = {k: (runs[k].to_dict(), str((out / k).resolve()), k) for k in todo}
    history = read_json(out / "jobs.json", {})
    for key, record in submit_array(out, calls, budget_name, threads, options, job_fn):
        _record(out, history, key, record)
