"""BVH read / write.

The reader is generic (any hierarchy, any per-joint channel order, End Sites kept as leaf
offsets) and returns raw channels; `euler_to_matrix` turns rotation channels into matrices.
The writer emits our 22-joint skeleton (rest offsets, ZYX Euler channels, degrees, meters).

BVH semantics: "CHANNELS 3 Zrotation Yrotation Xrotation" means the local rotation is
R = Rz @ Ry @ Rx acting on column vectors, i.e. intrinsic rotations in the listed order.

SciPy's rotations are imported by the two conversions, not with the module: the body rig
imports this module (its skeleton tables), and every process that loads the body (the worker,
the API's validator, `goalmotion generate`) would pay 0.4 s and 4 MB for them otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

_AXIS = {"Xrotation": "X", "Yrotation": "Y", "Zrotation": "Z"}
_POS = {"Xposition": 0, "Yposition": 1, "Zposition": 2}


class BvhError(ValueError):
    """A file that is not a BVH we can read, with the reason."""


@dataclass
class BvhJoint:
    name: str
    parent: int
    offset: np.ndarray  # (3,) in file units
    channels: list[str] = field(default_factory=list)
    channel_start: int = 0
    end_site: np.ndarray | None = None  # offset of the End Site, if any


@dataclass
class BvhClip:
    joints: list[BvhJoint]
    frame_time: float
    motion: np.ndarray  # (frames, channels) float64, file units / degrees

    @property
    def names(self) -> list[str]:
        return [j.name for j in self.joints]

    @property
    def frames(self) -> int:
        return int(self.motion.shape[0])

    def index(self, name: str) -> int:
        return self.names.index(name)

    def local_transforms(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-frame local rotations (F, J, 3, 3) and local translations (F, J, 3).

        A joint without position channels translates by its OFFSET; one with position channels
        (the root) by the channel values.
        """
        frames, n = self.frames, len(self.joints)
        rots = np.broadcast_to(np.eye(3), (frames, n, 3, 3)).copy()
        trans = np.empty((frames, n, 3))
        for j, joint in enumerate(self.joints):
            trans[:, j] = joint.offset
            axes, cols = "", []
            for k, ch in enumerate(joint.channels):
                col = joint.channel_start + k
                if ch in _POS:
                    trans[:, j, _POS[ch]] = self.motion[:, col]
                elif ch in _AXIS:
                    axes += _AXIS[ch]
                    cols.append(col)
            if axes:
                rots[:, j] = euler_to_matrix(self.motion[:, cols], axes)
        return rots, trans

    def global_transforms(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-frame global rotations (F, J, 3, 3) and positions (F, J, 3) in file units."""
        local_r, local_t = self.local_transforms()
        glob_r = np.empty_like(local_r)
        glob_p = np.empty_like(local_t)
        for j, joint in enumerate(self.joints):
            p = joint.parent
            if p < 0:
                glob_r[:, j] = local_r[:, j]
                glob_p[:, j] = local_t[:, j]
            else:
                glob_r[:, j] = glob_r[:, p] @ local_r[:, j]
                glob_p[:, j] = glob_p[:, p] + np.einsum("fab,fb->fa", glob_r[:, p], local_t[:, j])
        return glob_r, glob_p


def euler_to_matrix(angles_deg: np.ndarray, axes: str) -> np.ndarray:
    """Intrinsic Euler angles in degrees, (..., len(axes)), to rotation matrices (..., 3, 3)."""
    from scipy.spatial.transform import Rotation

    shape = angles_deg.shape[:-1]
    flat = angles_deg.reshape(-1, len(axes))
    mats = Rotation.from_euler(axes.upper(), flat, degrees=True).as_matrix()
    return mats.reshape(*shape, 3, 3)


def matrix_to_euler(mats: np.ndarray, axes: str = "ZYX") -> np.ndarray:
    """Rotation matrices (..., 3, 3) to intrinsic Euler angles in degrees (..., 3)."""
    from scipy.spatial.transform import Rotation

    shape = mats.shape[:-2]
    eul = Rotation.from_matrix(mats.reshape(-1, 3, 3)).as_euler(axes.upper(), degrees=True)
    return eul.reshape(*shape, 3)


def read_bvh(path: str | Path) -> BvhClip:
    """Parse a BVH file. Raises BvhError with a reason on malformed input."""
    text = Path(path).read_text(errors="replace")
    head, sep, body = text.partition("MOTION")
    if not sep:
        raise BvhError(f"{path}: no MOTION section")
    tokens = head.split()
    joints: list[BvhJoint] = []
    stack: list[int] = []
    n_channels = 0
    i = 0
    pending_end = False
    try:
        while i < len(tokens):
            tok = tokens[i]
            if tok in ("ROOT", "JOINT"):
                parent = stack[-1] if stack else -1
                joints.append(BvhJoint(tokens[i + 1], parent, np.zeros(3)))
                i += 2
            elif tok == "End":
                pending_end = True
                i += 2
            elif tok == "{":
                stack.append(-2 if pending_end else len(joints) - 1)
                pending_end = False
                i += 1
            elif tok == "}":
                stack.pop()
                i += 1
            elif tok == "OFFSET":
                off = np.array([float(t) for t in tokens[i + 1 : i + 4]])
                if stack and stack[-1] == -2:
                    joints[_last_real(stack)].end_site = off
                else:
                    joints[-1].offset = off
                i += 4
            elif tok == "CHANNELS":
                count = int(tokens[i + 1])
                joints[-1].channels = tokens[i + 2 : i + 2 + count]
                joints[-1].channel_start = n_channels
                n_channels += count
                i += 2 + count
            else:
                i += 1
    except (IndexError, ValueError) as exc:
        raise BvhError(f"{path}: malformed HIERARCHY ({exc})") from exc
    if not joints:
        raise BvhError(f"{path}: no joints")
    lines = body.strip().split("\n", 2)
    if len(lines) < 2:
        raise BvhError(f"{path}: MOTION header incomplete")
    try:
        n_frames = int(lines[0].split(":")[1])
        frame_time = float(lines[1].split(":")[1])
    except (IndexError, ValueError) as exc:
        raise BvhError(f"{path}: bad Frames / Frame Time lines") from exc
    values = np.array(lines[2].split(), dtype=np.float64) if len(lines) > 2 else np.zeros(0)
    if n_channels == 0 or values.size % n_channels:
        raise BvhError(f"{path}: {values.size} motion values do not fill {n_channels} channels")
    motion = values.reshape(-1, n_channels)
    if motion.shape[0] != n_frames:
        raise BvhError(f"{path}: header says {n_frames} frames, data has {motion.shape[0]}")
    return BvhClip(joints, frame_time, motion)


def _last_real(stack: list[int]) -> int:
    for s in reversed(stack):
        if s >= 0:
            return s
    raise BvhError("End Site outside a joint")


def write_bvh(
    path: str | Path,
    names: list[str],
    parents: list[int],
    offsets: np.ndarray,
    local_rotations: np.ndarray,
    root_translation: np.ndarray,
    fps: float,
    end_sites: dict[int, np.ndarray] | None = None,
) -> None:
    """`bvh_text` written to `path`."""
    text = bvh_text(names, parents, offsets, local_rotations, root_translation, fps, end_sites)
    Path(path).write_text(text)


def bvh_text(
    names: list[str],
    parents: list[int],
    offsets: np.ndarray,
    local_rotations: np.ndarray,
    root_translation: np.ndarray,
    fps: float,
    end_sites: dict[int, np.ndarray] | None = None,
) -> str:
    """A BVH document with ZYX rotation channels per joint and XYZ position channels at the root.

    offsets: (J, 3) rest offsets (meters); local_rotations: (F, J, 3, 3); root_translation:
    (F, 3). Joints must be ordered parents-first (as our skeleton is). Leaves get an End Site
    (given in `end_sites`, else a short one along the parent bone).
    """
    n = len(names)
    children: list[list[int]] = [[] for _ in range(n)]
    for j, p in enumerate(parents):
        if p >= 0:
            children[p].append(j)
    end_sites = end_sites or {}
    out: list[str] = ["HIERARCHY"]

    def emit(j: int, depth: int) -> None:
        pad = "  " * depth
        kind = "ROOT" if parents[j] < 0 else "JOINT"
        out.append(f"{pad}{kind} {names[j]}")
        out.append(f"{pad}{{")
        o = offsets[j] if parents[j] >= 0 else np.zeros(3)
        out.append(f"{pad}  OFFSET {o[0]:.6f} {o[1]:.6f} {o[2]:.6f}")
        if parents[j] < 0:
            out.append(
                f"{pad}  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation"
            )
        else:
            out.append(f"{pad}  CHANNELS 3 Zrotation Yrotation Xrotation")
        for c in children[j]:
            emit(c, depth + 1)
        if not children[j]:
            e = end_sites.get(j)
            if e is None:
                e = offsets[j] * 0.25 if np.linalg.norm(offsets[j]) > 0 else np.array([0, 0.05, 0])
            out.append(f"{pad}  End Site")
            out.append(f"{pad}  {{")
            out.append(f"{pad}    OFFSET {e[0]:.6f} {e[1]:.6f} {e[2]:.6f}")
            out.append(f"{pad}  }}")
        out.append(f"{pad}}}")

    order: list[int] = []

    def visit(j: int) -> None:
        order.append(j)
        for c in children[j]:
            visit(c)

    roots = [j for j, p in enumerate(parents) if p < 0]
    if len(roots) != 1:
        raise ValueError("a BVH needs exactly one root")
    emit(roots[0], 0)
    visit(roots[0])
    frames = local_rotations.shape[0]
    eul = matrix_to_euler(local_rotations, "ZYX")  # (F, J, 3) as Z, Y, X
    cols = [root_translation]
    for j in order:
        cols.append(eul[:, j])
    data = np.concatenate(cols, axis=1)
    out.append("MOTION")
    out.append(f"Frames: {frames}")
    out.append(f"Frame Time: {1.0 / fps:.8f}")
    body = "\n".join(" ".join(f"{v:.6f}" for v in row) for row in data)
    return "\n".join(out) + "\n" + body + "\n"
