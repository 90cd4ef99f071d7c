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


def _lrs(sched, opt, n):
    out = []
    for _ in range(n):
        out.append([g["lr"] for g in opt.param_groups])
        opt.step()
        sched.step()
    return out


def test_cosine_schedule_warms_up_then_decays_every_group():
    from src.training.optim import make_scheduler

    body, head = torch.nn.Parameter(torch.zeros(2)), torch.nn.Parameter(torch.zeros(2))
    opt = make_optimizer([body], "adam", lr=1e-4)
    opt.add_param_group({"params": [head], "lr": 1e-3})
    sched = make_scheduler(opt, "cosine", warmup_frac=0.1, min_lr_frac=0.1, total_steps=100,
                           step_size=3, gamma=0.5)  # step keys are ignored by cosine
    assert sched.interval == "step"
    lrs = _lrs(sched, opt, 100)
    assert lrs[0] == pytest.approx([1e-5, 1e-4])                # 1/10 of the way up
    assert lrs[9] == pytest.approx([1e-4, 1e-3])                # peak at the end of the warm-up
    assert all(a[0] < b[0] for a, b in zip(lrs[:9], lrs[1:10]))       # rising
    assert all(a[0] >= b[0] for a, b in zip(lrs[9:], lrs[10:]))       # then never rising
    assert lrs[-1][0] == pytest.approx(1e-5, rel=0.01) and lrs[-1][1] == pytest.approx(1e-4, rel=0.01)
    assert lrs[55][1] == pytest.approx(1e-3 * (0.1 + 0.9 * 0.5), rel=1e-6)  # half-way through the decay


def test_step_schedule_is_steplr_per_epoch_and_bad_options_fail():
    from src.training.optim import make_scheduler

    opt = make_optimizer([torch.nn.Parameter(torch.zeros(1))], "sgd", lr=0.1)
    s = make_scheduler(opt, "step", step_size=2, gamma=0.5, warmup_frac=0.3)
    assert isinstance(s, torch.optim.lr_scheduler.StepLR) and s.interval == "epoch"
    assert [round(v[0], 4) for v in _lrs(s, opt, 5)] == [0.1, 0.1, 0.05, 0.05, 0.025]
    with pytest.raises(ValueError, match="unknown scheduler"):
        make_scheduler(opt, "plateau")
    with pytest.raises(ValueError, match="total_steps"):
        make_scheduler(opt, "cosine")
    with pytest.raises(ValueError, match="warmup_frac"):
        make_scheduler(opt, "cosine", total_steps=10, warmup_frac=1.0)
