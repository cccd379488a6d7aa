"""Networks shared by the agents. DMC: pixel ``Encoder``, the lab's ``StateEncoder``, tanh-Gaussian
``Actor``, twin-Q ``Critic``, ``mlp``. Atari: the Nature-CNN ``AtariEncoder`` with SPR's ``renormalize``,
the ``DuelingHead`` of ``NoisyLinear`` layers (SPR's Rainbow; ``agents/der.py``).

Architecture of the CURL / SAC-AE line (CURL ``encoder.py`` and ``curl_sac.py``): four 3x3 convs with
strides 2,1,1,1, a linear trunk to a 50-d feature, LayerNorm (and tanh, as in DrQ); MLPs of 1024;
orthogonal init for linear layers and delta-orthogonal init for convs.
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn


def weight_init(m: nn.Module) -> None:
    """Orthogonal init for Linear, delta-orthogonal (centre tap, ReLU gain) for Conv2d, zero biases (CURL)."""
    if isinstance(m, nn.Linear):
        nn.init.orthogonal_(m.weight.data)
        if m.bias is not None:
            m.bias.data.fill_(0.0)
    elif isinstance(m, nn.Conv2d):
        m.weight.data.fill_(0.0)
        mid = m.weight.size(2) // 2
        nn.init.orthogonal_(m.weight.data[:, :, mid, mid], nn.init.calculate_gain("relu"))
        if m.bias is not None:
            m.bias.data.fill_(0.0)


def mlp(in_dim: int, hidden: int, out_dim: int, depth: int = 2) -> nn.Sequential:
    """``depth`` hidden layers of width ``hidden`` with ReLU, then a linear output."""
    layers, d = [], in_dim
    for _ in range(depth):
        layers += [nn.Linear(d, hidden), nn.ReLU(inplace=True)]
        d = hidden
    layers.append(nn.Linear(d, out_dim))
    return nn.Sequential(*layers)


class Encoder(nn.Module):
    """Pixels ``(B, C, H, W)`` uint8 -> representation ``h (B, feature_dim)``.

    Normalises ``x / 255 - 0.5`` inside (one fused pass), convs run channels-last, then
    Linear -> LayerNorm (-> tanh). ``h`` is the representation DR2 masks.
    """

    def __init__(self, obs_shape: tuple[int, int, int], feature_dim: int = 50, num_filters: int = 32,
                 num_layers: int = 4, tanh: bool = True):
        super().__init__()
        c, h, w = obs_shape
        convs = [nn.Conv2d(c, num_filters, 3, stride=2)]
        for _ in range(num_layers - 1):
            convs.append(nn.Conv2d(num_filters, num_filters, 3, stride=1))
        self.convs = nn.ModuleList(convs)
        out_h = (h - 3) // 2 + 1 - 2 * (num_layers - 1)
        out_w = (w - 3) // 2 + 1 - 2 * (num_layers - 1)
        self.conv_dim = num_filters * out_h * out_w
        self.trunk = nn.Linear(self.conv_dim, feature_dim)
        self.norm = nn.LayerNorm(feature_dim)
        self.tanh = tanh
        self.feature_dim = feature_dim
        self.apply(weight_init)
        self.to(memory_format=torch.channels_last)

    bf16 = False
    """Run the convs under bf16 autocast (pays on CPUs with AMX or AVX512-BF16, and on bf16 GPUs; 10x slower on
    AVX2-only CPUs); weights, trunk and losses stay fp32."""

    def conv_maps(self, obs: torch.Tensor) -> torch.Tensor:
        """The last conv layer's activations ``(B, filters, 35, 35)`` (what Grad-CAM looks at)."""
        dev = obs.device
        x = torch.addcmul(torch.tensor(-0.5, device=dev), obs.float(), torch.tensor(1.0 / 255.0, device=dev))
        x = x.contiguous(memory_format=torch.channels_last)
        with torch.autocast(dev.type, dtype=torch.bfloat16, enabled=self.bf16):
            for conv in self.convs:
                x = torch.relu(conv(x))
        return x.float()

    def forward_conv(self, obs: torch.Tensor) -> torch.Tensor:
        return self.conv_maps(obs).flatten(1)

    def forward_head(self, conv: torch.Tensor) -> torch.Tensor:
        h = self.norm(self.trunk(conv))
        return torch.tanh(h) if self.tanh else h

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.forward_head(self.forward_conv(obs))


STATE_ENCODERS = ("mlp", "dimwise")


class StateEncoder(nn.Module):
    """State vectors ``(B, D)`` -> representation ``h`` for the confounder lab (``dr2_lite/lab.py``).

    - ``mlp``: Linear(D, hidden) - ReLU - Linear(hidden, feature_dim) - LayerNorm (- tanh): the conv
      encoder's trunk and head with an MLP in place of the convs; the mask weighs mixed latent dimensions.
    - ``dimwise``: ``h_i = a_i x_i + b_i`` (``feature_dim = D``): no mixing, so DR2's mask weighs the
      observation dimensions themselves and can be read against which of them are confounders.

    It has the conv encoder's interface: :meth:`forward_conv` (here: the float input; nothing that
    DR2's ``meta_scope='head'`` trial step leaves out) and :meth:`forward_head`.
    """

    def __init__(self, obs_dim: int, feature_dim: int = 50, hidden: int = 256, kind: str = "mlp",
                 tanh: bool = True):
        super().__init__()
        if kind not in STATE_ENCODERS:
            raise ValueError(f"state_encoder must be one of {', '.join(STATE_ENCODERS)}, got {kind!r}")
        self.kind, self.tanh, self.conv_dim = kind, tanh, obs_dim
        if kind == "mlp":
            self.trunk = nn.Sequential(nn.Linear(obs_dim, hidden), nn.ReLU(inplace=True),
                                       nn.Linear(hidden, feature_dim))
            self.norm = nn.LayerNorm(feature_dim)
            self.feature_dim = feature_dim
            self.apply(weight_init)
        else:
            self.scale = nn.Parameter(torch.ones(obs_dim))
            self.shift = nn.Parameter(torch.zeros(obs_dim))
            self.feature_dim = obs_dim

    bf16 = False  # no convs to run in bf16

    def forward_conv(self, obs: torch.Tensor) -> torch.Tensor:
        return obs.float()

    def forward_head(self, x: torch.Tensor) -> torch.Tensor:
        if self.kind == "dimwise":
            return x * self.scale + self.shift
        h = self.norm(self.trunk(x))
        return torch.tanh(h) if self.tanh else h

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.forward_head(self.forward_conv(obs))


class Actor(nn.Module):
    """Tanh-squashed Gaussian policy on a representation ``h (B, F)``; log-std squashed into [-10, 2]."""

    LOG_STD_MIN, LOG_STD_MAX = -10.0, 2.0

    def __init__(self, feature_dim: int, action_dim: int, hidden: int = 1024):
        super().__init__()
        self.net = mlp(feature_dim, hidden, 2 * action_dim)
        self.apply(weight_init)

    def forward(self, h: torch.Tensor, deterministic: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        """Returns ``(action in [-1, 1], log_prob (B, 1))``; the mean action when ``deterministic``."""
        mu, log_std = self.net(h).chunk(2, dim=-1)
        if deterministic:
            return torch.tanh(mu), torch.zeros_like(mu[:, :1])
        log_std = torch.tanh(log_std)
        log_std = self.LOG_STD_MIN + 0.5 * (self.LOG_STD_MAX - self.LOG_STD_MIN) * (log_std + 1)
        noise = torch.randn_like(mu)
        pre_tanh = mu + noise * log_std.exp()
        action = torch.tanh(pre_tanh)
        gaussian_log_prob = (-0.5 * noise.pow(2) - log_std).sum(-1, keepdim=True) \
            - 0.5 * math.log(2 * math.pi) * mu.shape[-1]
        # Change of variables for the tanh squashing (SAC, appendix C).
        log_prob = gaussian_log_prob - torch.log(torch.relu(1 - action.pow(2)) + 1e-6).sum(-1, keepdim=True)
        return action, log_prob


class DeterministicActor(nn.Module):
    """DrQ-v2's (and DrM's) actor on a representation ``h (B, F)``: the mean action ``mu = tanh(mlp(h))``,
    explored with Gaussian noise of a scheduled ``std`` (not learnt), clipped to ``+-clip`` where given (the
    actor's loss and the TD target) and the action clamped into ``[-1, 1]`` with a straight-through gradient
    (``TruncatedNormal.sample`` of facebookresearch/drqv2:utils.py)."""

    def __init__(self, feature_dim: int, action_dim: int, hidden: int = 1024):
        super().__init__()
        self.net = mlp(feature_dim, hidden, action_dim)
        self.apply(weight_init)

    def forward(self, h: torch.Tensor, std: float, clip: float | None = None,
                deterministic: bool = False) -> torch.Tensor:
        mu = torch.tanh(self.net(h))
        if deterministic:
            return mu
        noise = torch.randn_like(mu) * std
        if clip is not None:
            noise = noise.clamp(-clip, clip)
        x = mu + noise
        return x - x.detach() + x.detach().clamp(-1.0 + 1e-6, 1.0 - 1e-6)


class Critic(nn.Module):
    """Twin Q-functions ``Q_1, Q_2 (h, a) -> (B, 1)`` (clipped double Q)."""

    def __init__(self, feature_dim: int, action_dim: int, hidden: int = 1024):
        super().__init__()
        self.q1 = mlp(feature_dim + action_dim, hidden, 1)
        self.q2 = mlp(feature_dim + action_dim, hidden, 1)
        self.apply(weight_init)

    def forward(self, h: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        ha = torch.cat([h, action], dim=-1)
        return self.q1(ha), self.q2(ha)


# ---------------------------------------------------------------- Atari (SPR's Rainbow, baselines.md §6)
class NoisyLinear(nn.Module):
    """Factorised-Gaussian noisy linear layer (Fortunato et al. 2018), as in Rainbow/SPR.

    ``w = mu_w + sigma_w * (f(eps_out) f(eps_in)^T)``, ``f(x) = sign(x) sqrt|x|``; the noise is
    redrawn by :meth:`reset_noise` and used only in training mode (or with ``noise=True``).
    """

    def __init__(self, in_dim: int, out_dim: int, std0: float, noisy: bool = True):
        super().__init__()
        bound = 1.0 / math.sqrt(in_dim)
        self.noisy = noisy
        self.weight_mu = nn.Parameter(torch.empty(out_dim, in_dim).uniform_(-bound, bound))
        self.bias_mu = nn.Parameter(torch.empty(out_dim).uniform_(-bound, bound))
        if noisy:  # without noise the layer is a plain linear one (DrQ(eps)): no sigma, nothing to redraw
            self.weight_sigma = nn.Parameter(torch.full((out_dim, in_dim), std0 / math.sqrt(in_dim)))
            self.bias_sigma = nn.Parameter(torch.full((out_dim,), std0 / math.sqrt(out_dim)))
            self.register_buffer("eps_in", torch.zeros(in_dim))
            self.register_buffer("eps_out", torch.zeros(out_dim))

    @torch.no_grad()
    def reset_noise(self) -> None:
        if not self.noisy:
            return
        for eps in (self.eps_in, self.eps_out):
            x = torch.randn_like(eps)
            eps.copy_(x.sign() * x.abs().sqrt())

    def forward(self, x: torch.Tensor, noise: bool | None = None) -> torch.Tensor:
        if self.noisy and (self.training if noise is None else noise):
            w = self.weight_mu + self.weight_sigma * torch.outer(self.eps_out, self.eps_in)
            return F.linear(x, w, self.bias_mu + self.bias_sigma * self.eps_out)
        return F.linear(x, self.weight_mu, self.bias_mu)


def renormalize(x: torch.Tensor) -> torch.Tensor:
    """SPR's per-sample min-max rescaling of a latent to ``[0, 1]`` over all non-batch dims."""
    flat = x.flatten(1)
    lo, hi = flat.min(1, keepdim=True).values, flat.max(1, keepdim=True).values
    return ((flat - lo) / (hi - lo).clamp_min(1e-5)).view_as(x)


class ChannelLayerNorm(nn.Module):
    """LayerNorm over the channels of ``(B, C, H, W)`` at every pixel, with a gain and bias per channel
    (PLASTIC's ``LayerNorm(data_format="channels_first")``, eps 1e-6)."""

    def __init__(self, channels: int, eps: float = 1e-6):
        super().__init__()
        self.norm = nn.LayerNorm(channels, eps=eps)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.norm(x.permute(0, 2, 3, 1)).permute(0, 3, 1, 2)


class AtariEncoder(nn.Module):
    """Nature CNN (32/64/64, kernels 8/4/3, strides 4/2/1): ``(B, 4, 84, 84)`` -> ``h (B, 3136)``, renormalised.
    ``conv_norm``: a :class:`ChannelLayerNorm` after each conv, before its ReLU (PLASTIC)."""

    def __init__(self, in_channels: int, conv_norm: bool = False):
        super().__init__()
        layers, c_in = [], in_channels
        for c_out, kernel, stride in ((32, 8, 4), (64, 4, 2), (64, 3, 1)):
            layers.append(nn.Conv2d(c_in, c_out, kernel, stride=stride))
            layers += [ChannelLayerNorm(c_out), nn.ReLU()] if conv_norm else [nn.ReLU()]
            c_in = c_out
        self.convs = nn.Sequential(*layers)
        self.feature_dim, self.latent_shape = 64 * 7 * 7, (64, 7, 7)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return renormalize(self.convs(obs.float() / 255.0).flatten(1))


class DuelingHead(nn.Module):
    """Dueling head on ``h (B, F)``: ``(B, A, atoms)``, log-probabilities over C51's atoms when
    ``distributional``, else Q-values with one "atom" (DrQ(eps)).

    Each stream is NoisyLinear(F -> hidden) -> ReLU -> NoisyLinear(hidden -> out) (plain linear layers
    without ``noisy``); the output is ``V + A - mean_a A``, through a softmax over atoms for C51
    (SPR models.py:593-653).
    """

    def __init__(self, in_dim: int, num_actions: int, num_atoms: int, hidden: int, std0: float,
                 distributional: bool = True, noisy: bool = True, crelu: bool = False):
        super().__init__()
        num_atoms = num_atoms if distributional else 1
        self.num_actions, self.num_atoms, self.distributional, self.crelu = num_actions, num_atoms, distributional, crelu
        first = hidden // 2 if crelu else hidden  # CReLU doubles the width back to ``hidden`` (PLASTIC)
        self.value = nn.ModuleList([NoisyLinear(in_dim, first, std0, noisy), NoisyLinear(hidden, num_atoms, std0, noisy)])
        self.advantage = nn.ModuleList([NoisyLinear(in_dim, first, std0, noisy),
                                        NoisyLinear(hidden, num_actions * num_atoms, std0, noisy)])

    def activation(self, x: torch.Tensor) -> torch.Tensor:
        """ReLU in place, as in ``mlp``, so a forward hook on a hidden layer sees its activation (the dormant
        ratio, ``plasticity.dormant_units``); CReLU ``[relu(x), relu(-x)]`` with ``crelu``."""
        return torch.cat([torch.relu(x), torch.relu(-x)], dim=-1) if self.crelu else torch.relu_(x)

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        v = self.value[1](self.activation(self.value[0](h))).view(-1, 1, self.num_atoms)
        a = self.advantage[1](self.activation(self.advantage[0](h))).view(-1, self.num_actions, self.num_atoms)
        out = v + a - a.mean(1, keepdim=True)
        return F.log_softmax(out, dim=-1) if self.distributional else out

    def projection(self, h: torch.Tensor) -> torch.Tensor:
        """SPR's ``q_l1`` projection: both streams' first layers, noise off, concatenated ``(B, 2*hidden)``."""
        return torch.cat([self.value[0](h, noise=False), self.advantage[0](h, noise=False)], dim=-1)

    def reset_noise(self) -> None:
        for m in self.modules():
            if isinstance(m, NoisyLinear):
                m.reset_noise()


@torch.no_grad()
def soft_update(net: nn.Module, target: nn.Module, tau: float) -> None:
    """``target <- (1 - tau) * target + tau * net`` for every parameter (Polyak averaging)."""
    torch._foreach_lerp_(list(target.parameters()), list(net.parameters()), tau)
