"""What a viewer shows: the skinned body of a motion.glb, every frame, computed from the file
alone (accessors, node hierarchy, skin, animation keys), independently of the code that wrote
it. The real-scene benchmark measures penetration and grounding on these vertices.

glTF 2.0 skinning: v' = sum_k w_k (G_{j_k} IBM_{j_k}) v, with G the joint node's global
transform at the frame (parent chain of T R S node transforms, animated channels replacing
the node's defaults) and IBM its inverse bind matrix; a skinned mesh ignores its own node's
transform. Keys here are one per frame (LINEAR), so frame i is key i.
"""

from __future__ import annotations

import json
import struct

import numpy as np
from scipy.spatial.transform import Rotation

_DTYPES = {5126: np.float32, 5121: np.uint8, 5123: np.uint16, 5125: np.uint32}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


class Glb:
    def __init__(self, data: bytes) -> None:
        magic, version, length = struct.unpack_from("<4sII", data, 0)
        if magic != b"glTF" or version != 2 or length != len(data):
            raise ValueError("not a glTF 2.0 binary")
        n, _ = struct.unpack_from("<I4s", data, 12)
        self.doc = json.loads(data[20 : 20 + n])
        m, _ = struct.unpack_from("<I4s", data, 20 + n)
        self.bin = data[28 + n : 28 + n + m]

    def accessor(self, i: int) -> np.ndarray:
        acc = self.doc["accessors"][i]
        view = self.doc["bufferViews"][acc["bufferView"]]
        dtype = np.dtype(_DTYPES[acc["componentType"]])
        width = _WIDTH[acc["type"]]
        start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
        stride = view.get("byteStride", dtype.itemsize * width)
        raw = np.frombuffer(
            self.bin,
            np.uint8,
            count=stride * (acc["count"] - 1) + dtype.itemsize * width,
            offset=start,
        )
        rows = np.lib.stride_tricks.as_strided(
            raw, (acc["count"], dtype.itemsize * width), (stride, 1)
        )
        return np.ascontiguousarray(rows).view(dtype).reshape(acc["count"], width)


def _trs(t: np.ndarray, q: np.ndarray, s: np.ndarray) -> np.ndarray:
    """(F, 4, 4) from translations (F, 3), quaternions xyzw (F, 4), scales (F, 3)."""
    m = np.zeros((len(t), 4, 4))
    m[:, :3, :3] = Rotation.from_quat(q).as_matrix() * s[:, None, :]
    m[:, :3, 3] = t
    m[:, 3, 3] = 1.0
    return m


def skinned_vertices(data: bytes, mesh_name: str | None = None) -> np.ndarray:
    """(F, V, 3) world vertices of the (first, or named) skinned mesh of a GLB."""
    g = Glb(data)
    doc = g.doc
    nodes = doc["nodes"]
    mesh_node = next(
        n
        for n in nodes
        if "skin" in n
        and "mesh" in n
        and (mesh_name is None or doc["meshes"][n["mesh"]].get("name") == mesh_name)
    )
    skin = doc["skins"][mesh_node["skin"]]
    prim = doc["meshes"][mesh_node["mesh"]]["primitives"][0]
    pos = g.accessor(prim["attributes"]["POSITION"]).astype(np.float64)
    joints = g.accessor(prim["attributes"]["JOINTS_0"]).astype(np.int64)
    weights = g.accessor(prim["attributes"]["WEIGHTS_0"]).astype(np.float64)
    ibm = g.accessor(skin["inverseBindMatrices"]).reshape(-1, 4, 4).transpose(0, 2, 1)
    anim = doc["animations"][0]
    frames = max(len(g.accessor(s["input"])) for s in anim["samplers"])
    t = {
        i: np.tile(n.get("translation", [0.0, 0.0, 0.0]), (frames, 1)) for i, n in enumerate(nodes)
    }
    q = {
        i: np.tile(n.get("rotation", [0.0, 0.0, 0.0, 1.0]), (frames, 1))
        for i, n in enumerate(nodes)
    }
    s = {i: np.tile(n.get("scale", [1.0, 1.0, 1.0]), (frames, 1)) for i, n in enumerate(nodes)}
    for ch in anim["channels"]:
        out = g.accessor(anim["samplers"][ch["sampler"]]["output"]).astype(np.float64)
        target = {"translation": t, "rotation": q, "scale": s}[ch["target"]["path"]]
        target[ch["target"]["node"]] = out
    parent = {c: i for i, n in enumerate(nodes) for c in n.get("children", [])}
    cache: dict[int, np.ndarray] = {}

    def world(i: int) -> np.ndarray:
        if i not in cache:
            local = _trs(t[i], q[i], s[i])
            cache[i] = world(parent[i]) @ local if i in parent else local
        return cache[i]

    mats = np.stack([world(j) @ ibm[k] for k, j in enumerate(skin["joints"])], 1)  # (F, J, 4, 4)
    homo = np.c_[pos, np.ones(len(pos))]
    out = np.empty((frames, len(pos), 3))
    for f0 in range(0, frames, 16):  # (16, V, 4, 4) at a time
        blend = np.einsum("vk,fvkab->fvab", weights, mats[f0 : f0 + 16][:, joints])
        out[f0 : f0 + 16] = np.einsum("fvab,vb->fva", blend[..., :3, :], homo)
    return out


def skinned_faces(data: bytes) -> np.ndarray:
    """(T, 3) triangle vertex indices of the first skinned mesh of a GLB."""
    g = Glb(data)
    node = next(n for n in g.doc["nodes"] if "skin" in n and "mesh" in n)
    prim = g.doc["meshes"][node["mesh"]]["primitives"][0]
    return g.accessor(prim["indices"]).reshape(-1, 3).astype(np.int64)
