"""Stage 2 sampling: DDIM (or DDPM) over the full-body denoiser with the key-joint condition,
and the single-stage baseline (the base model alone, guided through FK by the Stage 1
objective: the paper's "Ours single-stage" row).

Conditioned sampling runs without gradients (the ControlNet branch carries the key joints);
with `objective` set, every step also applies the x_0 guidance of Stage 1 to the key-joint
features computed by FK from the x_0 estimate (gradients through the denoiser and FK).
With a pelvis key joint the root translation of x_0 is imputed from it at every step (and
the start pose into frame 0), and
with `projection` set FK of x_0 is pulled onto the other key joints before each scheduler
step (`models/stage2/projection.py`), so that the output tracks Stage 1 and the denoiser's
remaining steps smooth the correction; with `collision` set the last steps also push the
skinned body out of the scene (`models/stage2/collision.py`): before the projection, and on
the very last step after it and after the temporal low-pass (`smoothing`,
`models/stage2/smoothing.py`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from models.diffusion import make_scheduler
from models.diffusion.cpu import native_convolutions
from models.diffusion.schedule import cosine_schedule
from models.stage1.guidance import Objective
from models.stage1.keyjoints import features_from_motion
from models.stage2.collision import BodyCollision
from models.stage2.model import ROOT_SLICE, ROT_CH, MotionDenoiser, split_motion
from models.stage2.projection import ProjectionConfig, project
from models.stage2.smoothing import smooth_motion
from models.tasks import ALL_KEY_JOINTS
from models.temporal import gaussian_smooth

Progress = Callable[[int, int], None]
PELVIS = ALL_KEY_JOINTS.index("pelvis")


@dataclass
class Stage2Result:
    rot6d: torch.Tensor  # (S, N, 22, 6) local (root's global), canonical
    root: torch.Tensor  # (S, N, 3)
    contacts: torch.Tensor  # (S, N, 4) predicted contact probabilities


class Stage2Sampler:
    def __init__(self, model: MotionDenoiser) -> None:
        self.model = model.eval()
        for p in self.model.parameters():
            p.requires_grad_(False)
        self.schedule = cosine_schedule(model.config.diffusion_steps)

    @native_convolutions
    def sample(
        self,
        shape: torch.Tensor,
        offsets: torch.Tensor,
        n_frames: int,
        key_feats: torch.Tensor | None = None,
        joint_mask: torch.Tensor | None = None,
        n_samples: int = 1,
        steps: int = 10,
        kind: str = "ddim",
        seed: int = 0,
        objective: Objective | None = None,
        task_joints: tuple[str, ...] = (),
        impute_root: bool = True,
        projection: ProjectionConfig | None = None,
        collision: BodyCollision | None = None,
        start: tuple[torch.Tensor, torch.Tensor] | None = None,
        progress: Progress | None = None,
        smoothing: float = 0.0,
        root_y_range: tuple[float, float] | None = None,
        root_near_targets: tuple[float, float, float] | None = None,
    ) -> Stage2Result:
        """key_feats (S, N, 5, 9) in ALL_KEY_JOINTS order + joint_mask (5,) for the
        conditioned model; None for the base alone (then `objective` guides it). `start`:
        the start pose (local 6D (22, 6), root (3,)), imputed into frame 0 of every x_0.
        `root_y_range`: without a pelvis key joint, the root's height is held in this range
        on every x_0 (the reach rule, standing height - drop .. + rise: hands-and-feet key
        joints alone let the denoiser lift the whole body off the floor).
        `root_near_targets` (radius, above_lowest, below_highest) m: without a pelvis key
        joint, the root is held on every x_0 within `radius` horizontally of its frame's
        key-joint targets' centroid, and between the lowest target + `above_lowest` and the
        highest + `below_highest` (a climb: hands and feet alone let the body drift away
        from them, and the projection then cannot reach them)."""
        m = self.model
        k = m.config.sampling_steps
        if k and (steps != k or kind != "ddim"):
            raise ValueError(f"this model is distilled for DDIM-{k}, not {kind.upper()}-{steps}")
        gen = torch.Generator().manual_seed(seed)
        sched = make_scheduler(kind, self.schedule, steps)
        pad = (-n_frames) % (2 ** (m.unet.levels - 1))
        n = n_frames + pad
        shp = shape.expand(n_samples, -1)
        hint = None
        root_known = None
        targets, target_names = None, ()
        if key_feats is not None:
            kf = key_feats
            if pad:
                kf = torch.cat([kf, kf[:, -1:].expand(-1, pad, -1, -1)], dim=1)
            mask = joint_mask.expand(n_samples, -1).float()
            hint = m.hint(kf, mask)
            if impute_root and bool(joint_mask[PELVIS] > 0):
                root_known = (kf[:, :, PELVIS, :3] - m.mean[ROOT_SLICE]) / m.std[ROOT_SLICE]
            sel = [i for i in range(len(ALL_KEY_JOINTS)) if joint_mask[i] > 0]
            target_names = tuple(ALL_KEY_JOINTS[i] for i in sel)
            targets = key_feats[:, :, sel, :3]
        start_x = None
        if start is not None:
            rot_ch = start[0].reshape(1, -1).float()
            sx = torch.cat([rot_ch, start[1].reshape(1, 3).float()], dim=-1)
            start_x = (sx - m.mean[: ROT_CH + 3]) / m.std[: ROT_CH + 3]  # (1, ROT_CH + 3)
        # one draw per sample, in turn: sample i's noise does not depend on how many follow
        # (one (S, C, N) draw fills its tail differently when C * N is not a multiple of 16)
        x = torch.cat(
            [torch.randn((1, m.mean.numel(), n), generator=gen) for _ in range(n_samples)]
        )
        n_t = len(sched.timesteps)
        for i, t in enumerate(sched.timesteps):
            tt = torch.full((n_samples,), t, dtype=torch.long)
            if objective is not None:
                with torch.enable_grad():
                    xg = x.detach().requires_grad_(True)
                    x0 = m(xg, tt, shp, hint)
                    rot6d, root, _ = split_motion(m.denormalize(x0)[:, :n_frames])
                    feats = features_from_motion(rot6d, root, offsets, task_joints)
                    (grad,) = torch.autograd.grad(objective.total(feats).sum(), xg)
                c = objective.config
                rms = grad.square().mean((1, 2), keepdim=True).sqrt().clamp_min(1e-8)
                x0 = x0.detach() - (c.scale * grad / rms).clamp(-c.max_step, c.max_step)
            else:
                with torch.no_grad():
                    x0 = m(x, tt, shp, hint)
            if root_known is not None:
                x0 = x0.clone()
                x0[:, ROOT_SLICE] = root_known.transpose(1, 2)
            elif root_y_range is not None:
                y = ROOT_SLICE.start + 1
                lo, hi = ((v - m.mean[y]) / m.std[y] for v in root_y_range)
                x0 = x0.clone()
                x0[:, y] = x0[:, y].clamp(min=float(lo), max=float(hi))
            elif root_near_targets is not None and targets is not None:
                x0 = self._root_near(x0, targets, n_frames, root_near_targets)
            push = collision is not None and i >= n_t - collision.config.last_steps
            proj = (
                projection is not None
                and targets is not None
                and i >= int(projection.from_step * n_t)
            )
            if push or proj:
                x0 = self._correct(
                    x0,
                    n_frames,
                    offsets,
                    targets,
                    target_names,
                    projection if proj else None,
                    collision if push else None,
                    final=i == n_t - 1,
                    smoothing=smoothing,
                )
            if start_x is not None:  # last, so that frame 0 is exactly the start pose
                x0 = x0.clone()
                x0[:, : ROT_CH + 3, 0] = start_x
            x = sched.step(x0, t, x, generator=gen).prev_sample.detach()
            if progress is not None:
                progress(i + 1, len(sched.timesteps))
        rot6d, root, contacts = split_motion(m.denormalize(x0)[:, :n_frames])
        if contacts is None:
            contacts = torch.zeros(*root.shape[:2], 4)
        return Stage2Result(rot6d.detach(), root.detach(), contacts.detach())

    def _root_near(
        self,
        x0: torch.Tensor,
        targets: torch.Tensor,
        n_frames: int,
        box: tuple[float, float, float],
    ) -> torch.Tensor:
        """x0's root (normalized channels) clamped near the key-joint targets (S, N, K, 3):
        see `sample`'s `root_near_targets`."""
        m = self.model
        radius, above, below = box
        mean, std = m.mean[ROOT_SLICE, None], m.std[ROOT_SLICE, None]
        x0 = x0.clone()
        r = x0[:, ROOT_SLICE, :n_frames] * std + mean  # (S, 3, N) canonical
        t = targets.transpose(1, 2)  # (S, K, N, 3)
        c = t.mean(1).transpose(1, 2)  # (S, 3, N) centroid
        d = r[:, [0, 2]] - c[:, [0, 2]]
        n = d.norm(dim=1, keepdim=True)
        xz = c[:, [0, 2]] + d * (n.clamp(max=radius) / n.clamp_min(1e-9))
        lo = t[..., 1].min(1).values + above
        hi = torch.maximum(t[..., 1].max(1).values + below, lo)
        y = torch.minimum(torch.maximum(r[:, 1], lo), hi)
        r = torch.stack([xz[:, 0], y, xz[:, 1]], 1)
        x0[:, ROOT_SLICE, :n_frames] = (r - mean) / std
        return x0

    def _correct(
        self,
        x0: torch.Tensor,
        n_frames: int,
        offsets: torch.Tensor,
        targets: torch.Tensor | None,
        names: tuple[str, ...],
        projection: ProjectionConfig | None,
        collision: BodyCollision | None,
        final: bool = False,
        smoothing: float = 0.0,
    ) -> torch.Tensor:
        """The body pushed out of the scene, then the key-joint projection, on x_0. On the
        last step (its x_0 is the output) the order flips: the projection's foot lock and IK
        could put a limb back into the scene, and nothing would smooth it afterwards, so the
        push, which keeps the key joints through its tracking term, has the last word."""
        m = self.model
        motion = m.denormalize(x0)
        r, root, contacts = split_motion(motion[:, :n_frames])
        if collision is not None and targets is None:
            targets, names = r.new_zeros(*r.shape[:2], 0, 3), ()
        if collision is not None and not final:
            r, _ = collision.push(r, root, offsets, targets, names)
        if projection is not None:
            r = project(r, root, offsets, targets, names, contacts, projection, final)
        if final and smoothing > 0 and targets is not None:
            if "pelvis" not in names:  # the root is the model's and the IK's: low-pass it too
                root = _smooth_root(root, smoothing)
            r = smooth_motion(r, root, offsets, targets, names, smoothing)
        if collision is not None and final:
            r, root = collision.push(r, root, offsets, targets, names, final=True)
        motion = motion.clone()
        motion[:, :n_frames, :ROT_CH] = r.flatten(-2)
        motion[:, :n_frames, ROOT_SLICE] = root
        return m.normalize(motion)


def _smooth_root(root: torch.Tensor, sigma: float) -> torch.Tensor:
    """Gaussian low-pass of the root translation (S, N, 3) in time, frame 0 (the start) kept
    and the filter's offset there faded out over ~2 sigma frames. Without a pelvis key joint
    the per-step IK of the projection moves the root, and its x_0 root jitters (root
    acceleration 43-74 m/s^2 on the contact bench, 11-14 without the projection)."""
    y = gaussian_smooth(root, sigma)
    n = root.shape[1]
    fade = torch.exp(-torch.arange(n, dtype=root.dtype) / (2 * sigma)).view(1, n, 1)
    y = y + (root[:, :1] - y[:, :1]) * fade
    y[:, 0] = root[:, 0]
    return y
