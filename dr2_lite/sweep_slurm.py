"""The Slurm side of :mod:`dr2_lite.sweep`: submitit's Slurm executor, one job array per launch, and
``squeue`` for the state of what was submitted.

Nothing here knows about the sweep folder's files (``sweep.json``, ``jobs.json``): :mod:`dr2_lite.sweep`
records what :func:`submit_array` returns and asks :func:`squeue_states` about the job ids it recorded.
Tested without a cluster by rendering the sbatch script (``tests/test_sweep.py``), and on a one-node
test cluster made by ``scripts/slurm_ci.sh``.
"""
from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import submitit

#: Default ``--time`` in minutes per budget, generous for playvirtual (the slowest agent).
SLURM_TIME_MIN = {"ci": 30, "small": 8 * 60, "full": 48 * 60}
#: What submitit calls on the submitting machine (``srun`` too, to read the node's CPU affinity).
SLURM_TOOLS = ("sbatch", "squeue", "srun")
#: ``jobs.json``'s log folder of a Slurm array task (submitit fills in ``%j``).
SLURM_LOG_FOLDER = "logs/slurm/%j"


def require_slurm() -> None:
    """Raise ValueError naming the missing tools unless Slurm can be used from here."""
    missing = [tool for tool in SLURM_TOOLS if shutil.which(tool) is None]
    if missing:
        raise ValueError(f"--executor slurm needs Slurm's sbatch on PATH; none found here: "
                         f"{', '.join(missing)} missing; use --executor local to run on this machine")


def squeue_states(job_ids: list[str]) -> dict[str, str] | None:
    """Slurm state of each queued/running job id (``12_3`` for array tasks); None if squeue is missing."""
    if not job_ids:
        return {}
    try:
        text = subprocess.run(["squeue", "-h", "-r", "-o", "%i %T", "-j", ",".join(job_ids)],
                              capture_output=True, text=True, timeout=60).stdout
    except (OSError, subprocess.TimeoutExpired):
        return None
    return dict(line.split()[:2] for line in text.splitlines() if len(line.split()) >= 2)


def thread_setup(threads: int) -> list[str]:
    """Shell lines run before each job (local or Slurm): BLAS/OpenMP pools as small as torch's (set by
    ``TrainConfig.threads``)."""
    return [f"export {v}={threads}" for v in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")]


def slurm_executor(folder: str | Path, budget_name: str, threads_per_job: int = 1, partition: str | None = None,
                   time_min: int | None = None, cpus_per_task: int | None = None, mem_gb: float | None = None,
                   array_parallelism: int | None = None, extra: dict | None = None) -> submitit.AutoExecutor:
    """The submitit Slurm executor for a sweep; ``extra`` are submitit Slurm parameters
    (``qos``, ``account``, ...) or, under other names, raw ``#SBATCH --KEY=VALUE`` lines."""
    from submitit.slurm.slurm import _get_default_parameters

    known = _get_default_parameters()
    params, raw = {}, {}
    for key, value in (extra or {}).items():
        name = key.replace("-", "_")
        if name in known:
            params[f"slurm_{name}"] = value
        else:
            raw[key] = value
    executor = submitit.AutoExecutor(folder=folder, cluster="slurm")
    executor.update_parameters(
        name="dr2_lite", timeout_min=int(time_min or SLURM_TIME_MIN[budget_name]),
        cpus_per_task=int(cpus_per_task or threads_per_job), mem_gb=mem_gb, slurm_partition=partition,
        slurm_array_parallelism=array_parallelism or 256, slurm_setup=thread_setup(threads_per_job),
        slurm_additional_parameters=raw or None, **params)
    return executor


def submit_array(out: Path, calls: dict[str, tuple], budget_name: str, threads: int, options: dict,
                 job_fn) -> list[tuple[str, dict]]:
    """Submit ``job_fn(*calls[key])`` for every key as one Slurm job array, its files under
    ``out/logs/slurm``; ``options`` are :func:`slurm_executor`'s keyword arguments. Returns
    ``(key, record)`` pairs, ``record`` being what ``jobs.json`` keeps of the submission."""
    options = dict(options)
    executor = slurm_executor(out / SLURM_LOG_FOLDER, budget_name, threads,
                              extra=options.pop("extra", None), **options)
    keys = list(calls)
    with executor.batch():  # one job array
        submitted = [executor.submit(job_fn, *calls[k]) for k in keys]
    print(f"  submitted {len(keys)} runs as Slurm array {submitted[0].job_id.split('_')[0]}", flush=True)
    return [(k, {"executor": "slurm", "job_id": job.job_id, "folder": SLURM_LOG_FOLDER})
            for k, job in zip(keys, submitted)]
