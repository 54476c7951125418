"""What both trainers share: EMA weights, a time-boxed AdamW loop with a cosine learning
rate, the loss-curve figure and checkpoints with their JSON card.

A checkpoint is one `torch.save`d dict {"kind", "config", "state_dict" (EMA weights),
"extra"}; the card beside it (same name, .json) records the command, data version, steps,
metrics and git commit that made it.
"""

from __future__ import annotations

import copy
import json
import math
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import torch
from torch import nn

from models.settings import PROJECT_ROOT

M = TypeVar("M", bound=nn.Module)
CHECKPOINT_DIR = PROJECT_ROOT / "models" / "checkpoints"


class EMA:
    """Exponential moving average of parameters (Polyak averaging), decay per step."""

    def __init__(self, model: nn.Module, decay: float = 0.999) -> None:
        self.decay = decay
        self.model = copy.deepcopy(model).eval()
        for p in self.model.parameters():
            p.requires_grad_(False)

    @torch.no_grad()
    def update(self, model: nn.Module, step: int) -> None:
        d = min(self.decay, (1 + step) / (10 + step))  # warm-up: average less at first
        for e, p in zip(self.model.state_dict().values(), model.state_dict().values(), strict=True):
            if e.dtype.is_floating_point:
                e.mul_(d).add_(p.detach(), alpha=1 - d)
            else:
                e.copy_(p)


def train_loop(
    model: nn.Module,
    loss_fn: Callable[[int], tuple[torch.Tensor, dict]],
    max_steps: int,
    max_minutes: float,
    lr: float = 2e-4,
    warmup: int = 200,
    ema_decay: float = 0.999,
    log_every: int = 50,
    log=print,
) -> tuple[EMA, list]:
    """Train until `max_steps` or `max_minutes`, whichever comes first; returns the EMA and
    the history [{step, seconds, loss, ...}] averaged over each logging interval."""
    opt = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=0.0)
    ema = EMA(model, ema_decay)
    t0 = time.perf_counter()
    history: list[dict] = []
    acc: dict[str, float] = {}
    n_acc = 0
    step = 0
    while step < max_steps:
        elapsed = time.perf_counter() - t0
        if elapsed > 60 * max_minutes:
            break
        # cosine decay over the expected number of steps (whichever bound is tighter)
        frac = max(step / max_steps, elapsed / (60 * max_minutes))
        for g in opt.param_groups:
            g["lr"] = lr * min(1.0, (step + 1) / warmup) * 0.5 * (1 + math.cos(math.pi * frac))
        model.train()
        loss, parts = loss_fn(step)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        ema.update(model, step)
        for k, v in {"loss": float(loss.detach()), **parts}.items():
            acc[k] = acc.get(k, 0.0) + float(v)
        n_acc += 1
        step += 1
        if step % log_every == 0:
            row = {
                "step": step,
                "seconds": round(time.perf_counter() - t0, 1),
                **{k: v / n_acc for k, v in acc.items()},
            }
            history.append(row)
            log(json.dumps(row))
            acc, n_acc = {}, 0
    if n_acc:
        history.append(
            {
                "step": step,
                "seconds": round(time.perf_counter() - t0, 1),
                **{k: v / n_acc for k, v in acc.items()},
            }
        )
    return ema, history


def loss_png(history: list[dict], path: Path, title: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=110)
    steps = [h["step"] for h in history]
    for key in [k for k in history[0] if k not in ("step", "seconds")]:
        ax.plot(steps, [h[key] for h in history], label=key, lw=1)
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def git_commit() -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=PROJECT_ROOT,
            text=True,
            capture_output=True,
            check=True,
        )
        return out.stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def save_checkpoint(
    path: Path, kind: str, config: dict, state_dict: dict, extra: dict, card: dict
) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    torch.save({"kind": kind, "config": config, "state_dict": state_dict, "extra": extra}, tmp)
    tmp.replace(path)
    card = {
        "checkpoint": path.name,
        "kind": kind,
        "command": " ".join(sys.argv),
        "commit": git_commit(),
        "bytes": path.stat().st_size,
        **card,
    }
    path.with_suffix(".json").write_text(json.dumps(card, indent=1) + "\n")


def with_weights(make: Callable[[], M], state_dict: dict) -> M:
    """`make()` built on the meta device (no weight initialization, which is most of a cold
    load: Stage 2's 5.8M parameters 0.18 s -> 0.07 s), then given `state_dict`'s tensors."""
    with torch.device("meta"):
        model = make()
    model.load_state_dict(state_dict, assign=True)
    return model


def load_checkpoint(path: Path) -> dict:
    if not path.exists():
        raise FileNotFoundError(f"checkpoint {path} not found; see models/checkpoints/README.md")
    return torch.load(path, map_location="cpu", weights_only=False)
