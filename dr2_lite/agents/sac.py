"""Pixel SAC with random-shift augmentation (the RAD/DrQ recipe), the base every DMC agent extends.

One update, top to bottom (the template ``base.Agent.update_once``, with SAC's hooks):

1. sample a batch, augment ``obs`` and ``next_obs`` (random shift, or CURL's random crop);
2. TD target from the *target* encoder and target critic: ``r + gamma^n (min Q' - alpha log pi)``;
3. critic (+ encoder) step on the TD loss, plus the base agent's auxiliary loss (none here; CURL's
   InfoNCE, PlayVirtual's prediction and cycle losses in their files), plus ``beta * L_RR`` when DR2 is
   on (Eq. 4, mask frozen);
4. DR2 meta step: the mask from the TD loss only (Eq. 5-6), by default with the trial step over the
   weights after the conv stack (``DR2Config.meta_scope``);
5. every 2 updates: actor and temperature on the (detached) masked representation;
6. every 2 updates: soft target updates (Q 0.01, encoder 0.05, DR2's target projector)
   (``after_update``).

With DR2, ``z^A = projector(encoder(aug_1(obs)))`` and ``z^B = target_projector(target_encoder(aug_2(obs)))``,
and the mask multiplies the 50-d representation that both the actor and the critic read.
Hyper-parameters are CURL's / PlayVirtual's SAC (see ``SACConfig``).
"""
from __future__ import annotations

import copy
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from ..augment import AUGMENTATIONS, augment, center_crop
from ..nets import STATE_ENCODERS, Actor, Critic, Encoder, StateEncoder, soft_update
from ..plasticity import dormant_ratio
from ..plugin import DR2Config, MetaObjective
from ..ranges import bounded, check_fields, one_of
from .base import Agent


@dataclass
class SACConfig:
    """SAC hyper-parameters (CURL ``train.py``/``curl_sac.py``; PlayVirtual ``DMControl/src/configs``).

    Each field's valid values are declared beside it (:mod:`dr2_lite.ranges`) and checked whenever a
    config is built; a subclass that changes a default keeps the range declared here."""

    batch_size: int = bounded(512, ge=2)
    """PlayVirtual's configs use 512 on all six tasks (CURL's cartpole script: 128)."""
    lr: float = bounded(1e-3, gt=0)
    """Adam lr of actor, critic and encoder (CURL; PlayVirtual uses 2e-4 for cheetah_run)."""
    alpha_lr: float = bounded(1e-4, gt=0)
    """Adam lr of log(alpha), with beta1 0.5 (CURL)."""
    init_temperature: float = bounded(0.1, gt=0)
    """Initial alpha (CURL)."""
    gamma: float = bounded(0.99, ge=0, le=1)
    """Discount (CURL)."""
    tau_q: float = bounded(0.01, ge=0, le=1)
    """Soft-update rate of the target Q heads (CURL)."""
    tau_encoder: float = bounded(0.05, ge=0, le=1)
    """Soft-update rate of the target encoder (CURL)."""
    actor_update_every: int = bounded(2, ge=1)
    """Actor and temperature step every this many updates (CURL)."""
    target_update_every: int = bounded(2, ge=1)
    """Soft target updates every this many updates (CURL)."""
    hidden_dim: int = bounded(1024, ge=1)
    """Width of the actor and critic MLPs (CURL)."""
    feature_dim: int = bounded(50, ge=1)
    """Width of the encoder's representation (CURL)."""
    num_filters: int = bounded(32, ge=1)
    """CURL: 32; PlayVirtual's configs: 64."""
    tanh_feature: bool = True
    """LayerNorm + tanh feature (DrQ); CURL/PlayVirtual stop at LayerNorm."""
    augmentation: str = one_of("shift", AUGMENTATIONS)
    """``shift`` (DrQ/RAD, 84 px renders), ``crop`` (CURL, 100 px renders cropped to 84) or ``none``
    (the confounder lab's state vectors: DR2's two views then differ only by online vs target networks)."""
    n_step: int = bounded(1, ge=1)
    """n-step TD targets (1 in CURL/PlayVirtual; DrQ-v2 uses 3)."""
    bf16_convs: bool | Literal["auto"] = False
    """Run the encoder convs in bf16 autocast: faster where the device has native bf16 (AVX512-BF16 or AMX
    CPUs, Ampere+ GPUs), about 10x slower on AVX2-only CPUs, different numerics (see docs). ``auto``: on
    exactly where it is native (``device.native_bf16``), decided when a run starts and kept by its resumes."""
    state_encoder: str = one_of("mlp", STATE_ENCODERS)
    """Confounder-lab tasks (state vectors) only: ``mlp`` or ``dimwise`` (``nets.StateEncoder``)."""
    state_hidden_dim: int = bounded(256, ge=1)
    """Confounder-lab tasks only: hidden width of the ``mlp`` state encoder."""

    def __post_init__(self):
        check_fields(self)

    @property
    def render_size(self) -> int:
        return 100 if self.augmentation == "crop" else 84


TASK_OVERRIDES = {"cheetah_run": {"lr": 2e-4}}  # PlayVirtual configs/cheetah_run.yaml:21,26,34
STATE_OVERRIDES = {"hidden_dim": 256, "augmentation": "none"}
"""What the confounder lab's state tasks change (``resolve.agent_config``): 1024-wide MLPs are sized for
pixels and cost 16x the compute; shifting or cropping a state vector means nothing."""


@contextmanager
def frozen(module: nn.Module):
    """Temporarily stop gradients into ``module``'s parameters (e.g. the critic inside the actor loss)."""
    params = [p for p in module.parameters() if p.requires_grad]
    for p in params:
        p.requires_grad_(False)
    try:
        yield
    finally:
        for p in params:
            p.requires_grad_(True)


class EncoderQ(nn.Module):
    """``(x, mask, action) -> (Q1, Q2)`` through encoder, mask and critic: the function of theta whose
    TD loss is L_RL in DR2's meta step (evaluated with ``functional_call``). ``x`` is pixels, or the
    conv features when ``from_conv`` (DR2's ``meta_scope='head'``: the trial step skips the convs);
    ``mask`` applies Eq. 3 at the meta step's trial logits."""

    def __init__(self, encoder: Encoder, critic: Critic):
        super().__init__()
        self.encoder, self.critic = encoder, critic

    def forward(self, x: torch.Tensor, mask, from_conv: bool, action: torch.Tensor):
        h = self.encoder.forward_head(x) if from_conv else self.encoder(x)
        return self.critic(mask(h), action)


def twin_td_loss(q: tuple[torch.Tensor, torch.Tensor], target_q: torch.Tensor) -> torch.Tensor:
    """The critic's TD loss: MSE of both Q heads to the target."""
    return F.mse_loss(q[0], target_q) + F.mse_loss(q[1], target_q)


class SACAgent(Agent):
    """Pixel SAC; ``dr2`` (a :class:`DR2Config`) turns it into SAC + DR2."""

    def __init__(self, obs_shape: tuple[int, int, int], action_shape: tuple[int, ...], cfg: SACConfig,
                 dr2: DR2Config | None = None):
        super().__init__()
        self.cfg = cfg
        action_dim = int(np.prod(action_shape))
        if len(obs_shape) == 1:  # a state vector (the confounder lab)
            self.encoder = StateEncoder(obs_shape[0], cfg.feature_dim, cfg.state_hidden_dim, cfg.state_encoder,
                                        tanh=cfg.tanh_feature)
        else:
            self.encoder = Encoder((obs_shape[0], 84, 84), cfg.feature_dim, cfg.num_filters, tanh=cfg.tanh_feature)
        feature_dim = self.encoder.feature_dim
        self.critic = Critic(feature_dim, action_dim, cfg.hidden_dim)
        self.actor = self.build_actor(feature_dim, action_dim)
        self.encoder.bf16 = cfg.bf16_convs
        self.target_encoder = copy.deepcopy(self.encoder).requires_grad_(False)
        self.target_critic = copy.deepcopy(self.critic).requires_grad_(False)
        self.build_policy_extras(feature_dim, action_dim)
        self.attach_dr2(feature_dim, dr2)
        self.encoder_q = EncoderQ(self.encoder, self.critic)
        self.build_auxiliary(action_dim)

        self.critic_optimizer = torch.optim.Adam(self.theta_parameters(self.encoder, self.critic), lr=cfg.lr)
        self.build_policy_optimizers()

    # ------------------------------------------------------------------ the policy (DrM's is another)
    def build_actor(self, feature_dim: int, action_dim: int) -> nn.Module:
        """SAC's tanh-Gaussian actor."""
        return Actor(feature_dim, action_dim, self.cfg.hidden_dim)

    def build_policy_extras(self, feature_dim: int, action_dim: int) -> None:
        """What the policy needs beside the actor: SAC's temperature ``log_alpha`` and entropy target."""
        self.log_alpha = nn.Parameter(torch.tensor(float(np.log(self.cfg.init_temperature))))
        self.target_entropy = -float(action_dim)

    def build_policy_optimizers(self) -> None:
        """The actor's Adam and the temperature's (beta1 0.5, CURL)."""
        self.actor_optimizer = torch.optim.Adam(self.actor.parameters(), lr=self.cfg.lr)
        self.alpha_optimizer = torch.optim.Adam([self.log_alpha], lr=self.cfg.alpha_lr, betas=(0.5, 0.999))

    @property
    def theta_optimizer(self) -> torch.optim.Optimizer:
        """The critic's optimiser: encoder, critic, the base agent's modules and DR2's projector (theta)."""
        return self.critic_optimizer

    def rl_loss(self, h_masked: torch.Tensor, batch: dict, target: torch.Tensor) -> tuple[torch.Tensor, dict]:
        """The critic's loss on the (masked) online representation ``h_masked`` of the augmented
        ``batch["obs"]``: the TD loss of both Q heads here; SVEA adds the TD loss of a strongly augmented view."""
        q1, q2 = self.critic(h_masked, batch["action"])
        loss = twin_td_loss((q1, q2), target)
        return loss, {"critic_loss": loss.item(), "q_mean": q1.mean().item()}

    # ------------------------------------------------------------------ acting
    test_mask: torch.Tensor | None = None
    """A fixed 0/1 (or any) weight per representation dimension applied when acting, on top of DR2's
    mask: the random test-time masking of the paper's Fig. 2 (``analysis.masked_evaluation``)."""

    def policy_features(self, x: torch.Tensor) -> torch.Tensor:
        """The representation the actor reads for pixels ``x (B, k*C, 84, 84)``: masked, test mask applied."""
        h = self.masked(self.encoder(x))
        return h if self.test_mask is None else h * self.test_mask

    def policy_action(self, h: torch.Tensor, deterministic: bool = False) -> torch.Tensor:
        """The actor's action for a representation ``h``: sampled, or its mean when ``deterministic``."""
        return self.actor(h, deterministic=deterministic)[0]

    def mean_action(self, h: torch.Tensor) -> torch.Tensor:
        """The actor's mean action (with gradient) for a representation ``h``: what Grad-CAM explains."""
        return self.policy_action(h, deterministic=True)

    @torch.no_grad()
    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """Action in ``[-1, 1]^A`` for one stacked uint8 observation ``(k*C, H, W)`` (or a state vector)."""
        x = torch.from_numpy(obs)[None].to(self.device)
        x = center_crop(x, 84) if x.ndim == 4 else x
        return self.policy_action(self.policy_features(x), deterministic)[0].cpu().numpy()

    def agent_optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {"critic": self.critic_optimizer, "actor": self.actor_optimizer, "alpha": self.alpha_optimizer}

    # ------------------------------------------------------------------ learning (the hooks of base.Agent)
    def augment(self, x: torch.Tensor) -> torch.Tensor:
        return augment(x, self.cfg.augmentation)

    def represent(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(h, conv features)``: the trial step of ``meta_scope="head"`` starts after the conv stack."""
        conv = self.encoder.forward_conv(obs)
        return self.encoder.forward_head(conv), conv

    def rl_target(self, batch: dict, h_next: torch.Tensor) -> torch.Tensor:
        return self._td_from_features(h_next, batch["reward"], batch["discount"])

    def meta_objective(self, batch: dict, features: torch.Tensor, target: torch.Tensor) -> MetaObjective:
        """DR2's L_RL of Eq. 5-6: the critic's TD loss through encoder, mask and critic, with the conv
        features for ``meta_scope="head"`` (the trial step then skips the conv stack)."""
        return MetaObjective(self.encoder_q, inputs=batch["obs"], features=features,
                             feature_prefix="encoder.convs.", loss=twin_td_loss, net_args=(batch["action"],),
                             loss_args=(target,))

    def policy_dormant_ratio(self, h_masked: torch.Tensor) -> float:
        """The actor MLP's dormant ratio (its three linear layers; the trunk is the encoder's)."""
        return dormant_ratio(self.actor.net, h_masked)

    def after_update(self, batch: dict, h_masked: torch.Tensor, replay, logs: dict) -> None:
        """Every ``actor_update_every`` updates the actor and temperature on the (detached) masked
        representation; every ``target_update_every`` the soft target updates (and DR2's)."""
        cfg = self.cfg
        if self.num_updates % cfg.actor_update_every == 0:
            logs.update(self._update_actor(h_masked.detach()))
        if self.num_updates % cfg.target_update_every == 0:
            soft_update(self.critic, self.target_critic, cfg.tau_q)
            soft_update(self.encoder, self.target_encoder, cfg.tau_encoder)
            self.dr2.update_target()

    def _td_from_features(self, h_next, reward, discount) -> torch.Tensor:
        """``r + gamma^n (min Q'(s', a') - alpha log pi(a'|s'))`` from the target encoder's ``h_next``."""
        h_next = self.masked(h_next)
        next_action, next_log_prob = self.actor(h_next)
        tq1, tq2 = self.target_critic(h_next, next_action)
        return reward + discount * (torch.min(tq1, tq2) - self.log_alpha.exp() * next_log_prob)

    def _update_actor(self, h: torch.Tensor) -> dict[str, float]:
        action, log_prob = self.actor(h)
        with frozen(self.critic):
            q1, q2 = self.critic(h, action)
        alpha = self.log_alpha.exp().detach()
        actor_loss = (alpha * log_prob - torch.min(q1, q2)).mean()
        self.actor_optimizer.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_optimizer.step()

        alpha_loss = -(self.log_alpha * (log_prob.detach() + self.target_entropy)).mean()
        self.alpha_optimizer.zero_grad(set_to_none=True)
        alpha_loss.backward()
        self.alpha_optimizer.step()
        return {"actor_loss": actor_loss.item(), "alpha": alpha.item(), "entropy": -log_prob.mean().item()}
