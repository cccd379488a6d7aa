"""PlayVirtual on Atari (Yu et al. 2021): SPR's Rainbow + K-step latent prediction + cycle-consistent
virtual trajectories. The base DR2 is built on for Table 1 (baselines.md §5-6).

One update is DER-lite's (``agents/der.py``: dueling noisy C51, double Q, n-step 10, shift +
intensity) with this auxiliary loss added, on a batch of windows ``o_t, a_t, ..., a_{t+K-1}, o_{t+K}``:

1. ``z_0 = encoder(aug(o_t))`` (the renormalised 64x7x7 map); targets
   ``y_k = target_projection(target_encoder(aug(o_{t+k})))`` with SPR's projection ``q_l1`` (the Q
   head's first layers, noise off, 512-d);
2. forward prediction: ``z_k = T(z_{k-1}, a_{t+k-1})`` with SPR's convolutional transition model,
   loss ``sum_k 2 - 2 cos(predictor(projection(z_k)), y_k)`` (PlayVirtual: fp_weight x K x mean);
3. virtual cycle: ``M = int(aug_num * |A|)`` sequences of uniform random actions; roll ``z_0`` K steps
   forward with ``T`` and back with the backward model ``B`` over the reversed actions, and pull
   the end point onto ``y_0``; weight ramped by ``exp(-5 (1 - t / 50000)^2)`` over the first 50k agent
   steps (PlayVirtual Atari/src/algos.py:154-164).

With DR2 the mask multiplies the 3136-d ``h`` that the Q head reads (as in DER-lite); the prediction
and cycle losses read the unmasked latent, as PlayVirtual's. ``z^A``/``z^B`` as in ``der.py``.

``PlayVirtualAtariConfig`` holds the paper settings; ``PlayVirtualAtariCPUConfig`` (agent
``playvirtual_atari_cpu``) the CPU-sized option: K 5, M = |A| / 2, one update per agent step.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from ..nets import renormalize
from ..ranges import bounded
from .der import DERAgent, DERConfig
from .playvirtual import PlayVirtualLossConfig, playvirtual_loss


@dataclass
class PlayVirtualAtariConfig(PlayVirtualLossConfig, DERConfig):
    """PlayVirtual-Atari's settings on top of SPR's Rainbow (``DERConfig``), baselines.md §5-6, the loss
    settings of :class:`PlayVirtualLossConfig` after DER's."""

    noisy_std: float = 0.1
    """PlayVirtual's noisy-net sigma_0 (Atari/scripts/run.py:108-109; SPR 0.5)."""
    updates_per_step: int = 2
    """SPR/PlayVirtual: 2 updates per agent step (replay ratio 64 / batch 32)."""
    jumps: int = 9
    """K, prediction and cycle steps (README ``--jumps 9 --cycle-step 9``; SPR 5)."""
    vc_warmup_env_steps: int = 200_000
    """Cycle-weight ramp: 50000 sampler iterations (agent steps) x frame skip 4 (algos.py:154-164)."""
    aug_num: float = bounded(2.0, ge=0)
    """M = int(aug_num * |A|) virtual action sequences per sample (models.py:87)."""


@dataclass
class PlayVirtualAtariCPUConfig(PlayVirtualAtariConfig):
    """CPU-SIZED PlayVirtual-Atari: our choice, not the paper's, so a 2-core CPU can afford small runs."""

    updates_per_step: int = 1
    """CPU: 1 update per agent step (paper 2)."""
    jumps: int = 5
    """CPU: K = 5 (SPR's value; paper 9)."""
    aug_num: float = 0.5
    """CPU: M = |A| / 2 virtual sequences (paper 2 |A|)."""
    aux_batch: int | None = 16
    """CPU: 16 windows per auxiliary batch (paper: the 32 of the RL batch)."""


class ConvTransition(nn.Module):
    """SPR's transition model on ``z (B, 64, 7, 7)`` and a discrete action (one-hot planes):
    conv3x3 -> ReLU -> BatchNorm -> conv3x3 -> ReLU -> renormalise (SPR models.py:908-961)."""

    def __init__(self, channels: int, num_actions: int):
        super().__init__()
        self.num_actions = num_actions
        self.conv1 = nn.Conv2d(channels + num_actions, channels, 3, padding=1)
        self.norm = nn.BatchNorm2d(channels)
        self.conv2 = nn.Conv2d(channels, channels, 3, padding=1)

    def forward(self, z: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        planes = F.one_hot(action, self.num_actions).float()[:, :, None, None].expand(-1, -1, *z.shape[2:])
        x = self.norm(torch.relu(self.conv1(torch.cat([z, planes], dim=1))))
        return renormalize(torch.relu(self.conv2(x)))


class PlayVirtualAtariAgent(DERAgent):
    def build_auxiliary(self, num_actions: int) -> None:
        c = self.encoder.latent_shape[0]
        self.forward_model = ConvTransition(c, num_actions)
        self.backward_model = ConvTransition(c, num_actions)
        width = 2 * self.cfg.hidden
        self.predictor = nn.Linear(width, width)  # SPR: Linear(512 -> 512)

    def auxiliary_parameters(self) -> list[nn.Parameter]:
        return [*self.forward_model.parameters(), *self.backward_model.parameters(), *self.predictor.parameters()]

    def _y(self, z: torch.Tensor) -> torch.Tensor:
        """Online prediction in projection space: ``predictor(projection(z))``, ``z (B, 64, 7, 7)``."""
        return self.predictor(self.head.projection(z.flatten(1)))

    def auxiliary_loss(self, h, h_view2, replay, env_step):
        cfg = self.cfg
        k_steps = cfg.jumps
        b = cfg.aux_batch or cfg.batch_size
        seq = replay.sample_sequences(b, k_steps)
        obs, actions = seq["obs"], seq["action"].long()  # (b, K+1, 4, 84, 84), (b, K)
        shape = (-1, *self.encoder.latent_shape)

        z0 = self.encoder(self.augment(obs[:, 0])).view(shape)
        with torch.no_grad():
            h_t = self.target_encoder(self.augment(obs.flatten(0, 1)))
            y = self.target_head.projection(h_t).view(b, k_steps + 1, -1)

        m_virtual = max(1, int(cfg.aug_num * self.num_actions))
        virtual = torch.randint(self.num_actions, (m_virtual * b, k_steps), device=z0.device)
        return playvirtual_loss(cfg, z0, actions, virtual, y, self.forward_model, self.backward_model, self._y, env_step)

