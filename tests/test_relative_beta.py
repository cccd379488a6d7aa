"""Issue 55: the gradient each of DR2's terms sends into the representation, logged at every update, and
the relative beta that holds the RR term's share of it (``plugin.DR2``, ``beta_mode``)."""
import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

import dr2_lite as dr2
from dr2_lite.ranges import ConfigError
from dr2_lite.redundancy import rr_loss

from .test_cli import TRAIN, cli
from .test_plugin import Regression, TinyAgent


def test_the_logged_gradient_norms_are_the_hand_computed_ones():
    torch.manual_seed(0)
    d = dr2.DR2(feature_dim=6, cfg=dr2.DR2Config(beta_rr=0.3))
    w = torch.randn(6, 6, requires_grad=True)
    x, h_target, c = torch.randn(16, 6), torch.randn(16, 6), torch.randn(16, 6)
    h = x @ w
    logs = {}
    loss = d.add_rr((h * c).sum(), h, h_target, logs)  # the other term's gradient at h is c
    loss.backward()
    h2 = (x @ w).detach().requires_grad_(True)
    (g_rr,) = torch.autograd.grad(0.3 * rr_loss(d.projector(h2), d.target_projector(h_target), 1.0 / 50), [h2])
    assert logs["beta_rr"] == 0.3
    assert logs["grad_rest"] == pytest.approx(float(c.norm()), rel=1e-5)
    assert logs["grad_rr"] == pytest.approx(float(g_rr.norm()), rel=1e-5)
    assert logs["grad_rr_share"] == pytest.approx(float(g_rr.norm() / c.norm()), rel=1e-5)
    assert logs["grad_cos"] == pytest.approx(float((g_rr * c).sum() / (g_rr.norm() * c.norm())), rel=1e-4, abs=1e-6)
    assert d.grad_norms == pytest.approx([float(c.norm()), float(g_rr.norm()) / 0.3], rel=1e-5)


def test_a_second_pass_of_the_same_update_keeps_beta_and_is_not_averaged_twice():
    d = dr2.DR2(feature_dim=4, cfg=dr2.DR2Config(beta_mode="relative", rr_share_momentum=0.0))
    h_target = torch.randn(8, 4)
    for _ in range(2):  # SAM computes the loss twice on one update's second view
        h = torch.randn(8, 4, requires_grad=True)
        logs = {}
        d.add_rr(h.sum(), h, h_target, logs).backward()
    assert "grad_rr" not in logs and d.grad_norms is not None
    before = list(d.grad_norms)
    h = torch.randn(8, 4, requires_grad=True)
    d.add_rr(h.sum(), h, h_target, {}).backward()
    assert d.grad_norms == before


@pytest.mark.parametrize("share", [0.05, 0.5])
def test_the_relative_beta_holds_the_rr_share_of_the_gradient_after_warm_up(share):
    # Stationary gradients (fresh inputs of one distribution each update, nothing learnt): after the running
    # averages warm up (momentum 0.9: ~10 updates), the RR gradient's share at h is the configured one
    # within 10 % in the median. The first update uses beta_rr alone.
    torch.manual_seed(0)
    d = dr2.DR2(feature_dim=6, cfg=dr2.DR2Config(beta_mode="relative", rr_share=share, rr_share_momentum=0.9,
                                                 beta_rr=5.0))
    w = torch.randn(6, 6, requires_grad=True)
    shares, betas = [], []
    for _ in range(200):
        h = torch.randn(32, 6) @ w
        logs = {}
        d.add_rr((h * torch.randn(32, 6)).sum(), h, torch.randn(32, 6), logs).backward()
        shares.append(logs["grad_rr_share"])
        betas.append(logs["beta_rr"])
    assert betas[0] == 5.0 and betas[-1] != 5.0
    late = sorted(shares[50:])
    assert late[len(late) // 2] == pytest.approx(share, rel=0.1), late


def test_on_a_learning_agent_the_relative_beta_follows_the_shrinking_rl_gradient():
    # TinyAgent's regression gradient shrinks as it learns, so the running average lags it and the share
    # runs above its target: within a factor 2 here (a bias the Atari and DMC runs will measure).
    torch.manual_seed(0)
    a = TinyAgent(dr2.DR2Config(beta_mode="relative", rr_share=0.2, rr_share_momentum=0.9))
    logs = [a.update(Regression()) for _ in range(150)]
    late = sorted(row["grad_rr_share"] for row in logs[100:])
    assert 0.1 < late[len(late) // 2] < 0.4, late
    assert logs[-1]["beta_rr"] != logs[0]["beta_rr"] == 0.1


def test_the_running_averages_are_checkpointed():
    torch.manual_seed(0)
    a = TinyAgent(dr2.DR2Config(beta_mode="relative"))
    for _ in range(3):
        a.update(Regression())
    b = TinyAgent(dr2.DR2Config(beta_mode="relative"))
    b.set_extra_state(a.get_extra_state())
    assert b.dr2.grad_norms == a.dr2.grad_norms and b.dr2.beta() == a.dr2.beta() != 0.1


@pytest.mark.parametrize("overrides, phrase", [
    (dict(beta_mode="scaled"), "DR2Config.beta_mode must be one of 'auto', 'absolute', 'relative', got 'scaled'"),
    (dict(beta_mode="relative", rr_share=0.0), "DR2Config.rr_share must be a number > 0, got 0.0"),
    (dict(beta_mode="relative", rr_share=float("nan")), "DR2Config.rr_share must be"),
    (dict(beta_mode="relative", use_rr=False), "beta_mode='relative' scales the RR loss, and this variant has none"),
])
def test_bad_beta_settings_are_one_line(overrides, phrase):
    with pytest.raises(ConfigError) as err:
        dr2.DR2Config(**overrides)
    assert phrase in str(err.value) and "\n" not in str(err.value)


def test_the_default_is_the_relative_beta_wherever_there_is_an_rr_term():
    """Issue 55's decision: ``beta_mode`` ``auto`` resolves to ``relative`` (``rr_share`` 0.03) with RR and to
    ``absolute`` without it, so ``dr2_no_rr`` and ``DR2Config(use_rr=False)`` still build; what is recorded
    is the resolved mode, and an explicit choice stands."""
    assert (dr2.DR2Config().beta_mode, dr2.DR2Config().rr_share) == ("relative", 0.03)
    assert dr2.DR2Config.for_variant("dr2_no_mask").beta_mode == "relative"
    assert dr2.DR2Config.for_variant("dr2_no_rr").beta_mode == dr2.DR2Config(use_rr=False).beta_mode == "absolute"
    assert dr2.DR2Config.for_variant("dr2", beta_mode="absolute").beta_mode == "absolute"
    assert dataclasses.asdict(dr2.DR2Config(beta_mode="auto"))["beta_mode"] == "relative"


def test_relative_beta_on_the_variant_without_rr_is_refused_in_one_line(tmp_path):
    result = cli(*TRAIN, "--dr2-no-rr", "--dr2-set", "beta_mode=relative", "--out", str(tmp_path / "x"), check=False)
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 1 and len(lines) == 1 and "beta_mode='relative'" in lines[0], result.stderr


def test_the_calibration_reading_sets_rr_share_from_the_sac_median(tmp_path):
    """scripts/relative_beta_report.py's step 0 on two hand-made finished runs: rr_share is sac's median
    gradient share to one significant figure, and drq_eps's median is read against it."""
    import importlib.util
    import json

    import pandas as pd

    root = Path(__file__).resolve().parent.parent
    spec = importlib.util.spec_from_file_location("relative_beta_report", root / "scripts" / "relative_beta_report.py")
    report = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(report)
    for base, shares in (("sac", [0.03, 0.04, 0.05]), ("drq_eps", [0.2, 0.3, 0.4])):
        run = tmp_path / base
        run.mkdir()
        (run / "status.json").write_text(json.dumps({"finished": True, "provenance": {"cpu": "test cpu"}}))
        pd.DataFrame({"env_step": [1, 2, 3], "grad_rr_share": shares, "grad_cos": [0.0, 0.1, 0.2],
                      "beta_rr": [0.1] * 3}).to_csv(run / "train.csv", index=False)
    text = report.calibration_reading(tmp_path)
    assert "sac (sac + DR2 on cartpole_swingup (pixels), 12k env steps; beta_rr 0.1, test cpu): median 0.04" in text
    assert "rr_share := 0.04 (the sac median" in text
    assert "reaches drq_eps's h 7.5x as strongly as sac's: the absolute beta over-weights RR there" in text
    fig = report.calibration_figure(tmp_path)
    assert [t.get_text() for t in fig.legends[0].get_texts()] == [f"{b}: {w}" for b, w in report.CALIBRATION.items()]
    (tmp_path / "drq_eps" / "status.json").unlink()
    assert report.calibration_reading(tmp_path) is None


def _report_module():
    import importlib.util

    root = Path(__file__).resolve().parent.parent
    spec = importlib.util.spec_from_file_location("relative_beta_report", root / "scripts" / "relative_beta_report.py")
    report = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(report)
    return report


def _grid_run(root, agent, variant, task, seed, final, dr2_args=None, held=0.5, share=0.03, cpu="test cpu"):
    import json

    import pandas as pd

    run = root / f"{agent}-{variant}" / task / f"seed{seed}"
    run.mkdir(parents=True)
    cfg = dict(agent=agent, task=task, variant=variant, seed=seed, budget="small", agent_args={},
               dr2_args=dr2_args or {}, threads=1)
    prov = {"cpu": cpu}
    (run / "config.json").write_text(json.dumps({"config": cfg, "provenance": prov}))
    (run / "status.json").write_text(json.dumps({"finished": True, "provenance": prov}))
    pd.DataFrame({"agent": agent, "variant": variant, "task": task, "seed": seed, "env_step": [0, 1000],
                  "episode_return": [0.0, final], "return_std": 0.0, "eval_episodes": 10, "budget": "small",
                  "top_action_share": [0.5, held]}).to_csv(run / "eval.csv", index=False)
    pd.DataFrame({"env_step": [500, 1000], "grad_rr_share": [share, share], "grad_cos": 0.0,
                  "beta_rr": 1.0}).to_csv(run / "train.csv", index=False)


def test_the_grid_reading_pairs_relative_with_absolute_and_base_and_waits_for_the_whole_grid(tmp_path):
    """Step 1 on hand-made runs of a two-game, two-seed Atari grid and one DMC task: relative minus absolute
    is the hand-computed mean of the paired HNS differences; the collapse count reads the final held-action
    share; the decision waits until every pair is in, then follows the README's rule."""
    from dr2_lite.paper import human_normalized_score

    report = _report_module()
    rel_args = {"beta_mode": "relative", "rr_share": 0.03}
    committed = tmp_path / "committed"
    finals = {("Alien", 1): (300.0, 200.0, 400.0), ("Alien", 2): (350.0, 250.0, 300.0),
              ("RoadRunner", 1): (5000.0, 2000.0, 6000.0)}  # (base, absolute, relative)
    for (game, seed), (base, absolute, relative) in finals.items():
        _grid_run(committed, "drq_eps", "base", game, seed, base)
        _grid_run(committed, "drq_eps", "dr2", game, seed, absolute, held=0.999)
        _grid_run(tmp_path / "drq_eps", "drq_eps", "dr2", game, seed, relative, dr2_args=rel_args, held=0.6)
    for seed, (absolute, relative) in {1: (250.0, 260.0), 2: (300.0, 280.0)}.items():
        _grid_run(tmp_path / "sac_abs", "sac", "dr2", "cartpole_swingup", seed, absolute)
        _grid_run(tmp_path / "sac", "sac", "dr2", "cartpole_swingup", seed, relative, dr2_args=rel_args)
    grid = {"drq_eps": {"absolute": committed, "tasks": ("Alien", "RoadRunner"), "unit": "HNS"},
            "sac": {"absolute": tmp_path / "sac_abs", "tasks": ("cartpole_swingup",), "unit": "return"}}
    text = report.grid_reading(tmp_path, grid)
    hns = {k: [human_normalized_score(np.array([v]), k[0])[0] for v in vals] for k, vals in finals.items()}
    want = np.mean([h[2] - h[1] for h in hns.values()])
    assert "drq_eps (Alien, RoadRunner; HNS, final evaluation): 3 of 4 relative runs in" in text
    assert f"relative - absolute-beta DR2: {want:+.3f} (t [" in text, text
    assert "relative - base:" in text and "over 3 pairs" in text
    assert "at the end: relative 0 of 3, absolute 3 of the same pairs" in text
    assert "realised RR gradient share median 0.03; held-action share at the end relative 0.600, absolute 0.999" in text
    assert "sac (cartpole_swingup; return, final evaluation): 2 of 2 relative runs in" in text
    assert "relative - absolute-beta DR2: -5.0 (t [" in text
    assert "relative - base: no pair in yet" in text
    assert text.endswith("Decision (README): pending until every pair of the grid is in.")
    _grid_run(committed, "drq_eps", "base", "RoadRunner", 2, 5000.0)
    _grid_run(committed, "drq_eps", "dr2", "RoadRunner", 2, 2000.0)
    _grid_run(tmp_path / "drq_eps", "drq_eps", "dr2", "RoadRunner", 2, 6000.0, dr2_args=rel_args)
    last = report.grid_reading(tmp_path, grid).splitlines()[-1]
    assert "DMC -5.0: not both >= 0, so the absolute default stays" in last, last
    assert report.grid_reading(tmp_path / "nothing", grid) is None
