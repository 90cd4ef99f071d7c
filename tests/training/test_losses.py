"""The fine-tuning loss is the paper's eq. 7 on squared distances."""
import math

import pytest
import torch

from src.training.losses import triplet_margin_sq


def test_eq7_hand_computed():
    # 1-D "descriptors" embedded in 2-D so the squared distances are easy to read off.
    q = torch.tensor([[0.0, 0.0], [1.0, 0.0]])
    p = torch.tensor([[0.3, 0.0], [1.0, 0.2]])          # d^2 = 0.09, 0.04
    n = torch.tensor([[0.0, 0.35],                      # q0: d^2 = 0.1225 -> 0.09+0.1-0.1225 = 0.0675
                      [1.0, 0.0],                        # q0: d^2 = 1.0    -> 0
                      [1.0, 0.25]])                      # q1: d^2 = 0.0625 -> 0.04+0.1-0.0625 = 0.0775
    loss = triplet_margin_sq(q, p, n, [2, 1], margin=0.1)
    expected = ((0.0675 + 0.0) + 0.0775) / 2
    assert loss.item() == pytest.approx(expected, abs=1e-6)


def test_margin_is_on_squared_distances_not_sqrt_margin():
    q = torch.zeros(1, 2)
    p = torch.tensor([[0.2, 0.0]])   # d = 0.2, d^2 = 0.04
    n = torch.tensor([[0.4, 0.0]])   # d = 0.4, d^2 = 0.16
    # eq. 7: max(0, 0.04 + 0.1 - 0.16) = 0 ; pytorch-NetVlad's form: max(0, 0.2 + sqrt(0.1) - 0.4) > 0
    assert triplet_margin_sq(q, p, n, [1]).item() == 0.0
    assert 0.2 + math.sqrt(0.1) - 0.4 > 0


def test_gradient_flows_and_counts_checked():
    q = torch.randn(3, 8, requires_grad=True)
    p = torch.randn(3, 8)
    n = torch.randn(6, 8)
    loss = triplet_margin_sq(q, p, n, [1, 2, 3], margin=10.0)
    loss.backward()
    assert q.grad is not None and q.grad.abs().sum() > 0
    with pytest.raises(ValueError):
        triplet_margin_sq(q, p, n, [1, 2, 2])
