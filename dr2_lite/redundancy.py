"""Dimensional redundancy reduction: the cross-correlation of Eq. (2) and the RR loss of Eq. (1).

Derived step by step in ``notebooks/03_redundancy_reduction_loss.ipynb``.

Shapes: ``z_a, z_b: (B, D)`` are the online-projector and target-projector outputs of two augmented
views of the same batch of observations (``B`` samples, ``D`` dimensions).
"""
from __future__ import annotations

from typing import NamedTuple

import torch

# The squared norm of a dimension is clamped from below by this before the square root, so an
# all-zero dimension gives C_ij = 0 (not NaN) and its gradient stays finite.
_NORM_EPS = 1e-12


def cross_correlation(z_a: torch.Tensor, z_b: torch.Tensor, center: bool = False) -> torch.Tensor:
    """Batch-normalised cross-correlation matrix ``C`` of Eq. (2), shape ``(D, D)``.

    ``C_ij = sum_b z_a[b,i] z_b[b,j] / (sqrt(sum_b z_a[b,i]^2) * sqrt(sum_b z_b[b,j]^2))``.

    The paper's Eq. (2) does not centre the embeddings (``center=False``, the default). With
    ``center=True`` each dimension's batch mean is subtracted first, so ``C`` becomes the Pearson
    correlation matrix that Barlow Twins (Zbontar et al. 2021) computes from batch-standardised
    embeddings. Entries lie in ``[-1, 1]``; a dimension that is zero over the batch gives a zero row
    (or column), never NaN.
    """
    if z_a.ndim != 2 or z_a.shape != z_b.shape:
        raise ValueError(f"z_a and z_b must both be (B, D); got {tuple(z_a.shape)} and {tuple(z_b.shape)}")
    if center:
        z_a = z_a - z_a.mean(dim=0, keepdim=True)
        z_b = z_b - z_b.mean(dim=0, keepdim=True)
    norm_a = z_a.pow(2).sum(dim=0).clamp_min(_NORM_EPS).sqrt()
    norm_b = z_b.pow(2).sum(dim=0).clamp_min(_NORM_EPS).sqrt()
    return (z_a / norm_a).T @ (z_b / norm_b)


def rr_terms_from_c(c: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The two terms of Eq. (1) from a cross-correlation matrix: ``sum_i (1-C_ii)^2`` and ``sum_{i!=j} C_ij^2``."""
    diag = torch.diagonal(c)
    invariance = (1.0 - diag).pow(2).sum()
    redundancy = c.pow(2).sum() - diag.pow(2).sum()
    return invariance, redundancy


def rr_terms(z_a: torch.Tensor, z_b: torch.Tensor, center: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
    """Invariance term and (unweighted) redundancy-reduction term of Eq. (1).

    Returns ``(sum_i (1 - C_ii)^2, sum_i sum_{j != i} C_ij^2)`` with ``C = cross_correlation(z_a, z_b, center)``.
    """
    return rr_terms_from_c(cross_correlation(z_a, z_b, center=center))


class RRLoss(NamedTuple):
    """Eq. (1) with its parts: the loss, its two terms and the cross-correlation ``C`` they come from."""

    loss: torch.Tensor
    invariance: torch.Tensor
    redundancy: torch.Tensor
    c: torch.Tensor


def rr_loss_terms(z_a: torch.Tensor, z_b: torch.Tensor, lambda_offdiag: float, center: bool = False) -> RRLoss:
    """:func:`rr_loss` with its terms and ``C`` (what the DR2 plug-in runs and logs)."""
    c = cross_correlation(z_a, z_b, center=center)
    invariance, redundancy = rr_terms_from_c(c)
    return RRLoss(invariance + lambda_offdiag * redundancy, invariance, redundancy, c)


def rr_loss(z_a: torch.Tensor, z_b: torch.Tensor, lambda_offdiag: float, center: bool = False) -> torch.Tensor:
    """Redundancy-reduction loss, Eq. (1): ``sum_i (1-C_ii)^2 + lambda_offdiag * sum_{i!=j} C_ij^2``."""
    return rr_loss_terms(z_a, z_b, lambda_offdiag, center=center).loss


def mean_abs_offdiag(c: torch.Tensor) -> torch.Tensor:
    """Mean ``|C_ij|`` over the ``D(D-1)`` off-diagonal entries: a one-number redundancy summary."""
    d = c.shape[0]
    if d < 2:
        return c.new_zeros(())
    return (c.abs().sum() - torch.diagonal(c).abs().sum()) / (d * (d - 1))
