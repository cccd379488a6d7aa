"""Agent registry: every agent, the action space it fits, and how to build it with or without DR2."""
from __future__ import annotations

from dataclasses import dataclass

import torch

from ..device import settle_bf16
from ..dr2_config import VARIANTS, DR2Config
from .curl import CURLAgent, CURLConfig
from .der import DERAgent, DERConfig, DrQEpsConfig
from .drm import DrMAgent, DrMConfig
from .plastic import PlasticAgent, PlasticConfig
from .playvirtual import PlayVirtualAgent, PlayVirtualConfig
from .playvirtual_atari import PlayVirtualAtariAgent, PlayVirtualAtariConfig, PlayVirtualAtariCPUConfig
from .sac import STATE_OVERRIDES as SAC_STATE_OVERRIDES
from .sac import TASK_OVERRIDES as SAC_TASK_OVERRIDES
from .sac import SACAgent, SACConfig
from .svea import SVEAAgent, SVEAConfig


@dataclass(frozen=True)
class AgentSpec:
    cls: type
    config: type
    kind: str
    """``continuous`` (DMC) or ``discrete`` (Atari)."""
    description: str
    task_overrides: dict
    state_overrides: dict | None = None
    """Config changes for the confounder lab's state tasks (``dr2_lite/lab.py``, applied by
    ``resolve.agent_config``); None: pixels only."""


AGENTS = {
    "sac": AgentSpec(SACAgent, SACConfig, "continuous",
                     "pixel SAC with random-shift augmentation (RAD/DrQ recipe, CURL hyper-parameters); "
                     "from states with a state encoder on the confounder lab's tasks",
                     SAC_TASK_OVERRIDES, SAC_STATE_OVERRIDES),
    "curl": AgentSpec(CURLAgent, CURLConfig, "continuous",
                      "CURL: SAC + contrastive InfoNCE between two random crops (momentum key encoder)",
                      SAC_TASK_OVERRIDES),
    "playvirtual": AgentSpec(PlayVirtualAgent, PlayVirtualConfig, "continuous",
                             "PlayVirtual: SAC + K-step latent prediction + cycle-consistent virtual "
                             "trajectories (the paper's DMC base)", SAC_TASK_OVERRIDES),
    "svea": AgentSpec(SVEAAgent, SVEAConfig, "continuous",
                      "SVEA: SAC whose critic also learns from a strongly augmented view (random overlay), "
                      "Q targets from the shifted view only (the paper's DMC-GB base)", {}),
    "drm": AgentSpec(DrMAgent, DrMConfig, "continuous",
                     "DrM: SAC's encoder and critic with a deterministic actor, the actor's dormant ratio driving "
                     "awaken exploration, periodic perturbation toward a fresh init and an expectile V-target "
                     "(a plug-and-play base of the paper's Fig. 5); from states on the confounder lab's tasks",
                     SAC_TASK_OVERRIDES, SAC_STATE_OVERRIDES),
    "der": AgentSpec(DERAgent, DERConfig, "discrete",
                     "DER-lite: SPR's Rainbow (dueling noisy C51, double Q, n-step 10) with shift+intensity "
                     "augmentation, no auxiliary loss", {}),
    "drq_eps": AgentSpec(DERAgent, DrQEpsConfig, "discrete",
                         "DrQ(eps): dueling double DQN (no noisy layers, no C51, Huber loss), eps-greedy 1 -> 0.01 "
                         "over 5000 steps, shift+intensity augmentation (dopamine's Atari-100k recipe)", {}),
    "plastic": AgentSpec(PlasticAgent, PlasticConfig, "discrete",
                         "PLASTIC on DrQ(eps): LayerNorm after each conv, CReLU in the head, SAM (rho 0.01) on the "
                         "backbone, the head reset periodically (a plug-and-play base of the paper's Fig. 5)", {}),
    "playvirtual_atari": AgentSpec(PlayVirtualAtariAgent, PlayVirtualAtariConfig, "discrete",
                                   "PlayVirtual on SPR: K=9 latent prediction + virtual cycles, 2 updates per "
                                   "step (the paper's Atari base)", {}),
    "playvirtual_atari_cpu": AgentSpec(PlayVirtualAtariAgent, PlayVirtualAtariCPUConfig, "discrete",
                                       "CPU-sized playvirtual_atari: K=5, |A|/2 virtual cycles, aux batch 16, "
                                       "1 update per step", {}),
}

VARIANT_HELP = {
    "base": "the agent alone",
    "dr2": "+ redundancy-reduction loss and meta-learned dimensional mask (full DR2)",
    "dr2_no_rr": "+ mask only (paper's 'DR2 w/o RR' ablation)",
    "dr2_no_mask": "+ redundancy-reduction loss only (paper's 'DR2 w/o dimensional mask')",
}
assert set(VARIANT_HELP) == set(VARIANTS)


class UnknownAgentError(ValueError):
    """An agent name not in :data:`AGENTS`, or an agent that does not fit the task's action space."""


TASK_FAMILY = {"continuous": "DMC tasks (continuous actions)", "discrete": "Atari games (discrete actions)"}


def mismatch_error(name: str, task: str, task_kind: str) -> "UnknownAgentError":
    """The one-line error for agent ``name`` on a task of the other action kind, naming what fits each."""
    fits = [a for a, spec in AGENTS.items() if spec.kind == task_kind]
    return UnknownAgentError(f"agent {name!r} is for {TASK_FAMILY[AGENTS[name].kind]} but task {task!r} is one of "
                             f"the {TASK_FAMILY[task_kind]}; agents for it: {', '.join(fits)}")


def agent_spec(name: str) -> AgentSpec:
    if name not in AGENTS:
        raise UnknownAgentError(f"unknown agent {name!r}; valid agents: {', '.join(AGENTS)}")
    return AGENTS[name]


def make_agent(name: str, env, variant: str = "base", agent_cfg=None, dr2_args: dict | None = None,
               device: torch.device | str | None = None):
    """Build agent ``name`` for ``env`` (which gives ``frame_shape``, ``frame_stack``, ``action_shape``),
    on ``device`` (a resolved torch device; None: the CPU)."""
    spec = agent_spec(name)
    if spec.kind != env.kind:
        raise mismatch_error(name, env.name, env.kind)
    dr2_cfg = DR2Config.for_variant(variant, **(dr2_args or {}))
    obs_shape = (env.frame_shape[0] * env.frame_stack, *env.frame_shape[1:])
    extra = {"num_actions": env.num_actions} if spec.kind == "discrete" else {}
    agent_cfg = settle_bf16(agent_cfg or spec.config(), device=torch.device(device or "cpu"))  # auto: native here
    agent = spec.cls(obs_shape, env.action_shape, agent_cfg, dr2_cfg, **extra)
    return agent if device is None else agent.to(device)  # a no-op on the CPU
