"""Binary glTF 2.0 (`motion.glb`) of a motion: the CC0 body mesh skinned to our 22-joint
skeleton and animated, optionally with the scene mesh, goal markers and Stage-1 key-joint paths.

Layout of the file (a small numpy writer, no glTF library):
- Nodes: one node per joint, named as `models.skeleton.JOINT_NAMES`, in the skeleton's hierarchy
  (pelvis at the scene root). A joint node's translation is its rest offset (the pelvis': the
  root translation) and its rotation is the joint's local rotation, so glTF's node transforms are
  exactly our forward kinematics. The defaults are the pose of frame 0.
- `body`: a root node with the skinned mesh. Its vertices are the rest (T-pose) mesh fitted to
  the motion's skeleton (`BodyModel.rest_vertices_for`), pelvis at the origin; the inverse bind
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

import json
import struct
from typing import Any

import numpy as np
import torch

from models.rotations import matrix_to_quat, sixd_to_matrix
from models.skeleton import JOINT_NAMES, NUM_JOINTS, PARENTS, rest_positions

MAX_SCENE_TRIANGLES = 60_000
DEFAULT_HEIGHT_M = 1.70
MARKER_RADIUS_M = 0.035
GENERATOR = "goalmotion models.gltf"

# glTF constants
_FLOAT, _UBYTE, _USHORT, _UINT = 5126, 5121, 5123, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_TRIANGLES, _LINE_STRIP = 4, 3
_COMPONENT = {np.dtype(np.float32): _FLOAT, np.dtype(np.uint8): _UBYTE,
              np.dtype(np.uint16): _USHORT, np.dtype(np.uint32): _UINT}  # fmt: skip
_TYPE = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4", 16: "MAT4"}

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


# ----------------------------------------------------------------------------- writer


class _GlbWriter:
    """Accumulates glTF JSON and one binary buffer; `to_bytes` makes the GLB container."""

    def __init__(self) -> None:
        self.doc: dict[str, Any] = {
            "asset": {"version": "2.0", "generator": GENERATOR},
            "scene": 0,
            "scenes": [{"name": "scene", "nodes": []}],
            "nodes": [],
            "meshes": [],
            "materials": [],
            "skins": [],
            "animations": [],
            "accessors": [],
            "bufferViews": [],
            "buffers": [],
        }
        self.bin = bytearray()

    def _add(self, key: str, item: dict) -> int:
        self.doc[key].append(item)
        return len(self.doc[key]) - 1

    def node(self, item: dict, root: bool = True) -> int:
        i = self._add("nodes", item)
        if root:
            self.doc["scenes"][0]["nodes"].append(i)
        return i

    def material(self, name: str, color, roughness: float = 0.7, double_sided: bool = False):
        mat = {"name": name, "pbrMetallicRoughness": {
            "baseColorFactor": [float(c) for c in color], "metallicFactor": 0.0,
            "roughnessFactor": roughness}}  # fmt: skip
        if double_sided:
            mat["doubleSided"] = True
        return self._add("materials", mat)

    def mesh(self, name: str, primitive: dict) -> int:
        return self._add("meshes", {"name": name, "primitives": [primitive]})

    def accessor(
        self,
        data: np.ndarray,
        target: int | None = None,
        minmax: bool = False,
        normalized: bool = False,
    ) -> int:
        """Append `data` ((n,), (n, k) or (n, 4, 4) row-major matrices) as an accessor."""
        arr = np.asarray(data)
        if arr.ndim == 3:  # matrices: glTF stores them column-major
            arr = arr.transpose(0, 2, 1).reshape(len(arr), -1)
        arr = np.ascontiguousarray(arr)
        width = 1 if arr.ndim == 1 else arr.shape[1]
        self.bin.extend(b"\0" * (-len(self.bin) % 4))
        view: dict[str, Any] = {"buffer": 0, "byteOffset": len(self.bin), "byteLength": arr.nbytes}
        if target is not None:
            view["target"] = target
        self.bin.extend(arr.tobytes())
        acc: dict[str, Any] = {
            "bufferView": self._add("bufferViews", view),
            "componentType": _COMPONENT[arr.dtype],
            "count": len(arr),
            "type": _TYPE[width],
        }
        if normalized:
            acc["normalized"] = True
        if minmax:
            flat = arr.reshape(len(arr), width)
            acc["min"] = [_num(v) for v in flat.min(axis=0)]
            acc["max"] = [_num(v) for v in flat.max(axis=0)]
        return self._add("accessors", acc)

    def to_bytes(self) -> bytes:
        self.bin.extend(b"\0" * (-len(self.bin) % 4))
        doc = {k: v for k, v in self.doc.items() if v != []}
        if self.bin:
            doc["buffers"] = [{"byteLength": len(self.bin)}]
        body = json.dumps(doc, separators=(",", ":")).encode()
        body += b" " * (-len(body) % 4)
        chunks = struct.pack("<I4s", len(body), b"JSON") + body
        if self.bin:
            chunks += struct.pack("<I4s", len(self.bin), b"BIN\0") + bytes(self.bin)
        return struct.pack("<4sII", b"glTF", 2, 12 + len(chunks)) + chunks


def _num(v) -> float | int:
    return int(v) if np.issubdtype(type(v), np.integer) else float(v)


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


def icosphere(radius: float, subdivisions: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Unit icosphere scaled to `radius`: vertices (V, 3), faces (T, 3)."""
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return np.asarray(sphere.vertices), np.asarray(sphere.faces)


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
    d6 = torch.as_tensor(np.asarray(motion["rotations_6d"], dtype=np.float64))
    if d6.ndim != 3 or d6.shape[1:] != (NUM_JOINTS, 6):
        raise ValueError(f"rotations_6d must be [frames][{NUM_JOINTS}][6], got {tuple(d6.shape)}")
    return sixd_to_matrix(d6).numpy()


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
    from models.body import load_body
    from models.settings import get_settings

    return load_body(get_settings().body_dir)


def _quaternions(rot: np.ndarray) -> np.ndarray:
    """(F, J, 3, 3) -> (F, J, 4) XYZW unit quaternions, sign-continuous over frames."""
    q = matrix_to_quat(torch.as_tensor(rot)).numpy()
    for f in range(1, len(q)):
        flip = (q[f] * q[f - 1]).sum(axis=-1) < 0
        q[f, flip] *= -1.0
    return q


def _unit32(v: np.ndarray) -> np.ndarray:
    """Normalize rows in float64, then cast to float32 (unit to float32 precision)."""
    return (v / np.linalg.norm(v, axis=-1, keepdims=True)).astype(np.float32)


def _weights32(w: np.ndarray) -> np.ndarray:
    """Skin weights as float32 rows that sum to 1 in float32 arithmetic (rounding error goes
    to the largest weight)."""
    w32 = (w / w.sum(axis=1, keepdims=True)).astype(np.float32)
    top = np.argmax(w32, axis=1)
    rows = np.arange(len(w32))
    w32[rows, top] = 0.0
    w32[rows, top] = np.float32(1.0) - w32.sum(axis=1, dtype=np.float32)
    return w32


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
    body: a `models.body.BodyModel` (default: the shared one from the settings' body folder).
    """
    body = body or _default_body()
    local_rot = _local_rotations(motion)
    n_frames = len(local_rot)
    if n_frames < 1:
        raise ValueError("the motion has no frames")
    root = _root_translation(motion, n_frames)
    offsets = motion_offsets(motion, local_rot, body)
    fps = float(motion.get("fps") or 30.0)

    w = _GlbWriter()
    w.doc["scenes"][0]["extras"] = {"fps": fps, "frames": n_frames}

    # --- skeleton nodes (defaults = frame 0), pelvis at the scene root
    quats = _quaternions(local_rot)
    joint_nodes = []
    for j, name in enumerate(JOINT_NAMES):
        trans = root[0] if PARENTS[j] < 0 else offsets[j]
        node = {"name": name, "translation": [float(x) for x in trans],
                "rotation": [float(x) for x in _unit32(quats[0, j])]}  # fmt: skip
        joint_nodes.append(w.node(node, root=PARENTS[j] < 0))
    for j, p in enumerate(PARENTS):
        if p >= 0:
            w.doc["nodes"][joint_nodes[p]].setdefault("children", []).append(joint_nodes[j])

    # --- skinned body mesh
    off_t = torch.as_tensor(offsets, dtype=torch.float64)
    rest_v = body.rest_vertices_for(off_t).numpy()
    rest_j = rest_positions(offsets)
    ibm = np.tile(np.eye(4), (NUM_JOINTS, 1, 1))
    ibm[:, :3, 3] = -rest_j
    skin = w._add("skins", {"name": "skeleton", "joints": joint_nodes, "skeleton": joint_nodes[0],
                            "inverseBindMatrices": w.accessor(ibm.astype(np.float32))})  # fmt: skip
    weights = _weights32(np.asarray(body.vertex_weights, dtype=np.float64))
    joints = np.where(weights > 0, body.joint_indices, 0).astype(np.uint8)
    faces = np.asarray(body.faces)
    index_type = np.uint16 if len(rest_v) < 65535 else np.uint32
    prim = {
        "attributes": {
            "POSITION": w.accessor(rest_v.astype(np.float32), _ARRAY_BUFFER, minmax=True),
            "NORMAL": w.accessor(_unit32(vertex_normals(rest_v, faces)), _ARRAY_BUFFER),
            "JOINTS_0": w.accessor(joints, _ARRAY_BUFFER),
            "WEIGHTS_0": w.accessor(weights, _ARRAY_BUFFER),
        },
        "indices": w.accessor(faces.reshape(-1).astype(index_type), _ELEMENT_ARRAY_BUFFER),
        "material": w.material("body", BODY_COLOR, roughness=0.6),
        "mode": _TRIANGLES,
    }
    w.node({"name": "body", "mesh": w.mesh("body", prim), "skin": skin})

    # --- animation: root translation + all local rotations, one key per frame
    times = w.accessor((np.arange(n_frames) / fps).astype(np.float32), minmax=True)
    samplers = [{"input": times, "output": w.accessor(root.astype(np.float32)),
                 "interpolation": "LINEAR"}]  # fmt: skip
    channels = [{"sampler": 0, "target": {"node": joint_nodes[0], "path": "translation"}}]
    for j in range(NUM_JOINTS):
        samplers.append({"input": times, "output": w.accessor(_unit32(quats[:, j])),
                         "interpolation": "LINEAR"})  # fmt: skip
        channels.append({"sampler": j + 1, "target": {"node": joint_nodes[j], "path": "rotation"}})
    w._add("animations", {"name": "motion", "samplers": samplers, "channels": channels})

    # --- scene mesh
    if include_scene:
        if scene is None:
            raise ValueError("include_scene=True needs a scene")
        _add_scene(w, scene, max_scene_triangles)

    # --- goal markers and key-joint paths
    materials: dict[str, int] = {}

    def joint_material(name: str) -> int:
        if name not in materials:
            materials[name] = w.material(f"marker_{name}", JOINT_COLORS.get(name, _OTHER_COLOR),
                                         roughness=0.4)  # fmt: skip
        return materials[name]

    goals = list(motion.get("goals") or [])
    if markers and goals:
        sv, sf = icosphere(MARKER_RADIUS_M)
        sphere_attrs = {
            "POSITION": w.accessor(sv.astype(np.float32), _ARRAY_BUFFER, minmax=True),
            "NORMAL": w.accessor(_unit32(sv), _ARRAY_BUFFER),
        }
        sphere_idx = w.accessor(sf.reshape(-1).astype(np.uint16), _ELEMENT_ARRAY_BUFFER)
        sphere_mesh: dict[str, int] = {}
        seen: dict[str, int] = {}
        for goal in goals:
            joint = str(goal["joint"])
            if joint not in sphere_mesh:
                sphere_mesh[joint] = w.mesh(f"goal_{joint}", {
                    "attributes": sphere_attrs, "indices": sphere_idx,
                    "material": joint_material(joint), "mode": _TRIANGLES})  # fmt: skip
            k = seen.get(joint, 0)
            seen[joint] = k + 1
            frame = goal.get("frame")
            w.node({
                "name": f"goal_{joint}" + (f"_{k}" if k else ""),
                "mesh": sphere_mesh[joint],
                "translation": [float(x) for x in goal["position"]],
                "extras": {"joint": joint, "frame": frame if frame is None else int(frame)},
            })  # fmt: skip
    if markers if paths is None else paths:
        for name, track in (motion.get("key_joints") or {}).items():
            pts = np.asarray(track, dtype=np.float32).reshape(-1, 3)
            if len(pts) < 2:
                continue
            prim = {"attributes": {"POSITION": w.accessor(pts, _ARRAY_BUFFER, minmax=True)},
                    "material": joint_material(name), "mode": _LINE_STRIP}  # fmt: skip
            w.node({"name": f"keyjoints_{name}", "mesh": w.mesh(f"keyjoints_{name}", prim),
                    "extras": {"joint": name}})  # fmt: skip
    return w.to_bytes()


def scene_to_glb(scene, max_triangles: int = MAX_SCENE_TRIANGLES) -> bytes:
    """The scene mesh alone as a binary glTF (decimated if large): what the web client shows."""
    w = _GlbWriter()
    _add_scene(w, scene, max_triangles)
    return w.to_bytes()


def _add_scene(w: _GlbWriter, scene, max_triangles: int) -> int:
    """Add the (decimated) scene mesh as root node `scene_mesh`; returns the node index."""
    sv, sf = decimate(*_scene_arrays(scene), max_triangles=max_triangles)
    idx_type = np.uint16 if len(sv) < 65535 else np.uint32
    prim = {
        "attributes": {"POSITION": w.accessor(sv.astype(np.float32), _ARRAY_BUFFER, minmax=True)},
        "indices": w.accessor(sf.reshape(-1).astype(idx_type), _ELEMENT_ARRAY_BUFFER),
        "material": w.material("scene", SCENE_COLOR, roughness=0.9, double_sided=True),
        "mode": _TRIANGLES,
    }
    return w.node({"name": "scene_mesh", "mesh": w.mesh("scene_mesh", prim),
                   "extras": {"triangles": len(sf), "vertices": len(sv)}})  # fmt: skip


__all__ = ["JOINT_COLORS", "decimate", "motion_offsets", "motion_to_glb", "scene_to_glb"]
