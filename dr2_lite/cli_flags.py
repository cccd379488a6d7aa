"""Argparse types, flags and help texts of the command line: those the ``train`` parser (``cli.py``) and the
``sweep`` parser (``sweep_cli.py``) share, and the number types ``cli.py``'s commands take. A bad value is
refused while the flags are parsed, in one line naming the valid ones (``docs/reliability.md``)."""
from __future__ import annotations

import argparse

from .config import int_at_least

_positive = int_at_least(1)  # --shadow-size


def task_name(text: str) -> str:
    """An argparse ``type`` for a task name: the name if it is one, else a one-line refusal listing the valid ones."""
    from .envs import UnknownTaskError, env_id
    from .lab import UnknownLabTaskError

    try:
        env_id(text)  # every family's name, or an error that lists them all
    except (UnknownTaskError, UnknownLabTaskError) as err:
        raise argparse.ArgumentTypeError(str(err)) from None
    return text


def device_name(text: str) -> str:
    """An argparse ``type`` for ``--device``: auto, cpu, cuda or cuda:N (whether it is there is checked
    where the run starts: a sweep may be submitted from a machine without the GPU its nodes have)."""
    from .device import check_device_name
    from .ranges import ConfigError

    try:
        return check_device_name(text)
    except ConfigError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def add_override_flags(parser, scope: str = "") -> None:
    """``--shadow-size``, ``--set`` and ``--dr2-set`` (``train``; ``sweep`` with ``scope=", every run"``)."""
    parser.add_argument("--shadow-size", type=_positive, dest="render_shadow_size", metavar="TEXELS",
                        help=f"DMC: MuJoCo shadow-map size{scope} (default: 2048, the paper's pixels; 256 renders "
                             f"1.6-2x faster)")
    parser.add_argument("--set", action="append", metavar="KEY=VALUE",
                        help=f"override an agent config field{scope}, e.g. lr=3e-4 (repeatable; default: none)")
    parser.add_argument("--dr2-set", action="append", metavar="KEY=VALUE",
                        help=f"override a DR2Config field{scope}, e.g. meta_every=4 (repeatable; default: none)")


def comma_list(what: str, valid=None, check=None):
    """An argparse ``type`` for a comma-separated list whose every item is in ``valid`` (or passes ``check``);
    the refusal names the first bad item and the valid ones, in one line."""
    def parse(text: str) -> str:
        items = [item.strip() for item in text.split(",")]
        for item in items:
            if valid is not None and item not in valid:
                raise argparse.ArgumentTypeError(f"unknown {what} {item!r}; valid: {', '.join(valid)}")
            if check is not None:
                check(item)
        return ",".join(items)
    return parse


STEP_NOTE = ("All step counts are ENVIRONMENT steps (simulator steps) = agent steps x action repeat, "
             "as DMC-100k counts them: cartpole_swingup (action repeat 8) at 100000 env steps is 12500 "
             "agent steps and updates.")

TASK_HELP = "a DMC task, an Atari game or a confounder-lab task (`python -m dr2_lite tasks` lists them)"


def add_device_flag(parser, what: str = "the networks") -> None:
    parser.add_argument("--device", type=device_name, default="auto", metavar="auto|cpu|cuda",
                        help=f"where {what} run: auto (a CUDA GPU when torch sees one, else the CPU), cpu, "
                             f"cuda or cuda:N (default: auto)")


def positive_float(text: str) -> float:
    """An argparse ``type``: a finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (value > 0 and value != float("inf")):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text!r}")
    return value


def fraction(text: str) -> float:
    """An argparse ``type``: a number strictly between 0 and 1."""
    value = positive_float(text)
    if value >= 1:
        raise argparse.ArgumentTypeError(f"expected a number strictly between 0 and 1, got {text!r}")
    return value
