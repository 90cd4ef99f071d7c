import pytest
import torch

from src.training.optim import make_optimizer


def test_optimizer_factory_passes_only_relevant_arguments():
    p = [torch.nn.Parameter(torch.zeros(2))]
    sgd = make_optimizer(p, "sgd", lr=0.1, momentum=0.5, weight_decay=1e-3)
    assert isinstance(sgd, torch.optim.SGD) and sgd.defaults["momentum"] == 0.5
    adam = make_optimizer(p, "adam", lr=1e-3, momentum=0.9)  # momentum is ignored for Adam
    assert isinstance(adam, torch.optim.Adam) and adam.defaults["lr"] == 1e-3
    with pytest.raises(ValueError, match="unknown optimizer"):
        make_optimizer(p, "lbfgs")
