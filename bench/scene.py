"""Scene benchmark over the real meshes in shared/data/scenes (a script, not a timed test).

Per mesh: triangles, cold ingest seconds (parse + build + write + load, empty cache), cache-hit
seconds (`SceneCache.load` by key, median of 5), grid shape and voxel, SDF error figures,
floor, walkable fraction, an A* end-effector path between far-apart free points at hand height
(first call, so it includes labelling free space), a root path, BPS feature time, and 100k SDF
queries with gradient. Refused meshes are listed with their error code and detail. Writes one
inspection PNG per mesh to `artifacts_dir/scenes/`.
"""

import statistics
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from scipy import ndimage

from bench.scene_render import render_scene_png
from models.scene.cache import SceneCache
from models.scene.config import SceneConfig
from models.scene.errors import SceneError
from models.scene.scene import Scene


@dataclass(frozen=True)
class BenchMesh:
    name: str
    files: tuple[str, ...]
    up_axis: str = "y"


MESHES = (
    BenchMesh(
        "drake_furnished_living_room",
        ("drake_furnished_living_room_composite/furnished_living_room_geometry_yup.glb",),
    ),
    BenchMesh(
        "drake_living_room_shell",
        ("drake_living_room_shell/living_room.gltf", "drake_living_room_shell/curtain_open.gltf"),
    ),
    BenchMesh("polyhaven_sofa_03", ("polyhaven_sofa_03/sofa_03_1k.gltf",)),
    BenchMesh("polyhaven_wooden_table_02", ("polyhaven_wooden_table_02/wooden_table_02_1k.gltf",)),
    BenchMesh(
        "polyhaven_wooden_bookshelf_worn",
        ("polyhaven_wooden_bookshelf_worn/wooden_bookshelf_worn_1k.gltf",),
    ),
    BenchMesh(
        "polyhaven_painted_wooden_cabinet",
        ("polyhaven_painted_wooden_cabinet/painted_wooden_cabinet_1k.gltf",),
    ),
    BenchMesh(
        "polyhaven_painted_wooden_cabinet_02",
        ("polyhaven_painted_wooden_cabinet_02/painted_wooden_cabinet_02_1k.gltf",),
    ),
    BenchMesh(
        "polyhaven_painted_wooden_stool",
        ("polyhaven_painted_wooden_stool/painted_wooden_stool_1k.gltf",),
    ),
    BenchMesh("adept_kitchen", ("adept_kitchen/adept_kitchen_assembled_visual_yup.glb",)),
    BenchMesh("habitat_fridge", ("habitat_fridge/fridge_assembled_closed_yup.glb",)),
    BenchMesh("habitat_chair", ("habitat_chair/chair.glb",)),
    BenchMesh("habitat_simple_room", ("habitat_simple_room/simple_room.glb",), up_axis="z"),
    BenchMesh("recast_nav_test", ("recast_nav_test/nav_test.obj",)),
    BenchMesh("recast_dungeon", ("recast_dungeon/dungeon.obj",)),
)

TARGETS = {
    "furnished_room_ingest_s": 10.0,
    "cache_hit_s": 0.050,
    "astar_6m_s": 0.200,
    "sdf_100k_grad_s": 0.020,
}


def _median_time(fn: Callable[[], object], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def sdf_query_seconds(scene: Scene, n: int = 100_000, repeat: int = 20) -> float:
    """Median seconds of one batched query with gradient over n points in the grid box."""
    lo, hi = np.asarray(scene.spec.origin), scene.spec.upper
    gen = torch.Generator().manual_seed(0)
    pts = (torch.rand(n, 3, generator=gen) * torch.tensor(hi - lo) + torch.tensor(lo)).float()
    pts.requires_grad_(True)

    def once() -> None:
        pts.grad = None
        scene.sdf(pts).sum().backward()

    once()
    return _median_time(once, repeat)


def far_apart_pair(scene: Scene) -> tuple[np.ndarray, np.ndarray] | None:
    """Two walkable floor points far apart in the largest walkable region (or None)."""
    walk = scene.walkable()
    labels, n = ndimage.label(walk.walkable, structure=np.ones((3, 3)))
    if n == 0:
        return None
    biggest = np.argmax(np.bincount(labels.reshape(-1))[1:]) + 1
    cells = np.argwhere(labels == biggest)
    xz = np.stack([walk.xs[cells[:, 0]], walk.zs[cells[:, 1]]], axis=1)
    a = xz[np.argmax(np.linalg.norm(xz - xz.mean(0), axis=1))]
    b = xz[np.argmax(np.linalg.norm(xz - a, axis=1))]
    y = scene.floor.y
    return np.array([a[0], y, a[1]]), np.array([b[0], y, b[1]])


def bench_mesh(item: BenchMesh, scenes_dir: Path, config: SceneConfig, png_dir: Path | None):
    paths = [scenes_dir / f for f in item.files]
    row: dict = {"name": item.name, "files": list(item.files)}
    with tempfile.TemporaryDirectory(prefix="goalmotion-bench-") as tmp:
        cache = SceneCache.local(Path(tmp), config)
        try:
            t = time.perf_counter()
            scene, _ = cache.get_or_build(paths, up_axis=item.up_axis)
            row["ingest_s"] = time.perf_counter() - t
        except SceneError as exc:
            row.update(refused=True, error=exc.to_dict())
            return row
        row["cache_hit_s"] = _median_time(lambda: cache.load(scene.key), 5)
        t = time.perf_counter()
        scene, hit = cache.get_or_build(paths, up_axis=item.up_axis)
        row["cache_hit_with_parse_s"] = time.perf_counter() - t
        row["second_call_hit"] = hit
        meta = scene.meta
        row.update(
            refused=False,
            key=scene.key,
            triangles=meta["triangles"],
            grid_shape=meta["grid"]["shape"],
            voxel_m=meta["grid"]["voxel"],
            voxel_coarsened=meta["grid"]["voxel_coarsened"],
            floor=meta["floor"],
            parts=meta["parts"],
            accuracy=meta["accuracy"],
            timings=meta["timings"],
            walkable_fraction=float(scene.walkable().walkable.mean()),
        )
        row["sdf_100k_grad_s"] = sdf_query_seconds(scene)
        route = None
        pair = far_apart_pair(scene)
        if pair is not None:
            a, b = pair
            hand = np.array([0.0, 1.0, 0.0])
            try:
                path = scene.end_effector_path(a + hand, b + hand, 120)
                row["astar"] = {
                    "start": (a + hand).round(2).tolist(),
                    "goal": (b + hand).round(2).tolist(),
                    "straight_m": float(np.linalg.norm(b - a)),
                    "length_m": path.length_m,
                    "seconds": path.seconds,
                    "expanded": path.expanded,
                    "min_clearance_m": path.min_clearance_m,
                }
                t = time.perf_counter()
                scene.bps_features(path.points)
                row["bps_s"] = time.perf_counter() - t
            except SceneError as exc:
                row["astar"] = {"error": exc.to_dict()}
            try:
                root = scene.root_path(a, b, 120)
                route = root.points
                row["root_path"] = {"length_m": root.length_m, "seconds": root.seconds}
            except SceneError as exc:
                row["root_path"] = {"error": exc.to_dict()}
        if png_dir is not None:
            out = render_scene_png(
                scene.grid, scene.walkable(), png_dir / f"{item.name}.png", item.name, route=route
            )
            row["png"] = str(out)
    return row


def run_bench(
    scenes_dir: Path,
    config: SceneConfig,
    png_dir: Path | None,
    only: list[str] | None = None,
    progress: Callable[[str], None] | None = None,
) -> dict:
    rows = []
    for item in MESHES:
        if only and not any(o in item.name for o in only):
            continue
        if progress:
            progress(item.name)
        rows.append(bench_mesh(item, scenes_dir, config, png_dir))
    return {
        "scenes": rows,
        "targets": TARGETS,
        "config": config.model_dump(),
        "torch_threads": torch.get_num_threads(),
    }


def markdown_table(result: dict) -> str:
    head = (
        "| scene | tris | ingest s | hit ms | grid (voxel) | SDF rms / max mm | "
        "A* ms (m) | 100k q+grad ms | floor |"
    )
    lines = [head, "|" + "---|" * 9]
    for r in result["scenes"]:
        if r["refused"]:
            lines.append(f"| {r['name']} | | refused: {r['error']['code']} | | | | | | |")
            continue
        acc, a = r["accuracy"], r.get("astar", {})
        astar = (
            f"{a['seconds'] * 1e3:.0f} ({a['straight_m']:.1f})"
            if "seconds" in a
            else a.get("error", {}).get("reason", "-")
        )
        vox = f"{r['voxel_m'] * 100:.1f} cm" + (" auto" if r["voxel_coarsened"] else "")
        lines.append(
            f"| {r['name']} | {r['triangles']:,} | {r['ingest_s']:.2f} | "
            f"{r['cache_hit_s'] * 1e3:.1f} | {'x'.join(map(str, r['grid_shape']))} ({vox}) | "
            f"{acc['vs_exact_rms_m'] * 1e3:.1f} / {acc['vs_exact_max_m'] * 1e3:.0f} | {astar} | "
            f"{r['sdf_100k_grad_s'] * 1e3:.1f} | {r['floor']['y']:.2f} {r['floor']['kind']} |"
        )
    return "\n".join(lines)
