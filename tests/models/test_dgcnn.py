"""DGCNN: parameter count, factorised EdgeConv == literal, invariance, training step at 4096 points."""
from __future__ import annotations

import pytest
import torch

from datamodules.batch import SceneBatch
from models.dgcnn import DGCNN, EdgeConv
from models.ops import knn
from models.ops.edge import neighbour_sum_max
from tests.models.test_pointnet import check_forward_backward, count_with_head, random_batch

HEAD = {"hidden": [512, 256], "dropout": 0.5, "activation": "leaky_relu"}


@pytest.mark.parametrize("channels,paper", [(0, 1.80e6), (3, 1.81e6)])
def test_parameter_count_is_the_papers(channels, paper):
    n = count_with_head(DGCNN(channels), **HEAD)
    assert abs(n / paper - 1) < 0.01, n
    assert count_with_head(DGCNN(channels, k=40), **HEAD) == n


@pytest.mark.parametrize("channels", [0, 3])
def test_forward_backward_4096_points(channels):
    torch.manual_seed(0)
    check_forward_backward(DGCNN(channels), random_batch(2, 4096, channels), **HEAD)


def test_neighbour_sum_max_reference_and_gradcheck():
    torch.manual_seed(0)
    p = torch.randn(2, 30, 4, dtype=torch.float64, requires_grad=True)
    _, idx = knn(p, 5)
    total, top = neighbour_sum_max(p, idx, max_bytes=7 * 5 * 4 * 8)  # several blocks
    grouped = p[torch.arange(2)[:, None, None], idx]
    torch.testing.assert_close(total, grouped.sum(2))
    torch.testing.assert_close(top, grouped.amax(2))
    assert torch.autograd.gradcheck(lambda t: neighbour_sum_max(t, idx, 7 * 5 * 4 * 8), (p,))
    # a tie (a duplicated point) sends the max's gradient to one copy, as torch.max does
    dup = torch.tensor([[[1.0], [1.0], [0.0]]], dtype=torch.float64, requires_grad=True)
    neighbour_sum_max(dup, torch.tensor([[[0, 1], [0, 1], [2, 2]]]))[1].sum().backward()
    assert sorted(dup.grad.view(-1).tolist()) == [0.0, 1.0, 2.0]


def test_duplicated_points_give_the_literal_weight_gradients():
    """Padding duplicates points: which copy gets the max's gradient moves nothing else."""
    torch.manual_seed(0)
    batch = random_batch(2, 60, 3, dtype=torch.float64)
    keep = torch.cat([torch.arange(50), torch.arange(10)])  # the last 10 points repeat the first 10
    keep = torch.cat([keep, keep + 60])
    batch = SceneBatch(batch.xyz[keep], batch.feats[keep], batch.offsets, batch.label, batch.sem)
    fast = DGCNN(3, k=8).double()
    literal = DGCNN(3, k=8, factorized=False, knn_backend="torch").double()
    literal.load_state_dict(fast.state_dict())
    weights = torch.randn(2, fast.out_dim, dtype=torch.float64)
    (fast(batch) * weights).sum().backward()
    (literal(batch) * weights).sum().backward()
    for (name, a), b in zip(fast.named_parameters(), literal.parameters()):
        torch.testing.assert_close(a.grad, b.grad, msg=name)


def test_edgeconv_factorised_equals_literal_with_either_sign_of_gamma():
    torch.manual_seed(0)
    x = torch.randn(2, 40, 5, dtype=torch.float64, requires_grad=True)
    _, idx = knn(x, 6)
    fast = EdgeConv(5, 8).double()
    with torch.no_grad():  # negative scales take the min over neighbours: test both branches
        fast.layer.norm.weight.copy_(torch.linspace(-1.5, 1.5, 8))
        fast.layer.norm.bias.normal_()
    literal = EdgeConv(5, 8, factorized=False).double()
    literal.load_state_dict(fast.state_dict())
    x2 = x.detach().clone().requires_grad_()
    out_fast, out_literal = fast(x, idx), literal(x2, idx)
    torch.testing.assert_close(out_fast, out_literal)
    weights = torch.randn_like(out_fast)
    (out_fast * weights).sum().backward()
    (out_literal * weights).sum().backward()
    torch.testing.assert_close(x.grad, x2.grad)
    for (name, a), b in zip(fast.named_parameters(), literal.parameters()):
        torch.testing.assert_close(a.grad, b.grad, msg=name)
    for name, a in fast.state_dict().items():  # running statistics and batch counter
        torch.testing.assert_close(a, literal.state_dict()[name], msg=name)
    fast.eval()
    literal.eval()
    torch.testing.assert_close(fast(x, idx), literal(x, idx))
    assert torch.autograd.gradcheck(lambda t: fast(t, idx), (x.detach().requires_grad_(),))
    fast.train()
    assert torch.autograd.gradcheck(lambda t: fast(t, idx), (x.detach().requires_grad_(),))


@pytest.mark.parametrize("graph_on_input", [False, True])
def test_model_factorised_equals_literal_and_backends_agree(graph_on_input):
    torch.manual_seed(0)
    batch = random_batch(2, 300, 3, dtype=torch.float64)
    fast = DGCNN(3, k=10, graph_on_input=graph_on_input).double()
    literal = DGCNN(3, k=10, graph_on_input=graph_on_input, factorized=False, knn_backend="torch").double()
    literal.load_state_dict(fast.state_dict())
    torch.testing.assert_close(fast(batch), literal(batch))


def test_permutation_invariant():
    torch.manual_seed(0)
    model = DGCNN(0, k=8).double().eval()
    batch = random_batch(1, 256, 0, dtype=torch.float64)
    perm = torch.randperm(256)
    shuffled = SceneBatch(batch.xyz[perm], batch.feats[perm], batch.offsets, batch.label, batch.sem)
    torch.testing.assert_close(model(batch), model(shuffled))


def test_fewer_points_than_neighbours():
    out = DGCNN(0, k=40)(random_batch(2, 24, 0))
    assert out.shape == (2, 2048) and torch.isfinite(out).all()
