"""models/adam.py takes the steps torch.optim.Adam takes (two groups, a parameter that gets no
gradient on some steps)."""

import torch

from models.adam import Adam


def _run(make):
    g = torch.Generator().manual_seed(0)
    target = torch.randn(5, 3, generator=g)
    x = torch.zeros(5, 3, requires_grad=True)
    y = torch.ones(4, requires_grad=True)
    opt = make([{"params": [x], "lr": 0.05}, {"params": [y], "lr": 0.01}])
    for k in range(30):
        loss = (x - target).square().sum() + (y.sin().sum() if k % 3 else 0.0)
        opt.zero_grad()
        loss.backward()
        opt.step()
    return x.detach(), y.detach()


def test_the_same_steps_as_torch():
    ours, theirs = _run(Adam), _run(torch.optim.Adam)
    for a, b in zip(ours, theirs, strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=1e-7)
    assert not torch.equal(ours[1], torch.ones(4))  # y moved
