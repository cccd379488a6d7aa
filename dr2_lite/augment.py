"""Image augmentations on batches of stacked frames ``x: (B, C, H, W)`` (uint8 or float).

- :func:`random_shift`: DrQ's random shift (replicate-pad by ``pad`` then random crop back to
  ``H x W``), done with integer indices: replicate padding is the same as clamping the source index,
  so no padded copy and no ``grid_sample`` are needed. Integer shifts, as in DrQ; DrQ-v2's
  ``grid_sample`` version also only moves by whole pixels.
- :func:`random_crop`: CURL/RAD's random crop (e.g. 100 -> 84).
- :func:`center_crop`: the deterministic crop used when acting and evaluating.
- :func:`intensity`: SPR/PlayVirtual's intensity jitter ``x * (1 + 0.05 * clip(N(0,1), -2, 2))``.

Random draws use torch's global generator, so a seeded run is reproducible.
"""
from __future__ import annotations

import torch


def _gather_window(x: torch.Tensor, top: torch.Tensor, left: torch.Tensor, out_h: int, out_w: int,
                   clamp: bool) -> torch.Tensor:
    """Per-sample window ``x[b, :, top_b : top_b+out_h, left_b : left_b+out_w]`` by index gathering.

    The result is laid out channels-last in memory (the fast layout for CPU convolutions).
    """
    b, _, h, w = x.shape
    rows = top[:, None] + torch.arange(out_h, device=x.device)[None, :]  # (B, out_h)
    cols = left[:, None] + torch.arange(out_w, device=x.device)[None, :]  # (B, out_w)
    if clamp:
        rows, cols = rows.clamp_(0, h - 1), cols.clamp_(0, w - 1)
    batch = torch.arange(b, device=x.device)[:, None, None]
    # Advanced indices around a slice put the indexed dims first: (B, out_h, out_w, C).
    window = x[batch, :, rows[:, :, None], cols[:, None, :]]
    return window.permute(0, 3, 1, 2)


def random_shift(x: torch.Tensor, pad: int = 4) -> torch.Tensor:
    """DrQ random shift: each sample moved by an integer offset in ``[-pad, pad]`` on both axes, edges replicated."""
    b, _, h, w = x.shape
    top = torch.randint(0, 2 * pad + 1, (b,), device=x.device) - pad
    left = torch.randint(0, 2 * pad + 1, (b,), device=x.device) - pad
    return _gather_window(x, top, left, h, w, clamp=True)


def random_crop(x: torch.Tensor, size: int = 84) -> torch.Tensor:
    """CURL/RAD random crop of a ``size x size`` window from each (larger) sample."""
    b, _, h, w = x.shape
    if h < size or w < size:
        raise ValueError(f"cannot crop {size}x{size} from {h}x{w} frames")
    top = torch.randint(0, h - size + 1, (b,), device=x.device)
    left = torch.randint(0, w - size + 1, (b,), device=x.device)
    return _gather_window(x, top, left, size, size, clamp=False)


def center_crop(x: torch.Tensor, size: int = 84) -> torch.Tensor:
    """Central ``size x size`` window of ``x: (..., H, W)``; identity when already that size."""
    h, w = x.shape[-2:]
    top, left = (h - size) // 2, (w - size) // 2
    return x[..., top:top + size, left:left + size]


def intensity(x: torch.Tensor, scale: float = 0.05) -> torch.Tensor:
    """Per-sample brightness jitter of SPR/PlayVirtual: ``x * (1 + scale * clip(N(0,1), -2, 2))`` (float input)."""
    noise = torch.randn(x.shape[0], 1, 1, 1, device=x.device).clamp_(-2.0, 2.0)
    return x * (1.0 + scale * noise)


AUGMENTATIONS = ("shift", "crop", "none")  # names accepted by augment()


def augment(x: torch.Tensor, kind: str, out_size: int = 84) -> torch.Tensor:
    """Apply the named training augmentation (``shift`` or ``crop``) to a uint8 batch; ``none`` gives
    ``x`` back (the confounder lab's state vectors)."""
    if kind == "none":
        return x
    if kind == "shift":
        return random_shift(center_crop(x, out_size))
    if kind == "crop":
        return random_crop(x, out_size)
    raise ValueError(f"unknown augmentation {kind!r}; choose one of {', '.join(AUGMENTATIONS)}")
