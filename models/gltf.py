"""Binary glTF 2.0 (`motion.glb`) of a motion: the CC0 body mesh skinned to our 22-joint
skeleton and animated, optionally with the scene mesh, goal markers and Stage-1 key-joint paths.

Layout of the file (a small numpy writer, `models.gltf_writer`; no glTF library):
- Nodes: one node per joint, named as `models.skeleton.JOINT_NAMES`, in the skeleton's hierarchy
  (pelvis at the scene root). A joint node's translation is its rest offset (the pelvis': the
  root translation) and its rotation is the joint's local rotation, so glTF's node transforms are
  exactly our forward kinematics. The defaults are the pose of frame 0.
- `body`: a root node with the skinned mesh. Its vertices are the rest (T-pose) mesh fitted to
  the motion's skeleton (`BodyMesh.rest_vertices_np`), pelvis at the origin; the inverse bind
  matrix of joint j is a translation by minus its rest position (rest global rotations are the
  identity), so glTF's skinning (node global transform @ inverse bind matrix, blended by
  JOINTS_0 / WEIGHTS_0) is `BodyModel.skin`'s linear blend skinning.
- One animation `motion`: the pelvis translation and all joint rotations, one key per frame
  (t = frame / fps), LINEAR.
- Options: `scene` (`include_scene`): the scene mesh, decimated by vertex clustering when it has
  more than `MAX_SCENE_TRIANGLES` triangles, without normals (viewers compute flat ones);
  `markers`: a sphere per goal (node `goal_<joint>`, `_<k>` appended when a joint has several)
  and the key-joint paths as line strips (nodes `keyjoints_<joint>`).

The motion's skeleton: `motion["offsets"]` (22 rest offsets, meters) when present, else derived
from `positions` and the rotations (the offsets that best explain the positions, averaged over
frames), else the body's offsets for `motion["body"]["height_m"]` (default 1.70).
"""

from __future__ import annotations

import numpy as np

from models.gltf_writer import (
    ARRAY_BUFFER,
    ELEMENT_ARRAY_BUFFER,
    LINE_STRIP,
    TRIANGLES,
    GlbWriter,
    unit32,
    weights32,
)
from models.posing import sixd_to_matrix
from models.skeleton import JOINT_NAMES, NUM_JOINTS, PARENTS, rest_positions

MAX_SCENE_TRIANGLES = 60_000
DEFAULT_HEIGHT_M = 1.70
MARKER_RADIUS_M = 0.035

BODY_COLOR = (0.30, 0.36, 0.46, 1.0)  # linear RGB: a slate-blue mannequin
SCENE_COLOR = (0.60, 0.57, 0.52, 1.0)
# Marker / path colours per key joint (the web client uses the same palette).
JOINT_COLORS: dict[str, tuple[float, float, float, float]] = {
    "pelvis": (0.95, 0.75, 0.10, 1.0),
    "right_wrist": (0.90, 0.20, 0.25, 1.0),
    "left_wrist": (0.20, 0.45, 0.95, 1.0),
    "right_foot": (0.95, 0.50, 0.10, 1.0),
    "left_foot": (0.15, 0.70, 0.45, 1.0),
}
_OTHER_COLOR = (0.60, 0.30, 0.80, 1.0)


# ----------------------------------------------------------------------------- geometry


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals (V, 3); +Y where a vertex has no area."""
    tri = vertices[faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    out = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(out, faces[:, k], fn)
    norm = np.linalg.norm(out, axis=1, keepdims=True)
    return np.where(norm > 1e-12, out / np.maximum(norm, 1e-12), np.array([0.0, 1.0, 0.0]))


def decimate(
    vertices: np.ndarray, faces: np.ndarray, max_triangles: int = MAX_SCENE_TRIANGLES
) -> tuple[np.ndarray, np.ndarray]:
    """Vertex-clustering decimation: vertices snapped to a grid and merged (cluster mean),
    collapsed and duplicate triangles dropped; the coarsest grid tried is doubled until the
    result has at most `max_triangles`. Meshes already under the budget are returned as is."""
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if len(faces) <= max_triangles:
        return vertices, faces
    extent = float(np.ptp(vertices, axis=0).max()) or 1.0
    cell = extent / 2048.0
    while True:
        key = np.floor((vertices - vertices.min(axis=0)) / cell).astype(np.int64)
        _, cluster, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
        cluster = cluster.reshape(-1)
        verts = np.zeros((len(counts), 3))
        np.add.at(verts, cluster, vertices)
        verts /= counts[:, None]
        f = cluster[faces]
        ok = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
        f = f[ok]
        _, first = np.unique(np.sort(f, axis=1), axis=0, return_index=True)
        f = f[np.sort(first)]
        if len(f) <= max_triangles:
            used, remap = np.unique(f, return_inverse=True)
            return verts[used], remap.reshape(-1, 3)
        cell *= 1.5


def uv_sphere(radius: float, rings: int = 8, segments: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """A goal marker: a latitude-longitude sphere of `radius`, vertices (V, 3) and faces
    (T, 3) wound counter-clockwise seen from outside (two poles, `rings - 1` rings of
    `segments` vertices; numpy only, so that the API writes a glb without trimesh)."""
    theta = np.pi * np.arange(1, rings) / rings  # polar angle of each ring
    phi = 2 * np.pi * np.arange(segments) / segments
    ring = np.stack(
        [
            np.sin(theta)[:, None] * np.cos(phi)[None],
            np.cos(theta)[:, None].repeat(segments, 1),
            -np.sin(theta)[:, None] * np.sin(phi)[None],
        ],
        -1,
    ).reshape(-1, 3)
    verts = np.concatenate([[[0.0, 1.0, 0.0]], ring, [[0.0, -1.0, 0.0]]]) * radius
    bottom = len(verts) - 1
    j = np.arange(segments)
    k = (j + 1) % segments
    faces = [np.stack([np.zeros(segments, int), 1 + j, 1 + k], -1)]  # the top cap
    for r in range(rings - 2):  # quads between ring r and r + 1, as two triangles each
        a, b = 1 + r * segments + j, 1 + r * segments + k
        c, d = a + segments, b + segments
        faces += [np.stack([a, c, b], -1), np.stack([b, c, d], -1)]
    last = 1 + (rings - 2) * segments
    faces.append(np.stack([np.full(segments, bottom), last + k, last + j], -1))  # bottom cap
    return verts, np.concatenate(faces).astype(np.int64)


def _scene_arrays(scene) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, faces) of a scene given as an object with `.vertices` / `.faces` (Scene,
    SceneMesh, trimesh), a dict with those keys, or a (vertices, faces) pair."""
    if isinstance(scene, dict):
        v, f = scene["vertices"], scene["faces"]
    elif isinstance(scene, tuple | list):
        v, f = scene
    else:
        v, f = scene.vertices, scene.faces
    return np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int64).reshape(-1, 3)


# ----------------------------------------------------------------------------- motion


def _local_rotations(motion: dict) -> np.ndarray:
    """(F, 22, 3, 3) orthonormal local rotations from `rotations_6d`."""
    d6 = np.asarray(motion["rotations_6d"], dtype=np.float64)
    if d6.ndim != 3 or d6.shape[1:] != (NUM_JOINTS, 6):
        raise ValueError(f"rotations_6d must be [frames][{NUM_JOINTS}][6], got {tuple(d6.shape)}")
    return sixd_to_matrix(d6)


def _root_translation(motion: dict, n_frames: int) -> np.ndarray:
    if motion.get("root_translation") is not None:
        root = np.asarray(motion["root_translation"], dtype=np.float64)
    else:
        root = np.asarray(motion["positions"], dtype=np.float64)[:, 0]
    if root.shape != (n_frames, 3):
        raise ValueError(f"root_translation must be [{n_frames}][3], got {root.shape}")
    return root


def motion_offsets(motion: dict, local_rot: np.ndarray | None = None, body=None) -> np.ndarray:
    """(22, 3) rest offsets of the motion's skeleton (see the module docstring)."""
    if motion.get("offsets") is not None:
        off = np.asarray(motion["offsets"], dtype=np.float64)
        if off.shape != (NUM_JOINTS, 3):
            raise ValueError(f"offsets must be [{NUM_JOINTS}][3], got {off.shape}")
        return off
    if motion.get("positions") is not None:
        pos = np.asarray(motion["positions"], dtype=np.float64)
        rot = _local_rotations(motion) if local_rot is None else local_rot
        glob = np.zeros_like(rot)
        for j, p in enumerate(PARENTS):
            glob[:, j] = rot[:, j] if p < 0 else glob[:, p] @ rot[:, j]
        off = np.zeros((NUM_JOINTS, 3))
        for j, p in enumerate(PARENTS):
            if p >= 0:  # offset_j = R_p^T (x_j - x_p), averaged over frames
                rel = pos[:, j] - pos[:, p]
                off[j] = np.einsum("fba,fb->fa", glob[:, p], rel).mean(axis=0)
        return off
    body = body or _default_body()
    height = float((motion.get("body") or {}).get("height_m") or DEFAULT_HEIGHT_M)
    return body.offsets_for_height(height)


def _default_body():
    from models.body.mesh import load_body_mesh
    from models.settings import get_settings

    return load_body_mesh(get_settings().body_dir)


def _quaternions(rot: np.ndarray) -> np.ndarray:
    """(F, J, 3, 3) -> (F, J, 4) XYZW unit quaternions, sign-continuous over frames."""
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(rot.reshape(-1, 3, 3)).as_quat().reshape(*rot.shape[:-2], 4)
    for f in range(1, len(q)):
        flip = (q[f] * q[f - 1]).sum(axis=-1) < 0
        q[f, flip] *= -1.0
    return q


# ----------------------------------------------------------------------------- parts


def _add_skeleton(
    w: GlbWriter, quats0: np.ndarray, root0: np.ndarray, offsets: np.ndarray
) -> list[int]:
    """One node per joint in the skeleton's hierarchy (defaults = frame 0: local rotations
    `quats0` (22, 4), root translation `root0`), pelvis at the scene root; their indices."""
    joint_nodes = []
    for j, name in enumerate(JOINT_NAMES):
        trans = root0 if PARENTS[j] < 0 else offsets[j]
        node = {
            "name": name,
            "translation": [float(x) for x in trans],
            "rotation": [float(x) for x in unit32(quats0[j])],
        }
        joint_nodes.append(w.node(node, root=PARENTS[j] < 0))
    for j, p in enumerate(PARENTS):
        if p >= 0:
            w.doc["nodes"][joint_nodes[p]].setdefault("children", []).append(joint_nodes[j])
    return joint_nodes


def _add_skin(w: GlbWriter, joint_nodes: list[int], offsets: np.ndarray) -> int:
    """The skin over the joint nodes; inverse bind matrix j = translation by minus joint j's
    rest position (rest global rotations are the identity)."""
    ibm = np.tile(np.eye(4), (NUM_JOINTS, 1, 1))
    ibm[:, :3, 3] = -rest_positions(offsets)
    return w.skin(
        {
            "name": "skeleton",
            "joints": joint_nodes,
            "skeleton": joint_nodes[0],
            "inverseBindMatrices": w.accessor(ibm.astype(np.float32)),
        }
    )


def _add_body_mesh(w: GlbWriter, body, offsets: np.ndarray, skin: int) -> int:
    """Root node `body`: the rest mesh fitted to `offsets`, skinned by `skin`; its index."""
    rest_v = body.rest_vertices_np(offsets)
    weights = weights32(np.asarray(body.vertex_weights, dtype=np.float64))
    joints = np.where(weights > 0, body.joint_indices, 0).astype(np.uint8)
    faces = np.asarray(body.faces)
    index_type = np.uint16 if len(rest_v) < 65535 else np.uint32
    prim = {
        "attributes": {
            "POSITION": w.accessor(rest_v.astype(np.float32), ARRAY_BUFFER, minmax=True),
            "NORMAL": w.accessor(unit32(vertex_normals(rest_v, faces)), ARRAY_BUFFER),
            "JOINTS_0": w.accessor(joints, ARRAY_BUFFER),
            "WEIGHTS_0": w.accessor(weights, ARRAY_BUFFER),
        },
        "indices": w.accessor(faces.reshape(-1).astype(index_type), ELEMENT_ARRAY_BUFFER),
        "material": w.material("body", BODY_COLOR, roughness=0.6),
        "mode": TRIANGLES,
    }
    return w.node({"name": "body", "mesh": w.mesh("body", prim), "skin": skin})


def _add_animation(
    w: GlbWriter, joint_nodes: list[int], quats: np.ndarray, root: np.ndarray, fps: float
) -> int:
    """Animation `motion`: root translation + all local rotations, one LINEAR key per frame."""
    times = w.accessor((np.arange(len(root)) / fps).astype(np.float32), minmax=True)
    samplers = [
        {"input": times, "output": w.accessor(root.astype(np.float32)), "interpolation": "LINEAR"}
    ]
    channels = [{"sampler": 0, "target": {"node": joint_nodes[0], "path": "translation"}}]
    for j in range(NUM_JOINTS):
        samplers.append(
            {"input": times, "output": w.accessor(unit32(quats[:, j])), "interpolation": "LINEAR"}
        )
        channels.append({"sampler": j + 1, "target": {"node": joint_nodes[j], "path": "rotation"}})
    return w.animation({"name": "motion", "samplers": samplers, "channels": channels})


class _JointMaterials:
    """One marker material per key joint, added on first use (shared by goals and paths)."""

    def __init__(self, w: GlbWriter) -> None:
        self.w = w
        self.materials: dict[str, int] = {}

    def __call__(self, name: str) -> int:
        if name not in self.materials:
            self.materials[name] = self.w.material(
                f"marker_{name}", JOINT_COLORS.get(name, _OTHER_COLOR), roughness=0.4
            )
        return self.materials[name]


def _add_goal_markers(w: GlbWriter, goals: list[dict], material: _JointMaterials) -> None:
    """A sphere node per goal (`goal_<joint>`, `_<k>` appended for a joint's later goals)."""
    if not goals:
        return
    sv, sf = uv_sphere(MARKER_RADIUS_M)
    sphere_attrs = {
        "POSITION": w.accessor(sv.astype(np.float32), ARRAY_BUFFER, minmax=True),
        "NORMAL": w.accessor(unit32(sv), ARRAY_BUFFER),
    }
    sphere_idx = w.accessor(sf.reshape(-1).astype(np.uint16), ELEMENT_ARRAY_BUFFER)
    sphere_mesh: dict[str, int] = {}
    seen: dict[str, int] = {}
    for goal in goals:
        joint = str(goal["joint"])
        if joint not in sphere_mesh:
            sphere_mesh[joint] = w.mesh(
                f"goal_{joint}",
                {
                    "attributes": sphere_attrs,
                    "indices": sphere_idx,
                    "material": material(joint),
                    "mode": TRIANGLES,
                },
            )
        k = seen.get(joint, 0)
        seen[joint] = k + 1
        frame = goal.get("frame")
        w.node(
            {
                "name": f"goal_{joint}" + (f"_{k}" if k else ""),
                "mesh": sphere_mesh[joint],
                "translation": [float(x) for x in goal["position"]],
                "extras": {"joint": joint, "frame": frame if frame is None else int(frame)},
            }
        )


def _add_key_joint_paths(w: GlbWriter, key_joints: dict, material: _JointMaterials) -> None:
    """A line-strip node `keyjoints_<joint>` per key-joint track of at least two points."""
    for name, track in key_joints.items():
        pts = np.asarray(track, dtype=np.float32).reshape(-1, 3)
        if len(pts) < 2:
            continue
        prim = {
            "attributes": {"POSITION": w.accessor(pts, ARRAY_BUFFER, minmax=True)},
            "material": material(name),
            "mode": LINE_STRIP,
        }
        w.node(
            {
                "name": f"keyjoints_{name}",
                "mesh": w.mesh(f"keyjoints_{name}", prim),
                "extras": {"joint": name},
            }
        )


# ----------------------------------------------------------------------------- public


def motion_to_glb(
    motion: dict,
    scene=None,
    include_scene: bool = False,
    markers: bool = True,
    body=None,
    paths: bool | None = None,
    max_scene_triangles: int = MAX_SCENE_TRIANGLES,
) -> bytes:
    """A motion JSON (DESIGN.md schema) -> binary glTF 2.0 bytes; see the module docstring.

    scene: the scene (anything `_scene_arrays` takes), drawn when `include_scene`.
    markers: goal spheres; paths: key-joint line strips (default: as `markers`).
    body: a `models.body.mesh.BodyMesh` (default: the shared one from the settings' body folder).
    """
    body = body or _default_body()
    local_rot = _local_rotations(motion)
    n_frames = len(local_rot)
    if n_frames < 1:
        raise ValueError("the motion has no frames")
    root = _root_translation(motion, n_frames)
    offsets = motion_offsets(motion, local_rot, body)
    fps = float(motion.get("fps") or 30.0)

    w = GlbWriter()
    w.doc["scenes"][0]["extras"] = {"fps": fps, "frames": n_frames}
    quats = _quaternions(local_rot)
    joint_nodes = _add_skeleton(w, quats[0], root[0], offsets)
    _add_body_mesh(w, body, offsets, _add_skin(w, joint_nodes, offsets))
    _add_animation(w, joint_nodes, quats, root, fps)
    if include_scene:
        if scene is None:
            raise ValueError("include_scene=True needs a scene")
        _add_scene(w, scene, max_scene_triangles)
    material = _JointMaterials(w)
    if markers:
        _add_goal_markers(w, list(motion.get("goals") or []), material)
    if markers if paths is None else paths:
        _add_key_joint_paths(w, motion.get("key_joints") or {}, material)
    return w.to_bytes()


def scene_to_glb(scene, max_triangles: int = MAX_SCENE_TRIANGLES) -> bytes:
    """The scene mesh alone as a binary glTF (decimated if large): what the web client shows."""
    w = GlbWriter()
    _add_scene(w, scene, max_triangles)
    return w.to_bytes()


def _add_scene(w: GlbWriter, scene, max_triangles: int) -> int:
    """Add the (decimated) scene mesh as root node `scene_mesh`; returns the node index."""
    sv, sf = decimate(*_scene_arrays(scene), max_triangles=max_triangles)
    idx_type = np.uint16 if len(sv) < 65535 else np.uint32
    prim = {
        "attributes": {"POSITION": w.accessor(sv.astype(np.float32), ARRAY_BUFFER, minmax=True)},
        "indices": w.accessor(sf.reshape(-1).astype(idx_type), ELEMENT_ARRAY_BUFFER),
        "material": w.material("scene", SCENE_COLOR, roughness=0.9, double_sided=True),
        "mode": TRIANGLES,
    }
    return w.node(
        {
            "name": "scene_mesh",
            "mesh": w.mesh("scene_mesh", prim),
            "extras": {"triangles": len(sf), "vertices": len(sv)},
        }
    )


__all__ = ["JOINT_COLORS", "decimate", "motion_offsets", "motion_to_glb", "scene_to_glb"]
