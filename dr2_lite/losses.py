"""Representation losses of the base agents DR2 plugs into (ground floor: plain torch).

- :func:`infonce_loss`: CURL's contrastive loss with a bilinear similarity (Laskin et al. 2020).
- :func:`normalized_l2`: SPR/PlayVirtual's prediction loss, ``||a/|a| - b/|b|||^2 = 2 - 2 cos(a, b)``.
- :func:`project_distribution`: C51's projection of a shifted return distribution onto its atoms.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F


def infonce_loss(anchor: torch.Tensor, positive: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """CURL's InfoNCE: ``logits = anchor W positive^T``, the diagonal holds each anchor's positive.

    ``anchor, positive: (B, F)``, ``w: (F, F)``; the other ``B - 1`` positives are the negatives.
    The row maximum is subtracted before the cross-entropy (CURL; it does not change the loss).
    """
    logits = anchor @ w @ positive.T
    logits = logits - logits.max(dim=1, keepdim=True).values
    return F.cross_entropy(logits, torch.arange(anchor.shape[0], device=anchor.device))


def normalized_l2(prediction: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Per-sample ``2 - 2 cos(prediction, target)`` over the last dimension, shape ``(...)``."""
    return 2.0 - 2.0 * F.cosine_similarity(prediction, target, dim=-1, eps=1e-8)


def project_distribution(probs: torch.Tensor, reward: torch.Tensor, discount: torch.Tensor,
                         support: torch.Tensor) -> torch.Tensor:
    """C51's projection of ``r + discount * z`` (``probs (B, N)`` on ``support (N,)``) back onto the support.

    ``reward, discount: (B, 1)``. Each shifted atom's mass is split between its two nearest atoms.
    """
    n, v_min, v_max = support.numel(), support[0].item(), support[-1].item()
    dz = (v_max - v_min) / (n - 1)
    tz = (reward + discount * support[None, :]).clamp(v_min, v_max)
    b = (tz - v_min) / dz
    lower, upper = b.floor().long(), b.ceil().long()
    same = lower == upper  # landed exactly on an atom: give it all the mass
    out = torch.zeros_like(probs)
    out.scatter_add_(1, lower, probs * (upper.float() - b + same.float()))
    out.scatter_add_(1, upper, probs * (b - lower.float()))
    return out
