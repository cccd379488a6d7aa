"""The processes of a local sweep: is a job alive, stop jobs as Ctrl-C would, hold Ctrl-C while one starts.

submitit's local executor runs each job as ``sh -c`` (what ``local_setup`` adds) around a controller
process around the training task; the job id it reports is the wrapper's pid. :mod:`dr2_lite.sweep`
records that pid in ``jobs.json`` and uses these helpers to tell whether the job still runs (also one
left by a sweep process that was killed) and to stop it on Ctrl-C. Linux only: they read ``/proc``.
"""
from __future__ import annotations

import os
import signal
import threading
import time
from contextlib import contextmanager
from pathlib import Path


def _stat_fields(pid: int | str) -> list[str] | None:
    """The fields of ``/proc/PID/stat`` after the command name (state first), or None if there is no such pid."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None


def _cmdline(pid: int | str) -> bytes:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return b""


def is_live_job(pid: int | str) -> bool:
    """Is ``pid`` a live (not zombie) submitit process, e.g. a local job? Guards against reused pids."""
    fields = _stat_fields(pid)
    return fields is not None and fields[0] != "Z" and b"submitit" in _cmdline(pid)


def process_tree(pid: int) -> list[int]:
    """``pid`` and every live descendant of it, parents first (from ``/proc/*/stat``)."""
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        fields = _stat_fields(stat.parent.name)
        if fields is not None:
            children.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    tree = [pid]
    for p in tree:
        tree += children.get(p, [])
    return tree


def processes_of(folder: str | Path) -> list[int]:
    """Live submitit processes that were given ``folder`` (a job's submitit folder) as an argument: the
    job's controller and its training task, also after the controller has died and the task was
    reparented."""
    arg = str(Path(folder).absolute()).encode()
    found = []
    for proc in Path("/proc").glob("[0-9]*"):
        if arg in _cmdline(proc.name).split(b"\0") and is_live_job(proc.name):
            found.append(int(proc.name))
    return found


def stop_jobs(jobs: list[tuple[str, str | Path]], grace_s: float = 20.0, poll_s: float = 0.2) -> None:
    """Stop local jobs, given as ``(pid, submitit folder)``, as Ctrl-C in their terminal would, and wait
    until none of their processes is left.

    Each process of a job (its process tree, and every process naming its folder) gets one SIGINT, so
    the training task stops at once and its run resumes from its checkpoint when the sweep is rerun;
    processes that appear meanwhile (a task the controller was starting) get theirs when they are seen,
    and whatever is left after ``grace_s`` seconds gets SIGKILL. ``LocalJob.cancel`` alone would not do:
    it signals only the ``sh -c`` wrapper, which then waits for its child.
    """
    deadline, signalled = time.time() + grace_s, set()
    while True:
        pids = set()
        for pid, folder in jobs:
            if is_live_job(pid):
                pids.update(process_tree(int(pid)))
            pids.update(processes_of(folder))
        live = {(p, _cmdline(p)) for p in pids if (_stat_fields(p) or ["Z"])[0] != "Z"}  # a zombie has ended
        if not live:
            return
        late = time.time() >= deadline
        for p, _ in live if late else live - signalled:  # a pid whose program changed (exec) is signalled again
            try:
                os.kill(p, signal.SIGKILL if late else signal.SIGINT)
            except ProcessLookupError:
                pass
        signalled |= live
        if late:
            return
        time.sleep(poll_s)


@contextmanager
def holding_ctrl_c():
    """Hold a Ctrl-C (SIGINT) that arrives inside the block until its end, so that a job is never started
    without being recorded in ``jobs.json`` and in the list the interrupt handler stops. Does nothing
    off the main thread or where SIGINT is ignored (a process started with ``&`` from a script)."""
    held = []
    if threading.current_thread() is not threading.main_thread() or signal.getsignal(signal.SIGINT) in (
            signal.SIG_IGN, None):
        yield
        return
    previous = signal.signal(signal.SIGINT, lambda *_: held.append(True))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if held:
        raise KeyboardInterrupt
