"""``python tests/crashing_cli.py STEP ARGS...``: ``python -m dr2_lite ARGS...`` whose training loop exits
at once with status 3 (no clean-up, as a killed process would) when env step STEP is reached.

The fault is injected from the test side, through ``dr2_lite.loop.train_loop``'s ``on_step`` argument;
the package itself has no test hook.
"""
import functools
import os
import sys

from dr2_lite import loop
from dr2_lite.cli import main


def crash_at(step: int, env_step: int) -> None:
    if env_step >= step:
        os._exit(3)


if __name__ == "__main__":
    loop.train_loop = functools.partial(loop.train_loop, on_step=functools.partial(crash_at, int(sys.argv[1])))
    sys.exit(main(sys.argv[2:]))
