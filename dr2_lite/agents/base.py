"""The skeleton every agent shares: its DR2 plug-in, the update counter, what a checkpoint saves, and
the hooks through which a base agent (CURL, PlayVirtual, SPR/PlayVirtual-Atari) adds its own loss.

An agent subclasses :class:`Agent` (through ``sac.SACAgent`` on DMC, ``der.DERAgent`` on Atari), builds
its networks, calls :meth:`Agent.attach_dr2` with the width of the representation its RL head reads,
and names its own optimisers in :meth:`Agent.agent_optimizers` (and any extra state of its own in
:meth:`Agent.agent_state`). DR2's part (mask optimiser, counters) is added here, so no agent branches
on whether DR2 is on: a base agent holds the no-op plug-in.
"""
from __future__ import annotations

import torch
from torch import nn

from ..device import module_device
from ..plugin import DR2, DR2Config


class Agent(nn.Module):
    """What the agents share; see the module docstring."""

    def __init__(self):
        super().__init__()
        self.num_updates = 0

    @property
    def device(self) -> torch.device:
        """Where the agent's networks are (``--device``; the CPU unless a run moved them)."""
        return module_device(self)

    def attach_dr2(self, feature_dim: int, cfg: DR2Config | None) -> DR2:
        """``self.dr2``: DR2 on a ``feature_dim``-wide representation (``cfg`` None: the no-op plug-in)."""
        self.dr2 = DR2(feature_dim, cfg)
        return self.dr2

    def masked(self, h: torch.Tensor) -> torch.Tensor:
        """The representation the RL head reads: ``h * omega`` (omega frozen), ``h`` for a base agent."""
        return self.dr2.masked(h)

    # ------------------------------------------------------------------ what a base agent adds
    def build_auxiliary(self, action_dim: int) -> None:
        """Create the base agent's representation-learning modules (none for plain SAC or DER)."""

    def auxiliary_parameters(self) -> list[nn.Parameter]:
        """Their parameters, trained with the encoder and the RL head (theta)."""
        return []

    # ------------------------------------------------------------------ checkpoints
    def agent_optimizers(self) -> dict[str, torch.optim.Optimizer]:
        """The agent's own optimisers by checkpoint name."""
        raise NotImplementedError

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        """Every optimiser a checkpoint saves: the agent's and DR2's (the mask's)."""
        return {**self.agent_optimizers(), **self.dr2.optimizers()}

    def agent_state(self) -> dict:
        """Non-tensor state of the agent's own for checkpoints (beyond ``num_updates``)."""
        return {}

    def load_agent_state(self, state: dict) -> None:
        """Restore :meth:`agent_state` from a checkpoint's extra state."""

    def get_extra_state(self):
        return {"num_updates": self.num_updates, **self.dr2.get_state(), **self.agent_state()}

    def set_extra_state(self, state):
        self.num_updates = state["num_updates"]
        self.dr2.set_state(state)
        self.load_agent_state(state)
