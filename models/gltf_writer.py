"""A small binary glTF 2.0 (GLB) writer for `models.gltf`: the glTF enum values, `GlbWriter`
(glTF JSON plus one binary buffer, packed into the GLB container by `to_bytes`) and the float32
encodings of unit vectors and skin weights.
"""

from __future__ import annotations

import json
import struct
from typing import Any

import numpy as np

GENERATOR = "goalmotion models.gltf"

# glTF constants
FLOAT, UBYTE, USHORT, UINT = 5126, 5121, 5123, 5125
ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER = 34962, 34963
TRIANGLES, LINE_STRIP = 4, 3
_COMPONENT = {
    np.dtype(np.float32): FLOAT,
    np.dtype(np.uint8): UBYTE,
    np.dtype(np.uint16): USHORT,
    np.dtype(np.uint32): UINT,
}
_TYPE = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4", 16: "MAT4"}


class GlbWriter:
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
        mat = {
            "name": name,
            "pbrMetallicRoughness": {
                "baseColorFactor": [float(c) for c in color],
                "metallicFactor": 0.0,
                "roughnessFactor": roughness,
            },
        }
        if double_sided:
            mat["doubleSided"] = True
        return self._add("materials", mat)

    def mesh(self, name: str, primitive: dict) -> int:
        return self._add("meshes", {"name": name, "primitives": [primitive]})

    def skin(self, item: dict) -> int:
        return self._add("skins", item)

    def animation(self, item: dict) -> int:
        return self._add("animations", item)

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


def unit32(v: np.ndarray) -> np.ndarray:
    """Normalize rows in float64, then cast to float32 (unit to float32 precision)."""
    return (v / np.linalg.norm(v, axis=-1, keepdims=True)).astype(np.float32)


def weights32(w: np.ndarray) -> np.ndarray:
    """Skin weights as float32 rows that sum to 1 in float32 arithmetic (rounding error goes
    to the largest weight)."""
    w32 = (w / w.sum(axis=1, keepdims=True)).astype(np.float32)
    top = np.argmax(w32, axis=1)
    rows = np.arange(len(w32))
    w32[rows, top] = 0.0
    w32[rows, top] = np.float32(1.0) - w32.sum(axis=1, dtype=np.float32)
    return w32
