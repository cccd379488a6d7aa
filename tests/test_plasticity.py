"""DrM's maths (``dr2_lite/plasticity.py``) against hand computations, and DrM's agent (``agents/drm.py``):
its schedules, its perturbation, its bad input and an exact resume through the real CLI."""
import copy
import json
import math

import numpy as np
import pandas as pd
import pytest
import torch
from torch import nn

import dr2_lite as dr2
from dr2_lite.agents import AGENTS, make_agent
from dr2_lite.agents.drm import DrMConfig
from dr2_lite.agents.plastic import PlasticConfig
from dr2_lite.nets import weight_init
from dr2_lite.plasticity import (dormant_ratio, dormant_units, expectile_loss, forget_optimizer_state, perturb,
                                 perturb_factor, sam_ascent, sam_return)
from dr2_lite.ranges import ConfigError

from .test_cli import TRAIN, cli
from .test_plugin import make_replay


@pytest.fixture(scope="module")
def replay():
    return make_replay(84)


def known_net():
    """Linear(2, 4) - ReLU (in place) - Linear(4, 2): hidden unit 0 dead (pre-activation -10 on every
    input), unit 1 at 0.01 against 1 for units 2 and 3, output units at 1 and 2 whatever the input."""
    net = nn.Sequential(nn.Linear(2, 4), nn.ReLU(inplace=True), nn.Linear(4, 2))
    with torch.no_grad():
        net[0].weight.zero_()
        net[0].bias.copy_(torch.tensor([-10.0, 0.01, 1.0, 1.0]))
        net[2].weight.zero_()
        net[2].bias.copy_(torch.tensor([1.0, 2.0]))
    return net


def test_dormant_ratio_counts_dead_and_nearly_silent_units():
    x = torch.randn(16, 2)
    # hidden activations (0, 0.01, 1, 1): layer mean 0.5025, threshold 0.025 * 0.5025 = 0.0126, so units 0 and
    # 1 are dormant; outputs (1, 2): none. 2 of 6 units.
    assert dormant_units(known_net(), x) == (2, 6)
    assert dormant_ratio(known_net(), x) == pytest.approx(1 / 3)
    # a threshold of 0.01 spares unit 1 (0.01 >= 0.005025); 0.9 also takes output unit 1 (1 < 0.9 * 1.5)
    assert dormant_units(known_net(), x, threshold=0.01) == (1, 6)
    assert dormant_units(known_net(), x, threshold=0.9) == (3, 6)
    assert dormant_ratio(nn.ReLU(), x) == 0.0  # no linear layer


def test_dormant_ratio_of_every_agent_draws_nothing_and_changes_nothing(replay):
    from .test_plugin import agent

    a = agent("base", "sac")  # SAC's actor samples its noise in forward: the ratio must run its MLP only
    h = torch.randn(8, a.cfg.feature_dim)
    before, rng = copy.deepcopy(a.state_dict()), torch.get_rng_state()
    ratio = a.policy_dormant_ratio(h)
    assert 0.0 <= ratio <= 1.0 and torch.equal(rng, torch.get_rng_state())
    for k, v in a.state_dict().items():
        assert not torch.is_tensor(v) or torch.equal(v, before[k]), k
    assert 0.0 <= a.update(replay)["dormant_ratio"] <= 1.0


@pytest.mark.parametrize("name", sorted(AGENTS))
def test_every_agent_logs_the_dormant_ratio_of_its_acting_network(name):
    from tests.golden_numerics import fingerprint

    logs = fingerprint(name, "base", "pixels")["logs"]
    assert all(0.0 <= row["dormant_ratio"] <= 1.0 for row in logs)


def test_perturb_factor_is_clipped():
    assert perturb_factor(0.1, 2.0, 0.2, 1.0) == pytest.approx(0.8)
    assert perturb_factor(0.5, 2.0, 0.2, 1.0) == 0.2  # 1 - 1 = 0, clipped up
    assert perturb_factor(0.0, 2.0, 0.2, 0.7) == 0.7  # 1, clipped down
    assert perturb_factor(0.5, 2.0, 0.3, 0.1) == 0.1  # a max below the min wins (DrM's min(max(...), max))


def test_perturb_moves_linear_layers_toward_a_fresh_init_and_keeps_the_rest():
    torch.manual_seed(0)
    net = nn.Sequential(nn.Conv2d(1, 2, 3), nn.Flatten(), nn.Linear(2, 3), nn.LayerNorm(3), nn.Linear(3, 1))
    net.apply(weight_init)
    with torch.no_grad():
        for p in net.parameters():
            p.add_(1.0)  # away from any init, biases too
    trained = copy.deepcopy(net)
    state = torch.get_rng_state()
    fresh = copy.deepcopy(net)
    fresh.apply(weight_init)  # what perturb draws, from the same RNG state
    torch.set_rng_state(state)
    perturb(net, 0.3)
    for i in (2, 4):
        torch.testing.assert_close(net[i].weight, 0.3 * trained[i].weight + 0.7 * fresh[i].weight)
        torch.testing.assert_close(net[i].bias, 0.3 * trained[i].bias)  # a fresh bias is 0
    for i in (0, 3):
        for p, q in zip(net[i].parameters(), trained[i].parameters()):
            assert torch.equal(p, q)


def test_forget_optimizer_state_drops_only_the_given_modules():
    a, b = nn.Linear(2, 2), nn.Linear(2, 2)
    opt = torch.optim.Adam([*a.parameters(), *b.parameters()])
    (a(torch.ones(1, 2)).sum() + b(torch.ones(1, 2)).sum()).backward()
    opt.step()
    forget_optimizer_state(opt, [a])
    assert all(p not in opt.state for p in a.parameters()) and all(p in opt.state for p in b.parameters())


def test_expectile_loss_by_hand():
    v, q = torch.tensor([1.0, 3.0, 2.0]), torch.tensor([2.0, 2.0, 0.0])
    # errors -1 (below: weight 0.9), +1 (above: 0.1), +2 (above: 0.1 * 4)
    assert expectile_loss(v, q, 0.9).item() == pytest.approx((0.9 + 0.1 + 0.4) / 3)
    assert expectile_loss(v, q, 0.5).item() == pytest.approx(0.5 * (1 + 1 + 4) / 3)


# ---------------------------------------------------------------------------------------------- DrM's agent
def drm_agent(variant="base", **cfg):
    torch.manual_seed(0)
    config = DrMConfig(batch_size=8, hidden_dim=32, num_filters=8, **cfg)
    return AGENTS["drm"].cls((9, 84, 84), (1,), config, dr2.DR2Config.for_variant(variant))


def test_drm_schedules_by_hand():
    a = drm_agent()
    a.dormant = 0.3
    assert a.stddev() == pytest.approx(0.8 / (1 + math.exp(-10 * 0.1)))  # asleep: the dormant ratio's noise
    assert a.target_lambda() == pytest.approx(0.6 / (1 + math.exp(50 * 0.1)))
    a.dormant, a.awaken_update, a.num_updates = 0.1, 100, 600  # awake since update 100, decay over 2000
    sleepy = 0.8 / (1 + math.exp(-10 * -0.1))
    assert a.stddev() == pytest.approx(max(sleepy, 0.75 * 1.0 + 0.25 * 0.1))
    a.num_updates = 5000  # the schedule's end (0.1) is below the dormant noise (0.215)
    assert a.stddev() == pytest.approx(sleepy)
    a.dormant = 1.0
    assert a.target_lambda() == pytest.approx(0.0, abs=1e-15)  # exp(40) does not overflow


def test_drm_perturbs_at_the_start_of_the_update_after_each_period(replay):
    """As DrM (agents/drm.py ``update``): the update that follows a multiple of ``perturb_every`` starts with the
    perturbation, by the factor of the update before's dormant ratio; the period's own last update does not
    end with one, so an evaluation after it sees the trained network."""
    a = drm_agent("dr2", perturb_every=2)
    assert "perturb_factor" not in a.update(replay)
    assert "perturb_factor" not in a.update(replay)
    before = a.dormant
    assert a.update(replay)["perturb_factor"] == pytest.approx(perturb_factor(before, 2.0, 0.2, 1.0))
    assert "perturb_factor" not in a.update(replay)


def test_drm_perturbation_keeps_convs_and_norms_and_restarts_the_perturbed_optimiser_state(replay):
    a = drm_agent("dr2", actor_update_every=1)
    a.update(replay)  # every optimiser has state
    a.dormant = 0.3
    kept = {k: v.clone() for k, v in a.state_dict().items() if ".convs." in k or ".norm." in k}
    trunk = a.encoder.trunk.weight.detach().clone()
    proj_state = a.critic_optimizer.state[next(a.dr2.projector.parameters())]
    assert a.perturb_networks() == pytest.approx(0.4)  # 1 - 2 * 0.3
    assert kept and all(torch.equal(a.state_dict()[k], v) for k, v in kept.items())
    assert not torch.equal(a.encoder.trunk.weight, trunk)
    for optimizer, module in ((a.critic_optimizer, a.encoder), (a.critic_optimizer, a.critic),
                              (a.actor_optimizer, a.actor), (a.value_optimizer, a.value)):
        assert all(p not in optimizer.state for p in module.parameters())
    assert a.critic_optimizer.state[next(a.dr2.projector.parameters())] is proj_state  # DR2's is not DrM's
    assert a.dr2.mask.logits.requires_grad


def test_drm_real_awakening_is_recorded_and_checkpointed(replay):
    a = drm_agent()
    a.dormant = 0.5
    ratio = a.policy_dormant_ratio(torch.randn(8, a.cfg.feature_dim))
    assert a.dormant == ratio
    assert (a.awaken_update is None) == (ratio >= 0.2)
    state = a.get_extra_state()
    b = drm_agent()
    b.set_extra_state(state)
    assert (b.dormant, b.awaken_update) == (a.dormant, a.awaken_update)


@pytest.mark.parametrize("config, field, value, phrase", [
    (DrMConfig, "expectile", 1.0, "DrMConfig.expectile must be a number in (0, 1), got 1.0"),
    (DrMConfig, "dormant_threshold", 0.0, "DrMConfig.dormant_threshold must be a number in (0, 1)"),
    (DrMConfig, "perturb_every", 0, "DrMConfig.perturb_every must be an integer >= 1"),
    (DrMConfig, "max_perturb_factor", 1.5, "DrMConfig.max_perturb_factor must be a number in [0, 1]"),
    (PlasticConfig, "sam_rho", 0.0, "PlasticConfig.sam_rho must be a number in (0, 1], got 0.0"),
    (PlasticConfig, "sam_rho", 2.0, "PlasticConfig.sam_rho must be a number in (0, 1], got 2.0"),
    (PlasticConfig, "reset_every", 0, "PlasticConfig.reset_every must be an integer >= 1, got 0"),
    (PlasticConfig, "sam_norm", "head", "PlasticConfig.sam_norm must be one of"),
])
def test_bad_values_name_the_field_and_range(config, field, value, phrase):
    with pytest.raises(ConfigError) as err:
        config(**{field: value})
    assert phrase in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("agent, task, fits", [("drm", "Pong", "der, drq_eps"),
                                              ("plastic", "cartpole_swingup", "sac, curl")])
def test_a_base_on_the_other_benchmark_is_one_line_naming_the_agents_that_fit(tmp_path, agent, task, fits):
    result = cli("train", "--agent", agent, "--task", task, "--budget", "ci", "--out", str(tmp_path / "x"),
                 check=False)
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 1 and len(lines) == 1, result.stderr
    assert f"agent {agent!r} is for" in lines[0] and f"agents for it: {fits}" in lines[0]


DRM_COLS = ("env_step", "episode_return", "critic_loss", "value_loss", "dormant_ratio", "stddev", "rr_loss",
            "mask_mean")


def test_drm_with_dr2_resumes_exactly_with_its_schedules(tmp_path):
    # Perturbations every 20 updates: one before the checkpoint at env step 1000 (update 25), several after;
    # the awaken update and the dormant ratio resume with the agent.
    args = [*TRAIN, "--agent", "drm", "--dr2", "--batch-size", "8", "--set", "perturb_every=20", "--set", "hidden_dim=64",
            "--threads", "1"]
    whole, resumed = tmp_path / "whole", tmp_path / "resumed"
    cli(*args, "--out", str(whole))
    assert cli(*args, "--out", str(resumed), crash_at=1500, check=False).returncode == 3
    cli(*args, "--out", str(resumed))
    evals = pd.read_csv(whole / "eval.csv")
    assert list(evals["env_step"]) == [0, 1000, 2000]
    for a, b in ((whole, resumed),):
        pd.testing.assert_frame_equal(pd.read_csv(a / "eval.csv").drop(columns=["eval_s"]),
                                      pd.read_csv(b / "eval.csv").drop(columns=["eval_s"]))
        pd.testing.assert_frame_equal(pd.read_csv(a / "train.csv")[list(DRM_COLS)],
                                      pd.read_csv(b / "train.csv")[list(DRM_COLS)])
    train = pd.read_csv(whole / "train.csv")
    assert train["perturb_factor"].between(0.2 - 1e-12, 1.0 + 1e-12).all()  # a row: the mean of its updates' factors
    config = json.loads((whole / "config.json").read_text())
    assert config["agent_config"]["perturb_every"] == 20 and config["agent_config"]["expectile"] == 0.9


# ---------------------------------------------------------------------------------------------- PLASTIC
def test_sam_ascent_and_return_by_hand():
    # L(w) = |w|^2 / 2 + c.w: gradient w + c. At w = (1, 2), c = (1, 0): g = (2, 2), |g| = 2 sqrt 2, so with
    # rho 0.1 the ascent goes to w + 0.1 (2, 2) / (2 sqrt 2) = w + (0.0707, 0.0707), where the gradient is
    # (2.0707, 2.0707); a parameter without a gradient stays.
    w, still = nn.Parameter(torch.tensor([1.0, 2.0])), nn.Parameter(torch.tensor([5.0]))
    c = torch.tensor([1.0, 0.0])
    (0.5 * w.square().sum() + (c * w).sum()).backward()
    before = sam_ascent([w, still], 0.1)
    e = 0.1 / math.sqrt(2)
    torch.testing.assert_close(w.detach(), torch.tensor([1.0 + e, 2.0 + e]))
    assert before[1] is None and still.item() == 5.0
    w.grad = None
    (0.5 * w.square().sum() + (c * w).sum()).backward()
    torch.testing.assert_close(w.grad, torch.tensor([2.0 + e, 2.0 + e]))
    sam_return([w, still], before)
    assert w.detach().tolist() == [1.0, 2.0]  # exactly: copied back, not subtracted


def plastic_agent(variant="dr2", **cfg):
    from tests.golden_numerics import fake_env

    torch.manual_seed(0)
    config = PlasticConfig(batch_size=8, hidden=32, **cfg)
    return make_agent("plastic", fake_env("discrete", "pixels", 84), variant, config)


@pytest.mark.parametrize("sam_norm", ["encoder", "model"])
def test_plastic_steps_the_encoder_with_the_sharp_gradient_and_the_rest_with_the_plain_one(sam_norm):
    # "model" (PLASTIC's code): the ascent moves the encoder and the head, normed over both; "encoder": the
    # encoder alone. Either way only the encoder takes the sharp gradient.
    a = plastic_agent(grad_clip=1e9, sam_norm=sam_norm)  # no clipping, so the gradients compare as computed
    x = torch.rand(4, 4, 84, 84) * 255

    def objective():
        h = a.encoder(x)
        return a.head(h).square().mean() + a.dr2.projector(h).square().mean(), {}, None, None

    params = a.theta_parameter_list()
    encoder = list(a.encoder.parameters())
    ascended = encoder + (list(a.head.parameters()) if sam_norm == "model" else [])
    a.theta_optimizer.zero_grad()
    objective()[0].backward()
    plain = [p.grad.clone() for p in params]
    weights = [p.detach().clone() for p in params]
    before = sam_ascent(ascended, a.cfg.sam_rho)
    a.theta_optimizer.zero_grad()
    objective()[0].backward()
    sharp = {id(p): p.grad.clone() for p in encoder}
    sam_return(ascended, before)

    stepped = {}
    a.theta_optimizer.step = lambda: stepped.update({id(p): p.grad.clone() for p in params})
    logs = {}
    a.theta_step(objective()[0], objective, logs)
    for p, g, w in zip(params, plain, weights):
        torch.testing.assert_close(stepped[id(p)], sharp.get(id(p), g), rtol=0, atol=0)
        assert torch.equal(p.detach(), w)  # the ascent was undone exactly
    assert any(not torch.equal(sharp[id(p)], g) for p, g in zip(params, plain) if id(p) in sharp)
    assert logs["sam_sharpness"] > 0


@pytest.mark.parametrize("sam_norm", ["encoder", "model"])
def test_plastic_ascent_is_rho_along_the_gradient_of_what_it_spans(sam_norm):
    # Where theta_step evaluates the sharp loss: "encoder" moves the encoder by rho along its own gradient and
    # leaves the head; "model" moves both by rho g / ||g||, the norm over both, so ||e|| is rho in all.
    a = plastic_agent(grad_clip=1e9, sam_norm=sam_norm, sam_rho=0.05)
    x = torch.rand(4, 4, 84, 84) * 255
    encoder, head = list(a.encoder.parameters()), list(a.head.parameters())
    start = [p.detach().clone() for p in encoder + head]
    seen = []

    def objective():
        seen.append([p.detach().clone() for p in encoder + head])
        return a.head(a.encoder(x)).square().mean(), {}, None, None

    a.theta_optimizer.zero_grad()
    objective()[0].backward()
    grads = [p.grad.clone() for p in encoder + head]
    a.theta_optimizer.step = lambda: None
    a.theta_step(objective()[0], objective, {})
    moved = [w - w0 for w, w0 in zip(seen[-1], start)]
    spans = len(encoder) + (len(head) if sam_norm == "model" else 0)
    norm = torch.linalg.vector_norm(torch.stack([g.norm() for g in grads[:spans]]))
    for i, (d, g) in enumerate(zip(moved, grads)):
        torch.testing.assert_close(d, 0.05 * g / norm if i < spans else torch.zeros_like(d), rtol=1e-4, atol=1e-7)
    assert sum(float(d.square().sum()) for d in moved) == pytest.approx(0.05 ** 2, rel=1e-3)


def atari_replay(agent):
    from tests.golden_numerics import fake_env, fill
    from dr2_lite.loop import make_replay as make_atari_replay

    env = fake_env("discrete", "pixels", 84)
    buffer = make_atari_replay(env, agent, 200, total_agent_steps=100, seed=0)
    fill(buffer, env, np.random.default_rng(0))
    return buffer


def test_plastic_head_reset_keeps_the_encoder_and_restarts_the_head():
    a = plastic_agent()
    a.update(atari_replay(a))  # every optimiser state exists
    encoder = {k: v.clone() for k, v in a.encoder.state_dict().items()}
    head = {k: v.clone() for k, v in a.head.state_dict().items()}
    proj_state = a.theta_optimizer.state[next(a.dr2.projector.parameters())]
    a.reset_head()
    assert all(torch.equal(v, encoder[k]) for k, v in a.encoder.state_dict().items())
    assert all(not torch.equal(v, head[k]) for k, v in a.head.state_dict().items() if k.endswith("weight_mu"))
    assert all(torch.equal(v, a.target_head.state_dict()[k]) for k, v in a.head.state_dict().items())
    assert all(p not in a.theta_optimizer.state for p in [*a.encoder.parameters(), *a.head.parameters()])
    assert a.theta_optimizer.state[next(a.dr2.projector.parameters())] is proj_state  # DR2's is not PLASTIC's


def test_plastic_resets_on_schedule():
    a = plastic_agent("base", reset_every=2)
    buffer = atari_replay(a)
    assert ["head_reset" in a.update(buffer) for _ in range(4)] == [False, True, False, True]
