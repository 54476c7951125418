"""Scene ingest: an uploaded file (OBJ, PLY, STL, GLB, glTF, or a zip of them) -> one canonical,
validated triangle mesh in meters, +Y up, and its content address.

Steps: size / format checks, safe zip extraction (member count, expanded size counted while
streaming, so lying headers do not help a zip bomb), trimesh load with materials skipped, the
scene graph flattened with its node transforms, Z-up rotated to +Y up, unit scale applied, then
canonicalization: vertices snapped to a `weld_tolerance_m` grid and merged (weld), degenerate and
duplicate faces dropped, vertices sorted and faces rotated / sorted. The content address is the
sha256 of that canonical geometry plus the build fingerprint of the config and the processing
version, so the same geometry uploaded again, in whatever format stores the same float32
coordinates, is a cache hit.
"""

import hashlib
import logging
import shutil
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

import numpy as np
import trimesh

from models.scene.config import PROCESSING_VERSION, SceneConfig
from models.scene.errors import (
    ArchiveTooLarge,
    EmptyScene,
    FileTooLarge,
    InvalidArchive,
    InvalidParameter,
    NonFinite,
    TooLarge,
    TooManyTriangles,
    TooSmall,
    Unreadable,
    UnsupportedFormat,
)

log = logging.getLogger(__name__)

MESH_FORMATS = {".obj": "obj", ".ply": "ply", ".stl": "stl", ".glb": "glb", ".gltf": "gltf"}
SUPPORTED = (*MESH_FORMATS, ".zip")
_SKIP_MATERIALS = {"obj", "glb", "gltf"}
_Z_UP_TO_Y_UP = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])  # (x, y, z) -> (x, z, -y)


@dataclass(frozen=True)
class SceneMesh:
    """Canonical scene geometry: float64 vertices [V, 3] (m, +Y up), int64 faces [F, 3]."""

    vertices: np.ndarray
    faces: np.ndarray
    key: str
    source: dict = field(default_factory=dict)

    @property
    def bounds(self) -> np.ndarray:
        return np.stack([self.vertices.min(0), self.vertices.max(0)])


def ingest(
    paths: Path | list[Path], config: SceneConfig, up_axis: str = "y", scale: float = 1.0
) -> SceneMesh:
    """Load, validate and canonicalize one scene from one or more files (merged into one scene).

    Raises a `SceneError` subclass with a code and a human detail for every refusal.
    """
    paths = [Path(p) for p in ([paths] if isinstance(paths, str | Path) else paths)]
    if up_axis not in ("y", "z"):
        raise InvalidParameter(f"up_axis must be 'y' or 'z', not {up_axis!r}")
    if not (np.isfinite(scale) and scale > 0):
        raise InvalidParameter(f"scale must be a positive finite number, not {scale!r}")
    if not paths:
        raise InvalidParameter("no file given")

    chunks: list[tuple[np.ndarray, np.ndarray]] = []
    formats: list[str] = []
    for path in paths:
        for fmt, mesh_path in _mesh_files(path, config, formats):
            chunks.extend(_load_triangles(mesh_path, fmt))
    raw_faces = sum(len(f) for _, f in chunks)
    names = ", ".join(p.name for p in paths)
    if raw_faces == 0:
        raise EmptyScene(f"{names} holds no triangles (empty file, or only points / lines)")
    if raw_faces > config.max_triangles:
        raise TooManyTriangles(
            f"{names} has {raw_faces:,} triangles; the limit is {config.max_triangles:,}"
        )
    vertices, faces = _concatenate(chunks)
    bad = ~np.isfinite(vertices).all(axis=1)
    if bad.any():
        raise NonFinite(f"{int(bad.sum()):,} vertices of {names} are NaN or infinite")
    if up_axis == "z":
        vertices = vertices @ _Z_UP_TO_Y_UP.T
    vertices = (vertices * scale).astype(np.float32)  # the coordinates the formats store

    keys, faces = canonicalize(vertices, faces, config.weld_tolerance_m)
    if len(faces) == 0:
        raise EmptyScene(f"all {raw_faces:,} triangles of {names} are degenerate")
    verts = keys * config.weld_tolerance_m
    extents = verts.max(0) - verts.min(0)
    if extents.max() > config.max_extent_m:
        raise TooLarge(
            f"scene extents {_fmt(extents)} m exceed {config.max_extent_m:g} m "
            "(wrong unit? pass a scale, e.g. 0.01 for centimeters)"
        )
    if extents.max() < config.min_extent_m:
        raise TooSmall(
            f"scene extents {_fmt(extents)} m are under {config.min_extent_m:g} m "
            "(wrong unit? pass the scale that converts the file's unit to meters)"
        )
    key = content_address(keys, faces, config)
    source = {
        "files": [p.name for p in paths], "formats": formats, "raw_triangles": raw_faces,
        "triangles": len(faces), "vertices": len(verts), "up_axis": up_axis, "scale": scale,
    }
    return SceneMesh(vertices=verts, faces=faces, key=key, source=source)


def canonicalize(vertices: np.ndarray, faces: np.ndarray, tol: float) -> tuple[np.ndarray, ...]:
    """Weld on a `tol` grid and put the mesh in a canonical order.

    Returns integer vertex keys [V, 3] (position / tol, sorted lexicographically, unreferenced
    ones dropped) and faces [F, 3] (each rotated so its smallest index leads, which keeps the
    orientation; rows sorted; duplicates and zero-area faces dropped; the area test is exact in
    integer arithmetic).
    """
    q = np.round(vertices.astype(np.float64) / tol).astype(np.int64)
    keys, inverse = np.unique(q, axis=0, return_inverse=True)
    f = inverse.reshape(-1)[faces]
    cross = np.cross(keys[f[:, 1]] - keys[f[:, 0]], keys[f[:, 2]] - keys[f[:, 0]])
    f = f[np.any(cross != 0, axis=1)]
    lead = np.argmin(f, axis=1)
    f = f[np.arange(len(f))[:, None], (lead[:, None] + np.arange(3)) % 3]
    f = np.unique(f, axis=0)
    used, remap = np.unique(f, return_inverse=True)
    return keys[used], remap.reshape(-1, 3).astype(np.int64)


def content_address(keys: np.ndarray, faces: np.ndarray, config: SceneConfig) -> str:
    """sha256 over the processing version, the build fingerprint and the canonical geometry."""
    h = hashlib.sha256()
    h.update(f"goalmotion-scene|{PROCESSING_VERSION}|{config.fingerprint()}|".encode())
    h.update(np.ascontiguousarray(keys, dtype="<i8").tobytes())
    h.update(b"|")
    h.update(np.ascontiguousarray(faces, dtype="<i8").tobytes())
    return h.hexdigest()


# ---------------------------------------------------------------------------------- loading
def _mesh_files(path: Path, config: SceneConfig, formats: list[str]):
    """Yield (format, path) for one upload; a zip is extracted to a temporary folder first and
    every mesh file in it is part of the scene (the folder lives until the caller is done)."""
    if not path.is_file():
        raise Unreadable(f"{path.name}: no such file")
    suffix = path.suffix.lower()
    if suffix not in SUPPORTED:
        raise UnsupportedFormat(
            f"{path.name}: unsupported format {suffix or '(none)'}; "
            f"supported: {', '.join(SUPPORTED)} (glTF with its .bin / textures as a .zip)"
        )
    size = path.stat().st_size
    if size > config.max_file_bytes:
        raise FileTooLarge(f"{path.name} is {size:,} bytes; the limit is {config.max_file_bytes:,}")
    if size == 0:
        raise EmptyScene(f"{path.name} is an empty file")
    if suffix != ".zip":
        formats.append(MESH_FORMATS[suffix])
        yield MESH_FORMATS[suffix], path
        return
    tmp = Path(tempfile.mkdtemp(prefix="goalmotion-zip-"))
    try:
        members = _extract_zip(path, tmp, config)
        found = [m for m in members if m.suffix.lower() in MESH_FORMATS]
        if not found:
            raise EmptyScene(f"{path.name} holds no mesh file ({', '.join(MESH_FORMATS)})")
        for m in found:
            formats.append(f"zip:{MESH_FORMATS[m.suffix.lower()]}")
            yield MESH_FORMATS[m.suffix.lower()], m
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _extract_zip(path: Path, dest: Path, config: SceneConfig) -> list[Path]:
    """Extract with limits: member count, declared and actually written bytes, safe names."""
    try:
        zf = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError) as exc:
        raise InvalidArchive(f"{path.name} is not a readable zip archive ({exc})") from None
    with zf:
        infos = [i for i in zf.infolist() if not i.is_dir()]
        if len(infos) > config.max_archive_members:
            raise ArchiveTooLarge(
                f"{path.name} holds {len(infos):,} files; the limit is "
                f"{config.max_archive_members:,}"
            )
        declared = sum(i.file_size for i in infos)
        if declared > config.max_archive_bytes:
            raise ArchiveTooLarge(
                f"{path.name} expands to {declared:,} bytes; the limit is "
                f"{config.max_archive_bytes:,}"
            )
        written, out = 0, []
        for info in infos:
            name = PurePosixPath(info.filename)
            if name.is_absolute() or ".." in name.parts or info.flag_bits & 0x1:
                raise InvalidArchive(
                    f"{path.name}: member {info.filename!r} is encrypted or escapes the archive"
                )
            target = dest.joinpath(*name.parts)
            target.parent.mkdir(parents=True, exist_ok=True)
            try:
                with zf.open(info) as src, target.open("wb") as dst:
                    while block := src.read(1 << 20):
                        written += len(block)
                        if written > config.max_archive_bytes:
                            raise ArchiveTooLarge(
                                f"{path.name} expands past {config.max_archive_bytes:,} bytes"
                            )
                        dst.write(block)
            except (zipfile.BadZipFile, OSError, EOFError) as exc:
                raise InvalidArchive(
                    f"{path.name}: cannot extract {info.filename!r} ({exc})"
                ) from None
            out.append(target)
    return out


def _load_triangles(path: Path, fmt: str) -> list[tuple[np.ndarray, np.ndarray]]:
    """trimesh load, scene graph flattened with node transforms; returns (vertices, faces)."""
    kwargs = {"skip_materials": True} if fmt in _SKIP_MATERIALS else {}
    try:
        loaded = trimesh.load(path, file_type=fmt, force="scene", process=False, **kwargs)
    except Exception as exc:  # trimesh raises anything from KeyError to struct.error
        message = str(exc).splitlines()[0][:200] if str(exc) else type(exc).__name__
        raise Unreadable(f"could not read {path.name} as {fmt.upper()}: {message}") from None
    out = []
    for node in loaded.graph.nodes_geometry:
        transform, name = loaded.graph[node]
        geom = loaded.geometry.get(name)
        if not isinstance(geom, trimesh.Trimesh) or len(geom.faces) == 0:
            continue
        v = np.asarray(geom.vertices, dtype=np.float64)
        v = v @ transform[:3, :3].T + transform[:3, 3]
        f = np.asarray(geom.faces, dtype=np.int64)
        if np.linalg.det(transform[:3, :3]) < 0:  # mirroring node: keep outward orientation
            f = f[:, ::-1]
        out.append((v, f))
    return out


def _concatenate(chunks: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    offsets = np.cumsum([0] + [len(v) for v, _ in chunks[:-1]])
    vertices = np.concatenate([v for v, _ in chunks])
    faces = np.concatenate([f + o for (_, f), o in zip(chunks, offsets, strict=True)])
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise Unreadable("face indices point outside the vertex list")
    return vertices, faces


def _fmt(extents: np.ndarray) -> str:
    return " x ".join(f"{e:.3g}" for e in extents)
