"""The skeleton every agent shares: the update, written once, and what a checkpoint saves.

One update (:meth:`Agent.update_once`), the same for every agent, with the agent's part in the hooks:

1. ``batch = self.sample(replay, batch_size)``: a replay batch, ``obs`` and ``next_obs`` augmented;
2. without gradient, one target-encoder pass over ``next_obs`` and, where DR2's RR loss (z^B) or the
   base agent's own loss needs it, a second augmented view of ``obs`` (``DR2.target_views``); then
   ``target = self.rl_target(batch, h_next)``;
3. ``h, features = self.represent(batch["obs"])``: the online representation (with gradient) and
   the activations that DR2's ``meta_scope="head"`` starts the trial step from;
4. ``loss = self.rl_loss(self.masked(h), batch, target)`` (omega frozen, Eq. 3 in Eq. 4), plus
   ``self.auxiliary_loss(h, h_view2, replay, env_step)`` (CURL's, PlayVirtual's; none for the plain
   bases), plus ``beta * L_RR`` (``DR2.add_rr``): Eq. 4;
5. one optimiser step on theta (``self.theta_step``: ``self.theta_optimizer`` down the gradient, its norm
   clipped to ``grad_clip`` if set; PLASTIC's SAM step recomputes steps 3-4 at perturbed weights);
6. DR2's meta step on ``self.meta_objective(batch, features, target)``: omega from L_RL alone (Eq. 5-6);
7. ``logs["dormant_ratio"]`` from ``self.policy_dormant_ratio(h_masked)`` (the acting network's dormant
   units on this batch, DrM's diagnostic), then ``self.after_update(batch, h_masked, replay, logs)``: the
   agent's other steps (SAC's actor and
   temperature, priorities, target networks and ``DR2.update_target``).

An agent subclasses :class:`Agent`, builds its networks (``encoder`` and ``target_encoder`` among them),
calls :meth:`attach_dr2` with the width of the representation its RL head reads, sets
``theta_optimizer`` over :meth:`theta_parameters`, and writes the hooks. DR2's part (the second view,
the mask, the RR term, the mask optimiser, its counters) lives in the plug-in, so no agent branches on
whether DR2 or its RR term is on: a base agent holds the no-op plug-in. ``tests/test_plugin.py``
builds a complete agent in a dozen lines.
"""
from __future__ import annotations

import torch
from torch import nn

from ..device import module_device
from ..plugin import DR2, DR2Config, MetaObjective


class Agent(nn.Module):
    """What the agents share; see the module docstring."""

    needs_second_view = False
    """Whether :meth:`auxiliary_loss` reads the target encoder's view of a second augmentation of obs
    (CURL's key); DR2 asks for it itself when its RR loss is on."""
    grad_clip: float | None = None
    """Clip the norm of theta's gradient to this before the step (logged as ``grad_norm``); None: no clip."""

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

    def theta_parameters(self, *modules: nn.Module) -> list[nn.Parameter]:
        """theta of Eq. 4: the parameters of ``modules`` (encoder and RL head), the base agent's auxiliary
        modules and DR2's online projector; give them to ``theta_optimizer``."""
        return [*(p for m in modules for p in m.parameters()), *self.auxiliary_parameters(),
                *self.dr2.theta_parameters()]

    # ------------------------------------------------------------------ the update
    def updates_per_call(self) -> int:
        """How many updates one :meth:`update` call makes (``updates_per_step`` on Atari)."""
        return 1

    def update(self, replay, batch_size: int | None = None, env_step: int | None = None) -> dict[str, float]:
        """:meth:`updates_per_call` updates on batches of ``batch_size`` (None: the agent's); the last one's logs."""
        for _ in range(self.updates_per_call()):
            logs = self.update_once(replay, batch_size or self.cfg.batch_size, env_step)
        return logs

    def update_once(self, replay, batch_size: int, env_step: int | None) -> dict[str, float]:
        """One update, steps 1-7 of the module docstring."""
        dr2 = self.dr2
        batch = self.sample(replay, batch_size)
        with torch.no_grad():
            h_next, h_view2 = dr2.target_views(self.target_encoder, batch["next_obs"],
                                               lambda: self.augment(batch["raw_obs"]), self.needs_second_view)
            target = self.rl_target(batch, h_next)

        def objective():
            """Steps 3-4 at the current weights: ``(loss, logs, h_masked, features)``."""
            h, features = self.represent(batch["obs"])
            h_masked = self.masked(h)
            loss, logs = self.rl_loss(h_masked, batch, target)
            aux, aux_logs = self.auxiliary_loss(h, h_view2, replay, env_step)
            if aux is not None:
                loss = loss + aux
                logs.update(aux_logs)
            return dr2.add_rr(loss, h, h_view2, logs), logs, h_masked, features

        loss, logs, h_masked, features = objective()
        self.theta_step(loss, objective, logs)
        logs.update(dr2.meta_step(self.meta_objective(batch, features, target)))
        self.num_updates += 1
        ratio = self.policy_dormant_ratio(h_masked.detach())
        if ratio is not None:
            logs["dormant_ratio"] = ratio
        self.after_update(batch, h_masked, replay, logs)
        return logs

    def theta_step(self, loss: torch.Tensor, objective, logs: dict) -> None:
        """Step 5: one optimiser step on theta down ``loss``'s gradient, its norm clipped to ``grad_clip``
        (if set). ``objective()`` recomputes the loss (and what goes with it) at the weights as they are
        then, for a step that needs a second pass (PLASTIC's SAM); this one does not call it."""
        self.theta_optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.clip_theta_gradient(logs)
        self.theta_optimizer.step()

    def clip_theta_gradient(self, logs: dict) -> None:
        """Clip theta's gradient norm to ``grad_clip`` (if set), logging the norm before as ``grad_norm``."""
        if self.grad_clip is not None:
            logs["grad_norm"] = nn.utils.clip_grad_norm_(self.theta_parameter_list(), self.grad_clip).item()

    def theta_parameter_list(self) -> list[nn.Parameter]:
        """Every parameter ``theta_optimizer`` steps."""
        return [p for group in self.theta_optimizer.param_groups for p in group["params"]]

    def rl_objective(self, replay, batch_size: int) -> MetaObjective:
        """L_RL on one replay batch exactly as the meta step of :meth:`update_once` sees it, nothing updated
        (no second view drawn): for measuring DR2's meta-gradient (``DR2.meta_gradient``) at a trained agent."""
        batch = self.sample(replay, batch_size)
        with torch.no_grad():
            target = self.rl_target(batch, self.target_encoder(batch["next_obs"]))
        _, features = self.represent(batch["obs"])
        return self.meta_objective(batch, features, target)

    # ------------------------------------------------------------------ the hooks
    def augment(self, x: torch.Tensor) -> torch.Tensor:
        """The agent's augmentation of a replay batch of observations (none by default)."""
        return x

    def sample(self, replay, batch_size: int) -> dict:
        """A batch of n-step transitions (``cfg.n_step``, ``cfg.gamma``) with ``obs`` and ``next_obs``
        augmented (in that order) and the unaugmented ``obs`` kept as ``raw_obs`` (for the second view)."""
        batch = replay.sample(batch_size, n_step=self.cfg.n_step, gamma=self.cfg.gamma)
        batch["raw_obs"] = batch["obs"]
        batch["obs"] = self.augment(batch["raw_obs"])
        batch["next_obs"] = self.augment(batch["next_obs"])
        return batch

    def represent(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(h, features)``: the online representation of ``obs`` and the activations the trial step of
        ``meta_scope="head"`` starts from (``h`` itself by default)."""
        h = self.encoder(obs)
        return h, h

    def rl_target(self, batch: dict, h_next: torch.Tensor) -> torch.Tensor:
        """The TD target from the target encoder's representation ``h_next`` of ``batch["next_obs"]``."""
        raise NotImplementedError

    def rl_loss(self, h_masked: torch.Tensor, batch: dict, target: torch.Tensor) -> tuple[torch.Tensor, dict]:
        """``(L_RL, logs)`` on the masked online representation."""
        raise NotImplementedError

    def auxiliary_loss(self, h: torch.Tensor, h_view2: torch.Tensor | None, replay, env_step: int | None):
        """The base agent's representation loss added to L_RL: ``(loss or None, logs)``. ``h``: the online
        representation of ``obs`` (with gradient); ``h_view2``: the target encoder's of a second augmentation
        of ``obs`` (no gradient; None unless ``needs_second_view`` or DR2's RR is on)."""
        return None, {}

    def meta_objective(self, batch: dict, features: torch.Tensor, target: torch.Tensor) -> MetaObjective:
        """DR2's L_RL of Eq. 5-6 as a function of theta and omega (see ``plugin.MetaObjective``)."""
        raise NotImplementedError

    def policy_dormant_ratio(self, h_masked: torch.Tensor) -> float | None:
        """The dormant ratio (:func:`dr2_lite.plasticity.dormant_ratio`) of the network that acts from the
        masked representation, on this update's batch (before :meth:`after_update` steps it): logged as
        ``dormant_ratio``; None (the default): not logged. One forward pass, no gradient, no random draw."""
        return None

    def after_update(self, batch: dict, h_masked: torch.Tensor, replay, logs: dict) -> None:
        """Everything after the meta step (``num_updates`` already counts this update): by default DR2's
        target projector's EMA step; agents with target networks update them here too."""
        self.dr2.update_target()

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
