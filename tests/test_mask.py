"""Eq. (3)-(6): the mask, trial weights and the meta-gradient in its three modes."""
import numpy as np
import pytest
import torch

import dr2_lite as dr2


def make_problem(seed=0, b=20, d=4):
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(b, d, generator=g, dtype=torch.float64)
    y = torch.randn(b, generator=g, dtype=torch.float64)
    theta = torch.randn(d, generator=g, dtype=torch.float64)
    omega = torch.rand(d, generator=g, dtype=torch.float64) + 0.5
    return x, y, theta, omega


def lq_loss(x, y):
    """L(theta, omega) = 1/(2B) sum_b (theta . (x_b * omega) - y_b)^2."""
    def loss(params, omega):
        return 0.5 * ((x * omega) @ params["theta"] - y).pow(2).mean()
    return loss


def closed_form_meta_grad(x, y, theta, omega, lr):
    x, y, theta, omega = (t.numpy() for t in (x, y, theta, omega))
    b = len(y)
    u = x * omega
    r = u @ theta - y
    grad_theta = (r[:, None] * u).mean(0)
    theta_t = theta - lr * grad_theta
    r_t = u @ theta_t - y
    g1 = (r_t[:, None] * theta_t[None, :] * x).mean(0)            # dL/domega at theta'
    v = (r_t[:, None] * u).mean(0)                                   # dL/dtheta at theta'
    # J[j, k] = d(grad_theta_j)/d(omega_k)
    jac = (x[:, :, None] * omega[None, :, None] * theta[None, None, :] * x[:, None, :]).sum(0) / b
    jac += np.diag((r[:, None] * x).mean(0))
    return g1 - lr * jac.T @ v


def test_trial_weights_is_one_sgd_step():
    x, y, theta, omega = make_problem()
    loss = lq_loss(x, y)
    params = {"theta": theta.clone().requires_grad_(True)}
    trial = dr2.trial_weights(lambda p: loss(p, omega), params, lr=0.1)
    r = (x * omega) @ theta - y
    expected = theta - 0.1 * (r[:, None] * x * omega).mean(0)
    torch.testing.assert_close(trial["theta"], expected)
    assert params["theta"].grad is None


def test_second_order_matches_closed_form():
    x, y, theta, omega = make_problem(1)
    got = dr2.mask_meta_grad(lq_loss(x, y), {"theta": theta}, omega, lr=0.3, mode="second_order")
    np.testing.assert_allclose(got.numpy(), closed_form_meta_grad(x, y, theta, omega, 0.3), rtol=1e-10)


def test_second_order_matches_finite_difference_of_full_objective():
    x, y, theta, omega = make_problem(2)
    loss, lr, h = lq_loss(x, y), 0.2, 1e-6

    def meta_objective(w):
        trial = dr2.trial_weights(lambda p: loss(p, w), {"theta": theta.clone().requires_grad_(True)}, lr)
        return loss(trial, w).item()

    fd = np.array([(meta_objective(omega + h * e) - meta_objective(omega - h * e)) / (2 * h)
                   for e in torch.eye(len(omega), dtype=torch.float64)])
    got = dr2.mask_meta_grad(loss, {"theta": theta}, omega, lr=lr)
    np.testing.assert_allclose(got.numpy(), fd, rtol=1e-6, atol=1e-9)


def test_finite_difference_mode_close_to_second_order():
    x, y, theta, omega = make_problem(3)
    loss = lq_loss(x, y)
    exact = dr2.mask_meta_grad(loss, {"theta": theta}, omega, lr=0.2, mode="second_order")
    approx = dr2.mask_meta_grad(loss, {"theta": theta}, omega, lr=0.2, mode="finite_difference", fd_eps=1e-4)
    first = dr2.mask_meta_grad(loss, {"theta": theta}, omega, lr=0.2, mode="first_order")
    torch.testing.assert_close(approx, exact, rtol=1e-5, atol=1e-8)
    assert not torch.allclose(first, exact, rtol=1e-3)  # the second-order term is not negligible here


@pytest.mark.parametrize("seed", [0, 1, 3])
def test_default_fd_eps_estimates_the_second_order_correction(seed):
    """The decision in docs/implementation-details.md (``fd_eps`` row): at DR2's default ``fd_eps`` and
    ``meta_lr``, float32, a small tanh network, the DARTS estimate of the second-order correction (the
    part of the exact meta-gradient the first-order mode drops) is within 5 % of the exact one."""
    from dr2_lite.plugin import DR2Config

    g = torch.Generator().manual_seed(seed)
    x, y = torch.randn(64, 8, generator=g), torch.randn(64, 1, generator=g)
    params = {"w1": 0.5 * torch.randn(8, 16, generator=g), "w2": 0.3 * torch.randn(16, 1, generator=g)}

    def loss(p, logits):
        return torch.nn.functional.smooth_l1_loss((torch.tanh(x @ p["w1"]) * torch.sigmoid(logits)) @ p["w2"], y)

    cfg = DR2Config()
    grad = {m: dr2.mask_meta_grad(loss, params, torch.zeros(16), lr=cfg.meta_lr, mode=m, fd_eps=cfg.fd_eps)
            for m in dr2.mask.META_MODES}
    exact = grad["second_order"] - grad["first_order"]
    approx = grad["finite_difference"] - grad["first_order"]
    assert exact.norm() > 0
    assert (approx - exact).norm() / exact.norm() < 0.05


def test_first_order_is_gradient_at_detached_trial_weights():
    x, y, theta, omega = make_problem(4)
    loss = lq_loss(x, y)
    trial = dr2.trial_weights(lambda p: loss(p, omega), {"theta": theta.clone().requires_grad_(True)}, 0.2)
    w = omega.clone().requires_grad_(True)
    expected = torch.autograd.grad(loss({"theta": trial["theta"].detach()}, w), w)[0]
    got = dr2.mask_meta_grad(loss, {"theta": theta}, omega, lr=0.2, mode="first_order")
    torch.testing.assert_close(got, expected)


def test_meta_grad_leaves_params_alone():
    x, y, theta, omega = make_problem(5)
    p = torch.nn.Parameter(theta.clone())
    w = torch.nn.Parameter(omega.clone())
    for mode in dr2.mask.META_MODES:
        dr2.mask_meta_grad(lq_loss(x, y), {"theta": p}, w, lr=0.1, mode=mode)
    assert p.grad is None and w.grad is None
    torch.testing.assert_close(p.detach(), theta)


def test_unknown_mode():
    x, y, theta, omega = make_problem()
    with pytest.raises(ValueError, match="meta_mode"):
        dr2.mask_meta_grad(lq_loss(x, y), {"theta": theta}, omega, lr=0.1, mode="zeroth_order")


def test_dimensional_mask_forward_and_init():
    mask = dr2.DimensionalMask(3)
    torch.testing.assert_close(mask.weights(), torch.full((3,), 0.5))
    z = torch.ones(2, 5, 3)
    torch.testing.assert_close(mask(z), torch.full((2, 5, 3), 0.5))
    with pytest.raises(ValueError):
        dr2.DimensionalMask(0)


@pytest.mark.parametrize("mode", ["second_order", "first_order"])
def test_mask_learns_to_suppress_confounders(mode):
    """Regression on 4 informative dims + 4 loud noise dims: the meta-learned mask down-weights the noise."""
    torch.manual_seed(0)
    d_inf, d_noise, b = 4, 4, 128
    net = torch.nn.Linear(d_inf + d_noise, 1)
    mask = dr2.DimensionalMask(d_inf + d_noise)
    opt_theta = torch.optim.SGD(net.parameters(), lr=0.01)
    opt_mask = torch.optim.Adam(mask.parameters(), lr=0.02)

    def batch():
        signal = torch.randn(b, d_inf)
        noise = 3.0 * torch.randn(b, d_noise)
        return torch.cat([signal, noise], 1), signal.sum(1, keepdim=True)

    for _ in range(300):
        x, y = batch()
        loss = ((net(x * mask.weights().detach()) - y) ** 2).mean()  # Eq. 4: omega frozen
        opt_theta.zero_grad()
        loss.backward()
        opt_theta.step()

        def rl_loss(params, logits):
            out = torch.func.functional_call(net, params, (x * mask.weights(logits),))
            return ((out - y) ** 2).mean()
        opt_mask.zero_grad()
        mask.logits.grad = dr2.mask_meta_grad(rl_loss, dict(net.named_parameters()), mask.logits, 0.01, mode)
        opt_mask.step()
    w = mask.weights().detach()
    assert w[d_inf:].max() < w[:d_inf].min(), w
