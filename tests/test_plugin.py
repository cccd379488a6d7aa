"""The DR2 plug-in on every DMC agent: variants, RR only from theta, mask only from the RL loss."""
import numpy as np
import pytest
import torch

import dr2_lite as dr2
from dr2_lite.agents import AGENTS
from dr2_lite.replay import ReplayBuffer

SMALL = dict(batch_size=8, hidden_dim=32, num_filters=8, actor_update_every=1, target_update_every=1)
DMC_AGENTS = ("sac", "curl", "playvirtual")


def small_config(name="sac"):
    return AGENTS[name].config(**SMALL)


def make_replay(size):
    rng = np.random.default_rng(0)
    buf = ReplayBuffer(200, (3, size, size), (1,), frame_stack=3)
    for e in range(3):
        buf.start_episode(rng.integers(0, 255, (3, size, size), dtype=np.uint8))
        for t in range(20):
            buf.add(rng.uniform(-1, 1, 1).astype(np.float32), float(rng.random()),
                    rng.integers(0, 255, (3, size, size), dtype=np.uint8), episode_end=t == 19)
    return buf


@pytest.fixture(scope="module")
def replays():
    return {84: make_replay(84), 100: make_replay(100)}


@pytest.fixture(scope="module")
def replay(replays):
    return replays[84]


def agent(variant, name="sac", **dr2_args):
    torch.manual_seed(0)
    return AGENTS[name].cls((9, 84, 84), (1,), small_config(name), dr2.DR2Config.for_variant(variant, **dr2_args))


def test_variants():
    assert dr2.DR2Config.for_variant("base") is None
    assert dr2.DR2Config.for_variant("dr2_no_rr").use_rr is False
    assert dr2.DR2Config.for_variant("dr2_no_mask").use_mask is False
    with pytest.raises(ValueError, match="unknown variant"):
        dr2.DR2Config.for_variant("dr3")
    with pytest.raises(ValueError, match="meta_mode"):
        dr2.DR2Config(meta_mode="exact")
    with pytest.raises(ValueError, match="meta_every"):
        dr2.DR2Config(meta_every=0)


@pytest.mark.parametrize("name", DMC_AGENTS)
def test_no_mask_variant_has_no_mask_and_logs_rr(replays, name):
    a = agent("dr2_no_mask", name)
    assert a.dr2.mask is None and "mask" not in a.optimizers()
    logs = a.update(replays[a.cfg.render_size])
    assert "rr_loss" in logs and "mask_mean" not in logs


@pytest.mark.parametrize("name", DMC_AGENTS)
def test_no_rr_variant_adds_no_rr_term(replays, name):
    a = agent("dr2_no_rr", name)
    assert a.dr2.projector is None
    logs = a.update(replays[a.cfg.render_size])
    assert "rr_loss" not in logs and "mask_mean" in logs
    h = torch.randn(4, a.cfg.feature_dim)
    loss, rr_logs = a.dr2.rr_loss(h, h)
    assert loss.item() == 0.0 and rr_logs == {}


@pytest.mark.parametrize("name", DMC_AGENTS)
def test_mask_moves_only_through_the_meta_step(replays, name):
    """RL, RR and the base agent's own losses train theta; only the meta step (RL loss) moves omega."""
    a = agent("dr2", name, meta_every=2)
    replay = replays[a.cfg.render_size]
    before = a.dr2.mask.logits.detach().clone()
    a.update(replay)  # update 1: meta step runs
    after_first = a.dr2.mask.logits.detach().clone()
    assert not torch.equal(before, after_first)
    a.update(replay)  # update 2: skipped (meta_every=2): theta trains on every loss, omega must not move
    torch.testing.assert_close(a.dr2.mask.logits.detach(), after_first, rtol=0, atol=0)


def test_rr_loss_does_not_reach_the_mask():
    d = dr2.DR2(feature_dim=6, cfg=dr2.DR2Config())
    h = torch.randn(16, 6, requires_grad=True)
    loss, _ = d.rr_loss(d.masked(h), torch.randn(16, 6))
    loss.backward()
    assert d.mask.logits.grad is None  # the RR loss (and the masked features) leave omega alone
    assert h.grad is not None and all(p.grad is not None for p in d.projector.parameters())


def test_meta_scope_head_leaves_the_convs_out_of_the_trial_step(replay):
    a = agent("dr2")
    head, full = a.encoder_q.meta_parameters("head"), a.encoder_q.meta_parameters("all")
    assert not any(k.startswith("encoder.convs.") for k in head)
    assert set(full) - set(head) == {k for k in full if k.startswith("encoder.convs.")} != set()
    grads = {}
    for scope in ("head", "all"):
        a = agent("dr2", meta_scope=scope)
        a.update(replay)
        grads[scope] = a.dr2.mask.logits.detach().clone()
    assert all(torch.isfinite(g).all() for g in grads.values())
    assert not torch.equal(grads["head"], grads["all"])  # different trial steps, different omega
    with pytest.raises(ValueError, match="meta_scope"):
        dr2.DR2Config(meta_scope="convs")
    with pytest.raises(ValueError, match="meta_batch"):
        dr2.DR2Config(meta_batch=1)


def test_meta_mode_and_amortisation_train(replay):
    for mode in ("first_order", "finite_difference"):
        logs = agent("dr2", meta_mode=mode).update(replay)
        assert np.isfinite(logs["meta_grad_norm"])


def test_act_is_in_bounds():
    a = agent("dr2")
    obs = np.random.default_rng(1).integers(0, 255, (9, 84, 84), dtype=np.uint8)
    for det in (True, False):
        act = a.act(obs, deterministic=det)
        assert act.shape == (1,) and np.all(np.abs(act) <= 1)
