"""The confounder lab's kinds that the training loss can see (flaky, heavy), the bad forms of a lab task,
and what the mask's meta step saw (``DR2.drain_meta_window``, ``meta_grad.csv``)."""
import json
import os
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
import torch
from torch import nn

from dr2_lite.envs import make_env
from dr2_lite.lab import FLAKY_BREAK_SHARE, HEAVY_DF, LabTask, UnknownLabTaskError, parse_lab_task, state_env
from dr2_lite.plugin import DR2, DR2Config, MetaObjective

TASK = "cartpole_swingup-states+noise2+flaky5+heavy3"


def _steps(env, steps, seed=0):
    rng = np.random.default_rng(seed)
    return np.array([env.step(env.random_action(rng))[0] for _ in range(steps)])


def test_new_kinds_lay_out_after_the_old_ones_and_seed_like_them():
    env = make_env(TASK, seed=3)
    assert env.frame_shape == (5 + 2 + 5 + 3,)
    assert list(env.kinds()) == ["state"] * 5 + ["noise"] * 2 + ["flaky"] * 5 + ["heavy"] * 3
    assert env.layout[7] == "flaky:position0" and env.layout[11] == "flaky:velocity1"
    env.reset()
    again = make_env(TASK, seed=3)
    again.reset()
    a, b = _steps(env, 40), _steps(again, 40)
    assert a.dtype == np.float32 and np.array_equal(a, b)
    other = make_env(TASK, seed=4)
    other.reset()
    assert not np.array_equal(a, _steps(other, 40))
    assert make_env("cartpole_swingup-states+heavy2", seed=1).layout[-2:] == ["heavy", "heavy"]


def test_flaky_dims_break_in_the_stated_share_of_training_episodes_and_always_in_evaluation():
    env = make_env("cartpole_swingup-states+flaky5", seed=1)
    broken = []
    for _ in range(400):
        first, _ = env.reset()
        broken.append(env.broken)
        sign = -1.0 if env.broken else 1.0
        assert np.abs(first[5:] - sign * first[:5]).max() < 0.6  # noise 0.1: 6 standard deviations
    share = np.mean(broken)
    assert abs(share - FLAKY_BREAK_SHARE) < 3 * np.sqrt(FLAKY_BREAK_SHARE * (1 - FLAKY_BREAK_SHARE) / 400)
    # within an episode the sign holds: every step of a broken episode is inverted
    while not env.broken:
        env.reset()
    obs = _steps(env, 60)
    assert np.abs(obs[:, 5:] + obs[:, :5]).mean() < 0.2
    evaluation = make_env("cartpole_swingup-states+flaky5", seed=1, mode="eval")
    for _ in range(20):
        first, _ = evaluation.reset()
        assert evaluation.broken and np.abs(first[5:] + first[:5]).mean() < 0.2


def test_heavy_dims_are_student_t_noise_unrelated_to_the_state():
    env = make_env("cartpole_swingup-states+heavy8", seed=2)
    env.reset()
    obs = _steps(env, 1500)
    heavy = obs[:, 5:].ravel()
    assert abs(np.median(np.abs(heavy)) - 0.765) < 0.05  # Student-t(3)'s median |x|
    beyond = np.mean(np.abs(heavy) > 5)  # t(3): 1.5 %; a Gaussian of the same variance: 0.4 %
    assert 0.009 < beyond < 0.025 and HEAVY_DF == 3
    assert max(abs(np.corrcoef(obs[:, 5 + i], obs[:, j])[0, 1]) for i in range(8) for j in range(5)) < 0.2


def test_the_env_state_continues_the_episode_draws_identically():
    """Saved at an episode boundary (where checkpoints are taken), the env redraws the same flaky episodes."""
    env = make_env("cartpole_swingup-states+flaky3+heavy1", seed=5)
    env.reset()
    _steps(env, 5)
    saved = json.loads(json.dumps(env.get_state()))
    after = [(env.reset()[0], env.broken, _steps(env, 5)) for _ in range(6)]
    env.set_state(saved)
    again = [(env.reset()[0], env.broken, _steps(env, 5)) for _ in range(6)]
    for (a, b, c), (x, y, z) in zip(after, again):
        assert np.array_equal(a, x) and b == y and np.array_equal(c, z)


@pytest.mark.parametrize("bad, why", [
    ("cartpole_swingup-states+flaky2.5", "must be a whole number"),
    ("cartpole_swingup-states+heavy", "must be a whole number"),
    ("cartpole_swingup-states+heavy-1", "negative count"),
    ("cartpole_swingup-states+flaky1+flaky2", "given twice"),
    ("cartpole_swingup-states+lagged3", "kinds: noise, spurious, flaky, heavy"),
])
def test_bad_counts_and_kinds_are_one_line_errors_naming_the_valid_forms(bad, why):
    with pytest.raises(UnknownLabTaskError, match=why) as err:
        parse_lab_task(bad)
    assert "valid forms:" in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("count", [-1, 1.5, True, "3"])
def test_counts_given_as_arguments_are_checked_too(count):
    with pytest.raises(UnknownLabTaskError, match="whole number >= 0"):
        LabTask("cartpole_swingup", flaky=count)
    with pytest.raises(UnknownLabTaskError, match="whole number >= 0"):
        state_env("cartpole_swingup", heavy=count)


def test_parsed_names_round_trip():
    lab = parse_lab_task(TASK)
    assert (lab.noise, lab.spurious, lab.flaky, lab.heavy) == (2, 0, 5, 3) and lab.name == TASK


# ---- what the meta step saw ----

class _Linear(nn.Module):
    """``y_hat = w . (omega * x)`` with ``w = (1, 1)``: the toy of the meta-window tests."""

    def __init__(self):
        super().__init__()
        self.w = nn.Parameter(torch.ones(2))

    def forward(self, x, mask, from_features):
        return mask(x) @ self.w


def _toy_objective(rng):
    """Target ``y = x_0``; ``x_1`` is noise the read-out weighs as much as ``x_0``. At ``omega = 0.5``,
    ``dL/domega = (-1, +1)`` in expectation, so ``dL/dlogit = (-0.25, +0.25)``: raise ``omega_0``, lower
    ``omega_1``."""
    x = torch.as_tensor(rng.standard_normal((4096, 2)), dtype=torch.float32)
    return MetaObjective(net=_Linear(), inputs=x, features=x, feature_prefix="none.",
                         loss=lambda out, y: ((out - y) ** 2).mean(), loss_args=(x[:, 0],))


@pytest.mark.parametrize("mask_lr", [0.0, 1e-2])
def test_the_meta_window_reads_a_toy_whose_meta_gradient_is_known(mask_lr):
    dr2 = DR2(2, DR2Config(use_rr=False, meta_lr=0.0, mask_lr=mask_lr, meta_scope="all"))
    assert dr2.drain_meta_window() == {}
    rng = np.random.default_rng(0)
    for _ in range(20):
        dr2.meta_step(_toy_objective(rng))
    row = dr2.drain_meta_window()
    assert row["meta_steps"] == row["meta_steps_total"] == 20
    assert row["allowed_travel"] == pytest.approx(20 * mask_lr)
    if mask_lr == 0:  # omega stays at 0.5, where the expected meta-gradient is known
        assert row["g0"] == pytest.approx(-0.25, abs=0.02) and row["g1"] == pytest.approx(0.25, abs=0.02)
        assert row["gsd0"] < 0.02 and row["gsd1"] < 0.02
    assert row["g0"] < 0 < row["g1"] and row["agree0"] == row["agree1"] == 1.0
    # Adam moves a logit with a steady sign by about mask_lr a step: the whole allowance
    for i in (0, 1):
        assert row[f"travel{i}"] == pytest.approx(20 * mask_lr, rel=0.05, abs=1e-12)
    assert dr2.drain_meta_window() == {}  # drained
    dr2.meta_step(_toy_objective(rng))
    assert dr2.drain_meta_window()["meta_steps_total"] == 21


def test_the_meta_window_counts_sign_agreement_and_spread_by_hand():
    dr2 = DR2(3, DR2Config(use_rr=False, mask_lr=0.0))
    for g in ([1.0, -2.0, 0.5], [3.0, -2.0, -1.5], [-1.0, 1.0, 0.5]):
        dr2._record_meta_gradient(torch.tensor(g))
    state = dr2.get_state()
    dr2.set_state(json.loads(json.dumps(state)))  # checkpoints carry the window
    row = dr2.drain_meta_window()
    assert row["g0"] == pytest.approx(1.0) and row["agree0"] == pytest.approx(2 / 3)
    assert row["g1"] == pytest.approx(-1.0) and row["agree1"] == pytest.approx(2 / 3)
    assert row["g2"] == pytest.approx(-1 / 6) and row["agree2"] == pytest.approx(1 / 3)
    assert row["gsd0"] == pytest.approx(np.std([1.0, 3.0, -1.0]))
    assert row["travel0"] == row["allowed_travel"] == 0.0


@pytest.mark.parametrize("task", ["cartpole_swingup-states+flaky3", "cartpole_swingup-states+heavy3"])
def test_a_ci_run_of_each_new_kind_through_the_cli_writes_the_meta_window(tmp_path, task):
    out = tmp_path / "run"
    done = subprocess.run([sys.executable, "-m", "dr2_lite", "train", "--agent", "sac", "--dr2", "--task", task,
                           "--budget", "ci", "--seed", "1", "--threads", "1", "--no-progress", "--out", str(out),
                           "--set", "state_encoder=dimwise", "--set", "hidden_dim=32"],
                          capture_output=True, text=True, env={**os.environ}, timeout=600)
    assert done.returncode == 0, done.stderr
    meta = pd.read_csv(out / "meta_grad.csv")
    assert list(meta.env_step) == [1000, 2000] and meta.meta_steps_total.is_monotonic_increasing
    for name in ("g", "gsd", "agree", "travel"):
        assert [c for c in meta.columns if c.rstrip("0123456789") == name] == [f"{name}{i}" for i in range(8)]
    agree = meta[[f"agree{i}" for i in range(8)]].to_numpy()
    assert ((agree >= 0) & (agree <= 1)).all() and (agree > 0).any()
    travel = meta[[f"travel{i}" for i in range(8)]].to_numpy()
    # Adam's step is mask_lr where the gradient's sign and size hold, at most 1/sqrt(1 - beta2) / 10 = 3.16x that
    assert (travel <= meta[["allowed_travel"]].to_numpy() * 3.17).all()


def test_meta_window_by_kind_averages_each_kind_and_sets_it_against_the_state():
    from dr2_lite.lab_diagnostics import meta_window_by_kind

    kinds = ["state", "state", "flaky", "heavy"]
    rows = []
    for step, g in ((1000, [-0.2, -0.4, 0.1, -0.35]), (2000, [0.0, 0.2, 0.5, 0.1])):
        row = {"env_step": step, "meta_steps": 10, "meta_steps_total": step // 100, "allowed_travel": step / 1e5}
        row.update({f"g{i}": v for i, v in enumerate(g)})
        row.update({f"gsd{i}": 0.1 * i for i in range(4)})
        row.update({f"agree{i}": 0.5 + 0.1 * i for i in range(4)})
        row.update({f"travel{i}": step / 1e6 for i in range(4)})
        rows.append(row)
    by_kind = meta_window_by_kind(pd.DataFrame(rows), kinds)
    first = by_kind[by_kind.env_step == 1000].set_index("kind")
    assert first.loc["state", "mean_grad"] == pytest.approx(-0.3) and first.loc["state", "push_vs_state"] == 0
    assert first.loc["flaky", "push_vs_state"] == pytest.approx(0.4)
    assert first.loc["heavy", "push_vs_state"] == pytest.approx(-0.05)
    assert first.loc["state", "grad_sd"] == pytest.approx(0.05) and first.loc["heavy", "sign_agree"] == pytest.approx(0.8)
    with pytest.raises(ValueError, match="input-site mask"):
        meta_window_by_kind(pd.DataFrame(rows), kinds[:3])


def test_the_lab_report_reads_the_meta_window_of_an_input_site_run(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    from dr2_lite.lab_analysis import lab_report, meta_window_over_training

    out = tmp_path / "runs" / "sac-dr2" / "cartpole_swingup-states+flaky2" / "seed1"
    done = subprocess.run([sys.executable, "-m", "dr2_lite", "train", "--agent", "sac", "--dr2", "--task",
                           "cartpole_swingup-states+flaky2", "--budget", "ci", "--seed", "1", "--threads", "1",
                           "--no-progress", "--out", str(out), "--set", "state_encoder=dimwise",
                           "--set", "hidden_dim=16", "--env-steps", "1200", "--eval-every", "600"],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    window = meta_window_over_training(out)
    assert set(window.kind) == {"state", "flaky"} and set(window.method) == {"dr2"}
    tables = lab_report([tmp_path / "runs"], tmp_path / "report", reps=50)
    assert (tmp_path / "report" / "meta_window.csv").is_file() and (tmp_path / "report" / "lab_meta_window.png").is_file()
    assert len(tables["meta_window"]) == len(window)
    ratio = tables["mask_ratio"].set_index("kind")
    mask = pd.read_csv(out / "mask.csv").iloc[-1]
    assert ratio.loc["state", "ratio"] == 1.0
    assert ratio.loc["flaky", "weight"] == pytest.approx(np.mean([mask[f"w{i}"] for i in range(5, 7)]))
    assert ratio.loc["flaky", "ratio"] == pytest.approx(ratio.loc["flaky", "weight"] / np.mean([mask[f"w{i}"] for i in range(5)]))


def test_the_meta_window_reading_counts_seeds_in_the_first_and_the_last_window():
    from dr2_lite.lab_analysis import meta_window_lines, window_pushes

    rows = []
    for seed, (early, late) in {1: (0.2, -0.1), 2: (0.4, -0.3)}.items():
        for step, push in ((8000, early), (24000, late)):
            rows += [{"env_step": step, "kind": "state", "push_vs_state": 0.0, "travel": 0.3, "allowed_travel": 2.75,
                      "method": "dr2", "seed": seed},
                     {"env_step": step, "kind": "heavy", "push_vs_state": push, "travel": 0.1, "allowed_travel": 2.75,
                      "method": "dr2", "seed": seed}]
    pushes = window_pushes(pd.DataFrame(rows)).set_index(["window", "kind"])
    assert pushes.loc[("first", "heavy"), ["push", "seeds", "right_way"]].tolist() == pytest.approx([0.3, 2, 2])
    assert pushes.loc[("last", "heavy"), "right_way"] == 0
    # two seeds: mean -0.2, sd 0.1414, t_{0.975,1} = 12.706 -> half-width 12.706 * 0.1 = 1.2706
    assert pushes.loc[("last", "heavy"), ["low", "high"]].tolist() == pytest.approx([-0.2 - 1.2706, -0.2 + 1.2706], abs=1e-3)
    text = "\n".join(meta_window_lines(pd.DataFrame(rows)))
    assert "dr2, first window: heavy 2/2 seeds the right way (mean push +0.3 [" in text
    assert "dr2, last window: heavy 0/2 seeds the right way (mean push -0.2 [" in text
    assert "logits' travel by the end: heavy 0.10, state 0.30 of 2.75 allowed" in text
    assert meta_window_lines(None) == []


def test_ratio_intervals_set_each_kind_against_a_ratio_of_one_over_seeds():
    from dr2_lite.lab_analysis import ratio_intervals, ratio_lines

    rows = [{"method": "dr2", "seed": s, "kind": k, "weight": w, "ratio": r}
            for s, heavy in ((1, 0.8), (2, 0.9), (3, 1.0)) for k, w, r in (("state", 0.6, 1.0), ("heavy", 0.6 * heavy, heavy))]
    table = ratio_intervals(pd.DataFrame(rows)).set_index("kind")
    assert list(table.index) == ["heavy"]
    # mean 0.9, sd 0.1, t_{0.975,2} = 4.3027 -> half-width 4.3027 * 0.1 / sqrt(3) = 0.2484
    assert table.loc["heavy", ["ratio", "low", "high"]].tolist() == pytest.approx([0.9, 0.9 - 0.2484, 0.9 + 0.2484], abs=1e-4)
    assert table.loc["heavy", ["seeds", "below"]].tolist() == [3, 2]
    assert "dr2, heavy/state: 0.900 (t [0.652, 1.148]) over 3 seeds; below 1 on 2 of 3" in "\n".join(ratio_lines(pd.DataFrame(rows)))
    one = ratio_intervals(pd.DataFrame(rows[:2]))
    assert one["seeds"].tolist() == [1] and np.isnan(one["low"].iloc[0])
