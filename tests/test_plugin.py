"""The DR2 plug-in on every DMC agent: variants, RR only from theta, mask only from the RL loss."""
import copy
from types import SimpleNamespace

import numpy as np
import pytest
import torch
import torch.nn.functional as F

import dr2_lite as dr2
from dr2_lite.agents import AGENTS
from dr2_lite.agents.base import Agent
from dr2_lite.redundancy import rr_loss
from dr2_lite.replay import ReplayBuffer

SMALL = dict(batch_size=8, hidden_dim=32, num_filters=8, actor_update_every=1, target_update_every=1)
DMC_AGENTS = ("sac", "curl", "playvirtual", "svea", "drm")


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


class TinyAgent(Agent):
    """A complete agent on the skeleton (``agents/base.py``) in a dozen lines: regression ``y ~ head(h)``
    with ``h = encoder(x)``, its "TD target" the batch's reward. Only its networks and losses are its own."""

    def __init__(self, dr2_cfg):
        super().__init__()
        self.cfg = SimpleNamespace(batch_size=32, n_step=1, gamma=0.0)
        self.encoder, self.head = torch.nn.Linear(5, 8), torch.nn.Linear(8, 1)
        self.target_encoder = copy.deepcopy(self.encoder).requires_grad_(False)
        self.net = TinyNet(self.encoder, self.head)
        self.attach_dr2(8, dr2_cfg)
        self.theta_optimizer = torch.optim.Adam(self.theta_parameters(self.encoder, self.head), lr=1e-2)

    def augment(self, x):
        return x + 0.01 * torch.randn_like(x)

    def rl_target(self, batch, h_next):
        return batch["reward"]

    def rl_loss(self, h_masked, batch, target):
        loss = F.mse_loss(self.head(h_masked), target)
        return loss, {"mse": loss.item()}

    def meta_objective(self, batch, features, target):
        return dr2.MetaObjective(self.net, inputs=batch["obs"], features=features, feature_prefix="encoder.",
                                 loss=F.mse_loss, loss_args=(target,))

    def agent_optimizers(self):
        return {"theta": self.theta_optimizer}


class TinyNet(torch.nn.Module):
    def __init__(self, encoder, head):
        super().__init__()
        self.encoder, self.head = encoder, head

    def forward(self, x, mask, from_features):
        return self.head(mask(x if from_features else self.encoder(x)))


class Regression:
    """A replay buffer for :class:`TinyAgent`: the same 32 samples ``x``, reward ``2 x_0``."""

    def __init__(self):
        self.x = torch.randn(32, 5)

    def sample(self, batch_size, n_step, gamma):
        x = self.x[:batch_size]
        return {"obs": x, "next_obs": x, "action": x[:, :0], "reward": 2.0 * x[:, :1], "discount": 0 * x[:, :1]}


@pytest.mark.parametrize("variant", ["base", "dr2", "dr2_no_rr", "dr2_no_mask"])
def test_plugin_contract_on_a_minimal_agent(variant):
    """The skeleton alone makes the dozen-line agent "agent + DR2": it learns with DR2 on and off, logs what
    each variant adds, and the base holds the no-op plug-in (no mask, no RR term, no optimiser, no meta step)."""
    torch.manual_seed(0)
    a = TinyAgent(dr2.DR2Config.for_variant(variant, meta_batch=16))
    replay = Regression()
    first = a.update(replay)
    logs = [a.update(replay) for _ in range(199)][-1]
    assert logs["mse"] < 0.1 * first["mse"]  # it learns the regression
    cfg = dr2.DR2Config.for_variant(variant)
    assert ("rr_loss" in logs) == bool(cfg and cfg.use_rr) == (a.dr2.project(torch.zeros(1, 8)) is not None)
    assert ("meta_grad_norm" in logs) == bool(cfg and cfg.use_mask) == ("mask" in a.optimizers())
    state = a.dr2.get_state()
    assert state["dr2_updates"] == (200 if cfg and cfg.use_mask else 0) and a.num_updates == 200
    assert (state["dr2_grad_norms"] is not None) == bool(cfg and cfg.use_rr)  # the RR gradient is watched
    if cfg is None:
        h = torch.randn(3, 8)
        assert a.dr2.masked(h) is h and a.dr2.theta_parameters() == [] and a.dr2.meta_step(None) == {}
        loss = torch.tensor(1.5)
        assert a.dr2.add_rr(loss, h, None, {}) is loss and a.dr2.weights() is None
        assert a.dr2.target_views(a.target_encoder, replay.x, lambda: pytest.fail("drew a second view"))[1] is None


def test_one_update_is_eq_4_with_the_mask_frozen():
    """The encoder's step of one library update is the gradient of ``L_RL + beta * L_RR`` with omega frozen
    (Eq. 4), computed here by hand from the same batch and second view; omega then moves only by the meta
    step, and the target projector only by its EMA."""
    torch.manual_seed(0)
    a = TinyAgent(dr2.DR2Config(beta_rr=0.3, meta_every=1000))  # meta step at update 1 only
    a.theta_optimizer = torch.optim.SGD(a.theta_parameters(a.encoder, a.head), lr=0.1)
    replay = Regression()
    before = copy.deepcopy(a)
    torch.manual_seed(1)
    a.update(replay)
    torch.manual_seed(1)  # the same noise for the views
    x = replay.x
    obs, _next_obs, view2 = before.augment(x), before.augment(x), before.augment(x)  # the update's draw order
    h = before.encoder(obs)
    omega = before.dr2.weights()
    rl = F.mse_loss(before.head(h * omega), 2.0 * x[:, :1])
    z_a = before.dr2.projector(h)
    z_b = before.dr2.target_projector(before.target_encoder(view2))
    rr = rr_loss(z_a, z_b, 1.0 / before.dr2.cfg.proj_dim)
    grads = torch.autograd.grad(rl + 0.3 * rr, [before.encoder.weight])
    torch.testing.assert_close(a.encoder.weight.detach(), before.encoder.weight.detach() - 0.1 * grads[0])


def test_rr_loss_does_not_reach_the_mask():
    d = dr2.DR2(feature_dim=6, cfg=dr2.DR2Config())
    h = torch.randn(16, 6, requires_grad=True)
    loss, _ = d.rr_loss(d.masked(h), torch.randn(16, 6))
    loss.backward()
    assert d.mask.logits.grad is None  # the RR loss (and the masked features) leave omega alone
    assert h.grad is not None and all(p.grad is not None for p in d.projector.parameters())


def test_meta_scope_head_leaves_the_convs_out_of_the_trial_step(replay):
    params = {}
    for scope in ("head", "all"):
        a = agent("dr2", meta_scope=scope)
        obs = torch.zeros(4, 9, 84, 84)
        objective = a.meta_objective({"obs": obs, "action": torch.zeros(4, 1)}, a.encoder.forward_conv(obs), torch.zeros(4, 1))
        params[scope] = a.dr2.meta_loss(objective)[1]
    head, full = params["head"], params["all"]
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


def test_meta_modes_train(replay):
    for mode in ("first_order", "finite_difference"):
        logs = agent("dr2", meta_mode=mode).update(replay)
        assert np.isfinite(logs["meta_grad_norm"])


def test_meta_every_amortises_the_meta_step():
    """``meta_every=3``: the meta step runs on updates 1, 4, 7 of 7 and the mask moves on those only."""
    torch.manual_seed(0)
    a = TinyAgent(dr2.DR2Config(meta_every=3))
    replay, ran, moved = Regression(), [], []
    for _ in range(7):
        before = a.dr2.logits()
        ran.append("meta_grad_norm" in a.update(replay))
        moved.append(not torch.equal(before, a.dr2.logits()))
    assert ran == moved == [True, False, False, True, False, False, True] and a.dr2.get_state()["dr2_updates"] == 7


def test_act_is_in_bounds():
    a = agent("dr2")
    obs = np.random.default_rng(1).integers(0, 255, (9, 84, 84), dtype=np.uint8)
    for det in (True, False):
        act = a.act(obs, deterministic=det)
        assert act.shape == (1,) and np.all(np.abs(act) <= 1)


def test_mask_starts_where_the_docs_say():
    """``mask_scale`` 1 (default): every weight 0.5, the masked features half the base's; 2: every weight 1,
    the masked features the base's exactly."""
    h = torch.randn(4, 8)
    half = dr2.DR2(8, dr2.DR2Config())
    torch.testing.assert_close(half.masked(h), 0.5 * h, rtol=0, atol=0)
    one = dr2.DR2(8, dr2.DR2Config(mask_scale=2.0))
    assert torch.equal(one.masked(h), h) and torch.equal(one.mask.weights(), torch.ones(8))
    with pytest.raises(ValueError, match="mask_scale"):
        dr2.DR2Config(mask_scale=0)
    with pytest.raises(ValueError, match="mask_optimizer"):
        dr2.DR2Config(mask_optimizer="rmsprop")


@pytest.mark.parametrize("optimizer", ["adam", "sgd"])
def test_mask_optimizers_step_as_documented(optimizer):
    """A zero meta-gradient leaves the mask where it is. A nonzero one moves every logit by ``mask_lr``
    whatever its size (Adam's first step), or by ``mask_lr`` times the gradient (SGD's first step)."""
    torch.manual_seed(0)
    a = TinyAgent(dr2.DR2Config(use_rr=False, mask_optimizer=optimizer, mask_lr=0.1, meta_lr=0.0))  # no trial step: the gradient is linear in the loss
    x = torch.randn(32, 5)
    y = x[:, :1]

    def objective(scale):
        return dr2.MetaObjective(a.net, inputs=x, features=a.encoder(x), feature_prefix="encoder.",
                                 loss=lambda out, t: scale * F.mse_loss(out, t), loss_args=(y,))
    a.dr2.meta_step(objective(0.0))  # L_RL independent of omega
    assert torch.equal(a.dr2.mask.logits.detach(), torch.zeros(8))
    moved = {}
    for scale in (1.0, 1e-2):  # the same objective, its gradient scaled
        a.dr2.mask.logits.data.zero_()
        a.dr2.mask_optimizer.state.clear()
        a.dr2.meta_step(objective(scale))
        moved[scale] = a.dr2.mask.logits.detach().abs()
    if optimizer == "adam":
        for m in moved.values():
            torch.testing.assert_close(m, torch.full((8,), 0.1), rtol=0.01, atol=0)
    else:
        torch.testing.assert_close(moved[1e-2], 1e-2 * moved[1.0], rtol=1e-3, atol=0)
        assert moved[1.0].max() > 1e-3
