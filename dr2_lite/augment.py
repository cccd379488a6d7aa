"""Image augmentations on batches of stacked frames ``x: (B, C, H, W)`` (uint8 or float).

- :func:`random_shift`: DrQ's random shift (replicate-pad by ``pad`` then random crop back to
  ``H x W``), done with integer indices: replicate padding is the same as clamping the source index,
  so no padded copy and no ``grid_sample`` are needed. Integer shifts, as in DrQ; DrQ-v2's
  ``grid_sample`` version also only moves by whole pixels.
- :func:`random_crop`: CURL/RAD's random crop (e.g. 100 -> 84).
- :func:`center_crop`: the deterministic crop used when acting and evaluating.
- :func:`intensity`: SPR/PlayVirtual's intensity jitter ``x * (1 + 0.05 * clip(N(0,1), -2, 2))``.
- :func:`random_overlay` and :func:`random_conv`: SVEA's strong augmentations (float output): an image
  blended over every frame of a sample, or a random 3x3 convolution per sample (``agents/svea.py``).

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


def random_overlay(x: torch.Tensor, images: torch.Tensor, alpha: float = 0.5) -> torch.Tensor:
    """``(1 - alpha) * x + alpha * image`` per sample (SODA/SVEA's random overlay, mixing factor 0.5).

    ``x (B, k*3, H, W)`` (uint8 or float in [0, 255]); ``images (N, 3, S, S)`` float in [0, 255] with
    ``S >= H, W``. Each sample gets one image (the same over its ``k`` stacked frames, as in SODA), an
    ``H x W`` window at a random place of it, flipped left-right with probability 1/2. Returns float.
    """
    b, c, h, w = x.shape
    n, _, s_h, s_w = images.shape
    if c % 3 or s_h < h or s_w < w:
        raise ValueError(f"random_overlay needs RGB stacks (k*3 channels) and images at least {h}x{w}; "
                         f"got {c} channels, images {s_h}x{s_w}")
    pick = images[torch.randint(0, n, (b,), device=x.device)]
    top = torch.randint(0, s_h - h + 1, (b,), device=x.device)
    left = torch.randint(0, s_w - w + 1, (b,), device=x.device)
    window = _gather_window(pick, top, left, h, w, clamp=False)
    flip = torch.rand(b, device=x.device) < 0.5
    window = torch.where(flip[:, None, None, None], window.flip(-1), window)
    return (1.0 - alpha) * x.float() + alpha * window.repeat(1, c // 3, 1, 1)


def random_conv(x: torch.Tensor) -> torch.Tensor:
    """SVEA's random convolution (its official strong augmentation): per sample one random 3x3 conv
    ``RGB -> RGB`` (weights ``N(0, 1)``, replicate padding) on every stacked frame, through a sigmoid.

    ``x (B, k*3, H, W)`` in [0, 255]; returns float in [0, 255].
    """
    b, c, h, w = x.shape
    if c % 3:
        raise ValueError(f"random_conv needs RGB stacks (k*3 channels), got {c}")
    k = c // 3
    weights = torch.randn(b * 3, 3, 3, 3, device=x.device)
    frames = (x.float() / 255.0).reshape(b, k, 3, h, w).transpose(0, 1).reshape(k, b * 3, h, w)
    frames = torch.nn.functional.pad(frames, (1, 1, 1, 1), mode="replicate")
    out = torch.sigmoid(torch.nn.functional.conv2d(frames, weights, groups=b)) * 255.0
    return out.reshape(k, b, 3, h, w).transpose(0, 1).reshape(b, c, h, w)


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
