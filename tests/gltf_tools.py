"""Test helpers for glTF files: a minimal independent GLB reader, glTF skinning / animation
sampling in numpy, and the Khronos glTF-Validator (npm `gltf-validator`, run with node)."""

from __future__ import annotations

import json
import shutil
import struct
import subprocess
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
WEB_DIR = ROOT / "clients" / "web"
VALIDATE_SCRIPT = WEB_DIR / "scripts" / "validate-gltf.mjs"

_DTYPES = {5126: np.float32, 5121: np.uint8, 5123: np.uint16, 5125: np.uint32}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


class Glb:
    """A parsed GLB: `doc` (the JSON) and `accessor(i)` as numpy arrays."""

    def __init__(self, data: bytes) -> None:
        magic, version, length = struct.unpack_from("<4sII", data, 0)
        assert magic == b"glTF" and version == 2 and length == len(data)
        json_len, kind = struct.unpack_from("<I4s", data, 12)
        assert kind == b"JSON"
        self.doc = json.loads(data[20 : 20 + json_len])
        self.bin = b""
        pos = 20 + json_len
        if pos < len(data):
            bin_len, kind = struct.unpack_from("<I4s", data, pos)
            assert kind == b"BIN\0"
            self.bin = data[pos + 8 : pos + 8 + bin_len]

    def accessor(self, i: int) -> np.ndarray:
        acc = self.doc["accessors"][i]
        view = self.doc["bufferViews"][acc["bufferView"]]
        width = _WIDTH[acc["type"]]
        dtype = _DTYPES[acc["componentType"]]
        start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
        arr = np.frombuffer(self.bin, dtype=dtype, count=acc["count"] * width, offset=start)
        arr = arr.reshape(acc["count"], width) if width > 1 else arr
        if acc["type"] == "MAT4":  # column-major -> row-major (n, 4, 4)
            arr = arr.reshape(-1, 4, 4).transpose(0, 2, 1)
        return np.array(arr)

    def node_index(self, name: str) -> int:
        return next(i for i, n in enumerate(self.doc["nodes"]) if n.get("name") == name)

    # --- animation and skinning
    def pose_at_key(self, key: int) -> tuple[np.ndarray, np.ndarray]:
        """Every node's (translation, rotation XYZW) at animation key `key` of animation 0."""
        nodes = self.doc["nodes"]
        trans = np.array([n.get("translation", [0.0, 0.0, 0.0]) for n in nodes], dtype=np.float64)
        rot = np.array([n.get("rotation", [0.0, 0.0, 0.0, 1.0]) for n in nodes], dtype=np.float64)
        anim = self.doc["animations"][0]
        for ch in anim["channels"]:
            sampler = anim["samplers"][ch["sampler"]]
            out = self.accessor(sampler["output"])
            target = trans if ch["target"]["path"] == "translation" else rot
            target[ch["target"]["node"]] = out[key]
        return trans, rot

    def global_matrices(self, key: int) -> np.ndarray:
        """(N, 4, 4) world matrices of all nodes at animation key `key`."""
        trans, rot = self.pose_at_key(key)
        nodes = self.doc["nodes"]
        local = np.tile(np.eye(4), (len(nodes), 1, 1))
        local[:, :3, :3] = quat_to_matrix(rot)
        local[:, :3, 3] = trans
        out = np.zeros_like(local)
        parent = {c: i for i, n in enumerate(nodes) for c in n.get("children", [])}

        def world(i: int) -> np.ndarray:
            if not out[i].any():
                out[i] = local[i] if i not in parent else world(parent[i]) @ local[i]
            return out[i]

        for i in range(len(nodes)):
            world(i)
        return out

    def skinned_vertices(self, mesh_node: str, key: int) -> np.ndarray:
        """(V, 3) vertices of a skinned mesh node at animation key `key`, skinned as glTF
        specifies: sum_k w_k (G_joint_k @ IBM_joint_k) v."""
        node = self.doc["nodes"][self.node_index(mesh_node)]
        skin = self.doc["skins"][node["skin"]]
        prim = self.doc["meshes"][node["mesh"]]["primitives"][0]
        v = self.accessor(prim["attributes"]["POSITION"]).astype(np.float64)
        joints = self.accessor(prim["attributes"]["JOINTS_0"]).astype(np.int64)
        weights = self.accessor(prim["attributes"]["WEIGHTS_0"]).astype(np.float64)
        ibm = self.accessor(skin["inverseBindMatrices"]).astype(np.float64)
        glob = self.global_matrices(key)
        mats = glob[np.asarray(skin["joints"])] @ ibm  # (J, 4, 4)
        vh = np.concatenate([v, np.ones((len(v), 1))], axis=1)
        blended = np.einsum("vk,vkab->vab", weights, mats[joints])
        return np.einsum("vab,vb->va", blended, vh)[:, :3]


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4) XYZW -> (..., 3, 3)."""
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            1 - 2 * (y * y + z * z),
            2 * (x * y - z * w),
            2 * (x * z + y * w),
            2 * (x * y + z * w),
            1 - 2 * (x * x + z * z),
            2 * (y * z - x * w),
            2 * (x * z - y * w),
            2 * (y * z + x * w),
            1 - 2 * (x * x + y * y),
        ],
        axis=-1,
    ).reshape(*q.shape[:-1], 3, 3)


# ----------------------------------------------------------------------------- node tools


@lru_cache(maxsize=1)
def node_tools() -> str | None:
    """Why node tools are unusable (None when usable). Installs the web client's npm packages
    (`npm ci`) when node and npm exist but they are missing."""
    if shutil.which("node") is None:
        return "node is not installed"
    if not (WEB_DIR / "node_modules" / "gltf-validator").exists():
        if shutil.which("npm") is None:
            return "npm is not installed"
        proc = subprocess.run(
            ["npm", "ci", "--no-audit", "--no-fund"],
            cwd=WEB_DIR,
            capture_output=True,
            text=True,
            timeout=600,
        )
        if proc.returncode != 0:
            raise RuntimeError(f"npm ci failed in {WEB_DIR}:\n{proc.stdout}\n{proc.stderr}")
    return None


def require_node_tools() -> None:
    reason = node_tools()
    if reason:
        pytest.skip(reason)


def validate(*paths: Path) -> list[dict]:
    """Run the glTF-Validator on files; one report dict per file (errors, warnings, messages)."""
    require_node_tools()
    proc = subprocess.run(
        ["node", str(VALIDATE_SCRIPT), *map(str, paths)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    if proc.returncode not in (0, 1) or not proc.stdout.strip():
        raise RuntimeError(f"validator failed ({proc.returncode}): {proc.stderr}")
    return [json.loads(line) for line in proc.stdout.splitlines() if line.strip()]


def assert_valid(*paths: Path) -> list[dict]:
    reports = validate(*paths)
    for r in reports:
        problems = [m for m in r["messages"] if m["severity"] <= 1]
        assert r["errors"] == 0 and r["warnings"] == 0, f"{r['file']}: {problems}"
    return reports
