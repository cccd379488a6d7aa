"""DER-lite: data-efficient Rainbow with augmentation, the plain Atari-100k baseline (and PlayVirtual's base).

Which baseline and why: the Rainbow of the SPR codebase with SPR's loss switched off. It is the
Q-learner that PlayVirtual-Atari and PLASTIC's Atari agent sit on (baselines.md §5, §6, §11: dueling
noisy C51, double Q, n-step 10, batch 32, Adam 1e-4 / eps 1.5e-4, grad clip 10, shift + intensity
augmentation also on the bootstrap input), so "der" vs "playvirtual_atari" isolates PlayVirtual's
representation losses, and "der + DR2" is DR2 on the simplest Atari agent of that line. Plain
DrQ(eps) (no distribution, no noisy nets, eps-greedy) would need a second Q head for the same lesson.

One update, top to bottom (the template ``base.Agent.update_once``, with DER's hooks):

1. sample n-step transitions (``replay.sample``), augment ``obs`` and ``next_obs`` (random shift 4 +
   intensity 0.05, SPR); draw fresh noisy-net noise for the online and target nets;
2. double-DQN C51 target: ``a* = argmax_a E[Z_online(next_obs, a)]``, target distribution
   ``Z_target(next_obs, a*)`` shifted by ``r + gamma^n z`` (0 after a terminal) and projected onto the
   51 atoms in ``[-10, 10]``;
3. loss = cross-entropy of the online distribution of the taken action (L_RL), + the base agent's
   auxiliary loss (none here; SPR/PlayVirtual's in ``playvirtual_atari.py``), + ``beta * L_RR`` with
   DR2 (Eq. 4, mask frozen); Adam step, gradient norm clipped to 10;
4. DR2 meta step: the mask from L_RL alone (Eq. 5-6);
5. target nets: ``target <- tau * online + (1 - tau) * target`` with tau 1 (a copy; SPR).

DR2 here: the representation ``h`` is the encoder's output, the min-max renormalised 64x7x7 Nature-CNN
map flattened to 3136 dims: exactly what the dueling C51 head reads, so the mask (3136 weights)
multiplies it, in the online and the target net. ``z^A = projector(encoder(aug_1(obs)))``,
``z^B = target_projector(target_encoder(aug_2(obs)))``. ``meta_scope="head"`` moves the head's weights
in the trial step, ``"all"`` the convs too.

Acting: noisy nets explore (no eps after the training loop's uniform-random warm-up, as SPR); in
evaluation noise is off and eps = 0.001 (SPR). Departures: ``docs/implementation-details.md``.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from ..augment import intensity, random_shift
from ..losses import project_distribution
from ..nets import AtariEncoder, DuelingHead, soft_update
from ..plasticity import dormant_ratio
from ..ranges import ConfigError, bounded, check_fields
from ..plugin import DR2Config, MetaObjective
from .base import Agent


@dataclass
class DERConfig:
    """Q-learning settings of SPR's Rainbow (baselines.md §6) unless a field says otherwise. Each field's
    valid values are declared beside it (:mod:`dr2_lite.ranges`); a subclass that changes a default keeps them."""

    batch_size: int = bounded(32, ge=2)
    """SPR/PLASTIC batch 32."""
    lr: float = bounded(1e-4, gt=0)
    """Adam lr (SPR src/utils.py:33)."""
    adam_eps: float = bounded(1.5e-4, gt=0)
    """Adam eps (SPR src/utils.py:38)."""
    gamma: float = bounded(0.99, ge=0, le=1)
    """Discount (SPR)."""
    n_step: int = bounded(10, ge=1)
    """n-step returns (SPR scripts/run.py:93-94; PLASTIC drq.yaml)."""
    num_atoms: int = bounded(51, ge=2)
    """C51 atoms (SPR)."""
    v_min: float = bounded(-10.0)
    """Lowest C51 atom (SPR); any finite number below ``v_max``."""
    v_max: float = bounded(10.0)
    """Highest C51 atom (SPR)."""
    hidden: int = bounded(256, ge=1)
    """Width of each dueling stream (SPR: 3136 -> 256 -> out; PLASTIC 512)."""
    noisy_std: float = bounded(0.5, ge=0)
    """sigma_0 of the factorised noisy layers (SPR 0.5; PlayVirtual 0.1)."""
    noisy: bool = True
    """Noisy layers in the head (Rainbow/SPR); False: plain linear layers (DrQ(eps))."""
    distributional: bool = True
    """C51 head and cross-entropy loss (Rainbow/SPR); False: one Q-value per action and the Huber loss
    (DQN; DrQ(eps), dopamine ``labs/atari_100k/configs/DrQ_eps.gin``)."""
    train_epsilon: float = bounded(0.0, ge=0, le=1)
    """eps-greedy exploration while training: eps falls linearly from 1 to this value over
    ``epsilon_decay_steps`` agent steps after the uniform-random warm-up (dopamine's
    ``linearly_decaying_epsilon``; DrQ(eps) 0.01 over 5000). 0 with no decay: none (noisy nets explore, SPR)."""
    epsilon_decay_steps: int = bounded(0, ge=0)
    """Agent steps over which the training eps decays to ``train_epsilon`` (0: it is ``train_epsilon`` at once)."""
    target_tau: float = bounded(1.0, ge=0, le=1)
    """Target-net update rate after every update; 1 = copy (SPR run.py:80-81; PLASTIC uses 0.01)."""
    grad_clip: float = bounded(10.0, gt=0)
    """Gradient-norm clip (SPR src/algos.py:137-146)."""
    fused_adam: bool = True
    """Adam's fused CPU kernel: the same update up to rounding, its step ~7x faster on the 3.7M weights
    (an update 20-30 % faster; ``docs/performance.md``). Atari runs before 2026-12-16 used the
    per-tensor loop (their ``config.json`` says ``fused_adam: false``)."""
    updates_per_step: int = bounded(1, ge=1)
    """Updates per agent step. DER and DrQ(eps) take 1; SPR/PlayVirtual 2 (replay ratio 64 / batch 32)."""
    augment: bool = True
    """Random shift (pad 4) + intensity (0.05) on obs and next_obs (SPR ``target-augmentation 1``)."""
    prioritized_replay: bool = False
    """Proportional prioritised replay (``replay.PrioritizedReplayBuffer``), as SPR and DER use it; each
    transition's C51 loss is its priority. False: uniform replay."""
    priority_alpha: float = bounded(0.5, ge=0)
    """Priority exponent alpha (SPR/DER: 0.5)."""
    priority_beta0: float = bounded(0.4, ge=0, le=1)
    """Importance-sampling exponent at the start, annealed linearly to 1 over training (SPR/DER: 0.4)."""
    eval_epsilon: float = bounded(0.001, ge=0, le=1)
    """Random-action probability when evaluating (SPR src/utils.py:52-53; PLASTIC)."""
    render_size: int = bounded(84, ge=84, le=84)
    """Frame size the env renders (84; no crop): the Nature CNN's 64x7x7 output is sized for it."""

    def __post_init__(self):
        check_fields(self)
        if self.v_min >= self.v_max:
            raise ConfigError(f"{type(self).__name__}.v_min must be below v_max, got {self.v_min} and {self.v_max}")


@dataclass
class DrQEpsConfig(DERConfig):
    """DrQ(eps) (Agarwal et al. 2021, the Atari-100k baseline of "Deep RL at the edge of the statistical
    precipice"), as dopamine configures it (``labs/atari_100k/configs/DrQ_eps.gin``): DER's network and
    optimiser without noisy layers or C51 (dueling double DQN, Huber loss), eps-greedy from 1 to 0.01
    over 5000 agent steps, a target copy after every update, uniform replay, shift + intensity augmentation.
    Departures (hidden width 256, SPR's renormalised encoder output): ``docs/implementation-details.md``."""

    noisy: bool = False
    distributional: bool = False
    train_epsilon: float = 0.01
    epsilon_decay_steps: int = 5000


class EncoderHead(nn.Module):
    """``(x, mask) -> head output`` through encoder, mask and head: the function of theta whose TD loss
    is L_RL in DR2's meta step. ``x`` is pixels, or ``h`` itself when ``from_h`` (``meta_scope='head'``);
    ``mask`` applies Eq. 3 at the meta step's trial logits."""

    def __init__(self, encoder: AtariEncoder, head: DuelingHead):
        super().__init__()
        self.encoder, self.head = encoder, head

    def forward(self, x: torch.Tensor, mask, from_h: bool = False) -> torch.Tensor:
        return self.head(mask(x if from_h else self.encoder(x)))


class DERAgent(Agent):
    """DER-lite; ``dr2`` (a :class:`DR2Config`) turns it into DER + DR2."""

    def __init__(self, obs_shape: tuple[int, int, int], action_shape: tuple[int, ...], cfg: DERConfig,
                 dr2: DR2Config | None = None, num_actions: int | None = None):
        super().__init__()
        if num_actions is None:
            raise ValueError("DERAgent needs the number of discrete actions (num_actions)")
        self.cfg, self.num_actions = cfg, num_actions
        self.encoder = self.build_encoder(obs_shape[0])
        f = self.encoder.feature_dim
        self.head = self.build_head(f)
        self.target_encoder = copy.deepcopy(self.encoder).requires_grad_(False)
        self.target_head = copy.deepcopy(self.head).requires_grad_(False)
        self.register_buffer("support", torch.linspace(cfg.v_min, cfg.v_max, cfg.num_atoms))
        self.attach_dr2(f, dr2)
        self.encoder_head = EncoderHead(self.encoder, self.head)
        self.build_auxiliary(num_actions)
        self.optimizer = torch.optim.Adam(self.theta_parameters(self.encoder, self.head), lr=cfg.lr,
                                          eps=cfg.adam_eps, fused=cfg.fused_adam or None)
        self.grad_clip = cfg.grad_clip
        self.eval_rng = torch.Generator().manual_seed(0)

    def build_encoder(self, in_channels: int) -> AtariEncoder:
        """The Nature CNN (PLASTIC's adds LayerNorms)."""
        return AtariEncoder(in_channels)

    def build_head(self, in_dim: int) -> DuelingHead:
        """The dueling head on the encoder's ``in_dim``-wide output (PLASTIC's has CReLUs)."""
        cfg = self.cfg
        return DuelingHead(in_dim, self.num_actions, cfg.num_atoms, cfg.hidden, cfg.noisy_std, cfg.distributional,
                           cfg.noisy)

    # ------------------------------------------------------------------ acting
    def augment(self, x: torch.Tensor) -> torch.Tensor:
        """Random shift (pad 4) then intensity jitter (SPR), or the frames as floats (``augment=False``)."""
        return intensity(random_shift(x).float()) if self.cfg.augment else x.float()

    @torch.no_grad()
    def act(self, obs: np.ndarray, deterministic: bool = False) -> int:
        """Greedy action of the mean return for one stacked uint8 observation ``(4, 84, 84)``.

        ``deterministic`` (evaluation) takes a uniform action with probability ``eval_epsilon``, drawn
        from the agent's own generator so evaluation leaves the training RNG streams alone.
        """
        if deterministic and torch.rand((), generator=self.eval_rng).item() < self.cfg.eval_epsilon:
            return int(torch.randint(self.num_actions, (), generator=self.eval_rng))
        if not deterministic:
            eps = self.train_epsilon()
            if eps > 0 and torch.rand(()).item() < eps:  # the training RNG (a checkpoint restores it)
                return int(torch.randint(self.num_actions, ()))
        out = self.head(self.masked(self.encoder(torch.from_numpy(obs)[None].to(self.device))))
        return int(self.q_values(out).argmax(-1))

    def train_epsilon(self) -> float:
        """The training eps now: linear from 1 to ``train_epsilon`` over ``epsilon_decay_steps`` agent steps
        of learning (counted from the updates, so a resumed run continues the schedule)."""
        cfg = self.cfg
        if cfg.epsilon_decay_steps <= 0:
            return cfg.train_epsilon
        steps = self.num_updates / cfg.updates_per_step
        return max(cfg.train_epsilon, 1.0 - (1.0 - cfg.train_epsilon) * steps / cfg.epsilon_decay_steps)

    def q_values(self, out: torch.Tensor) -> torch.Tensor:
        """Expected returns ``(..., A)`` from the head's output ``(..., A, atoms)``."""
        return (out.exp() * self.support).sum(-1) if self.cfg.distributional else out[..., 0]

    def td_target(self, out_next: torch.Tensor, batch: dict) -> torch.Tensor:
        """The n-step target from the target head's output for the chosen next actions ``(B, atoms)``:
        C51's projected distribution ``(B, atoms)``, or ``r + gamma^n Q`` ``(B,)``."""
        if self.cfg.distributional:
            return project_distribution(out_next.exp(), batch["reward"], batch["discount"], self.support)
        return batch["reward"][:, 0] + batch["discount"][:, 0] * out_next[:, 0]

    def td_loss(self, out_taken: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """Per-sample loss ``(B,)`` of the online output for the taken actions: C51 cross-entropy or Huber."""
        if self.cfg.distributional:
            return -(target * out_taken).sum(-1)
        return F.smooth_l1_loss(out_taken[:, 0], target, reduction="none")

    def agent_optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {"q": self.optimizer}

    def agent_state(self) -> dict:
        return {"eval_rng": self.eval_rng.get_state()}

    def load_agent_state(self, state: dict) -> None:
        self.eval_rng.set_state(state["eval_rng"])

    # ------------------------------------------------------------------ learning (the hooks of base.Agent)
    @property
    def theta_optimizer(self) -> torch.optim.Optimizer:
        return self.optimizer

    def updates_per_call(self) -> int:
        return self.cfg.updates_per_step

    def sample(self, replay, batch_size: int) -> dict:
        """The augmented batch (actions as indices) and fresh noisy-net noise for the online and target heads."""
        batch = super().sample(replay, batch_size)
        batch["action"] = batch["action"].long()
        self.head.reset_noise()
        self.target_head.reset_noise()
        return batch

    def rl_target(self, batch: dict, h_next: torch.Tensor) -> torch.Tensor:
        """Double DQN: the online net picks ``a*`` on ``next_obs``, the target net's output for ``a*``
        gives the n-step target (C51's projected distribution, or ``r + gamma^n Q``)."""
        best = self.q_values(self.head(self.masked(self.encoder(batch["next_obs"])))).argmax(-1)
        rows = torch.arange(best.shape[0], device=best.device)
        return self.td_target(self.target_head(self.masked(h_next))[rows, best], batch)

    def rl_loss(self, h_masked: torch.Tensor, batch: dict, target: torch.Tensor) -> tuple[torch.Tensor, dict]:
        """The mean TD loss of the taken actions (importance-weighted under prioritised replay); each
        sample's loss is kept in ``batch["per_sample"]`` for the new priorities (the first pass's, if a SAM
        step computes the loss twice)."""
        action = batch["action"]
        out = self.head(h_masked)[torch.arange(action.shape[0], device=action.device), action]
        per_sample = self.td_loss(out, target)
        weights = batch.get("weights")  # prioritised replay's importance weights
        rl_loss = per_sample.mean() if weights is None else (weights[:, 0] * per_sample).mean()
        batch.setdefault("per_sample", per_sample.detach())
        logs = {"rl_loss": rl_loss.item(), "q_mean": self.q_values(out.detach()).mean().item()}
        if self.cfg.epsilon_decay_steps > 0 or self.cfg.train_epsilon > 0:
            logs["epsilon"] = self.train_epsilon()
        return rl_loss, logs

    def meta_objective(self, batch: dict, features: torch.Tensor, target: torch.Tensor) -> MetaObjective:
        """DR2's L_RL of Eq. 5-6: the TD loss (C51 cross-entropy or Huber) through encoder, mask and head,
        with the encoder output ``h`` for ``meta_scope="head"`` (the trial step then moves the head only)."""
        return MetaObjective(self.encoder_head, inputs=batch["obs"], features=features, feature_prefix="encoder.",
                             loss=self._taken_td_loss, loss_args=(batch["action"], target))

    def policy_dormant_ratio(self, h_masked: torch.Tensor) -> float:
        """The dueling head's dormant ratio (its four linear layers, noisy ones with this update's noise)."""
        return dormant_ratio(self.head, h_masked)

    def after_update(self, batch: dict, h_masked: torch.Tensor, replay, logs: dict) -> None:
        """New priorities under prioritised replay, then the target nets (and DR2's target projector)."""
        if "index" in batch:
            replay.update_priorities(batch["index"].cpu().numpy(), batch["per_sample"].cpu().numpy())
        self.update_targets()

    def _taken_td_loss(self, out: torch.Tensor, action: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        return self.td_loss(out[torch.arange(action.shape[0], device=action.device), action], target).mean()

    @torch.no_grad()
    def update_targets(self) -> None:
        """``target <- tau * online + (1 - tau) * target`` (tau 1: a copy, SPR), and DR2's target projector."""
        soft_update(self.encoder, self.target_encoder, self.cfg.target_tau)
        soft_update(self.head, self.target_head, self.cfg.target_tau)
        self.dr2.update_target()
