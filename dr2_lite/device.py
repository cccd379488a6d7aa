"""Where the networks run: ``--device auto|cpu|cuda`` (``auto``: the first CUDA GPU torch sees, else the CPU).

On the CPU nothing moves: the agents, their updates and the replay buffer are what they always were. On a
GPU the agent's modules (and its optimisers' state) live on the device, the replay buffer stays in host
memory, and each sampled batch crosses over through pinned memory (:class:`DeviceReplay`); acting moves one
observation over and the action back. Results (``eval.csv``, checkpoints, exported policies) have the
same format on both: a checkpoint is loaded onto whichever device the resumed run uses, and an exported
policy always loads on the CPU. The device is not part of a run's identity (like ``threads``): a run started
on a GPU resumes on a CPU and the other way round; ``config.json`` and ``status.json`` record the one used.

Autocast: ``bf16_convs`` runs the encoder convs in bf16 on either device (on CUDA it needs a GPU with bf16,
Ampere or later, and no loss scaler: bf16 has fp32's exponent range). No fp16 path is offered.
``bf16_convs=auto`` turns it on only where the device computes bf16 natively (:func:`native_bf16`): there
it is faster (1.57x for ``sac`` on an AVX512-BF16 EPYC, 1.91x with AMX; ``docs/performance.md``), and on
a CPU without (AVX2 only) it would be about 10x slower. It is decided once per run, when the run starts;
``config.json`` and ``status.json`` record the choice (``provenance.bf16_convs``) and a resume elsewhere
keeps it (:func:`settle_bf16`).
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import torch

from .ranges import ConfigError
from .results import read_json

DEVICES = ("auto", "cpu", "cuda")
"""What ``--device`` takes (``cuda:N`` picks GPU ``N``); :func:`resolve_device` resolves them."""


def check_device_name(name) -> str:
    """``name`` if it is one of :data:`DEVICES` or ``cuda:N``; :class:`ConfigError` otherwise."""
    if isinstance(name, str) and (name in DEVICES or (name.startswith("cuda:") and name[5:].isdigit())):
        return name
    raise ConfigError(f"device must be one of {', '.join(DEVICES)} or cuda:N, got {name!r}")


def resolve_device(name: str = "auto") -> torch.device:
    """The torch device ``name`` means on this machine; :class:`ConfigError` (one line) for a CUDA device
    that is not there."""
    name = check_device_name(name)
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cpu":
        return torch.device("cpu")
    if not torch.cuda.is_available():
        build = f"CUDA {torch.version.cuda}" if torch.version.cuda else "CPU only"
        raise ConfigError(f"device {name!r}: torch sees no CUDA GPU here (torch {torch.__version__}, built for "
                          f"{build}); use --device cpu or auto")
    device = torch.device(name)
    if device.index is not None and device.index >= torch.cuda.device_count():
        raise ConfigError(f"device {name!r}: this machine has {torch.cuda.device_count()} CUDA GPU(s)")
    return device


def native_bf16(device: torch.device) -> bool:
    """Whether ``device`` computes bf16 natively: a CPU with AVX512-BF16 or AMX (as torch detects them), a
    CUDA GPU with bf16 units (Ampere or later; not the emulation torch offers on older GPUs)."""
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported(including_emulation=False)
    if device.type != "cpu":
        return False
    probes = (getattr(torch.cpu, name, None) for name in ("_is_avx512_bf16_supported", "_is_amx_tile_supported"))
    return any(probe() for probe in probes if probe is not None)


def run_bf16(run_dir) -> bool | None:
    """The ``bf16_convs`` the run in folder ``run_dir`` computed with, as its config.json recorded when it
    started (``provenance.bf16_convs``); None for a folder that records none (not started, or older)."""
    chosen = (read_json(Path(run_dir) / "config.json", {}, strict=False).get("provenance") or {}).get("bf16_convs")
    return chosen if isinstance(chosen, bool) else None


def settle_bf16(acfg, started: bool | None = None, device: torch.device | None = None):
    """``acfg`` with ``bf16_convs=auto`` decided once per run: ``started``, the choice the run made when it
    began (:func:`run_bf16`, or an exported policy's record), so that a resume or a load on another machine
    kind keeps the run's precision; for a run not begun, what is native on ``device`` (the CPU)."""
    if getattr(acfg, "bf16_convs", None) != "auto":
        return acfg
    chosen = started if isinstance(started, bool) else native_bf16(device or torch.device("cpu"))
    return dataclasses.replace(acfg, bf16_convs=chosen)


def describe(device: torch.device) -> str:
    """``"cpu"`` or ``"cuda:0 (NVIDIA H100 80GB HBM3)"``: what ``config.json`` and ``bench`` record."""
    if device.type != "cuda":
        return device.type
    index = device.index if device.index is not None else torch.cuda.current_device()
    return f"cuda:{index} ({torch.cuda.get_device_name(index)})"


def to_device(batch: dict, device: torch.device) -> dict:
    """A sampled batch's tensors on ``device``: unchanged on the CPU; on a GPU through pinned host memory,
    copied asynchronously (the copy overlaps the work already queued on the GPU)."""
    if device.type == "cpu":
        return batch
    return {k: v.pin_memory().to(device, non_blocking=True) if isinstance(v, torch.Tensor) else v
            for k, v in batch.items()}


class DeviceReplay:
    """A replay buffer (kept in host memory) seen from an agent on ``device``: what it samples arrives
    there (:func:`to_device`), priorities sent back are brought to the host first; everything else
    (adding, checkpoints) is the buffer's own."""

    def __init__(self, replay, device: torch.device):
        self.replay, self.device = replay, device

    def sample(self, *args, **kwargs) -> dict:
        return to_device(self.replay.sample(*args, **kwargs), self.device)

    def sample_sequences(self, *args, **kwargs) -> dict:
        return to_device(self.replay.sample_sequences(*args, **kwargs), self.device)

    def update_priorities(self, index, priorities) -> None:
        host = [t.detach().cpu() if isinstance(t, torch.Tensor) else t for t in (index, priorities)]
        self.replay.update_priorities(*host)

    def __getattr__(self, name):
        return getattr(self.replay, name)

    def __len__(self) -> int:
        return len(self.replay)


def on_device(replay, device: torch.device):
    """``replay`` itself on the CPU, else a :class:`DeviceReplay` view of it."""
    return replay if device.type == "cpu" else DeviceReplay(replay, device)


def module_device(module: torch.nn.Module) -> torch.device:
    """The device of ``module``'s first parameter (the CPU for one without parameters)."""
    for p in module.parameters():
        return p.device
    return torch.device("cpu")
