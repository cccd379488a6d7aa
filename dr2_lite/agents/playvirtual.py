"""PlayVirtual (Yu et al. 2021) on DMC: pixel SAC + SPR-style latent prediction + cycle-consistent
virtual trajectories. The base DR2 is instantiated on in the paper (Tables 2-3, Fig. 4).

One update is SAC's (``agents/sac.py``) with this auxiliary loss added to the encoder/critic step, on a
separate batch of windows ``o_t, a_t, ..., a_{t+K-1}, o_{t+K}`` from the replay buffer:

1. ``z_0 = encoder(aug(o_t))``; targets ``y_k = target_projection(target_encoder(aug(o_{t+k})))``;
2. forward prediction: ``z_k = forward_model(z_{k-1}, a_{t+k-1})`` for k = 1..K, loss
   ``sum_k 2 - 2 cos(predictor(projection(z_k)), y_k)``;
3. virtual cycle: M sequences of random actions ``U[-1, 1]``: roll ``z_0`` K steps forward with the
   forward model, then back with the backward model and the same actions reversed, and pull the end
   point onto ``y_0`` (``2 - 2 cos`` in projection space); its weight ramps up as
   ``exp(-5 (1 - t / 50000)^2)`` over the first 50k env steps.

Settings from microsoft/Playvirtual ``DMControl/src/cycdm_sac.py`` and ``configs/*.yaml`` (see
``docs/implementation-details.md`` for what we changed for the CPU: one encoder step, shared target
encoder, the auxiliary batch tied to the RL batch, one augmentation of ``o_t`` for the cycle target).
"""
from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import torch
from torch import nn

from ..augment import intensity, random_crop, random_shift
from ..losses import normalized_l2
from ..nets import soft_update
from ..ranges import bounded
from .sac import SACAgent, SACConfig


@dataclass
class PlayVirtualLossConfig:
    """The settings of PlayVirtual's prediction and cycle losses (:func:`playvirtual_loss`) and of their
    batch, shared by the DMC and the Atari agent: each agent's config inherits them after its base agent's
    fields (``class C(PlayVirtualLossConfig, SACConfig)``) and redeclares a default where it differs (its
    range stays the one declared here). Defaults: PlayVirtual's DMC ones."""

    jumps: int = bounded(6, ge=1)
    """K, prediction steps (configs: ``jumps: 6``)."""
    fp_weight: float = bounded(1.0, ge=0)
    """Forward-prediction loss weight, summed over the K steps (DMC configs: ``fp_loss_weight: 1``; Atari
    README ``--fp-weight 1``)."""
    vc_weight: float = bounded(1.0, ge=0)
    """Virtual-cycle loss weight (DMC configs: ``vc_loss_weight: 1``; Atari README ``--vc-weight 1``)."""
    vc_warmup_env_steps: int = bounded(50_000, ge=0)
    """Env steps over which the cycle weight ramps up (hard-coded 50000 in ``cycdm_sac.py``)."""
    aux_batch: int | None = bounded(None, ge=1)
    """Windows per auxiliary batch; None means the agent's default: batch_size // 4 on DMC (PlayVirtual: 128
    beside an RL batch of 512), the RL batch size on Atari (SPR draws both from the same 32 samples)."""


@dataclass
class PlayVirtualConfig(PlayVirtualLossConfig, SACConfig):
    """PlayVirtual's DMC settings on top of CURL's SAC (``SACConfig``), the loss settings of
    :class:`PlayVirtualLossConfig` after SAC's."""

    augmentation: str = "crop"
    """100 -> 84 random crops for the RL batch (configs: pre_image_size 100, image_size 84)."""
    tanh_feature: bool = False
    """The CURL encoder: LayerNorm, no tanh."""
    virtual_sequences: int = bounded(10, ge=1)
    """M, virtual action sequences per sample (configs: ``num_aug_actions: 10``)."""
    model_hidden: int = bounded(512, ge=1)
    """Hidden width of the forward and backward transition models (``transition_model.py``)."""
    head_hidden: int = bounded(100, ge=1)
    """Hidden width of the projection and prediction heads (configs: ``latent_dim: 100``)."""
    head_tau: float = bounded(0.05, ge=0, le=1)
    """EMA rate of the target projection (configs: ``encoder_tau: 0.05``)."""


class Transition(nn.Module):
    """Deterministic latent model ``(z, a) -> z'``: Linear -> LayerNorm -> ReLU -> Linear (PlayVirtual)."""

    def __init__(self, feature_dim: int, action_dim: int, hidden: int):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(feature_dim + action_dim, hidden), nn.LayerNorm(hidden), nn.ReLU(),
                                 nn.Linear(hidden, feature_dim))

    def forward(self, z: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([z, action], dim=-1))


def playvirtual_loss(cfg, z0: torch.Tensor, actions: torch.Tensor, virtual: torch.Tensor, y: torch.Tensor,
                     forward_model: nn.Module, backward_model: nn.Module, predict, env_step: int | None):
    """PlayVirtual's auxiliary loss, on DMC and on Atari alike: ``(fp_weight * L_fp + vc_weight * w(t) * L_vc, logs)``.

    ``z0 (b, ...)``: the online latent of ``o_t``; ``actions (b, K, ...)``: the real actions;
    ``virtual (M b, K, ...)``: M random action sequences per sample; ``y (b, K+1, P)``: the target
    projections of ``o_t .. o_{t+K}``; ``predict(z)``: the online prediction in projection space.
    L_fp sums ``2 - 2 cos`` of the K forward predictions with the real actions; L_vc rolls ``z0`` K steps
    forward and back along each virtual sequence and pulls the end onto ``y_0``; ``w(t) =
    exp(-5 (1 - t / T)^2)`` ramps the cycle in over ``T = cfg.vc_warmup_env_steps`` (``env_step`` None: 1).
    """
    k_steps = actions.shape[1]
    z, fp = z0, z0.new_zeros(())
    for k in range(k_steps):
        z = forward_model(z, actions[:, k])
        fp = fp + normalized_l2(predict(z), y[:, k + 1]).mean()

    m_virtual = virtual.shape[0] // z0.shape[0]
    zc = z0.repeat(m_virtual, *([1] * (z0.ndim - 1)))
    for k in range(k_steps):
        zc = forward_model(zc, virtual[:, k])
    for k in reversed(range(k_steps)):
        zc = backward_model(zc, virtual[:, k])
    vc = normalized_l2(predict(zc), y[:, 0].repeat(m_virtual, 1)).mean()

    t = env_step if env_step is not None else cfg.vc_warmup_env_steps
    warm = math.exp(-5.0 * (1.0 - t / cfg.vc_warmup_env_steps) ** 2) if t < cfg.vc_warmup_env_steps else 1.0
    loss = cfg.fp_weight * fp + cfg.vc_weight * warm * vc
    return loss, {"fp_loss": fp.item(), "vc_loss": vc.item(), "vc_warmup": warm}


def _head(feature_dim: int, hidden: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(feature_dim, hidden), nn.ReLU(), nn.Linear(hidden, feature_dim))


class PlayVirtualAgent(SACAgent):
    def build_auxiliary(self, action_dim: int) -> None:
        cfg, f = self.cfg, self.cfg.feature_dim
        self.forward_model = Transition(f, action_dim, cfg.model_hidden)
        self.backward_model = Transition(f, action_dim, cfg.model_hidden)
        self.projection = _head(f, cfg.head_hidden)
        self.predictor = _head(f, cfg.head_hidden)
        self.target_projection = copy.deepcopy(self.projection).requires_grad_(False)
        self.action_dim = action_dim

    def auxiliary_parameters(self) -> list[nn.Parameter]:
        return [*self.forward_model.parameters(), *self.backward_model.parameters(),
                *self.projection.parameters(), *self.predictor.parameters()]

    def _aug(self, x: torch.Tensor) -> torch.Tensor:
        """PlayVirtual's auxiliary augmentation: random crop (or shift) then intensity jitter."""
        x = random_crop(x, 84) if self.cfg.augmentation == "crop" else random_shift(x)
        return intensity(x.float())

    def _y(self, z: torch.Tensor) -> torch.Tensor:
        """Online prediction in projection space: ``predictor(projection(z))``."""
        return self.predictor(self.projection(z))

    def auxiliary_loss(self, h, h_view2, replay, env_step):
        cfg = self.cfg
        k_steps, m_virtual = cfg.jumps, cfg.virtual_sequences
        b = cfg.aux_batch or max(2, h.shape[0] // 4)
        seq = replay.sample_sequences(b, k_steps)
        obs, actions = seq["obs"], seq["action"].float()  # (b, K+1, C, H, W), (b, K, A)

        z0 = self.encoder(self._aug(obs[:, 0]))
        with torch.no_grad():
            flat = self._aug(obs.flatten(0, 1))
            y = self.target_projection(self.target_encoder(flat)).view(b, k_steps + 1, -1)

        virtual = torch.empty(m_virtual * b, k_steps, self.action_dim, device=z0.device).uniform_(-1.0, 1.0)
        return playvirtual_loss(cfg, z0, actions, virtual, y, self.forward_model, self.backward_model, self._y, env_step)

    def after_update(self, batch, h_masked, replay, logs):
        super().after_update(batch, h_masked, replay, logs)
        if self.num_updates % self.cfg.target_update_every == 0:
            soft_update(self.projection, self.target_projection, self.cfg.head_tau)
