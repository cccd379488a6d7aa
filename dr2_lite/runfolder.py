"""What keeps a run (or sweep) folder honest: one writer at a time, and a record of who wrote it.

:class:`FolderLock` is an ``flock`` on a lock file inside the folder: a second process that wants the
folder is refused at once with the holder's pid, and a lock left by a killed process is free again
(the OS drops an ``flock`` with its process), so it is simply taken over. :func:`provenance` is what
``config.json`` and ``status.json`` record about the code and the machine: the package version, the git
commit when the package runs from a checkout, and the CPU (the speed of every run depends on it).
Ground floor: imports nothing of ours.
"""
from __future__ import annotations

import fcntl
import os
import platform
import re
import subprocess
from pathlib import Path


class FolderBusy(ValueError):
    """Another live process holds the folder's lock."""


class FolderLock:
    """``with FolderLock(folder / "run.lock", "training", "choose another --out"):`` holds the folder for
    this process.

    Refuses (:class:`FolderBusy`) while another process holds it, in this process too (two notebook
    kernels, or two ``train()`` calls on one folder), naming the holder's pid; ``hint`` ends the message."""

    def __init__(self, path: str | Path, what: str = "", hint: str = "wait for it to end"):
        self.path, self.what, self.hint, self.file = Path(path), what, hint, None

    def __enter__(self) -> FolderLock:
        self.file = open(self.path, "a+")
        try:
            fcntl.flock(self.file, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self.file.seek(0)
            holder = self.file.read().strip() or "unknown: it has not written it yet"
            self.file.close()
            what = f"{self.what} " if self.what else ""
            raise FolderBusy(f"another {what}process (pid {holder}) is working in {self.path.parent}; "
                             f"{self.hint}") from None
        self.file.seek(0)
        self.file.truncate(0)
        self.file.write(str(os.getpid()))
        self.file.flush()
        return self

    def __exit__(self, *exc) -> None:
        fcntl.flock(self.file, fcntl.LOCK_UN)
        self.file.close()


def cpu_name() -> str:
    """``"Intel(R) Xeon(R) ... (avx2, avx512f, amx_bf16)"``: the CPU model and the vector extensions that
    decide our speeds (bf16 convs need AVX512-BF16 or AMX), from /proc/cpuinfo where there is one."""
    try:
        text = Path("/proc/cpuinfo").read_text()
        model = next(line.split(":", 1)[1].strip() for line in text.splitlines() if line.startswith("model name"))
        flags = text.split("flags", 1)[1].split("\n", 1)[0].split()
        isa = [f for f in ("avx2", "avx512f", "avx512_bf16", "amx_bf16") if f in flags]
        return f"{model} ({', '.join(isa)})"
    except (OSError, StopIteration, IndexError):
        return platform.processor() or platform.machine()


def cpu_slug(cpu: str | None = None) -> str:
    """``cpu`` (default: :func:`cpu_name`) as a folder name: lower case, every other run of characters one
    ``-`` (``"AMD EPYC (avx2, avx512f, avx512_bf16)"`` -> ``amd-epyc-avx2-avx512f-avx512-bf16``); results
    and records that hold on one CPU kind only are filed under it."""
    return re.sub(r"[^a-z0-9]+", "-", (cpu_name() if cpu is None else cpu).lower()).strip("-")


def git_commit() -> str | None:
    """The commit of the checkout this package runs from (``+dirty`` with uncommitted changes), or None
    when it is not a git checkout or git is missing."""
    here = Path(__file__).resolve().parent
    try:
        run = lambda *args: subprocess.run(["git", *args], cwd=here, capture_output=True, text=True, timeout=10)
        head = run("rev-parse", "HEAD")
        if head.returncode != 0:
            return None
        dirty = run("status", "--porcelain", "--untracked-files=no", "--", ".").stdout.strip()
        return head.stdout.strip() + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return None


def provenance(version: str) -> dict:
    """What a run folder records about the code and machine that wrote it."""
    import torch

    return {"dr2_lite": version, "git_commit": git_commit(), "cpu": cpu_name(), "cores": os.cpu_count(),
            "torch": torch.__version__, "python": platform.python_version()}
