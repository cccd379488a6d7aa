"""Eq. (1)-(2) against an independent numpy computation and hand-made cases."""
import numpy as np
import pytest
import torch

import dr2_lite as dr2


def numpy_cross_correlation(a, b, center=False):
    if center:
        a, b = a - a.mean(0), b - b.mean(0)
    c = np.zeros((a.shape[1], b.shape[1]))
    for i in range(a.shape[1]):
        for j in range(b.shape[1]):
            c[i, j] = (a[:, i] * b[:, j]).sum() / (np.sqrt((a[:, i] ** 2).sum()) * np.sqrt((b[:, j] ** 2).sum()))
    return c


@pytest.mark.parametrize("center", [False, True])
def test_cross_correlation_matches_numpy(center):
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(64, 7)) + 0.3, rng.normal(size=(64, 7))
    got = dr2.cross_correlation(torch.tensor(a), torch.tensor(b), center=center).numpy()
    np.testing.assert_allclose(got, numpy_cross_correlation(a, b, center), rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("center", [False, True])
def test_rr_loss_matches_numpy(center):
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(32, 5)), rng.normal(size=(32, 5))
    c = numpy_cross_correlation(a, b, center)
    lam = 0.3
    expected = ((1 - np.diag(c)) ** 2).sum() + lam * (c ** 2 - np.diag(np.diag(c) ** 2)).sum()
    got = dr2.rr_loss(torch.tensor(a), torch.tensor(b), lambda_offdiag=lam, center=center).item()
    assert got == pytest.approx(expected, rel=1e-10)
    inv, red = dr2.rr_terms(torch.tensor(a), torch.tensor(b), center=center)
    assert inv.item() + lam * red.item() == pytest.approx(expected, rel=1e-10)


def test_identical_whitened_views_give_zero_loss():
    # Orthogonal columns: C = I exactly, so both terms vanish.
    q, _ = np.linalg.qr(np.random.default_rng(2).normal(size=(40, 6)))
    z = torch.tensor(q)
    assert dr2.rr_loss(z, z, lambda_offdiag=1.0).item() == pytest.approx(0.0, abs=1e-12)


def test_perfectly_redundant_dimensions():
    # Every dimension is the same signal: C is all ones, the invariance term is 0 and the
    # off-diagonal term is D(D-1) = 12 for D = 4.
    s = torch.randn(50, 1, dtype=torch.float64)
    z = s.repeat(1, 4)
    inv, red = dr2.rr_terms(z, z)
    assert inv.item() == pytest.approx(0.0, abs=1e-12)
    assert red.item() == pytest.approx(12.0, rel=1e-12)
    assert dr2.rr_loss(z, z, lambda_offdiag=0.5).item() == pytest.approx(6.0, rel=1e-12)


def test_zero_dimension_is_safe():
    z_a = torch.randn(16, 3, dtype=torch.float64)
    z_a[:, 1] = 0.0
    z_a.requires_grad_(True)
    z_b = torch.randn(16, 3, dtype=torch.float64)
    c = dr2.cross_correlation(z_a, z_b)
    assert torch.isfinite(c).all() and (c[1] == 0).all()
    dr2.rr_loss(z_a, z_b, 0.1).backward()
    assert torch.isfinite(z_a.grad).all()


def test_shape_errors():
    with pytest.raises(ValueError, match="must both be"):
        dr2.cross_correlation(torch.randn(4, 3), torch.randn(4, 2))


def test_mean_abs_offdiag():
    c = torch.tensor([[1.0, -0.5], [0.25, 1.0]])
    assert dr2.mean_abs_offdiag(c).item() == pytest.approx(0.375)
