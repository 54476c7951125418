"""Scene ingest: an uploaded file (OBJ, PLY, STL, GLB, glTF, or a zip of them) -> one canonical,
validated triangle mesh in meters, +Y up, and its content address.

Steps: size / format checks, safe zip extraction (member count, expanded size counted while
streaming, so lying headers do not help a zip bomb), trimesh load with materials skipped, the
files a glTF references (its `buffers[].uri`) found among the files given (see `_SideFiles`: by
relative path, else by base name, never outside their folder; a missing buffer is
`MissingFile`, a missing texture is no matter since materials are skipped), the
scene graph flattened with its node transforms, Z-up rotated to +Y up, unit scale applied, then
canonicalization: vertices snapped to a `weld_tolerance_m` grid and merged (weld), degenerate and
duplicate faces dropped, vertices sorted and faces rotated / sorted. The content address is the
sha256 of that canonical geometry plus the build fingerprint of the config and the processing
version, so the same geometry uploaded again, in whatever format stores the same float32
coordinates, is a cache hit.
"""

import hashlib
import json
import logging
import os
import shutil
import tempfile
import zipfile
from pathlib import Path, PurePosixPath
from urllib.parse import unquote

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
from models.scene.formats import MESH_FORMATS, SIDE_FORMATS, SUPPORTED, SceneMesh

log = logging.getLogger(__name__)

_SKIP_MATERIALS = {"obj", "glb", "gltf"}
_Z_UP_TO_Y_UP = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])  # (x, y, z) -> (x, z, -y)


class MissingFile(Unreadable):
    """A glTF references a buffer that is not among the files given (code `unreadable`);
    `extra["missing"]` names them."""


def ingest(
    paths: Path | list[Path], config: SceneConfig, up_axis: str = "y", scale: float = 1.0
) -> SceneMesh:
    """Load, validate and canonicalize one scene from one or more files (merged into one scene).

    Every mesh file (or zip) of `paths` is part of the scene; the other paths (`SIDE_FORMATS`:
    a glTF's .bin buffers and textures) are the files the meshes may reference.

    Raises a `SceneError` subclass with a code and a human detail for every refusal.
    """
    paths = [Path(p) for p in ([paths] if isinstance(paths, str | Path) else paths)]
    if up_axis not in ("y", "z"):
        raise InvalidParameter(f"up_axis must be 'y' or 'z', not {up_axis!r}")
    if not (np.isfinite(scale) and scale > 0):
        raise InvalidParameter(f"scale must be a positive finite number, not {scale!r}")
    if not paths:
        raise InvalidParameter("no file given")

    meshes, side = _split(paths, config)
    root = Path(os.path.commonpath([p.resolve().parent for p in (*meshes, *side)]))
    chunks: list[tuple[np.ndarray, np.ndarray]] = []
    formats: list[str] = []
    for path in meshes:
        for fmt, mesh_path, files in _mesh_files(path, config, formats, root, side):
            chunks.extend(_load_triangles(mesh_path, fmt, files))
    raw_faces = sum(len(f) for _, f in chunks)
    names = ", ".join(p.name for p in meshes)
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
        "files": [p.name for p in paths],
        "formats": formats,
        "raw_triangles": raw_faces,
        "triangles": len(faces),
        "vertices": len(verts),
        "up_axis": up_axis,
        "scale": scale,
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
def _split(paths: list[Path], config: SceneConfig) -> tuple[list[Path], list[Path]]:
    """(mesh files and zips, side files) of `paths`, after format and size checks."""
    meshes, side = [], []
    for path in paths:
        if not path.is_file():
            raise Unreadable(f"{path.name}: no such file")
        suffix = path.suffix.lower()
        if suffix not in SUPPORTED and suffix not in SIDE_FORMATS:
            raise UnsupportedFormat(
                f"{path.name}: unsupported format {suffix or '(none)'}; supported: "
                f"{', '.join(SUPPORTED)} (a glTF's .bin / textures with it, or all in a .zip)"
            )
        size = path.stat().st_size
        if size > config.max_file_bytes:
            raise FileTooLarge(
                f"{path.name} is {size:,} bytes; the limit is {config.max_file_bytes:,}"
            )
        (meshes if suffix in SUPPORTED else side).append(path)
    if not meshes:
        raise EmptyScene(
            f"no mesh file among {', '.join(p.name for p in paths)} (one of {', '.join(SUPPORTED)})"
        )
    return meshes, side


def _mesh_files(path: Path, config: SceneConfig, formats: list[str], root: Path, side: list[Path]):
    """Yield (format, path, side files) for one mesh file or zip; a zip is extracted to a
    temporary folder first and every mesh file in it is part of the scene (the folder lives until
    the caller is done), its other members the files they may reference."""
    suffix = path.suffix.lower()
    if path.stat().st_size == 0:
        raise EmptyScene(f"{path.name} is an empty file")
    if suffix != ".zip":
        formats.append(MESH_FORMATS[suffix])
        yield MESH_FORMATS[suffix], path, _SideFiles(root, side)
        return
    tmp = Path(tempfile.mkdtemp(prefix="goalmotion-zip-"))
    try:
        members = _extract_zip(path, tmp, config)
        found = [m for m in members if m.suffix.lower() in MESH_FORMATS]
        if not found:
            raise EmptyScene(f"{path.name} holds no mesh file ({', '.join(MESH_FORMATS)})")
        files = _SideFiles(tmp.resolve(), members)
        for m in found:
            formats.append(f"zip:{MESH_FORMATS[m.suffix.lower()]}")
            yield MESH_FORMATS[m.suffix.lower()], m, files
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


class _SideFiles(trimesh.resolvers.Resolver):
    """The trimesh resolver of a mesh's referenced files: a name is looked up relative to the
    referencing file (URL-decoded or not) but only inside `root` (the upload folder, the
    extracted zip), else by its base name among `pool` (an upload's parts may carry only base
    names: `textures/wood.jpg` is found as `wood.jpg`)."""

    def __init__(self, root: Path, pool: list[Path], base: Path | None = None) -> None:
        self.root = root.resolve()
        self.pool = sorted(p.resolve() for p in pool)
        self.base = base

    def at(self, base: Path) -> "_SideFiles":
        return _SideFiles(self.root, self.pool, base.resolve())

    def find(self, name: str) -> Path | None:
        name = name.strip()
        for cand in dict.fromkeys((name, unquote(name))):
            try:
                path = ((self.base or self.root) / cand.lstrip("/")).resolve()
                if path.is_relative_to(self.root) and path.is_file():
                    return path
            except (OSError, ValueError):  # a NUL byte, a name too long: not a file here
                continue
        for cand in dict.fromkeys((name, unquote(name))):
            base = PurePosixPath(cand.replace("\\", "/")).name
            hits = [p for p in self.pool if p.name == base]
            if hits:
                return hits[0]
        return None

    def get(self, key: str) -> bytes:
        path = self.find(key)
        if path is None:
            raise FileNotFoundError(key)
        return path.read_bytes()

    def keys(self):
        return [
            p.relative_to(self.root).as_posix() for p in self.pool if p.is_relative_to(self.root)
        ]

    def namespaced(self, namespace: str) -> "_SideFiles":
        return self.at((self.base or self.root) / namespace)

    def write(self, name: str, data) -> None:
        raise NotImplementedError("ingest reads only")


def _check_references(path: Path, files: _SideFiles) -> None:
    """Refuse a glTF whose buffers are not among the files (textures may be missing: materials
    are skipped); a file that is not JSON is left to trimesh to refuse."""
    try:
        doc = json.loads(path.read_bytes())
    except (ValueError, OSError):
        return
    buffers = doc.get("buffers") if isinstance(doc, dict) else None
    missing = []
    for buf in buffers if isinstance(buffers, list) else []:
        uri = buf.get("uri") if isinstance(buf, dict) else None
        if isinstance(uri, str) and not uri.startswith("data:") and files.find(uri) is None:
            missing.append(uri)
    if missing:
        missing = [m[:200] for m in dict.fromkeys(missing)][:20]
        many = len(missing) > 1
        raise MissingFile(
            f"{path.name} needs {', '.join(missing)} (its binary buffer{'s' if many else ''}), "
            f"which {'are' if many else 'is'} not among the files given",
            missing=missing,
        )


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


def _load_triangles(
    path: Path, fmt: str, files: _SideFiles | None = None
) -> list[tuple[np.ndarray, np.ndarray]]:
    """trimesh load, scene graph flattened with node transforms; returns (vertices, faces)."""
    files = (files or _SideFiles(path.parent, [])).at(path.parent)
    if fmt == "gltf":
        _check_references(path, files)
    kwargs = {"skip_materials": True} if fmt in _SKIP_MATERIALS else {}
    try:
        loaded = trimesh.load(
            path, file_type=fmt, force="scene", process=False, resolver=files, **kwargs
        )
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
