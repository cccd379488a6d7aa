"""DR2 diagnostics on a trained agent (state encoders, the confounder lab's ``lab.py``): where its mask,
representation and meta-gradient stand with respect to observation dimensions whose nature we know.
Each function takes an agent and observations (or a replay buffer) and returns numbers; reading a run
folder is ``run_reader.py``'s job, the lab's tables and report ``lab_analysis.py``'s.

- :func:`input_gain`: for any state encoder, how strongly each *observation* dimension moves the
  representation the critic and actor read, with and without the mask: the mask's effective weight on
  an observation dimension is the ratio (for ``dimwise`` it is exactly that dimension's weight);
  :func:`effective_weights_over_training` reads every evaluation's mask (``mask.csv``) the same way.
- :func:`meta_gradients`: the mask's meta-gradient per dimension on replay batches, nothing updated, and
  :func:`gradient_by_kind`, :func:`common_mode_share` to read it (why a mask moves, or does not).
- :func:`meta_window_by_kind`: what the mask's meta step saw during training (``meta_grad.csv``, written
  by the loop from ``DR2.drain_meta_window``) per observation kind of an input-site (``dimwise``) mask,
  (``lab_analysis.window_pushes`` reads its first and last window over seeds).
- :func:`confounder_probe`: how much of each observation dimension a linear read-out of ``h`` recovers
  (held-out R^2), with the confounder columns shuffled across samples so that they are independent of
  the state: a probe-based reading in the spirit of the "denoising factor" of arXiv 2506.00563.
- :func:`correlations`, :func:`mean_abs_offdiagonal`: how redundant the dimensions of ``h`` and ``z`` are.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import torch

from .analysis import correlation_matrix
from .replay import ReplayBuffer


def latent_input_gains(agent, obs: np.ndarray) -> np.ndarray:
    """``G[k, d]``: root-mean-square over ``obs`` of ``d h_k / d x_d``, how strongly observation dimension
    ``d`` moves latent dimension ``k`` of the (unmasked) representation."""
    x = torch.as_tensor(obs, dtype=torch.float32)
    jacobians = torch.func.vmap(torch.func.jacrev(lambda v: agent.encoder(v[None])[0]))(x)  # (N, K, D)
    return jacobians.pow(2).mean(0).sqrt().detach().numpy()


def effective_weights(gains: np.ndarray, omega) -> np.ndarray:
    """The mask's effective weight on each observation dimension: ``|omega * G[:, d]| / |G[:, d]|``."""
    omega = np.asarray(omega, dtype=float)[:, None]
    plain = np.sqrt((gains ** 2).sum(0))
    return np.sqrt(((omega * gains) ** 2).sum(0)) / np.where(plain > 0, plain, 1.0)


def input_gain(agent, obs: np.ndarray) -> pd.DataFrame:
    """Per observation dimension ``d``: how strongly it moves the representation (``gain``, the norm of
    ``G[:, d]`` of :func:`latent_input_gains`), the same for the masked ``h * omega`` (``masked_gain``),
    and their ratio (``effective_weight``: the mask's weight on that observation dimension; 1 without a
    mask, exactly ``omega_d`` for a ``dimwise`` encoder)."""
    gains = latent_input_gains(agent, obs)
    dr2 = getattr(agent, "dr2", None)
    omega = None if dr2 is None else dr2.weights()
    omega = np.ones(gains.shape[0]) if omega is None else omega.numpy()
    weight = effective_weights(gains, omega)
    plain = np.sqrt((gains ** 2).sum(0))
    return pd.DataFrame({"dim": np.arange(gains.shape[1]), "gain": plain, "masked_gain": weight * plain,
                         "effective_weight": weight})


def effective_weights_over_training(agent, obs: np.ndarray, mask_csv: str | Path, kinds) -> pd.DataFrame:
    """The mask's effective weight per observation kind at every evaluation of ``mask.csv``: each
    evaluation's ``omega`` through the *final* encoder's gains (an approximation: the encoder moved too).
    Columns ``env_step``, ``kind``, ``weight``."""
    gains = latent_input_gains(agent, obs)
    df = pd.read_csv(mask_csv)
    cols = [c for c in df.columns if c.startswith("w") and c[1:].isdigit()]
    kinds = np.asarray(kinds)
    rows = []
    for step, omega in zip(df["env_step"], df[cols].to_numpy()):
        w = effective_weights(gains, omega)
        rows += [{"env_step": int(step), "kind": k, "weight": float(w[kinds == k].mean())} for k in dict.fromkeys(kinds)]
    return pd.DataFrame(rows)


def shuffled_confounders(obs: np.ndarray, kinds, seed: int = 0) -> np.ndarray:
    """``obs`` with every non-state column permuted across samples on its own: marginals kept, and
    independent of the state and of each other."""
    rng = np.random.default_rng(seed)
    out = obs.copy()
    for d in np.flatnonzero(np.asarray(kinds) != "state"):
        out[:, d] = out[rng.permutation(len(out)), d]
    return out


def confounder_probe(agent, obs: np.ndarray, kinds, ridge: float = 1e-3, seed: int = 0) -> pd.DataFrame:
    """Held-out R^2 of a ridge read-out of each observation dimension from the representation ``h`` (and
    from the masked ``h * omega``), with the confounders first made independent of the state
    (:func:`shuffled_confounders`). Columns: ``dim``, ``kind``, ``r2_h``, ``r2_masked``. High R^2 on a
    noise or spurious dimension: the representation still carries it."""
    x = shuffled_confounders(obs, kinds, seed)
    with torch.no_grad():
        h = agent.encoder(torch.as_tensor(x))
        feats = {"r2_h": h.numpy(), "r2_masked": agent.masked(h).numpy()}
    half = len(x) // 2
    out = {"dim": np.arange(x.shape[1]), "kind": np.asarray(kinds)}
    for name, f in feats.items():
        f = np.hstack([f, np.ones((len(f), 1))])
        a, b = f[:half], f[half:]
        w = np.linalg.solve(a.T @ a + ridge * len(a) * np.eye(a.shape[1]), a.T @ x[:half])
        resid = ((b @ w - x[half:]) ** 2).sum(0)
        total = ((x[half:] - x[half:].mean(0)) ** 2).sum(0)
        out[name] = 1.0 - resid / np.where(total > 0, total, 1.0)
    return pd.DataFrame(out)


def mean_abs_offdiagonal(c: np.ndarray) -> float:
    """Mean ``|C_ij|`` over ``i != j`` of a correlation matrix (0: no redundancy between dimensions)."""
    d = c.shape[0]
    return float((np.abs(c).sum() - np.abs(np.diag(c)).sum()) / max(d * (d - 1), 1))


def correlations(agent, obs: np.ndarray) -> dict[str, np.ndarray]:
    """Correlation matrices of ``h`` (the encoder's representation) and, with DR2's RR loss, of ``z``
    (the online projector's output): ``{'h': (F, F), 'z': (D, D)}``."""
    with torch.no_grad():
        h = agent.encoder(torch.as_tensor(obs, dtype=torch.float32))
        out = {"h": correlation_matrix(h)}
        z = None if getattr(agent, "dr2", None) is None else agent.dr2.project(h)
        if z is not None:
            out["z"] = correlation_matrix(z)
    return out


def meta_gradients(agent, replay: ReplayBuffer, batches: int = 32, batch_size: int = 128,
                   meta_lr: float | None = None, seed: int = 0, mode: str | None = None,
                   fd_eps: float | None = None) -> np.ndarray:
    """DR2's meta-gradient ``d L_RL(theta'(omega), omega) / d logits`` (Eq. 5-6, the agent's meta mode) on
    ``batches`` replay batches at the agent's current weights, nothing updated: ``(batches, mask dims)``.
    A positive mean pushes a weight down (the optimiser descends). ``meta_lr``, ``mode`` and ``fd_eps``
    replace the agent's trial step size, meta mode and finite-difference step; the same ``seed`` draws
    the same batches."""
    if getattr(agent, "dr2", None) is None or agent.dr2.weights() is None:
        raise ValueError("the agent has no DR2 mask")
    torch.manual_seed(seed)
    replay.rng = np.random.default_rng(seed)
    return np.array([agent.dr2.meta_gradient(agent.rl_objective(replay, batch_size), lr=meta_lr, mode=mode,
                                             fd_eps=fd_eps).numpy() for _ in range(batches)])


def gradient_by_kind(grads: np.ndarray, kinds) -> pd.DataFrame:
    """Per observation kind (dims of a ``dimwise`` mask): the mean meta-gradient, its mean magnitude, and
    its sign consistency ``|mean g| / mean |g|`` per dim (1: every batch pushes the same way; near 0: the
    pushes cancel, and Adam moves the weight by far less than ``mask_lr`` per step)."""
    kinds = np.asarray(kinds)
    consistency = np.abs(grads.mean(0)) / np.maximum(np.abs(grads).mean(0), 1e-12)
    return pd.DataFrame([{"kind": k, "mean_grad": float(grads[:, kinds == k].mean()),
                          "mean_abs_grad": float(np.abs(grads[:, kinds == k]).mean()),
                          "sign_consistency": float(consistency[kinds == k].mean())} for k in dict.fromkeys(kinds)])


def common_mode_share(grads: np.ndarray) -> float:
    """Mean over batches of ``mean_d(g)^2 / mean_d(g^2)``: the share of the meta-gradient that pushes every
    mask weight the same way (a gain on the whole representation, not a choice between dimensions)."""
    return float(((grads.mean(1) ** 2) / np.maximum((grads ** 2).mean(1), 1e-24)).mean())


def meta_window_by_kind(meta: pd.DataFrame, kinds) -> pd.DataFrame:
    """``meta_grad.csv``'s per-dimension columns averaged per observation kind at every evaluation, for a
    mask whose dimensions are the observation dimensions (the input-site ``dimwise`` mask): ``env_step``,
    ``kind``, ``mean_grad`` (positive pushes the kind's weights down), ``grad_sd`` (the steps' spread),
    ``sign_agree`` (share of steps whose sign agrees with the window's mean), ``push_vs_state``
    (``mean_grad`` minus the state dimensions': positive turns the kind down *relative to* the state, the
    right way for a confounder), ``travel`` (mean distance of its logits from their start) and
    ``allowed_travel`` (``mask_lr`` times the meta steps so far)."""
    kinds = np.asarray(kinds)
    width = sum(1 for c in meta.columns if c.startswith("g") and c[1:].isdigit())
    if width != len(kinds):
        raise ValueError(f"meta_grad.csv has {width} mask dimensions and the task {len(kinds)} observation "
                         f"dimensions: per-kind readings need the input-site mask (--set state_encoder=dimwise)")
    rows = []
    for row in meta.itertuples(index=False):
        r = row._asdict()
        per = {name: np.array([r[f"{name}{i}"] for i in range(width)]) for name in ("g", "gsd", "agree", "travel")}
        state = per["g"][kinds == "state"].mean()
        for k in dict.fromkeys(kinds):
            sel = kinds == k
            rows.append({"env_step": int(r["env_step"]), "kind": str(k), "mean_grad": per["g"][sel].mean(),
                         "grad_sd": per["gsd"][sel].mean(), "sign_agree": per["agree"][sel].mean(),
                         "push_vs_state": per["g"][sel].mean() - state, "travel": per["travel"][sel].mean(),
                         "allowed_travel": float(r["allowed_travel"]), "meta_steps": int(r["meta_steps"])})
    return pd.DataFrame(rows)

