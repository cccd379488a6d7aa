"""The yardstick: a plain DrQ-v2-style pixel SAC update, written the obvious way.

Every speed in ``python -m dr2_lite bench`` is also given as a ratio to this update measured in the
same run, because absolute times on shared 2-core machines move by +-20 % from run to run.

Same architecture as ``dr2_lite``'s ``sac`` (4 convs of 32 filters, strides 2,1,1,1, a 50-d
LayerNorm+tanh trunk, twin-Q and actor MLPs of 1024), but none of its speed work: default (NCHW)
memory format, ``x / 255 - 0.5`` as separate ops, DrQ-v2's ``grid_sample`` random shift of an
explicitly padded copy, separate actor and critic trunks (DrQ-v2), and the actor's own encoder pass
on the observation. One call of :meth:`ReferenceSAC.update` = critic + encoder step, actor step,
temperature step and soft target update (every update), from a uint8 batch already in memory.
"""
from __future__ import annotations

import copy
import math

import torch
import torch.nn.functional as F
from torch import nn


def grid_sample_shift(x: torch.Tensor, pad: int = 4) -> torch.Tensor:
    """DrQ-v2's random shift: replicate-pad, then bilinear ``grid_sample`` at integer offsets."""
    n, _, h, w = x.shape
    x = F.pad(x, (pad,) * 4, mode="replicate")
    eps = 1.0 / (h + 2 * pad)
    arange = torch.linspace(-1.0 + eps, 1.0 - eps, h + 2 * pad, device=x.device)[:h]
    arange = arange.unsqueeze(0).repeat(h, 1).unsqueeze(2)
    base = torch.cat([arange, arange.transpose(1, 0)], dim=2).unsqueeze(0).repeat(n, 1, 1, 1)
    shift = torch.randint(0, 2 * pad + 1, (n, 1, 1, 2), device=x.device).float() * 2.0 / (h + 2 * pad)
    return F.grid_sample(x, base + shift, padding_mode="zeros", align_corners=False)


class ConvEncoder(nn.Module):
    def __init__(self, channels: int = 9, filters: int = 32):
        super().__init__()
        self.convs = nn.Sequential(nn.Conv2d(channels, filters, 3, stride=2), nn.ReLU(),
                                   nn.Conv2d(filters, filters, 3, stride=1), nn.ReLU(),
                                   nn.Conv2d(filters, filters, 3, stride=1), nn.ReLU(),
                                   nn.Conv2d(filters, filters, 3, stride=1), nn.ReLU())
        self.out_dim = filters * 35 * 35

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.convs(obs / 255.0 - 0.5).flatten(1)


def trunk(in_dim: int, feature_dim: int = 50) -> nn.Sequential:
    return nn.Sequential(nn.Linear(in_dim, feature_dim), nn.LayerNorm(feature_dim), nn.Tanh())


def mlp(in_dim: int, out_dim: int, hidden: int = 1024) -> nn.Sequential:
    return nn.Sequential(nn.Linear(in_dim, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
                         nn.Linear(hidden, out_dim))


class ReferenceSAC(nn.Module):
    def __init__(self, action_dim: int = 1, channels: int = 9, lr: float = 1e-3):
        super().__init__()
        self.encoder = ConvEncoder(channels)
        d = self.encoder.out_dim
        self.critic_trunk, self.actor_trunk = trunk(d), trunk(d)
        self.q1, self.q2 = mlp(50 + action_dim, 1), mlp(50 + action_dim, 1)
        self.actor = mlp(50, 2 * action_dim)
        self.target = copy.deepcopy(nn.ModuleList([self.encoder, self.critic_trunk, self.q1, self.q2]))
        self.log_alpha = nn.Parameter(torch.tensor(math.log(0.1)))
        critic_params = [*self.encoder.parameters(), *self.critic_trunk.parameters(),
                         *self.q1.parameters(), *self.q2.parameters()]
        self.critic_opt = torch.optim.Adam(critic_params, lr=lr)
        self.actor_opt = torch.optim.Adam([*self.actor_trunk.parameters(), *self.actor.parameters()], lr=lr)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=1e-4, betas=(0.5, 0.999))
        self.target_entropy = -float(action_dim)

    def policy(self, feature: torch.Tensor):
        mu, log_std = self.actor(feature).chunk(2, dim=-1)
        std = torch.tanh(log_std).add(1).mul(6).sub(10).exp()
        noise = torch.randn_like(mu)
        pre = mu + noise * std
        action = torch.tanh(pre)
        log_prob = (-0.5 * noise ** 2 - std.log() - 0.5 * math.log(2 * math.pi)).sum(-1, keepdim=True)
        log_prob = log_prob - torch.log(1 - action ** 2 + 1e-6).sum(-1, keepdim=True)
        return action, log_prob

    def update(self, obs, action, reward, next_obs, discount, gamma_tau=(0.99, 0.01, 0.05)):
        _, tau_q, tau_enc = gamma_tau
        obs, next_obs = grid_sample_shift(obs.float()), grid_sample_shift(next_obs.float())
        with torch.no_grad():
            enc_t, trunk_t, q1_t, q2_t = self.target
            next_action, next_log_prob = self.policy(self.actor_trunk(self.encoder(next_obs)))
            h_t = trunk_t(enc_t(next_obs))
            ha = torch.cat([h_t, next_action], -1)
            target_q = reward + discount * (torch.min(q1_t(ha), q2_t(ha)) - self.log_alpha.exp() * next_log_prob)
        h = self.critic_trunk(self.encoder(obs))
        ha = torch.cat([h, action], -1)
        critic_loss = F.mse_loss(self.q1(ha), target_q) + F.mse_loss(self.q2(ha), target_q)
        self.critic_opt.zero_grad()
        critic_loss.backward()
        self.critic_opt.step()

        feature = self.actor_trunk(self.encoder(obs).detach())
        pi, log_prob = self.policy(feature)
        ha = torch.cat([h.detach(), pi], -1)
        actor_loss = (self.log_alpha.exp().detach() * log_prob - torch.min(self.q1(ha), self.q2(ha))).mean()
        self.actor_opt.zero_grad()
        actor_loss.backward()
        self.actor_opt.step()
        alpha_loss = -(self.log_alpha * (log_prob.detach() + self.target_entropy)).mean()
        self.alpha_opt.zero_grad()
        alpha_loss.backward()
        self.alpha_opt.step()
        with torch.no_grad():
            online = [self.encoder, self.critic_trunk, self.q1, self.q2]
            for i, (net, tgt) in enumerate(zip(online, self.target)):
                tau = tau_enc if i == 0 else tau_q
                for p, tp in zip(net.parameters(), tgt.parameters()):
                    tp.mul_(1 - tau).add_(tau * p)
        return critic_loss.item()


def random_batch(batch: int, action_dim: int = 1, channels: int = 9, size: int = 84, seed: int = 0):
    """A uint8 batch as a replay buffer would return it (the sampling cost is not part of the update)."""
    g = torch.Generator().manual_seed(seed)
    obs = torch.randint(0, 256, (batch, channels, size, size), generator=g, dtype=torch.uint8)
    next_obs = torch.randint(0, 256, (batch, channels, size, size), generator=g, dtype=torch.uint8)
    action = torch.rand(batch, action_dim, generator=g) * 2 - 1
    return obs, action, torch.rand(batch, 1, generator=g), next_obs, torch.full((batch, 1), 0.99)
