"""Adam (Kingma & Ba 2015, Algorithm 1) for the few-step optimizations of sampling: Stage 1's
refinement, Stage 2's body-collision push, the IK polish.

The same update as `torch.optim.Adam`'s default CPU path (betas 0.9 / 0.999, eps 1e-8, no
weight decay), written out because constructing the first `torch.optim` optimizer of a process
imports `torch._dynamo`: 1.2 s of a worker's first job on a 2-core machine, longer than the job.
tests/models/test_adam.py checks that both take the same steps.

    opt = Adam([{"params": [x], "lr": 0.02}, {"params": [y], "lr": 0.01}])
    loss.backward(); opt.step(); opt.zero_grad()
"""

from __future__ import annotations

from collections.abc import Iterable

import torch

BETAS = (0.9, 0.999)
EPS = 1e-8


class Adam:
    def __init__(self, params: Iterable, lr: float = 1e-3) -> None:
        params = list(params)
        if params and not isinstance(params[0], dict):
            params = [{"params": params}]
        self.groups = [{"params": list(g["params"]), "lr": float(g.get("lr", lr))} for g in params]
        self.state: dict[int, list] = {}  # id(param) -> [steps, m, v]

    def zero_grad(self) -> None:
        for g in self.groups:
            for p in g["params"]:
                p.grad = None

    @torch.no_grad()
    def step(self) -> None:
        """m <- b1 m + (1 - b1) g; v <- b2 v + (1 - b2) g^2;
        p <- p - lr / (1 - b1^t) * m / (sqrt(v) / sqrt(1 - b2^t) + eps)."""
        b1, b2 = BETAS
        for g in self.groups:
            for p in g["params"]:
                if p.grad is None:  # t counts a parameter's own steps, as torch's does
                    continue
                st = self.state.setdefault(id(p), [0, torch.zeros_like(p), torch.zeros_like(p)])
                st[0] += 1
                t, m, v = st
                m.lerp_(p.grad, 1 - b1)
                v.mul_(b2).addcmul_(p.grad, p.grad, value=1 - b2)
                denom = (v.sqrt() / (1 - b2**t) ** 0.5).add_(EPS)
                p.addcdiv_(m, denom, value=-g["lr"] / (1 - b1**t))
