"""Body-scene collision guidance for Stage 2 (the full body, not Stage 1's two boxes).

On the last denoising steps the x_0 estimate's local rotations take a few Adam steps on

  L = mean_f sum_p relu(m - SDF(T(skin(R)_p(f))))^2 / m^2          (body surface samples)
    + w_track * mean_{f,k} || FK(R)_k(f) - kj_k(f) ||^2 / (1 cm)^2   (keep the key joints)
    + w_prox  * mean || R - R_x0 ||^2                               (stay near the estimate)
    + w_smooth * sum_f || D^2_f (R - R_x0) ||^2 / #frames            (no new jitter in time)

with a fixed subset of the body model's surface samples, T the canonical -> world map and
SDF the scene's. Samples within `floor_band_m` of the floor do not count (standing is not a
collision), as in `models/metrics.py`. Only the frames whose samples come within
`margin_m + near_m` of the scene are optimized (elsewhere the first term and its gradient are
zero); the other frames get their tracking from the key-joint projection. On the last
denoising step (its x_0 is the output) the push runs after the projection, with more Adam
steps and denser samples (`final_iters`, `final_points`): the projection's foot lock and IK
could otherwise put a limb back into the scene. D^2 is the second difference over frames of
the change (zero on the frames not optimized). The root rotation stays; on the last step the
root's horizontal translation may move too (`root_lr`): a torso or a hip inside a counter or a
shelf cannot leave it by bending alone when Stage 1 put the pelvis there, so the body steps
back, with the terms

    + w_root * mean || dr ||^2 / (10 cm)^2 + w_smooth * sum_f || D^2_f dr ||^2 / (10 cm)^2 / #frames

on the root's change dr (x, z only: no levitation), and the pelvis key joint tracked at
`root_track` x w_track only, the hands at full weight (they stay on their goals by bending).

The first term is zero, and so is its gradient, at every sample at least `margin_m` from the
scene, which on most frames is most of the body: each push queries the SDF only at the samples
within `margin_m + watch_m` of the scene, chosen by one query of all of them, and chooses
again once a sample left out has moved (SDF - margin_m) / SDF_SLOPE since (the grid's
trilinear SDF changes by at most SDF_SLOPE x the move), so no sample left out can have come
within the margin: the same loss and gradient as querying all of them, for about a third
of the queries. A push stops at the first iterate with no sample within the margin and every
tracked joint within `track_tol_m` of its key joint (`stop_when_clear`): that iterate is
returned (stopping on the first condition alone left the wrist 10-13 cm off its goal in 5 of
150 benchmark reaches: on the last step the push's tracking is what puts the wrist back on its
key joint after the temporal low-pass).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from models.adam import Adam
from models.body.model import BodyModel, SurfaceSamples, apply_lbs, joint_transforms
from models.environment import Environment, Frame
from models.kinematics import fk
from models.rotations import sixd_to_matrix
from models.skeleton import JOINT_INDEX

# a bound on the grid SDF's change per metre moved: its lattice values are distances (slope
# <= 1 along each axis), so the trilinear interpolant's gradient is at most sqrt(3); 2 leaves
# room for the grid's rounding where a thin sheet's distance jumps
SDF_SLOPE = 2.0


@dataclass(frozen=True)
class CollisionConfig:
    iters: int = 6  # Adam steps per guided denoising step
    # on the last one (its x_0 is the output); 24: at 12 a hip stayed 7 cm in a sofa's seat
    final_iters: int = 24
    last_steps: int = 4  # guide the last k denoising steps
    lr: float = 0.02  # in 6D units
    margin_m: float = 0.02
    # frames with a sample within margin + this are optimized: the 128 samples are ~12 cm
    # apart (1.8 m^2 of skin / 128), so a frame clear by less than that may still collide
    near_m: float = 0.1
    # 3: with the stronger smoothness term the wrist drifted up to 4 cm off its key joint at 1
    w_track: float = 3.0
    w_prox: float = 1.0
    # 300: at 1 the push on the last step added jitter where it switches on (a bookshelf reach:
    # joint acceleration 61 m/s^2, 27 at 300, penetration the same)
    w_smooth: float = 300.0
    points: int = 128  # surface samples used
    # on the last step: ~6 cm apart (1.8 m^2 / 512), so that a forearm or shin cannot cross
    # a 10 cm slab between two samples unseen
    final_points: int = 512
    floor_band_m: float = 0.03
    # last step: Adam step (m) of the root's horizontal move; 0 keeps the root where it is
    root_lr: float = 0.01
    w_root: float = 1.0
    root_track: float = 0.05  # the pelvis key joint's tracking weight, relative to w_track
    # a sample whose SDF is its height above the floor (to this) is nearest to the floor
    floor_tol_m: float = 0.01
    # the SDF is queried at the samples within margin + this of the scene (module doc)
    watch_m: float = 0.2
    # stop the Adam steps at the first iterate with no sample within the margin and every
    # tracked joint within `track_tol_m` of its key joint (weighted as tracked); it is
    # returned as it is
    stop_when_clear: bool = True
    track_tol_m: float = 0.01


@dataclass
class BodyCollision:
    env: Environment
    frame: Frame
    body: BodyModel
    samples: SurfaceSamples
    config: CollisionConfig = CollisionConfig()

    def __post_init__(self) -> None:
        self._bases: dict[bool, tuple[torch.Tensor, torch.Tensor]] = {}
        self.subsets = {
            final: self._first(n)
            for final, n in ((False, self.config.points), (True, self.config.final_points))
        }

    def _basis(self, final: bool, offsets: torch.Tensor) -> torch.Tensor:
        """The samples' LBS basis for this body (`BodyModel.surface_basis`), made once per
        offsets: a job's ~50 pushes and checks all pose the same samples on the same body."""
        cached = self._bases.get(final)
        if cached is None or not torch.equal(cached[0], offsets):
            cached = (offsets, self.body.surface_basis(self.subsets[final], offsets))
            self._bases[final] = cached
        return cached[1]

    def _first(self, n: int) -> SurfaceSamples:
        n = min(n, len(self.samples.face_index))
        return SurfaceSamples(self.samples.face_index[:n], self.samples.barycentric[:n])

    def _posed(
        self, rot: torch.Tensor, root: torch.Tensor, offsets: torch.Tensor, final: bool
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The samples in the world (S, N, P, 3) and the frames' joint positions (S, N, 22,
        3) (`final`: the denser samples)."""
        pos, grot = fk(rot, root, offsets)
        pts = apply_lbs(joint_transforms(grot, pos, offsets), self._basis(final, offsets))
        return self.frame.to_world_torch(pts), pos

    def _scene_distance(
        self, rot: torch.Tensor, root: torch.Tensor, offsets: torch.Tensor, final: bool
    ) -> tuple[torch.Tensor, ...]:
        """Scene SDF at the samples (S, N, P), the frames' joint positions (S, N, 22, 3) and
        the samples' heights above the floor (S, N, P) (`final`: the denser samples)."""
        w, pos = self._posed(rot, root, offsets, final)
        return self.env.sdf(w), pos, w[..., 1] - self.env.floor_y

    def _clearance(
        self, rot: torch.Tensor, root: torch.Tensor, offsets: torch.Tensor, final: bool = False
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The SDF at the samples with those in the floor band read as +inf, and the joint
        positions."""
        d, pos, height = self._scene_distance(rot, root, offsets, final)
        above = height > self.config.floor_band_m
        return torch.where(above, d, torch.full_like(d, float("inf"))), pos

    def near_mask(
        self, rot6d: torch.Tensor, root: torch.Tensor, offsets: torch.Tensor, final: bool = False
    ) -> torch.Tensor:
        """(S, N) bool: the frames of each sample with a body sample within margin + `near_m`
        of something other than the floor: where the floor is the nearest surface the SDF
        equals the height (to `floor_tol_m`, the grid's interpolation), and a foot near the
        floor is standing, not colliding. Samples in the floor band count here: a foot sole
        inside a box on the floor is near."""
        c = self.config
        with torch.no_grad():
            d, _, height = self._scene_distance(sixd_to_matrix(rot6d), root, offsets, final)
            return ((d < c.margin_m + c.near_m) & (d < height - c.floor_tol_m)).any(-1)

    def near_frames(
        self, rot6d: torch.Tensor, root: torch.Tensor, offsets: torch.Tensor, final: bool = False
    ) -> torch.Tensor:
        """Indices of the frames near the scene in any sample (`near_mask`)."""
        return self.near_mask(rot6d, root, offsets, final).any(0).nonzero()[:, 0]

    def penalty(
        self, rot6d: torch.Tensor, root: torch.Tensor, offsets: torch.Tensor
    ) -> torch.Tensor:
        """Per-sample collision loss (S,)."""
        d, _ = self._clearance(sixd_to_matrix(rot6d), root, offsets)
        return self._penalty(d)

    def _penalty(self, d: torch.Tensor) -> torch.Tensor:
        """SDF at the samples (S, N, P) -> the collision term per sample (S,)."""
        m = self.config.margin_m
        return (m - d).clamp_min(0.0).square().sum(-1).mean(-1) / m**2

    def push(
        self,
        rot6d: torch.Tensor,
        root: torch.Tensor,
        offsets: torch.Tensor,
        targets: torch.Tensor,
        target_names: tuple[str, ...],
        final: bool = False,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """rot6d (S, N, 22, 6), root (S, N, 3) -> both with the body moved out of the scene
        (`final`: the last denoising step, `final_iters` Adam steps, the root may move).
        Each sample is optimized on its own near frames (`near_mask`), all samples' frames in
        one batch of (sample, frame) pairs; every term is a per-sample mean over its frames,
        so a sample's result does not depend on the others in the batch."""
        c = self.config
        s_idx, f_idx = self.near_mask(rot6d, root, offsets, final).nonzero(as_tuple=True)
        if len(s_idx) == 0:
            return rot6d, root
        n_s, n_f = rot6d.shape[:2]
        count = torch.bincount(s_idx, minlength=n_s).clamp_min(1).to(rot6d.dtype)
        per = (1.0 / count)[s_idx][None]  # (1, P): each pair's share of its sample's mean
        tracked = [JOINT_INDEX[n] for n in target_names]
        move_root = final and c.root_lr > 0
        weight = torch.tensor(
            [c.root_track if move_root and n == "pelvis" else 1.0 for n in target_names]
        )
        # the pairs as one sample of P frames: FK, skinning and the SDF are per frame
        base = rot6d[s_idx, f_idx].detach()[None]
        sub_root, sub_targets = root[s_idx, f_idx].detach()[None], targets[s_idx, f_idx][None]
        delta = torch.zeros_like(base[:, :, 1:])  # every joint but the root
        delta.requires_grad_(True)
        params = [{"params": [delta], "lr": c.lr}]
        # x and z move, y stays; frame 0 (the start pose) stays
        root_mask = torch.tensor([1.0, 0.0, 1.0]) * (f_idx != 0).float()[None, :, None]
        droot = torch.zeros_like(sub_root, requires_grad=True)
        if move_root:
            params.append({"params": [droot], "lr": c.root_lr})
        opt = Adam(params)
        zero = torch.zeros_like(base[:, :, :1])

        def accel(x: torch.Tensor) -> torch.Tensor:  # pairs -> (S, N) with zeros elsewhere
            full = x.new_zeros(n_s, n_f, *x.shape[2:]).index_put((s_idx, f_idx), x[0])
            acc = (full[:, 2:] - 2 * full[:, 1:-1] + full[:, :-2]).square()
            return (acc.flatten(1).sum(1) / count).sum()

        m = c.margin_m
        watched = _Watched(self.env, m, c.watch_m, SDF_SLOPE)
        with torch.enable_grad():
            for _ in range(c.final_iters if final else c.iters):
                r = base + torch.cat([zero, delta], dim=2)
                rt = sub_root + droot * root_mask
                w, pos = self._posed(sixd_to_matrix(r), rt, offsets, final)
                pts = w.reshape(-1, 3)
                ids = watched.update(pts)
                near = pts[ids]
                d = self.env.sdf(near)
                above = near[:, 1] - self.env.floor_y > c.floor_band_m
                d = torch.where(above, d, torch.full_like(d, float("inf")))
                err = (pos[:, :, tracked] - sub_targets).square().sum(-1) * weight
                if c.stop_when_clear and self._clear(d, err):
                    break
                share = per[0, ids // w.shape[2]]  # each sample's pair's share
                loss = ((m - d).clamp_min(0.0).square() * share).sum() / m**2
                if tracked:
                    loss = loss + c.w_track * (err.mean(-1) * per).sum() / 1e-4
                loss = loss + c.w_prox * (delta.square().mean((2, 3)) * per).sum()
                if c.w_smooth > 0:
                    loss = loss + c.w_smooth * accel(delta)
                if move_root:
                    dr = droot * root_mask / 0.1
                    loss = loss + c.w_root * (dr.square().sum(-1) * per).sum()
                    loss = loss + c.w_smooth * accel(dr)
                opt.zero_grad()
                loss.backward()
                opt.step()
        out = rot6d.detach().clone()
        out[s_idx, f_idx] = (base + torch.cat([zero, delta.detach()], dim=2))[0]
        out_root = root.detach().clone()
        out_root[s_idx, f_idx] = (sub_root + droot.detach() * root_mask)[0]
        return out, out_root

    def _clear(self, d: torch.Tensor, err: torch.Tensor) -> bool:
        """No watched sample within the margin (`d`, their SDF) and every tracked joint
        within `track_tol_m` of its key joint (`err`, weighted squared distances)."""
        c = self.config
        if bool((d < c.margin_m).any()):
            return False
        return err.numel() == 0 or bool(err.max() < c.track_tol_m**2)


class _Watched:
    """The indices of the points (P, 3) whose SDF was below `margin + watch` when last
    chosen, chosen again (one query of every point, no gradient) once a point left out has
    moved as far as its clearance allows: its SDF d less the margin, over `slope` (its SDF
    cannot have come below the margin yet)."""

    def __init__(self, env: Environment, margin: float, watch: float, slope: float) -> None:
        self.env, self.margin, self.watch, self.slope = env, margin, watch, slope
        self.at: torch.Tensor | None = None
        self.room_sq = torch.zeros(0)
        self.ids = torch.zeros(0, dtype=torch.long)

    def update(self, points: torch.Tensor) -> torch.Tensor:
        p = points.detach()
        if self.at is None or bool(((p - self.at).square().sum(-1) >= self.room_sq).any()):
            with torch.no_grad():
                d = self.env.sdf(p)
            near = d < self.margin + self.watch
            self.ids = near.nonzero()[:, 0]
            room = torch.where(near, float("inf"), (d - self.margin) / self.slope)
            self.room_sq = room.square()
            self.at = p.clone()
        return self.ids
