"""CURL and PlayVirtual: their losses on tiny inputs with known values, and every agent x DR2 variant
through the real CLI at a tiny budget."""
import math
import os
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
import torch

from dr2_lite.agents import AGENTS
from dr2_lite.agents.playvirtual import PlayVirtualAgent
from dr2_lite.losses import infonce_loss, normalized_l2


def test_infonce_known_values():
    anchor = torch.eye(2)
    w = 3.0 * torch.eye(2)
    # logits = 3 I: each row is [3, 0] up to order, loss = log(1 + e^-3)
    torch.testing.assert_close(infonce_loss(anchor, anchor, w), torch.tensor(math.log(1 + math.exp(-3.0))))
    # positives swapped: every anchor prefers the wrong column, loss = log(1 + e^3)
    torch.testing.assert_close(infonce_loss(anchor, anchor.flip(0), w), torch.tensor(math.log(1 + math.exp(3.0))))
    # the row-max shift changes nothing (a large constant on the logits)
    big = torch.ones(2, 2) * 100.0
    torch.testing.assert_close(infonce_loss(anchor, anchor, w + big / 2), infonce_loss(anchor, anchor, w))


def test_normalized_l2_known_values():
    a = torch.tensor([[1.0, 0.0], [1.0, 0.0], [2.0, 0.0], [1.0, 1.0]])
    b = torch.tensor([[0.0, 3.0], [-1.0, 0.0], [5.0, 0.0], [1.0, 0.0]])
    torch.testing.assert_close(normalized_l2(a, b), torch.tensor([2.0, 4.0, 0.0, 2.0 - math.sqrt(2.0)]))


def test_playvirtual_cycle_warmup_and_gradients():
    from tests.test_plugin import make_replay, small_config

    torch.manual_seed(0)
    cfg = small_config("playvirtual")
    a = PlayVirtualAgent((9, 84, 84), (1,), cfg)
    replay = make_replay(100)
    warm = [a.auxiliary_loss(torch.zeros(8, cfg.feature_dim), None, replay, t)[1]["vc_warmup"]
            for t in (0, 25_000, 50_000, 80_000)]
    np.testing.assert_allclose(warm, [math.exp(-5), math.exp(-5 * 0.25), 1.0, 1.0])
    h = a.encoder(torch.zeros(8, 9, 84, 84))
    loss, logs = a.auxiliary_loss(h, None, replay, 60_000)
    loss.backward()
    assert logs["fp_loss"] > 0 and logs["vc_loss"] > 0
    for module in (a.encoder.convs, a.forward_model, a.backward_model, a.projection, a.predictor):
        assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in module.parameters())
    assert all(p.grad is None for p in a.target_projection.parameters())


# ---- every agent and DR2 variant through the real CLI (one cartpole episode, 25 updates) ----
TINY = ["train", "--budget", "ci", "--task", "cartpole_swingup", "--seed", "2", "--env-steps", "1000",
        "--eval-every", "1000", "--eval-episodes", "1", "--init-agent-steps", "100", "--batch-size", "16",
        "--set", "hidden_dim=64", "--no-progress"]
VARIANT_FLAGS = {"base": [], "dr2": ["--dr2"], "dr2_no_rr": ["--dr2-no-rr"], "dr2_no_mask": ["--dr2-no-mask"]}
OWN_LOGS = {"sac": ["dormant_ratio"], "curl": ["curl_loss"], "playvirtual": ["fp_loss", "vc_loss"],
            "svea": ["svea_strong_loss"], "drm": ["dormant_ratio", "value_loss", "stddev", "target_lambda"]}
AGENT_KINDS = {"sac": "continuous", "curl": "continuous", "playvirtual": "continuous", "svea": "continuous",
               "drm": "continuous", "der": "discrete", "plastic": "discrete", "drq_eps": "discrete",
               "playvirtual_atari": "discrete",
               "playvirtual_atari_cpu": "discrete"}
"""Every agent and its action space, written out: the registry is checked against this list, not against itself."""
MATRIX = [(a, v) for a, kind in AGENT_KINDS.items() if kind == "continuous" for v in VARIANT_FLAGS
          if (a, v) not in {("sac", "base"), ("sac", "dr2"), ("svea", "dr2")}]
# (sac base and sac dr2 run in test_cli.py, svea dr2 in test_distractions.py; the Atari agents and their
# variants in test_atari.py)


def test_the_registry_holds_the_agents_written_out_here_and_the_matrix_runs_every_continuous_one():
    """An agent added to the registry, dropped from it or given the other action space fails here until
    AGENT_KINDS (and so MATRIX) takes it in."""
    assert {name: spec.kind for name, spec in AGENTS.items()} == AGENT_KINDS
    assert {a for a, _ in MATRIX} == {"sac", "curl", "playvirtual", "svea", "drm"}


@pytest.mark.parametrize("name,variant", MATRIX)
def test_every_agent_and_variant_trains_through_the_cli(tmp_path, name, variant):
    out = tmp_path / f"{name}-{variant}"
    result = subprocess.run([sys.executable, "-m", "dr2_lite", *TINY, "--agent", name, *VARIANT_FLAGS[variant],
                             "--out", str(out)], capture_output=True, text=True, env=os.environ, timeout=600)
    assert result.returncode == 0, result.stderr
    evals, train = pd.read_csv(out / "eval.csv"), pd.read_csv(out / "train.csv")
    assert list(evals["env_step"]) == [0, 1000] and set(evals["agent"]) == {name}
    assert set(evals["variant"]) == {variant} and np.isfinite(evals["episode_return"]).all()
    for column in OWN_LOGS[name]:
        assert np.isfinite(train[column]).all(), column
    assert ("rr_loss" in train) == (variant in ("dr2", "dr2_no_mask"))
    assert ("mask_mean" in train) == (variant in ("dr2", "dr2_no_rr"))
