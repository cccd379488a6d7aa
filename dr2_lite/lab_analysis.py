"""Reading the confounder lab (``lab.py``): where a trained agent's mask, representation and return stand
with respect to dimensions whose nature we know.

- :func:`final_returns`: each run's final return on the training distribution and on the shifted
  evaluation one (spurious dimensions inverted), one row per run; :func:`lab_intervals` turns them
  into rliable IQM point estimates with stratified-bootstrap 95% intervals (``stats.py``).
- :func:`input_gain`: for any state encoder, how strongly each *observation* dimension moves the
  representation the critic and actor read, with and without the mask: the mask's effective weight on
  an observation dimension is the ratio (for ``dimwise`` it is exactly that dimension's weight);
  :func:`effective_weights_over_training` reads every evaluation's mask (``mask.csv``) the same way.
- :func:`meta_gradients`: the mask's meta-gradient per dimension on replay batches, nothing updated, and
  :func:`gradient_by_kind`, :func:`common_mode_share` to read it (why a mask moves, or does not).
- :func:`confounder_probe`: how much of each observation dimension a linear read-out of ``h`` recovers
  (held-out R^2), with the confounder columns shuffled across samples so that they are independent of
  the state: a probe-based reading in the spirit of the "denoising factor" of arXiv 2506.00563.
- :func:`load_run_agent`: a run's full agent (critic and projector too) from its checkpoint.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from .analysis import correlation_matrix
from .config import TrainConfig
from .envs import make_env
from .lab import is_lab_task
from .replay import ReplayBuffer
from .results import load_results
from .device import run_bf16
from .resolve import build_agent
from . import stats
from .stats import interval_estimates, score_matrix


def method_name(variant: str, task: str) -> str:
    """``oracle`` for the base on a task without confounders, else the variant."""
    from .lab import parse_lab_task

    lab = parse_lab_task(task)
    return "oracle" if lab.noise == lab.spurious == 0 and variant == "base" else variant


def final_returns(*roots) -> pd.DataFrame:
    """One row per run under ``roots`` at its last evaluation, runs that have not reached the longest run's
    env steps left out (a note on stderr names them): ``method`` (see
    :func:`method_name`), ``seed``, ``env_step``, ``eval_return`` (shifted evaluation distribution) and
    ``train_return`` (training distribution)."""
    evals = pd.concat([load_results(r) for r in roots], ignore_index=True)
    evals = evals[evals["task"].map(is_lab_task)]
    last = evals.sort_values("env_step").groupby(["variant", "task", "seed"], as_index=False).tail(1)
    short = last["env_step"] < last["env_step"].max()
    if short.any():  # runs still going (or stopped early) are left out, not read as final
        print(f"note: {int(short.sum())} run(s) not yet at {int(last['env_step'].max())} env steps left out: "
              + ", ".join(f"{v}/{t}/seed{s} ({int(e)})" for v, t, s, e in
                          last.loc[short, ["variant", "task", "seed", "env_step"]].itertuples(index=False)),
              file=sys.stderr)
        last = last[~short]
    return pd.DataFrame({"method": [method_name(v, t) for v, t in zip(last["variant"], last["task"])],
                         "task": last["task"].to_numpy(), "seed": last["seed"].to_numpy(),
                         "env_step": last["env_step"].to_numpy(), "eval_return": last["episode_return"].to_numpy(),
                         "train_return": last["train_dist_return"].to_numpy()}).sort_values(["method", "seed"])


def lab_intervals(final: pd.DataFrame, reps: int = 2000, seed: int = 0) -> pd.DataFrame:
    """IQM of return / 1000 per method on each distribution, with 95% stratified-bootstrap intervals
    (rliable's definitions, ``stats.interval_estimates``), as a table: method, distribution, runs,
    iqm, low, high (in return units, x1000 undone)."""
    rows = []
    for column, dist in (("train_return", "training"), ("eval_return", "shifted evaluation")):
        df = final.assign(score=final[column] / 1000.0, one_task="lab")
        matrices = score_matrix(df, method_cols="method", score_col="score", task_col="one_task")
        points, intervals = interval_estimates(matrices, reps=reps, seed=seed)
        for method, m in matrices.items():
            iqm, (low, high) = points[method][0], intervals[method][:, 0]
            rows.append({"method": method, "distribution": dist, "runs": m.shape[0],
                         "iqm": 1000 * iqm, "low": 1000 * low, "high": 1000 * high})
    return pd.DataFrame(rows)


def load_run_agent(run_dir: str | Path):
    """The agent of run ``run_dir`` as its last checkpoint left it (every module, critic and DR2
    projector included), in eval mode, with ``.train_config`` and the run's evaluation env ``.env``."""
    run_dir = Path(run_dir)
    path = run_dir / "checkpoint" / "agent.pt"
    if not path.is_file():
        raise FileNotFoundError(f"{path} not found: the run has no checkpoint (rerun its train command)")
    cfg = TrainConfig.from_dict(json.loads((run_dir / "config.json").read_text())["config"])
    env = make_env(cfg.task, seed=cfg.seed, mode="eval")
    agent = build_agent(cfg, env, run_bf16(run_dir))
    agent.load_state_dict(torch.load(path, map_location="cpu", weights_only=True)["agent"])
    agent.train_config, agent.env = cfg, env
    return agent.eval()


def replay_observations(run_dir: str | Path, n: int = 2000, seed: int = 0) -> np.ndarray:
    """``n`` observations drawn from a run's saved replay buffer (its training distribution)."""
    with np.load(Path(run_dir) / "checkpoint" / "replay.npz", allow_pickle=False) as data:
        frames = data["frames"]
    rng = np.random.default_rng(seed)
    return frames[rng.choice(len(frames), size=min(n, len(frames)), replace=False)].astype(np.float32)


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



def run_readings(run_dir: str | Path, n: int = 2000) -> dict[str, pd.DataFrame]:
    """The per-run readings of a finished lab run, from its checkpoint and replay: ``gain``
    (:func:`input_gain`) and ``probe`` (:func:`confounder_probe`), each with the run's method and seed."""
    agent = load_run_agent(run_dir)
    try:
        obs = replay_observations(run_dir, n)
        kinds = agent.env.kinds()
        cfg = agent.train_config
        tag = {"method": method_name(cfg.variant, cfg.task), "seed": cfg.seed}
        gain = input_gain(agent, obs).assign(kind=kinds, layout=agent.env.layout, **tag)
        probe = confounder_probe(agent, obs, kinds).assign(**tag)
        mats = correlations(agent, obs)
        over = None
        if (Path(run_dir) / "mask.csv").is_file():
            over = effective_weights_over_training(agent, obs, Path(run_dir) / "mask.csv", kinds).assign(**tag)
        corr = pd.DataFrame([{**tag, "of": name, "dims": c.shape[0], "mean_abs_offdiag": mean_abs_offdiagonal(c)}
                             for name, c in mats.items()])
        return {"gain": gain, "probe": probe, "correlation": corr, "matrices": mats, "mask_over_training": over}
    finally:
        agent.env.close()


def lab_report(roots, out: str | Path, reps: int = 2000, seed: int = 0) -> dict[str, pd.DataFrame]:
    """Write the lab's tables and figures from the run trees ``roots`` into ``out`` and print a reading
    computed from them: ``final_returns.csv``, ``iqm.csv`` (both distributions) and, from every run with a
    checkpoint, ``input_gain.csv``, ``probe.csv``, ``correlation.csv`` and ``mask_over_training.csv``; figures
    ``lab_returns.png`` (both distributions), ``lab_mask.png``, ``lab_probe.png``, ``lab_correlations.png``."""
    from .plots import lab_figures
    from .results import run_dirs

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    final = final_returns(*roots)
    final.to_csv(out / "final_returns.csv", index=False)
    iqm = lab_intervals(final, reps=reps, seed=seed)
    iqm.to_csv(out / "iqm.csv", index=False)
    gains, probes, masks, corrs, first = [], [], [], [], {}
    for root in roots:
        for d in run_dirs(Path(root)):
            if (d / "checkpoint" / "agent.pt").is_file():
                r = run_readings(d)
                gains.append(r["gain"])
                probes.append(r["probe"])
                corrs.append(r["correlation"])
                if r["mask_over_training"] is not None:
                    masks.append(r["mask_over_training"])
                method = r["gain"]["method"].iloc[0]
                if method in ("base", "dr2") and method not in first:  # the lowest seed's matrices
                    first[method] = r["matrices"]
    tables = {"final": final, "iqm": iqm}
    for name, parts in (("input_gain", gains), ("probe", probes), ("mask_over_training", masks), ("correlation", corrs)):
        if parts:
            tables[name] = pd.concat(parts, ignore_index=True)
            tables[name].to_csv(out / f"{name}.csv", index=False)
    evals = pd.concat([load_results(r) for r in roots], ignore_index=True)
    evals["method"] = [method_name(v, t) for v, t in zip(evals["variant"], evals["task"])]
    figures = lab_figures(evals, tables)
    if first:
        from .plots import correlation_heatmaps

        figures["lab_correlations"] = correlation_heatmaps(
            {f"{m}: {k}": c for m, mats in first.items() for k, c in mats.items()})[0]
    for name, fig in figures.items():
        fig.savefig(out / f"{name}.png", dpi=110, bbox_inches="tight")
    print(reading(tables))
    return tables


def reading(tables: dict[str, pd.DataFrame]) -> str:
    """A plain reading of the lab's numbers (every figure in it computed from ``tables``)."""
    iqm, final = tables["iqm"], tables["final"]
    sizes = final.groupby("method").size()
    runs = str(sizes.min()) if sizes.min() == sizes.max() else f"{sizes.min()}-{sizes.max()}"
    lines = [f"Final return, IQM [95% bootstrap CI] over seeds ({runs} per method, "
             f"{int(final['env_step'].max())} env steps):"]
    for dist, g in iqm.groupby("distribution", sort=False):
        lines.append(f"  {dist}: " + "; ".join(f"{r.method} {r.iqm:.0f} [{r.low:.0f}, {r.high:.0f}]"
                                                  for r in g.itertuples()))
    point = {(r.method, r.distribution): r for r in iqm.itertuples()}
    base = point.get(("base", "shifted evaluation"))
    lines += paired_lines(final)
    oracle = point.get(("oracle", "shifted evaluation"))
    if oracle and base:
        lines.append(f"  The oracle (true state only) scores {oracle.iqm:.0f}: the confounders cost the base "
                     f"{oracle.iqm - base.iqm:.0f} at evaluation time.")
    gain = tables.get("input_gain")
    if gain is not None and (gain["method"] == "dr2").any():
        g = gain[gain["method"] == "dr2"].groupby("kind")["effective_weight"].mean()
        lines.append("  DR2's mask, effective weight per observation kind (mean over dims and seeds): "
                     + ", ".join(f"{k} {v:.2f}" for k, v in g.items()))
    corr = tables.get("correlation")
    if corr is not None:
        c = corr.groupby(["method", "of"])["mean_abs_offdiag"].mean()
        lines.append("  Mean |off-diagonal correlation| (mean over seeds): "
                     + ", ".join(f"{m} {of} {v:.3f}" for (m, of), v in c.items()))
    probe = tables.get("probe")
    if probe is not None:
        p = probe.groupby(["method", "kind"])["r2_h"].mean().unstack()
        lines.append("  Linear probe R^2 of each kind from h (confounders shuffled; mean over dims and seeds):")
        lines += [f"    {m}: " + ", ".join(f"{k} {v:.2f}" for k, v in row.dropna().items()) for m, row in p.iterrows()]
    return "\n".join(lines)


#: The two distributions of a lab run's final evaluation, as ``final_returns`` names their columns.
DISTRIBUTIONS = {"train_return": "training", "eval_return": "shifted evaluation"}


def paired_lines(final: pd.DataFrame) -> list[str]:
    """Each DR2 variant minus the base on both distributions, paired by seed (``final``: :func:`final_returns`):
    the mean difference with its t and bootstrap intervals over seeds and the sign count
    (:func:`dr2_lite.stats.paired_comparison`), or why there is none (one seed, no base). The IQMs above
    compare the variants' distributions, not seed-matched runs; these lines do."""
    lines = []
    base = final[final["method"] == "base"]
    others = [m for m in sorted(set(final["method"])) if m.startswith("dr2")]
    if base.empty or not others:
        return lines
    lines.append("  Paired by seed, variant - base (95 % intervals over seeds):")
    for method in others:
        o = final[final["method"] == method]
        for column, dist in DISTRIBUTIONS.items():
            b, d = dict(zip(base["seed"], base[column])), dict(zip(o["seed"], o[column]))
            try:
                c = stats.paired_comparison(b, d)
            except stats.PairingError as err:
                lines.append(f"    {method}, {dist}: {err}")
                continue
            lines.append(f"    {method}, {dist}: {c.line('+.0f')}; {c.verdict(method)}")
    return lines


def reading_from_folder(folder: str | Path) -> str:
    """:func:`reading` from a ``lab-report`` folder's CSVs (``final_returns.csv``, ``iqm.csv`` and, where they
    are, ``input_gain.csv``, ``correlation.csv``, ``probe.csv``): the reading of committed runs whose
    checkpoints were not committed."""
    folder = Path(folder)
    tables = {"final": pd.read_csv(folder / "final_returns.csv"), "iqm": pd.read_csv(folder / "iqm.csv")}
    for name in ("input_gain", "correlation", "probe"):
        if (folder / f"{name}.csv").is_file():
            tables[name] = pd.read_csv(folder / f"{name}.csv")
    return reading(tables)


def load_run_replay(run_dir: str | Path, env) -> ReplayBuffer:
    """A run's saved replay buffer (its checkpoint's ``replay.npz``), for a lab env's shapes."""
    path = Path(run_dir) / "checkpoint" / "replay.npz"
    with np.load(path, allow_pickle=False) as data:
        n = len(data["frames"])
    replay = ReplayBuffer(n, env.frame_shape, env.action_shape, env.frame_stack, np.float32,
                          frame_dtype=getattr(env, "frame_dtype", np.uint8))
    replay.load(path)
    return replay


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
