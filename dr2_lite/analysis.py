"""Looking inside a representation: the paper's Fig. 1 (embeddings as images), its redundancy
statistics, Fig. 2 (random test-time masking vs. return) and Fig. 6 (Grad-CAM).

Derived in ``notebooks/01_dimensional_redundancy``, ``02_dimensional_confounders`` and
``09_what_the_mask_sees``. Embeddings are arrays ``z: (N, D)``: N samples, D dimensions.
"""
from __future__ import annotations

from contextlib import contextmanager

import numpy as np
import pandas as pd
import torch
import torch.nn.functional as F

from .evaluate import evaluate


def _as_numpy(z) -> np.ndarray:
    z = z.detach().cpu().numpy() if isinstance(z, torch.Tensor) else np.asarray(z)
    if z.ndim != 2:
        raise ValueError(f"embeddings must be (N, D), got shape {z.shape}")
    return z.astype(np.float64)


def embedding_image(z) -> np.ndarray:
    """Fig. 1: embeddings ``(N, D)`` as an RGB image ``(N, ceil(D/3), 3)`` in [0, 1].

    Each dimension is min-max scaled over the samples, and every three consecutive dimensions form
    one pixel's (R, G, B) (D is zero-padded to a multiple of 3). Redundant dimensions show up as
    columns whose colours move together down the samples; a constant dimension is 0.
    """
    z = _as_numpy(z)
    lo, hi = z.min(axis=0), z.max(axis=0)
    scaled = np.where(hi > lo, (z - lo) / np.where(hi > lo, hi - lo, 1.0), 0.0)
    pad = (-scaled.shape[1]) % 3
    scaled = np.pad(scaled, ((0, 0), (0, pad)))
    return scaled.reshape(scaled.shape[0], -1, 3)


def correlation_matrix(z) -> np.ndarray:
    """Pearson correlation ``(D, D)`` of the dimensions over the samples; constant dimensions give 0."""
    z = _as_numpy(z)
    z = z - z.mean(axis=0)
    norm = np.sqrt((z ** 2).sum(axis=0))
    z = z / np.where(norm > 0, norm, 1.0)
    return z.T @ z


def effective_rank(z) -> float:
    """Effective rank ``exp(H(p))`` of the centred embeddings, ``p`` = normalised singular values
    (Roy & Vetterli 2007): D for perfectly spread variance, 1 when one direction carries it all."""
    z = _as_numpy(z)
    s = np.linalg.svd(z - z.mean(axis=0), compute_uv=False)
    if s.sum() == 0:
        return 0.0
    p = s / s.sum()
    p = p[p > 0]
    return float(np.exp(-(p * np.log(p)).sum()))


def redundancy_stats(z) -> dict:
    """One-number summaries of redundancy for embeddings ``(N, D)``.

    ``mean_abs_offdiag_corr``: mean |Pearson correlation| between distinct dimensions;
    ``effective_rank`` and ``effective_rank_ratio`` (over D); ``dead_dims``: constant dimensions.
    """
    z = _as_numpy(z)
    c = correlation_matrix(z)
    d = c.shape[0]
    off = (np.abs(c).sum() - np.abs(np.diag(c)).sum()) / max(d * (d - 1), 1)
    rank = effective_rank(z)
    return {"dims": d, "mean_abs_offdiag_corr": float(off), "effective_rank": rank,
            "effective_rank_ratio": rank / d, "dead_dims": int((z.std(axis=0) == 0).sum())}


@contextmanager
def _keeping_mode(agent):
    """Give the agent back in the mode it came in (as ``evaluate`` does): a DER agent left in eval mode
    trains on with its noisy nets off."""
    training = getattr(agent, "training", None)
    try:
        yield
    finally:
        if training is not None:
            agent.train(training)


@torch.no_grad()
def encode(agent, frames: np.ndarray, batch: int = 64) -> np.ndarray:
    """The representation the agent's policy reads (DR2's mask applied) for stacked observations
    ``frames: (N, k*C, H, W)`` uint8; returns ``(N, D)``."""
    from .augment import center_crop

    out = []
    for i in range(0, len(frames), batch):
        x = center_crop(torch.from_numpy(np.ascontiguousarray(frames[i:i + batch])), 84)
        out.append(agent.policy_features(x).numpy())
    return np.concatenate(out)


def collect_observations(agent, env, n: int, seed: int = 0) -> np.ndarray:
    """``n`` stacked observations ``(n, k*C, H, W)`` uint8 visited by ``agent`` (deterministic) in ``env``;
    ``agent=None``: by the uniform-random policy (actions drawn from ``seed``), the same states whatever
    agent is looked at afterwards."""
    from .envs import FrameStack

    stack = FrameStack(env.frame_stack)
    obs, frames = stack.reset(env.reset(seed=seed)[0]), []
    if agent is None:
        env.action_space.seed(seed)
    with _keeping_mode(agent):  # a no-op for agent=None
        if agent is not None:
            agent.eval()
        while len(frames) < n:
            frames.append(obs)
            action = env.action_space.sample() if agent is None else agent.act(obs, deterministic=True)
            frame, _, terminated, truncated, _ = env.step(action)
            obs = stack.reset(env.reset()[0]) if terminated or truncated else stack.push(frame)
    return np.stack(frames)


def fill_replay(agent, env, replay, steps: int, rng: np.random.Generator, eps: float = 1.0) -> None:
    """Play ``steps`` agent steps of ``env`` into ``replay`` (episodes started and ended as the training loop
    does): each action uniform-random (``env.random_action(rng)``) with probability ``eps``, else ``agent``'s
    greedy one. ``eps=1`` (the default) is the training loop's random warm-up and never calls ``agent``."""
    from .envs import FrameStack

    stack, obs = FrameStack(env.frame_stack), None
    for _ in range(steps):
        if obs is None:
            frame, _ = env.reset()
            obs = stack.reset(frame)
            replay.start_episode(frame)
        explore = eps >= 1 or rng.random() < eps
        action = env.random_action(rng) if explore else agent.act(obs, deterministic=True)
        frame, reward, terminated, truncated, _ = env.step(action)
        replay.add(action, reward, frame, terminal=terminated, episode_end=terminated or truncated)
        obs = None if terminated or truncated else stack.push(frame)


def q_spread(q) -> dict:
    """How much action values ``q: (N states, A actions)`` depend on the state and on the action.

    ``value_std_over_states``: the std over states of each state's mean value; ``advantage_std_over_states``:
    of the advantage ``q - mean_a q``, its std over states, averaged over actions (0 when each action's
    advantage is the same in every state); ``advantage_std_over_actions``: its std over actions, averaged over
    states (0 when every action is worth the same); ``greedy_top_share``: the share of states whose greedy
    action is the most frequent one (1.0: one action everywhere).
    """
    q = np.asarray(q, dtype=float)
    if q.ndim != 2 or q.shape[1] < 2:
        raise ValueError(f"q must be (states, actions) with at least 2 actions, got shape {q.shape}")
    adv = q - q.mean(axis=1, keepdims=True)
    return {"value_std_over_states": float(q.mean(axis=1).std()),
            "advantage_std_over_states": float(adv.std(axis=0).mean()),
            "advantage_std_over_actions": float(adv.std(axis=1).mean()),
            "greedy_top_share": float(np.bincount(q.argmax(axis=1)).max() / len(q))}


def random_masks(dim: int, ratio: float, n: int, seed: int = 0) -> np.ndarray:
    """``n`` 0/1 masks ``(n, dim)``, each zeroing ``round(ratio * dim)`` dimensions drawn at random."""
    if not 0.0 <= ratio <= 1.0:
        raise ValueError(f"mask ratio must be in [0, 1], got {ratio}")
    rng = np.random.default_rng(seed)
    k = int(round(ratio * dim))
    masks = np.ones((n, dim), np.float32)
    for row in masks:
        row[rng.choice(dim, size=k, replace=False)] = 0.0
    return masks


def masked_evaluation(agent, env, ratios=(0.0, 0.1, 0.2, 0.3, 0.5), masks_per_ratio: int = 5,
                      episodes: int = 1, seed: int = 0, unmasked_repeats: int = 1) -> pd.DataFrame:
    """Fig. 2: evaluate ``agent`` with random subsets of its representation zeroed at test time.

    For each ratio, ``masks_per_ratio`` random masks; every mask is evaluated on the same seeded
    episodes (``seed``). Ratio 0 is the unmasked agent: once on those episodes (``mask`` 0), and, for
    ``unmasked_repeats > 1``, again on other seeds (``seed + r``, ``mask`` r): the spread of those
    returns is the evaluation noise, the band a masked return must leave to mean anything. Returns one
    row per evaluation: ``ratio, mask, episode_return`` (mean over ``episodes``), ``dims_zeroed``,
    ``beats_unmasked`` (above the unmasked return on the same episodes) and ``beats_band`` (above every
    unmasked return).
    """
    if unmasked_repeats < 1:
        raise ValueError(f"unmasked_repeats must be >= 1, got {unmasked_repeats}")
    dim = agent.cfg.feature_dim
    rows = []
    try:
        for ratio in ratios:  # evaluate() gives the agent back in the mode it came in
            masks = random_masks(dim, ratio, 1 if ratio == 0 else masks_per_ratio, seed=seed + int(ratio * 1000))
            for i, mask in enumerate(masks):
                agent.test_mask = torch.from_numpy(mask)
                ret = float(evaluate(agent, env, episodes, seed=seed).mean())
                rows.append({"ratio": ratio, "mask": i, "dims_zeroed": int((mask == 0).sum()), "episode_return": ret})
            if ratio == 0:
                agent.test_mask = None
                rows += [{"ratio": 0.0, "mask": r, "dims_zeroed": 0,
                          "episode_return": float(evaluate(agent, env, episodes, seed=seed + r).mean())}
                         for r in range(1, unmasked_repeats)]
    finally:
        agent.test_mask = None
    df = pd.DataFrame(rows)
    unmasked = df.loc[df["ratio"] == 0, "episode_return"]
    df["beats_unmasked"] = df["episode_return"] > (unmasked.iloc[0] if len(unmasked) else np.inf)
    df["beats_band"] = df["episode_return"] > (unmasked.max() if len(unmasked) else np.inf)
    return df


def mask_ranking_evaluation(agent, env, k: int = 10, episodes: int = 3, n_random: int = 4,
                            seed: int = 1) -> pd.DataFrame:
    """Notebook 09's test of DR2's mask ranking: ``agent`` evaluated with no dimension zeroed, with the ``k``
    dimensions its mask weighs lowest zeroed, the ``k`` it weighs highest, and ``n_random`` random sets of
    ``k`` (drawn with ``numpy.random.default_rng(seed)``), every setting on the same ``episodes`` seeded
    episodes (``seed``), so the settings are paired. One row per setting and episode: ``setting``
    (``none``, ``lowest k``, ``highest k``, ``random k #i``), ``dims`` (the zeroed dims, space-separated),
    ``episode``, ``episode_return``."""
    omega = agent.dr2.weights().numpy()
    order = np.argsort(omega)
    rng = np.random.default_rng(seed)
    settings = {"none": [], f"lowest {k}": order[:k], f"highest {k}": order[-k:],
                **{f"random {k} #{i + 1}": rng.choice(len(omega), k, replace=False) for i in range(n_random)}}
    rows = []
    try:
        for name, dims in settings.items():
            keep = torch.ones(len(omega))
            keep[list(dims)] = 0
            agent.test_mask = keep
            for i, ret in enumerate(evaluate(agent, env, episodes, seed=seed)):
                rows.append({"setting": name, "dims": " ".join(str(int(d)) for d in dims), "episode": i,
                             "episode_return": float(ret)})
    finally:
        agent.test_mask = None
    return pd.DataFrame(rows)


MASK_RANKING_SETTINGS = {"ci": dict(k=10, episodes=2, n_random=1), "small": dict(k=10, episodes=3, n_random=4),
                         "full": dict(k=10, episodes=5, n_random=8)}
"""Notebook 09's :func:`mask_ranking_evaluation` per budget."""


MASKED_EVALUATION_SETTINGS = {
    "ci": dict(ratios=(0.0, 0.1, 0.3), masks_per_ratio=3, episodes=1, unmasked_repeats=2),
    "small": dict(ratios=(0.0, 0.1, 0.3, 0.5), masks_per_ratio=3, episodes=2, unmasked_repeats=4),
    "full": dict(ratios=(0.0, 0.1, 0.2, 0.3, 0.4, 0.5), masks_per_ratio=10, episodes=5, unmasked_repeats=5),
}
"""Notebook 02's Fig. 2 sweep per budget (:func:`masked_evaluations`)."""


def masked_evaluations(agents: dict, budget: str, task: str = "cartpole_swingup", seed: int = 1) -> pd.DataFrame:
    """:func:`masked_evaluation` of every agent of ``agents`` (``{variant: agent}``) on ``task`` with the
    budget's :data:`MASKED_EVALUATION_SETTINGS`, one table with an ``agent`` column (``sac/<variant>``):
    notebook 02's Fig. 2, and ``data/results/notebook_tables_small/`` at ``small``."""
    from .envs import make_env

    parts = []
    for variant, agent in agents.items():
        env = make_env(task, seed=seed)
        try:
            parts.append(masked_evaluation(agent, env, seed=seed, **MASKED_EVALUATION_SETTINGS[budget])
                         .assign(agent=f"sac/{variant}"))
        finally:
            env.close()
    return pd.concat(parts, ignore_index=True)


def grad_cam(agent, obs: np.ndarray, target: str = "actor") -> np.ndarray:
    """Fig. 6: Grad-CAM (Selvaraju et al. 2017) of the agent's last conv layer for one stacked
    observation ``obs: (k*C, H, W)`` uint8; returns a ``(84, 84)`` heat map in [0, 1].

    ``target="actor"`` (default): the norm of the actor's mean action; ``"q"``: the critic's min-Q of
    that action (needs a trained critic: exported policies have none). Channel weights are the spatially averaged gradients of the target
    with respect to the last conv activations; the map is ``relu(sum_c w_c A_c)``, upsampled.
    """
    from .augment import center_crop

    if target not in ("q", "actor"):
        raise ValueError(f"target must be 'q' or 'actor', got {target!r}")
    enc = agent.encoder
    x = center_crop(torch.from_numpy(np.ascontiguousarray(obs))[None], 84)
    a = enc.conv_maps(x).detach().requires_grad_(True)
    h = agent.masked(enc.forward_head(a.flatten(1)))
    if agent.test_mask is not None:
        h = h * agent.test_mask
    action = agent.mean_action(h)
    if target == "q":
        q1, q2 = agent.critic(h, action)
        out = torch.min(q1, q2).sum()
    else:
        out = action.norm()
    (grad,) = torch.autograd.grad(out, a)
    weights = grad.mean(dim=(2, 3), keepdim=True)
    cam = torch.relu((weights * a).sum(dim=1, keepdim=True))
    cam = F.interpolate(cam, size=(84, 84), mode="bilinear", align_corners=False)[0, 0]
    top = cam.max()
    return (cam / top if top > 0 else cam).detach().numpy()
