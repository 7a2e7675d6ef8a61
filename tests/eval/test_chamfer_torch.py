"""Differentiable chunked Chamfer against numpy, a naive loop and autograd.gradcheck."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import torch

import poe.eval.chamfer_torch as ct
from poe.eval import bidirectional_chamfer, unidirectional_chamfer
from poe.eval.chamfer_torch import chamfer_distance, nearest_neighbor_distances


def _naive(x, y, xn, yn, squared, bidirectional):
    """Python loops over points: per-cloud Chamfer with the first xn/yn points valid."""
    out = []
    for b in range(x.shape[0]):
        def side(p, q, n, m):
            total = 0.0
            for i in range(n):
                best = min(float(((p[b, i] - q[b, j]) ** 2).sum()) for j in range(m))
                total += best if squared else best**0.5
            return total / n

        v = side(x, y, xn[b], yn[b])
        if bidirectional:
            v += side(y, x, yn[b], xn[b])
        out.append(v)
    return np.array(out)


@pytest.fixture(scope="module")
def batch():
    g = torch.Generator().manual_seed(0)
    x = torch.randn(3, 40, 3, generator=g, dtype=torch.float64) * 10
    y = torch.randn(3, 55, 3, generator=g, dtype=torch.float64) * 10 + 2.0
    return x, y


@pytest.mark.parametrize("squared", [True, False])
@pytest.mark.parametrize("bidirectional", [True, False])
def test_matches_naive_loop_with_lengths(batch, squared, bidirectional):
    x, y = batch
    xn, yn = [40, 17, 1], [55, 3, 30]
    got = chamfer_distance(x, y, x_lengths=torch.tensor(xn), y_lengths=torch.tensor(yn), squared=squared,
                           bidirectional=bidirectional, reduction="none", chunk_size=7)
    np.testing.assert_allclose(got.numpy(), _naive(x.numpy(), y.numpy(), xn, yn, squared, bidirectional), rtol=1e-10)


def test_matches_numpy_metrics():
    rng = np.random.default_rng(4)
    xs, ys = rng.normal(size=(4, 500, 3)) * 30, rng.normal(size=(4, 650, 3)) * 30
    x, y = torch.tensor(xs, dtype=torch.float32), torch.tensor(ys, dtype=torch.float32)
    ucd = chamfer_distance(x, y, squared=False, bidirectional=False, reduction="none")
    np.testing.assert_allclose(ucd.numpy(), [unidirectional_chamfer(a, b) for a, b in zip(xs, ys)], rtol=1e-4)
    cd2 = chamfer_distance(x, y, reduction="none")
    np.testing.assert_allclose(cd2.numpy(), [bidirectional_chamfer(a, b, squared=True) for a, b in zip(xs, ys)], rtol=1e-4)
    assert chamfer_distance(x, y).item() == pytest.approx(cd2.mean().item(), rel=1e-6)
    assert chamfer_distance(x, y, reduction="sum").item() == pytest.approx(cd2.sum().item(), rel=1e-6)
    s = chamfer_distance(x, y, point_reduction="sum", bidirectional=False, reduction="none")
    np.testing.assert_allclose(s.numpy(), [500 * unidirectional_chamfer(a, b, squared=True) for a, b in zip(xs, ys)], rtol=1e-4)


def test_mask_equals_lengths_and_chunking_is_invisible(batch):
    x, y = batch
    xl, yl = torch.tensor([40, 17, 5]), torch.tensor([12, 55, 30])
    xm = torch.arange(40)[None] < xl[:, None]
    ym = torch.arange(55)[None] < yl[:, None]
    ref = chamfer_distance(x, y, x_lengths=xl, y_lengths=yl, reduction="none")
    for chunk in (1, 3, 40, None):
        got = chamfer_distance(x, y, x_mask=xm, y_mask=ym, reduction="none", chunk_size=chunk)
        torch.testing.assert_close(got, ref, rtol=1e-12, atol=1e-12)
    # scattered (non-prefix) masks equal dropping the points
    perm = torch.randperm(40, generator=torch.Generator().manual_seed(1))
    got = chamfer_distance(x[:, perm], y, x_mask=xm[:, perm], y_mask=ym, reduction="none")
    torch.testing.assert_close(got, ref, rtol=1e-12, atol=1e-12)


def test_nearest_neighbor_distances_and_unbatched(batch):
    x, y = batch
    d = nearest_neighbor_distances(x[0], y[0])
    assert d.shape == (40,)
    expected = torch.cdist(x[0], y[0]).min(dim=1).values
    torch.testing.assert_close(d, expected)
    d2 = nearest_neighbor_distances(x, y, squared=True, y_lengths=torch.tensor([5, 5, 5]))
    torch.testing.assert_close(d2, (torch.cdist(x, y[:, :5]) ** 2).min(dim=2).values)
    assert chamfer_distance(x[0], y[0]).item() == pytest.approx(chamfer_distance(x[:1], y[:1]).item())


@pytest.mark.parametrize("squared", [True, False])
def test_gradcheck(squared):
    g = torch.Generator().manual_seed(2)
    x = torch.randn(2, 6, 3, generator=g, dtype=torch.float64, requires_grad=True)
    y = torch.randn(2, 8, 3, generator=g, dtype=torch.float64, requires_grad=True)
    ym = torch.ones(2, 8, dtype=torch.bool)
    ym[1, 5:] = False

    def f(a, b):
        return chamfer_distance(a, b, y_mask=ym, squared=squared, reduction="none", chunk_size=4)

    assert torch.autograd.gradcheck(f, (x, y), eps=1e-6, atol=1e-7)


def test_gradient_is_analytic_for_squared_ucd(batch):
    x, y = batch
    x = x.clone().requires_grad_(True)
    chamfer_distance(x, y, bidirectional=False, reduction="sum").backward()
    nn = torch.cdist(x.detach(), y).argmin(dim=2)
    near = torch.gather(y, 1, nn.unsqueeze(-1).expand(-1, -1, 3))
    torch.testing.assert_close(x.grad, 2 * (x.detach() - near) / x.shape[1])


def test_coincident_points_have_finite_gradient():
    x = torch.tensor([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]], requires_grad=True)
    y = torch.tensor([[[0.0, 0.0, 0.0], [1.0, 1.0, 0.0]]], requires_grad=True)
    loss = chamfer_distance(x, y, squared=False)
    loss.backward()
    assert torch.isfinite(x.grad).all() and torch.isfinite(y.grad).all()
    assert loss.item() == pytest.approx(1.0)  # x: (0 + 1) / 2, y: (0 + 1) / 2


def test_chunking_bounds_memory(monkeypatch):
    """Every distance block stays within the budget; batch 32 x 3000 x 3000 gets small blocks."""
    c = ct._chunk_points(32, 3000, None)
    assert 1 <= c and c * 32 * 3000 <= ct.CHUNK_ELEMENTS
    # block (float32) plus a few same-sized temporaries: far below a dense 1.15 GB distance tensor
    assert 4 * 4 * c * 32 * 3000 < 300e6 < 4 * 32 * 3000 * 3000

    # the loop really uses blocks of that size and covers all points (small problem, small budget)
    shapes = []
    real_block = ct._sqdist_block

    def recording_block(xc, y, yy):
        shapes.append((xc.shape[0], xc.shape[1], y.shape[1]))
        return real_block(xc, y, yy)

    g = torch.Generator().manual_seed(3)
    x, y = torch.randn(4, 95, 3, generator=g), torch.randn(4, 50, 3, generator=g)
    expected = chamfer_distance(x, y, reduction="none", chunk_size=95)
    monkeypatch.setattr(ct, "_sqdist_block", recording_block)
    monkeypatch.setattr(ct, "CHUNK_ELEMENTS", 4 * 50 * 10)
    got = chamfer_distance(x, y, reduction="none")
    assert [s[1] for s in shapes] == [10] * 9 + [5]
    assert max(b * c * m for b, c, m in shapes) <= 4 * 50 * 10
    torch.testing.assert_close(got, expected)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"x": torch.zeros(2, 0, 3)}, r"x: expected shape \(batch, n, 3\) with batch, n >= 1"),
        ({"x": torch.zeros(2, 5, 2)}, r"x: expected shape \(batch, n, 3\) or \(n, 3\), got \(2, 5, 2\)"),
        ({"x": torch.full((2, 5, 3), float("nan"))}, "x: expected finite coordinates"),
        ({"y": torch.zeros(3, 4, 3)}, r"y: expected shape \(2, m, 3\) to match x's batch"),
        ({"x_lengths": torch.tensor([0, 5])}, r"x_lengths: expected values in \[1, 5\]"),
        ({"x_lengths": torch.tensor([5])}, r"x_lengths: expected an integer tensor of shape \(2,\)"),
        ({"y_mask": torch.zeros(2, 4, dtype=torch.bool)}, "y_mask: every cloud needs at least one valid point"),
        ({"reduction": "max"}, "reduction: expected 'mean', 'sum' or 'none'"),
        ({"chunk_size": 0}, "chunk_size: expected None or an int >= 1"),
        ({"x": np.zeros((2, 5, 3))}, "x: expected a torch.Tensor"),
    ],
)
def test_bad_input(kwargs, match):
    args = {"x": torch.zeros(2, 5, 3), "y": torch.ones(2, 4, 3)}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        chamfer_distance(args.pop("x"), args.pop("y"), **args)


def test_poe_eval_does_not_import_torch():
    code = (
        "import sys, poe.eval; assert 'torch' not in sys.modules, 'torch imported';"
        "poe.eval.unidirectional_chamfer([[0, 0, 0]], [[1, 0, 0]]);"
        "assert 'torch' not in sys.modules; f = poe.eval.chamfer_distance; assert 'torch' in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
