"""CURL (Laskin et al. 2020): pixel SAC + a contrastive loss between two random crops of each observation.

One update is SAC's (``agents/sac.py``) with one more term in the critic/encoder step:

    anchor   = encoder(crop_1(obs))           (the critic's own input, with gradient)
    positive = target_encoder(crop_2(obs))    (the momentum encoder, no gradient)
    L_CURL   = InfoNCE(anchor W positive^T)   (the rest of the batch are the negatives)

Settings from MishaLaskin/curl (``curl_sac.py``, ``train.py``): 100 -> 84 random crops, the 50-d
LayerNorm feature without tanh, bilinear ``W`` initialised ``U[0, 1)``, momentum encoder = the critic's
target encoder (tau 0.05). With DR2 the same second view also gives ``z^B`` (one target pass for both).
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from ..losses import infonce_loss
from ..ranges import bounded
from .sac import SACAgent, SACConfig


@dataclass
class CURLConfig(SACConfig):
    """CURL's SAC settings (``SACConfig``) with its own augmentation and feature."""

    augmentation: str = "crop"
    """CURL renders 100 x 100 and random-crops 84 x 84 (``train.py`` pre_transform_image_size)."""
    tanh_feature: bool = False
    """CURL's encoder stops at the LayerNorm (``output_logits=True``)."""
    curl_weight: float = bounded(1.0, ge=0)
    """Weight of L_CURL in the encoder step (CURL: 1, as a separate optimiser step; see docs)."""


class CURLAgent(SACAgent):
    needs_second_view = True

    def build_auxiliary(self, action_dim: int) -> None:
        f = self.cfg.feature_dim
        self.curl_w = nn.Parameter(torch.rand(f, f))  # CURL: W = torch.rand(z_dim, z_dim)

    def auxiliary_parameters(self) -> list[nn.Parameter]:
        return [self.curl_w]

    def auxiliary_loss(self, h, h_view2, replay, env_step):
        loss = infonce_loss(h, h_view2, self.curl_w)
        return self.cfg.curl_weight * loss, {"curl_loss": loss.item()}
