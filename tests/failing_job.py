"""A sweep job that fails on purpose for one run, injected into ``sweep.sweep(job=...)`` by the tests.

It lives in its own small module so that the submitit child process, which unpickles it by reference,
imports this file and nothing of the test suite (the tests put the repository root on PYTHONPATH).
"""
from dr2_lite.sweep import TrainJob


class FailingJob(TrainJob):
    """Trains every run as :class:`TrainJob` does, except ``broken``, which raises at start."""

    def __init__(self, broken: str):
        self.broken = broken

    def __call__(self, config: dict, run_dir: str, key: str) -> str:
        if key == self.broken:
            raise RuntimeError(f"{key}: this run was asked to fail (FailingJob)")
        return super().__call__(config, run_dir, key)
