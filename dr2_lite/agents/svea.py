"""SVEA (Hansen, Su & Wang 2021): pixel SAC whose critic also learns from a strongly augmented view,
with the Q target taken from the weakly augmented (shifted) next frames only.

One update is SAC's (``agents/sac.py``) with a different critic loss:

    T      = r + gamma * (min Q'(target_encoder(shift(next_obs))) - alpha log pi)   (weak view only)
    L_Q    = svea_alpha * TD(encoder(shift(obs)), T) + svea_beta * TD(encoder(strong(shift(obs))), T)

where ``TD`` is the MSE of both Q heads to ``T`` and ``strong`` is a random overlay (an image blended in
at 0.5; the issue's and the SVEA paper's choice) or a random convolution (``strong_augmentation="conv"``,
what SVEA's official code runs). The actor and the temperature see the weak view only.

With DR2 (``--dr2``) the mask multiplies both views' representations, the RR loss pairs two weak views
(as for SAC), and the mask's meta step minimises the weak view's TD loss: the L_RL of Eq. 5-6 is SAC's,
the strong view's term is not in it (``docs/implementation-details.md``).

Settings from ``nicklashansen/dmcontrol-generalization-benchmark`` (``src/arguments.py``,
``src/algorithms/svea.py``): alpha = beta = 0.5, batch 128, lr 1e-3, projection to 100 dims with
LayerNorm and tanh, hidden 1024, the rest SAC's. Our encoder keeps SAC's 4 conv layers (SVEA: 11) and
the overlay images are local textures (``images.image_pool("overlay")``; SVEA: Places365).
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from ..augment import random_conv, random_overlay
from ..images import image_pool
from ..ranges import ConfigError, bounded, one_of
from .sac import SACAgent, SACConfig, twin_td_loss

STRONG_AUGMENTATIONS = ("overlay", "conv")


@dataclass
class SVEAConfig(SACConfig):
    """SVEA's settings (``src/arguments.py`` of the DMC-GB repository) over SAC's."""

    batch_size: int = 128
    """SVEA: 128 (SAC here: PlayVirtual's 512)."""
    feature_dim: int = 100
    """SVEA's projection dimension (``projection_dim`` 100)."""
    svea_alpha: float = bounded(0.5, ge=0)
    """Weight of the weak view's TD loss (``svea_alpha``)."""
    svea_beta: float = bounded(0.5, ge=0)
    """Weight of the strong view's TD loss (``svea_beta``)."""
    strong_augmentation: str = one_of("overlay", STRONG_AUGMENTATIONS)
    """``overlay`` (image blended at ``overlay_alpha``; SVEA paper, issue 26) or ``conv`` (random 3x3
    convolution; SVEA's official code)."""
    overlay_alpha: float = bounded(0.5, ge=0, le=1)
    """Mixing factor of the overlay image (SODA/SVEA: 0.5)."""

    def __post_init__(self):
        super().__post_init__()
        if self.svea_alpha + self.svea_beta <= 0:
            raise ConfigError(f"SVEAConfig.svea_alpha and svea_beta must not both be 0, got {self.svea_alpha} "
                              f"and {self.svea_beta}")


class SVEAAgent(SACAgent):
    def build_auxiliary(self, action_dim: int) -> None:
        self._overlay_images = None  # loaded at the first update (not a parameter, not in checkpoints)

    def overlay_images(self) -> torch.Tensor:
        """The overlay pool as ``(N, 3, S, S)`` float in [0, 255] (local textures, see module docstring)."""
        if self._overlay_images is None:
            pool = image_pool("overlay")
            self._overlay_images = torch.from_numpy(pool.copy()).permute(0, 3, 1, 2).float().contiguous()
        if self._overlay_images.device != self.device:  # the agent moved (``--device cuda``)
            self._overlay_images = self._overlay_images.to(self.device)
        return self._overlay_images

    def strong(self, obs: torch.Tensor) -> torch.Tensor:
        """The strong view of an (already shifted) batch ``obs``, float in [0, 255]."""
        if self.cfg.strong_augmentation == "conv":
            return random_conv(obs)
        return random_overlay(obs, self.overlay_images(), self.cfg.overlay_alpha)

    def rl_loss(self, h_masked, batch, target):
        cfg = self.cfg
        weak, logs = super().rl_loss(h_masked, batch, target)
        h_strong = self.masked(self.encoder(self.strong(batch["obs"])))
        strong = twin_td_loss(self.critic(h_strong, batch["action"]), target)
        logs["svea_strong_loss"] = strong.item()
        return cfg.svea_alpha * weak + cfg.svea_beta * strong, logs
