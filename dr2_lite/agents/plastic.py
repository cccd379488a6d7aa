"""PLASTIC (Lee et al., NeurIPS 2023) on Atari: DrQ(eps) with input and label plasticity kept up. One of
the paper's four plug-and-play bases (Fig. 5); settings in ``baselines.md`` §11.

On the ``drq_eps`` agent (``agents/der.py``: dueling double DQN, Huber loss, eps-greedy, shift + intensity)
with PLASTIC's Atari recipe in the hooks:

- **LayerNorm after every conv** (``nets.ChannelLayerNorm``, over the channels at each pixel, eps 1e-6;
  PLASTIC atari/src/models/backbones/cnn/nature.py);
- **CReLU in the head**: each dueling stream is Linear(in -> hidden/2) -> [relu(x), relu(-x)] ->
  Linear(hidden -> out) (``CReLU_output``, atari/src/models/policies/rainbow_policy.py);
- **SAM over Adam on the backbone** (``sam_head=False``; ``sam_rho`` 0.01 here, PLASTIC's Atari 0.1 stalls
  learning on this base: see :attr:`PlasticConfig.sam_rho`): the encoder steps with the
  gradient taken at ``theta + rho g / ||g||`` (:func:`dr2_lite.plasticity.sam_ascent`; over the encoder, or
  the encoder and head as PLASTIC's code does, :attr:`PlasticConfig.sam_norm`), the head with the plain
  gradient; the step's gradient is then clipped to ``grad_clip`` as DrQ(eps)'s is;
- **Head reset** (PLASTIC's ``llf``): every ``reset_every`` updates the head of the online and the
  target network is drawn afresh and its optimiser state (and the encoder's) restarts; the encoder's
  weights are kept.

SAM costs a second forward and backward pass per update. With DR2 (``--dr2``) the RR term is part of the
loss SAM sharpens (its projector steps with the plain gradient, like the head); DR2's projector and mask
are not reset. The departures (the base's replay ratio, target update and hidden width, the reset period
scaled to a ``small`` run, SAM's head gradient) are in ``docs/implementation-details.md``.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from ..nets import AtariEncoder, DuelingHead
from ..plasticity import forget_optimizer_state, sam_ascent, sam_return
from ..ranges import bounded, one_of
from .der import DERAgent, DrQEpsConfig


#: What SAM's ascent spans (:attr:`PlasticConfig.sam_norm`).
SAM_NORMS = ("encoder", "model")


@dataclass
class PlasticConfig(DrQEpsConfig):
    """PLASTIC's Atari recipe (``atari/configs/agent/drq.yaml``, ``scripts/NeurIPS2023/drq_plastic_rr2.sh``)
    over DrQ(eps)'s settings."""

    conv_norm: bool = True
    """LayerNorm after each conv (``normalization=layernorm``)."""
    crelu: bool = True
    """CReLU in both dueling streams (``CReLU_output``)."""
    sam_rho: float = bounded(0.01, gt=0, le=1)
    """SAM's radius on the backbone. PLASTIC's Atari value is 0.1 (its DMC one 0.01); here 0.1 stalls learning
    (RoadRunner seed 1: a policy holding one action after 100k frames, the training returns flat from the
    start) and 0.01 or no SAM learns like ``drq_eps`` (``data/results/plugin_bases_small/plastic_diagnosis``,
    one seed; ``docs/implementation-details.md``). Runs before 2026-12-24 used 0.1 (``config.json`` says)."""
    sam_norm: str = one_of("encoder", SAM_NORMS)
    """What SAM's ascent spans. ``"encoder"``: the encoder alone, moved by ``sam_rho`` along its own gradient
    (``||e|| = rho``). ``"model"``: PLASTIC's code (``atari/src/agents/optimizer/sam.py``, driven by
    ``agents/base.py`` with ``sam_head=False``): the encoder and the head are both moved by
    ``rho * g / ||g||`` with the norm over the whole Q-network's gradient, so the encoder moves by
    ``rho * ||g_enc|| / ||g||``. In both the encoder steps with the gradient at the ascended point and the
    head with its plain gradient."""
    reset_every: int = bounded(5000, ge=1)
    """Reset the head every this many updates. PLASTIC: every 40000 optimiser steps of a 200k-step run
    (100k agent steps at replay ratio 2), 4 resets; a ``small`` run here makes about 23.4k updates
    (100k frames, 1600 random agent steps, 1 update per step), so 5000 also gives 4."""


class PlasticAgent(DERAgent):
    """PLASTIC on DrQ(eps) (module docstring); ``dr2`` adds DR2 through the plug-in."""

    def build_encoder(self, in_channels: int) -> AtariEncoder:
        return AtariEncoder(in_channels, conv_norm=self.cfg.conv_norm)

    def build_head(self, in_dim: int) -> DuelingHead:
        cfg = self.cfg
        return DuelingHead(in_dim, self.num_actions, cfg.num_atoms, cfg.hidden, cfg.noisy_std, cfg.distributional,
                           cfg.noisy, crelu=cfg.crelu)

    def theta_step(self, loss: torch.Tensor, objective, logs: dict) -> None:
        """SAM on the encoder, the plain gradient for the rest of theta (head, DR2's projector), then the
        clip and one Adam step."""
        optimizer = self.theta_optimizer
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        backbone = list(self.encoder.parameters())
        in_backbone = {id(p) for p in backbone}
        plain = {p: p.grad for p in self.theta_parameter_list() if id(p) not in in_backbone and p.grad is not None}
        ascended = backbone + (list(self.head.parameters()) if self.cfg.sam_norm == "model" else [])
        before = sam_ascent(ascended, self.cfg.sam_rho)
        optimizer.zero_grad(set_to_none=True)
        sharp_loss = objective()[0]
        sharp_loss.backward()
        sam_return(ascended, before)
        for p in self.theta_parameter_list():
            if id(p) not in in_backbone:
                p.grad = plain.get(p)
        self.clip_theta_gradient(logs)
        optimizer.step()
        logs["sam_sharpness"] = sharp_loss.item() - loss.item()  # what the ascent step added to the loss

    def after_update(self, batch: dict, h_masked: torch.Tensor, replay, logs: dict) -> None:
        super().after_update(batch, h_masked, replay, logs)
        if self.num_updates % self.cfg.reset_every == 0:
            self.reset_head()
            logs["head_reset"] = 1.0

    @torch.no_grad()
    def reset_head(self) -> None:
        """PLASTIC's ``llf`` reset: a fresh head (torch's global RNG) for the online and the target network;
        the optimiser state of the head and the encoder restarts (PLASTIC rebuilds its optimiser)."""
        fresh = self.build_head(self.encoder.feature_dim).to(self.device)
        self.head.load_state_dict(fresh.state_dict())
        self.target_head.load_state_dict(fresh.state_dict())
        forget_optimizer_state(self.theta_optimizer, (self.encoder, self.head))
