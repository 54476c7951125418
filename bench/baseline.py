"""The non-learned baseline a game engine would ship, for the benchmark's tables.

Reach: an A* root path on the scene's walkable map (`PathPlanner.root_path`, the service's own
planner) from the start to a standing spot in reach of the goal; one walk cycle cut from the
training data (`find_walk_cycle`), played along the path with its phase advanced by the distance
covered (time-warped: a longer path in the same frames plays it faster); the start pose blended
into the walk by the walking speed and back to it at the stop; the body turned to face the goal
and the right arm put on the goal by analytic two-bone IK (`two_bone_ik`) over the last second.
Nothing here is learned or guided: where the path is blocked, the goal is above reach or the
arm passes through furniture, the baseline fails, and the tables say so.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from models.data.build import MotionData
from models.environment import SceneEnvironment
from models.kinematics import fk, local_from_global
from models.rotations import sixd_to_matrix
from models.scene.errors import InvalidStart, Unreachable
from models.skeleton import FEET, JOINT_INDEX, NUM_JOINTS, PARENTS
from models.startpose import load_start_pose

FPS = 30.0
REACH_FRAMES = 30  # the arm's reach takes the last second
RAMP_FRAMES = 10  # speed ramps at the start and the stop
_ARM = (JOINT_INDEX["right_shoulder"], JOINT_INDEX["right_elbow"], JOINT_INDEX["right_wrist"])
_LEG = (JOINT_INDEX["left_hip"], JOINT_INDEX["left_knee"], JOINT_INDEX["left_ankle"])


@dataclass
class WalkCycle:
    """One gait cycle facing +Z: local rotations (the root's with the travel heading removed),
    the root height and the distance the root covers per cycle, for a leg of `leg_m`."""

    rot: np.ndarray  # (L, 22, 3, 3)
    height: np.ndarray  # (L,)
    stride_m: float
    leg_m: float
    source: str

    def pose(self, phase: float) -> tuple[np.ndarray, float]:
        """Local rotations and root height at a fractional cycle frame (wrapping)."""
        n = len(self.rot)
        i = int(np.floor(phase)) % n
        j, a = (i + 1) % n, phase - np.floor(phase)
        return _slerp_pose(self.rot[i], self.rot[j], a), float(
            (1 - a) * self.height[i] + a * self.height[j]
        )


def _slerp_pose(r0: np.ndarray, r1: np.ndarray, a: float) -> np.ndarray:
    """Per-joint slerp between two poses of (J, 3, 3) rotations: r0 exp(a log(r0^T r1))."""
    q0 = Rotation.from_matrix(r0)
    rel = (q0.inv() * Rotation.from_matrix(r1)).as_rotvec()
    return (q0 * Rotation.from_rotvec(a * rel)).as_matrix()


def _yaw(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def leg_length(offsets: np.ndarray) -> float:
    return float(sum(np.linalg.norm(offsets[j]) for j in _LEG[1:]))


def find_walk_cycle(data: MotionData) -> WalkCycle:
    """The straightest steady walk (0.9-1.6 m/s) in the training takes labelled "walk", cut
    at the cycle length (24-48 frames) whose first and last poses differ least."""
    best: tuple[float, int, int] | None = None
    for c in data.clip_indices("train"):
        if data.clips[c]["description"].strip().lower() != "walk":
            continue
        s0, n = int(data.starts[c]), int(data.lengths[c])
        xz = data.root[s0 : s0 + n][:, [0, 2]]
        for s in range(0, n - 60, 5):
            seg = xz[s : s + 60]
            v = np.linalg.norm(np.diff(seg, axis=0), axis=1) * FPS
            chord = np.linalg.norm(seg[-1] - seg[0])
            if not 0.9 <= v.mean() <= 1.6:
                continue
            cost = v.std() / v.mean() + (1 - chord / (v.sum() / FPS))
            if best is None or cost < best[0]:
                best = (cost, c, s0 + s)
    if best is None:
        raise RuntimeError("no steady walk in the training takes")
    _, c, f0 = best
    rot = sixd_to_matrix(torch.tensor(np.asarray(data.rot6d[f0 : f0 + 60]))).double().numpy()
    root = np.asarray(data.root[f0 : f0 + 60], dtype=np.float64)
    errs = {
        n: float(np.abs(rot[n, 1:] - rot[0, 1:]).mean() + abs(root[n, 1] - root[0, 1]))
        for n in range(24, 49)
    }
    length = min(errs, key=errs.__getitem__)
    travel = root[length, [0, 2]] - root[0, [0, 2]]
    heading = float(np.arctan2(travel[0], travel[1]))
    rot = rot[:length].copy()
    rot[:, 0] = _yaw(-heading)[None] @ rot[:, 0]
    return WalkCycle(
        rot,
        root[:length, 1].copy(),
        float(np.linalg.norm(travel)),
        leg_length(np.asarray(data.offsets[c], dtype=np.float64)),
        f"{data.clips[c]['name']} frames {f0 - int(data.starts[c])}+{length}",
    )


def _axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    return Rotation.from_rotvec(axis * angle[..., None]).as_matrix()


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-9)


def two_bone_ik(
    glob: np.ndarray, pos: np.ndarray, chain: tuple[int, int, int], target: np.ndarray
) -> np.ndarray:
    """Analytic two-bone IK, batched over frames: glob (F, 22, 3, 3) global rotations, pos
    (F, 22, 3) joint positions, chain (a, b, c) = root, middle and end joint of the limb,
    target (F, 3). Returns the global rotations with a and b turned so that c lands on the
    target (or as near as the limb's length allows): the middle joint's angle from the law of
    cosines in the limb's current bending plane, then the limb swung about a onto the target
    (D. Holden, "Simple two joint IK", 2017)."""
    a, b, c = (pos[:, k] for k in chain)
    lab = np.linalg.norm(b - a, axis=-1)
    lcb = np.linalg.norm(c - b, axis=-1)
    lat = np.clip(np.linalg.norm(target - a, axis=-1), 1e-4, lab + lcb - 1e-4)

    def angle(u: np.ndarray, v: np.ndarray) -> np.ndarray:
        return np.arccos(np.clip((_unit(u) * _unit(v)).sum(-1), -1.0, 1.0))

    ac_ab_0, ba_bc_0 = angle(c - a, b - a), angle(a - b, c - b)
    ac_ab_1 = np.arccos(np.clip((lcb**2 - lab**2 - lat**2) / (-2 * lab * lat), -1.0, 1.0))
    ba_bc_1 = np.arccos(np.clip((lat**2 - lab**2 - lcb**2) / (-2 * lab * lcb), -1.0, 1.0))
    axis = np.cross(c - a, b - a)
    straight = np.linalg.norm(axis, axis=-1) < 1e-6  # no bending plane: bend forward
    axis[straight] = np.cross(c - a, glob[:, 0, :, 2])[straight]
    axis = _unit(axis)
    r0 = _axis_angle(axis, ac_ab_1 - ac_ab_0)
    r1 = _axis_angle(axis, ba_bc_1 - ba_bc_0)
    b1 = a + np.einsum("fij,fj->fi", r0, b - a)
    c1 = b1 + np.einsum("fij,fj->fi", r0 @ r1, c - b)
    u, v = _unit(c1 - a), _unit(target - a)
    swing = np.cross(u, v)
    sin = np.linalg.norm(swing, axis=-1)
    r2 = _axis_angle(_unit(swing), np.arctan2(sin, (u * v).sum(-1)))
    out = glob.copy()
    out[:, chain[0]] = r2 @ r0 @ glob[:, chain[0]]
    out[:, chain[1]] = r2 @ r0 @ r1 @ glob[:, chain[1]]
    for j in range(chain[1] + 1, NUM_JOINTS):  # descendants keep their local rotations
        p = PARENTS[j]
        if p in (chain[0], chain[1]) or _descends(j, chain[1]):
            out[:, j] = out[:, p] @ (glob[:, p].transpose(0, 2, 1) @ glob[:, j])
    return out


def _descends(j: int, ancestor: int) -> bool:
    while j >= 0:
        j = PARENTS[j]
        if j == ancestor:
            return True
    return False


def _fk(rot: np.ndarray, root: np.ndarray, offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    p, g = fk(torch.from_numpy(rot), torch.from_numpy(root), torch.from_numpy(offsets))
    return p.numpy(), g.numpy()


def _speed_profile(frames: int, ramp: int) -> np.ndarray:
    """(frames + 1,) 0 -> 1 -> 0 trapezoid, the fraction of full speed at each frame."""
    t = np.arange(frames + 1, dtype=np.float64)
    return np.clip(np.minimum(t / ramp, (frames - t) / ramp), 0.0, 1.0)


def _along(poly: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points (S, 2) and unit tangents at arc lengths s along a polyline (P, 2)."""
    seg = np.diff(poly, axis=0)
    lens = np.linalg.norm(seg, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(lens)])
    k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    a = np.clip((s - cum[k]) / np.maximum(lens[k], 1e-9), 0.0, 1.0)
    return poly[k] + a[:, None] * seg[k], seg[k] / np.maximum(lens[k], 1e-9)[:, None]


def _root_path(env, start_xz: np.ndarray, goal: np.ndarray, n_frames: int):
    """The service's A* root path on the walkable map (a real scene or procedural boxes)."""
    if isinstance(env, SceneEnvironment):
        return env.scene.root_path(start_xz, goal, n_frames)
    return env.planner.root_path(env.walkable, start_xz, goal, n_frames)


def _unwrap_towards(a: float, b: float) -> float:
    """b moved by whole turns to within pi of a."""
    return a + (b - a + np.pi) % (2 * np.pi) - np.pi


def reach_motion(
    env,
    cycle: WalkCycle,
    start_rot6d: np.ndarray,
    start_root: np.ndarray,
    offsets: np.ndarray,
    goal: np.ndarray,
    n_frames: int,
) -> tuple[np.ndarray, np.ndarray]:
    """The baseline's reach: (F, 22, 3, 3) local rotations and (F, 3) root, world frame."""
    offsets = np.asarray(offsets, dtype=np.float64)
    start = sixd_to_matrix(torch.as_tensor(start_rot6d)).double().numpy()
    root0 = np.asarray(start_root, dtype=np.float64)
    fwd = start[0, :, 2]
    yaw0 = float(np.arctan2(fwd[0], fwd[2]))
    idle = sixd_to_matrix(torch.tensor(load_start_pose()["rotations_6d"])).double().numpy()
    fi = idle[0, :, 2]
    idle[0] = _yaw(-float(np.arctan2(fi[0], fi[2]))) @ idle[0]
    start_flat = start.copy()
    start_flat[0] = _yaw(-yaw0) @ start[0]  # the start pose with its heading removed

    def rest(t: int, until: int) -> np.ndarray:
        """The pose between steps: the start pose eased into the idle stance by `until`."""
        a = float(np.clip(t / max(until, 1), 0.0, 1.0))
        return _slerp_pose(start_flat, idle, a * a * (3 - 2 * a))

    try:
        path = _root_path(env, root0[[0, 2]], goal, n_frames)
        poly = np.asarray(path.waypoints, dtype=np.float64)[:, [0, 2]]
    except (InvalidStart, Unreachable):  # no path: reach from where it stands
        poly = root0[None, [0, 2]].repeat(2, 0)
    length = float(np.linalg.norm(np.diff(poly, axis=0), axis=1).sum())
    scale = leg_length(offsets) / cycle.leg_m
    stride = cycle.stride_m * scale
    walk_frames = n_frames - REACH_FRAMES - 1
    natural = int(np.ceil(length / (stride / len(cycle.rot) * FPS) * FPS)) + RAMP_FRAMES
    walk_frames = max(0, min(walk_frames, natural)) if length > 0.1 else 0
    rot = np.repeat(start[None], n_frames, 0)
    root = np.repeat(root0[None], n_frames, 0)
    yaw_end = yaw0
    if walk_frames > 0:
        speed = _speed_profile(walk_frames, min(RAMP_FRAMES, walk_frames // 2))
        s = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]))])
        s *= length / s[-1]
        xz, tangent = _along(poly, s)
        phase = s / stride * len(cycle.rot)
        yaw = yaw0
        for t in range(walk_frames + 1):
            w = float(speed[t])
            pose, h = cycle.pose(phase[t])
            target_yaw = _unwrap_towards(yaw, float(np.arctan2(tangent[t, 0], tangent[t, 1])))
            yaw = yaw + (target_yaw - yaw) * min(1.0, 0.25 + 0.5 * w)
            local = _slerp_pose(rest(t, walk_frames), pose, w)
            local[0] = _yaw(yaw) @ local[0]
            rot[t] = local
            root[t] = [xz[t, 0], (1 - w) * root0[1] + w * h * scale, xz[t, 1]]
        yaw_end = yaw
        rot[walk_frames:] = rot[walk_frames]
        root[walk_frames:] = root[walk_frames]
    else:  # no walk: ease into the idle stance where it stands
        for t in range(n_frames):
            rot[t] = rest(t, RAMP_FRAMES * 2)
            rot[t, 0] = _yaw(yaw0) @ rot[t, 0]
    # turn to face the goal over the first half of the reach, then the arm onto it
    t0 = walk_frames
    to_goal = goal[[0, 2]] - root[t0, [0, 2]]
    yaw_goal = _unwrap_towards(yaw_end, float(np.arctan2(to_goal[0], to_goal[1])) + 0.3)
    k = np.arange(n_frames - t0)
    turn = np.clip(k / (REACH_FRAMES / 2), 0.0, 1.0)
    for i, a in zip(range(t0, n_frames), turn, strict=True):
        rot[i, 0] = _yaw(yaw_end + a * (yaw_goal - yaw_end) - yaw_end) @ rot[t0, 0]
    # the lowest foot joint kept at the start pose's height above the floor (the cycle's
    # subject has other legs): the stance foot stays on the floor, the swing foot lifts
    pos, _ = _fk(rot, root, offsets)
    feet = pos[:, list(FEET), 1].min(1)
    root[:, 1] += feet[0] - feet
    pos, glob = _fk(rot, root, offsets)
    reach = np.clip((np.arange(n_frames) - t0) / (REACH_FRAMES - 5), 0.0, 1.0)
    reach = reach * reach * (3 - 2 * reach)  # smoothstep
    wrist = pos[:, _ARM[2]]
    target = wrist + reach[:, None] * (goal[None] - wrist)
    glob = two_bone_ik(glob, pos, _ARM, target)
    return local_from_global(torch.from_numpy(glob)).numpy(), root
