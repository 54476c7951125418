"""Stage 1 sampling: DDPM or DDIM over the key-joint denoiser, with start / goal imputation,
guidance on the x_0 estimate (gradients through the denoiser), a final refinement and
best-of-N ranking.

Per step t (paper Alg. 1 with x_0 parameterization):
  x_0 = D(x_t, t, c)                       (one forward pass, graph kept when guiding)
  g   = d L(x_0) / d x_t                   (L = `Objective.total`, backprop through D;
                                            `through_denoiser` off: d L / d x_0, no backward;
                                            `control_gradient` off: the ControlNet branch's
                                            residuals constant, the base U-Net's backward only)
  x_0 <- x_0 - scale * clip(g / ||g||_rms) (normalized step, clipped per entry)
  x_0[:, :, 0] <- start                    (imputation of the start frame)
  x_{t-1} = scheduler.step(x_0, t, x_t)    (DDPM posterior or DDIM eq. 12)
After the last step, x_0 is low-passed in time (`smooth_sigma`: the trained denoiser's x_0
is jittery at the frame level) and `refine_steps` gradient steps on x_0 itself (no network)
with an acceleration penalty keep the goal and clear the boxes. The N samples of a request are one
batch; `best` is the one with the smallest goal error + w * max box penetration. Last, each
goal's joint is carried onto its goal (`snap`): the offset left at the goal frame, faded in
over the `snap_frames` before it (and out after an intermediate goal) with a raised cosine,
when it is at most `snap_max_m`: guidance leaves the wrist 3-15 cm short where the boxes touch
the furniture, and Stage 2 reaches for the key joint it is given.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from models.adam import Adam
from models.diffusion import make_scheduler
from models.diffusion.cpu import native_convolutions
from models.diffusion.schedule import cosine_schedule
from models.request import GuidanceConfig
from models.rotations import matrix_to_6d, sixd_to_matrix
from models.stage1.guidance import Objective
from models.stage1.model import KeyJointDenoiser
from models.temporal import gaussian_smooth

Progress = Callable[[int, int], None]


@dataclass
class Stage1Result:
    features: torch.Tensor  # (S, N, K, 9) canonical, every sample
    best: int
    report: dict[str, torch.Tensor]  # per-sample figures (S,)
    order: list[int]  # samples ranked best first


class Stage1Sampler:
    def __init__(self, model: KeyJointDenoiser, box_mlp) -> None:
        self.model = model.eval()
        self.box_mlp = box_mlp.eval() if box_mlp is not None else None
        for p in self.model.parameters():
            p.requires_grad_(False)
        if self.box_mlp is not None:
            for p in self.box_mlp.parameters():
                p.requires_grad_(False)
        self.schedule = cosine_schedule(model.config.diffusion_steps)

    def known(self, objective: Objective, n: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Given entries as normalized (1, C, N) values and mask."""
        k = len(self.model.config.joints)
        vals = torch.zeros(1, n, k, 9)
        mask = torch.zeros(1, n, k, 9)
        if objective.start is not None:
            vals[0, 0], mask[0, 0] = objective.start, 1.0
        for g in objective.goals if objective.config.condition_on_goals else []:
            vals[0, g.frame, g.joint, :3] = torch.as_tensor(g.position, dtype=torch.float32)
            mask[0, g.frame, g.joint, :3] = 1.0
        m = self.model
        norm = ((vals.flatten(-2) - m.mean) / m.std).transpose(1, 2)
        return norm, mask.flatten(-2).transpose(1, 2)

    @native_convolutions
    def sample(
        self,
        objective: Objective,
        n_frames: int,
        n_samples: int = 1,
        steps: int = 20,
        kind: str = "ddim",
        hint: torch.Tensor | None = None,
        seed: int = 0,
        progress: Progress | None = None,
    ) -> Stage1Result:
        m = self.model
        k = m.config.sampling_steps
        if k and (steps != k or kind != "ddim"):
            raise ValueError(f"this model is distilled for DDIM-{k}, not {kind.upper()}-{steps}")
        cfg: GuidanceConfig = objective.config
        gen = torch.Generator().manual_seed(seed)
        sched = make_scheduler(kind, self.schedule, steps)
        c = m.config.channels
        known, mask = self.known(objective, n_frames)
        known, mask = known.expand(n_samples, -1, -1), mask.expand(n_samples, -1, -1)
        shape = objective.shape.expand(n_samples, -1)
        h = None if hint is None else hint.expand(n_samples, -1, -1)
        x = torch.randn((n_samples, c, n_frames), generator=gen)
        timesteps = list(sched.timesteps)
        start_guide = int(cfg.guide_after * len(timesteps))
        for i, t in enumerate(timesteps):
            tt = torch.full((n_samples,), t, dtype=torch.long)
            guide = i >= start_guide and (cfg.w_goal > 0 or cfg.w_start > 0 or cfg.collision)
            if guide:
                with torch.enable_grad():
                    if cfg.through_denoiser:  # d L / d x_t
                        var = x.detach().requires_grad_(True)
                        x0 = m(var, tt, known, mask, shape, h, control_grad=cfg.control_gradient)
                    else:  # d L / d x_0
                        with torch.no_grad():
                            x0 = m(x, tt, known, mask, shape, h)
                        var = x0.requires_grad_(True)
                    loss = objective.total(m.denormalize(x0)).sum()
                    (grad,) = torch.autograd.grad(loss, var)
                x0 = x0.detach()
                rms = grad.square().mean((1, 2), keepdim=True).sqrt().clamp_min(1e-8)
                x0 = x0 - (cfg.scale * grad / rms).clamp(-cfg.max_step, cfg.max_step)
            else:
                with torch.no_grad():
                    x0 = m(x, tt, known, mask, shape, h)
            if cfg.impute:  # the start frame only: goals must be reached, not pasted in
                x0 = (
                    torch.cat([known[..., :1], x0[..., 1:]], dim=-1)
                    if objective.start is not None
                    else x0
                )
            x = sched.step(x0, t, x, generator=gen).prev_sample.detach()
            if progress is not None:
                progress(i + 1, len(timesteps))
        feats = smooth(m.denormalize(x0), cfg.smooth_sigma, objective.start is not None)
        feats = objective.clamp_ground(self.refine(objective, feats, mask))
        report = objective.report(feats)  # ranks how the draws got there, before the snap
        score = report["goal_error_m"] + cfg.rank_w_penetration * report["max_penetration_m"]
        order = torch.argsort(score).tolist()
        feats = snap(feats, objective, cfg.snap_frames, cfg.snap_max_m)
        return Stage1Result(feats.detach(), order[0], report, order)

    def refine(self, objective: Objective, feats: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """A few Adam steps on the positions of x_0 (rotations kept) against the guidance
        losses plus an acceleration penalty; the start frame stays fixed."""
        cfg = objective.config
        if cfg.refine_steps <= 0:
            return feats
        fixed = torch.zeros_like(feats[..., :3], dtype=torch.bool)
        fixed[:, 0] = objective.start is not None  # the start frame stays; goals are pulled
        base = feats.detach()
        delta = torch.zeros_like(base[..., :3], requires_grad=True)
        opt = Adam([delta], lr=cfg.refine_lr)
        for _ in range(cfg.refine_steps):
            with torch.enable_grad():
                pos = base[..., :3] + torch.where(fixed, 0.0, delta)
                f = torch.cat([pos, base[..., 3:]], -1)
                acc = pos[:, 2:] - 2 * pos[:, 1:-1] + pos[:, :-2]
                base_acc = base[:, 2:, :, :3] - 2 * base[:, 1:-1, :, :3] + base[:, :-2, :, :3]
                smooth = (acc - base_acc).square().sum((-1, -2)).mean(-1)
                loss = (objective.total(f) + cfg.w_smooth * smooth).sum()
                opt.zero_grad()
                loss.backward()
            opt.step()
        with torch.no_grad():
            pos = base[..., :3] + torch.where(fixed, 0.0, delta)
            return torch.cat([pos, base[..., 3:]], -1)


def snap(feats: torch.Tensor, objective: Objective, frames: int, max_m: float) -> torch.Tensor:
    """Each goal's joint carried onto its goal (positions only): the offset at the goal frame
    f, weighted by a raised cosine from f - `frames` up to f (and down to f + `frames` after
    an intermediate goal); frame 0 never moves; a draw farther than `max_m` keeps its miss."""
    if frames <= 0 or not objective.goals:
        return feats
    out = feats.clone()
    n = feats.shape[1]
    t = torch.arange(n, dtype=feats.dtype)
    for g in objective.goals:
        off = feats.new_tensor(g.position) - feats[:, g.frame, g.joint, :3]  # (S, 3)
        off = off * (off.norm(dim=-1, keepdim=True) <= max_m)
        u = ((t - g.frame).abs() / frames).clamp(max=1.0)
        w = 0.5 * (1 + torch.cos(torch.pi * u))
        w[0] = 0.0
        out[:, :, g.joint, :3] += w[None, :, None] * off[:, None, :]
    return out


def smooth(feats: torch.Tensor, sigma: float, keep_start: bool) -> torch.Tensor:
    """Gaussian low-pass over time (sigma in frames) of features (S, N, K, 9): positions and
    6D (re-orthonormalized). With `keep_start` the start frame stays exact and the offset the
    filter made there fades out over ~2 sigma frames."""
    if sigma <= 0:
        return feats
    n = feats.shape[1]
    y = gaussian_smooth(feats, sigma)
    if keep_start:
        fade = torch.exp(-torch.arange(n, dtype=feats.dtype) / (2 * sigma)).view(1, n, 1, 1)
        y = y + (feats[:, :1] - y[:, :1]) * fade
    out = torch.cat([y[..., :3], matrix_to_6d(sixd_to_matrix(y[..., 3:]))], dim=-1)
    if keep_start:
        out[:, 0] = feats[:, 0]
    return out
