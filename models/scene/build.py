"""The once-per-scene computation: canonical mesh -> part classes, floor, SDF grid, accuracy
figures and the BPS basis, as named arrays plus JSON metadata (what the cache stores)."""

import time
from dataclasses import dataclass

import numpy as np

from models.scene.bps import bps_basis
from models.scene.config import PROCESSING_VERSION, SceneConfig
from models.scene.formats import SceneMesh
from models.scene.parts import classify_parts
from models.scene.sdf import SignedDistance, accuracy, build_sdf, grid_spec
from models.scene.walkable import detect_floor


@dataclass
class SceneData:
    arrays: dict[str, np.ndarray]
    meta: dict


def build_scene(mesh: SceneMesh, config: SceneConfig, with_accuracy: bool = True) -> SceneData:
    """Everything a job needs from a scene, computed once; timings are reported in `meta`."""
    t0 = time.perf_counter()
    timings: dict[str, float] = {}

    def lap(name: str, since: float) -> float:
        now = time.perf_counter()
        timings[name] = round(now - since, 4)
        return now

    parts = classify_parts(mesh.vertices, mesh.faces, config)
    t = lap("parts_s", t0)
    floor = detect_floor(mesh.vertices, parts, config)
    spec, coarsened = grid_spec(mesh.vertices, floor, config)
    sd = SignedDistance(mesh.vertices, parts, floor, config, voxel=spec.voxel)
    grid = build_sdf(sd, spec, config)
    t = lap("sdf_s", t)
    acc = accuracy(grid, sd, config) if with_accuracy else {}
    t = lap("accuracy_s", t)
    basis = bps_basis(config.bps_points, config.bps_radius_m, config.bps_seed)
    grid.values = grid.values.astype(np.float16)
    lap("total_s", t0)
    meta = {
        "key": mesh.key,
        "processing_version": PROCESSING_VERSION,
        "config_fingerprint": config.fingerprint(),
        "source": mesh.source,
        "triangles": len(mesh.faces),
        "bounds": mesh.bounds.tolist(),
        "parts": parts.counts(),
        "floor": {"y": floor.y, "kind": floor.kind, "coverage": floor.coverage},
        "grid": {
            "origin": list(spec.origin),
            "voxel": spec.voxel,
            "shape": list(spec.shape),
            "voxel_requested": config.voxel_size_m,
            "voxel_coarsened": coarsened,
        },
        "accuracy": acc,
        "timings": timings,
    }
    arrays = {
        "sdf": grid.values,
        "vertices": mesh.vertices.astype(np.float32),
        "faces": parts.faces.astype(np.int32),
        "face_kind": parts.face_kind().astype(np.uint8),
        "bps_basis": basis,
    }
    return SceneData(arrays=arrays, meta=meta)
