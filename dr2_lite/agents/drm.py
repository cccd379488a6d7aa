"""DrM (Xu et al., ICLR 2024): a DrQ-v2-style agent that watches the dormant ratio of its actor and uses it
three ways. One of the paper's four plug-and-play bases (Fig. 5); settings in ``baselines.md`` §12.

On our pixel SAC's skeleton (``agents/sac.py``: encoder, twin critic, target networks, random shift, the
update of ``base.Agent``) with DrM's parts in the hooks:

- **Deterministic actor** (DrQ-v2, ``nets.DeterministicActor``): ``a = clamp(tanh(mlp(h)) + noise)``,
  noise ``N(0, sigma^2)`` clipped to ``+-stddev_clip`` in the actor's loss and the TD target; the actor
  maximises ``min(Q1, Q2)``; no temperature.
- **Dormant ratio** ``beta`` (``plasticity.dormant_ratio``) of the actor on each update's batch, threshold
  ``dormant_threshold`` (0.025), logged as ``dormant_ratio``.
- **Awaken exploration** (``stddev_type: awake``): ``sigma = 0.8 * sigmoid(dormant_temp * (beta - 0.2))``
  until the first update at which ``beta < target_dormant_ratio`` (the awaken update); from then on the
  larger of that and a linear schedule ``stddev_init -> stddev_final`` over ``stddev_decay_updates``
  updates started at the awaken update (DrM agents/drm.py:186-213).
- **Perturbation**: every ``perturb_every`` updates, every linear layer of the encoder (its trunk), the
  actor, the critic, their targets and the V-network moves to ``alpha * theta + (1 - alpha) * theta_fresh``,
  ``alpha = clip(1 - perturb_rate * beta, min_perturb_factor, max_perturb_factor)``, and those modules'
  optimiser state restarts (``plasticity.perturb``; DrM utils.py:193-208, agents/drm.py:215-216,317-331).
- **Exploitation**: a V-network fit by expectile regression (``expectile`` 0.9) to ``min(Q1, Q2)(s, a)``
  on the detached features, and the TD target
  ``r + gamma^n [lambda V(s') + (1 - lambda) min Q'(s', a')]`` with
  ``lambda = target_lambda / (1 + exp(lambda_temp * (beta - target_dormant_ratio)))`` (agents/drm.py:218-275).

DrM's order within one update is perturb -> encode -> beta -> V -> critic -> actor -> targets. Ours is the
perturbation (where due) first, then the skeleton's: critic (with the TD target from the V-network and
``beta`` of the update before), DR2's meta step, then ``beta`` on this batch, V, actor and targets, so V
and ``beta`` enter the target one update later than in DrM. (Until 2026-12-24 the perturbation came last in
the update, so the evaluation right after it saw a network just perturbed:
``data/results/plugin_bases_small/drm_diagnosis``.) This and the other departures (SAC's hyper-parameters
and budget, the schedules in updates scaled to a ``small`` run, the shared encoder trunk) are listed in
``docs/implementation-details.md``.

With DR2 (``--dr2``) the mask multiplies the 50-d ``h`` that the actor, the critic and the V-network read;
the meta step's L_RL is the critic's TD loss, as for SAC. DR2's projector and mask are not perturbed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from ..nets import DeterministicActor, mlp, soft_update, weight_init
from ..plasticity import dormant_ratio, expectile_loss, forget_optimizer_state, perturb, perturb_factor
from ..ranges import bounded
from .sac import SACAgent, SACConfig, frozen


def _sigmoid(x: float) -> float:
    """``1 / (1 + exp(-x))`` without overflow for large ``|x|``."""
    if x >= 0:
        return 1.0 / (1.0 + math.exp(-x))
    e = math.exp(x)
    return e / (1.0 + e)


@dataclass
class DrMConfig(SACConfig):
    """DrM's settings (XuGW-Kevin/DrM ``cfgs/agent/drm.yaml``, ``cfgs/task/reacher_easy.yaml``) over our SAC's.

    DrM counts its schedules in agent steps of 1-3M-frame runs; a ``small`` run here makes 4000
    (cartpole_swingup) to 9000 (reacher_easy) updates, so the periods are in updates and scaled down
    (``docs/implementation-details.md``)."""

    dormant_threshold: float = bounded(0.025, gt=0, lt=1)
    """A unit is dormant below this share of its layer's mean |activation| (DrM: 0.025)."""
    target_dormant_ratio: float = bounded(0.2, gt=0, lt=1)
    """The dormant ratio at which exploration and exploitation switch (DrM: 0.2)."""
    dormant_temp: float = bounded(10.0, gt=0)
    """Temperature of the awaken noise's sigmoid (DrM: 10)."""
    lambda_temp: float = bounded(50.0, gt=0)
    """Temperature of lambda's sigmoid (DrM: 50)."""
    target_lambda: float = bounded(0.6, ge=0, le=1)
    """Largest weight of V(s') in the TD target (DrM's task files: 0.6)."""
    expectile: float = bounded(0.9, gt=0, lt=1)
    """Expectile of the V-network's regression (DrM: 0.9)."""
    perturb_every: int = bounded(1000, ge=1)
    """Perturb before every update that follows a multiple of this many (DrM: every 100k agent steps, a fifth
    of its reacher_easy run; here a quarter of a ``small`` cartpole run's 4000 updates: 3 perturbations,
    none at the end)."""
    perturb_rate: float = bounded(2.0, ge=0)
    """alpha = 1 - perturb_rate * beta before clipping (DrM: 2)."""
    min_perturb_factor: float = bounded(0.2, ge=0, le=1)
    """Lower clip of alpha (DrM: 0.2)."""
    max_perturb_factor: float = bounded(1.0, ge=0, le=1)
    """Upper clip of alpha (DrM's reacher_easy and cheetah_run: 1.0); applied after the lower one, so below
    ``min_perturb_factor`` it wins, as in DrM's formula."""
    stddev_init: float = bounded(1.0, gt=0)
    """Start of the exploration-noise schedule (DrM: 1.0)."""
    stddev_final: float = bounded(0.1, gt=0)
    """End of the schedule (DrM: 0.1)."""
    stddev_decay_updates: int = bounded(2000, ge=1)
    """Updates from the awaken update to the schedule's end (DrM medium: 500k agent steps, its whole run;
    here half a ``small`` cartpole run)."""
    stddev_clip: float = bounded(0.3, gt=0)
    """Clip of the noise in the actor's loss and the TD target (DrQ-v2/DrM: 0.3)."""


class DrMAgent(SACAgent):
    """DrM on the SAC skeleton (module docstring); ``dr2`` adds DR2 through the plug-in."""

    dormant = 1.0
    """The actor's dormant ratio at the last update (DrM starts from 1)."""
    awaken_update: int | None = None
    """The update at which the dormant ratio first fell below ``target_dormant_ratio`` (None: not yet)."""

    # ------------------------------------------------------------------ the policy (hooks of SACAgent)
    def build_actor(self, feature_dim: int, action_dim: int) -> nn.Module:
        return DeterministicActor(feature_dim, action_dim, self.cfg.hidden_dim)

    def build_policy_extras(self, feature_dim: int, action_dim: int) -> None:
        """DrM's V-network on the (masked) representation, the critic's width."""
        self.value = mlp(feature_dim, self.cfg.hidden_dim, 1)
        self.value.apply(weight_init)

    def build_policy_optimizers(self) -> None:
        self.actor_optimizer = torch.optim.Adam(self.actor.parameters(), lr=self.cfg.lr)
        self.value_optimizer = torch.optim.Adam(self.value.parameters(), lr=self.cfg.lr)

    def agent_optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {"critic": self.critic_optimizer, "actor": self.actor_optimizer, "value": self.value_optimizer}

    def agent_state(self) -> dict:
        return {"dormant": self.dormant, "awaken_update": self.awaken_update}

    def load_agent_state(self, state: dict) -> None:
        self.dormant, self.awaken_update = state["dormant"], state["awaken_update"]

    # ------------------------------------------------------------------ DrM's schedules
    def stddev(self) -> float:
        """The exploration noise's standard deviation now (awaken exploration, module docstring)."""
        cfg = self.cfg
        sleepy = 0.8 * _sigmoid(cfg.dormant_temp * (self.dormant - cfg.target_dormant_ratio))
        if self.awaken_update is None:
            return sleepy
        mix = min(max((self.num_updates - self.awaken_update) / cfg.stddev_decay_updates, 0.0), 1.0)
        return max(sleepy, (1.0 - mix) * cfg.stddev_init + mix * cfg.stddev_final)

    def target_lambda(self) -> float:
        """The weight of V(s') in the TD target: high when few actor units are dormant."""
        cfg = self.cfg
        return cfg.target_lambda * _sigmoid(-cfg.lambda_temp * (self.dormant - cfg.target_dormant_ratio))

    # ------------------------------------------------------------------ acting
    def policy_action(self, h: torch.Tensor, deterministic: bool = False) -> torch.Tensor:
        """The mean action, or with exploration noise of the scheduled std (unclipped, as DrM acts)."""
        return self.actor(h, self.stddev(), deterministic=deterministic)

    # ------------------------------------------------------------------ learning
    def _td_from_features(self, h_next, reward, discount) -> torch.Tensor:
        """``r + gamma^n [lambda V(s') + (1 - lambda) min Q'(s', a')]``, ``a'`` with clipped noise."""
        h_next = self.masked(h_next)
        next_action = self.actor(h_next, self.stddev(), clip=self.cfg.stddev_clip)
        tq1, tq2 = self.target_critic(h_next, next_action)
        lam = self.target_lambda()
        return reward + discount * (lam * self.value(h_next) + (1.0 - lam) * torch.min(tq1, tq2))

    def policy_dormant_ratio(self, h_masked: torch.Tensor) -> float:
        """beta: the actor's dormant ratio on this batch, kept for the schedules (DrM counts all the actor's
        linear layers; its trunk is the encoder's here)."""
        self.dormant = dormant_ratio(self.actor.net, h_masked, threshold=self.cfg.dormant_threshold)
        if self.awaken_update is None and self.dormant < self.cfg.target_dormant_ratio:
            self.awaken_update = self.num_updates
        return self.dormant

    def update_once(self, replay, batch_size: int, env_step: int | None) -> dict[str, float]:
        """The skeleton's update, after the perturbation where one is due: DrM perturbs at the start of the
        update whose step is a multiple of its period (DrM agents/drm.py ``update``), so an evaluation
        between two updates never sees a network just perturbed, and a run's last update is not a
        perturbation. The factor comes from the dormant ratio of the update before, as in DrM."""
        due = self.num_updates > 0 and self.num_updates % self.cfg.perturb_every == 0
        alpha = self.perturb_networks() if due else None
        logs = super().update_once(replay, batch_size, env_step)
        if alpha is not None:
            logs["perturb_factor"] = alpha
        return logs

    def after_update(self, batch: dict, h_masked: torch.Tensor, replay, logs: dict) -> None:
        """V by expectile regression, the actor every ``actor_update_every`` updates and the soft target
        updates every ``target_update_every`` (the perturbation is at the start of an update: :meth:`update_once`)."""
        cfg = self.cfg
        h = h_masked.detach()
        logs.update(self._update_value(h, batch["action"]))
        if self.num_updates % cfg.actor_update_every == 0:
            logs.update(self._update_actor(h))
        if self.num_updates % cfg.target_update_every == 0:
            soft_update(self.critic, self.target_critic, cfg.tau_q)
            soft_update(self.encoder, self.target_encoder, cfg.tau_encoder)
            self.dr2.update_target()
        logs["stddev"], logs["target_lambda"] = self.stddev(), self.target_lambda()

    def _update_value(self, h: torch.Tensor, action: torch.Tensor) -> dict[str, float]:
        with torch.no_grad():
            q = torch.min(*self.critic(h, action))
        loss = expectile_loss(self.value(h), q, self.cfg.expectile)
        self.value_optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.value_optimizer.step()
        return {"value_loss": loss.item()}

    def _update_actor(self, h: torch.Tensor) -> dict[str, float]:
        action = self.actor(h, self.stddev(), clip=self.cfg.stddev_clip)
        with frozen(self.critic):
            q1, q2 = self.critic(h, action)
        actor_loss = -torch.min(q1, q2).mean()
        self.actor_optimizer.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_optimizer.step()
        return {"actor_loss": actor_loss.item()}

    def perturb_networks(self) -> float:
        """Shrink every linear layer toward a fresh init by DrM's factor; their optimiser state restarts."""
        cfg = self.cfg
        alpha = perturb_factor(self.dormant, cfg.perturb_rate, cfg.min_perturb_factor, cfg.max_perturb_factor)
        modules = (self.encoder, self.target_encoder, self.actor, self.critic, self.target_critic, self.value)
        for module in modules:
            perturb(module, alpha)
        for optimizer in (self.critic_optimizer, self.actor_optimizer, self.value_optimizer):
            forget_optimizer_state(optimizer, (self.encoder, self.actor, self.critic, self.value))
        return alpha
