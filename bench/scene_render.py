"""Inspection PNG of a scene: SDF slices at 1 m and 0.4 m above the floor, a vertical section
through the middle, and the walkable map, seen from above (x to the right, z down the page)."""

from pathlib import Path

import numpy as np
from matplotlib.colors import ListedColormap, TwoSlopeNorm
from matplotlib.figure import Figure

from models.scene.grid import SdfGrid
from models.scene.walkable import WalkableMap


def render_scene_png(
    grid: SdfGrid,
    walk: WalkableMap,
    path: Path,
    title: str,
    heights_m: tuple[float, float] = (1.0, 0.4),
    route: np.ndarray | None = None,
) -> Path:
    """Write the PNG and return its path; `route` [T, 3] is drawn on the walkable map."""
    spec = grid.spec
    lo, hi = np.asarray(spec.origin), spec.upper
    xs, zs = walk.xs, walk.zs
    ys = spec.origin[1] + spec.voxel * np.arange(spec.shape[1])
    norm = TwoSlopeNorm(vmin=-0.3, vcenter=0.0, vmax=1.0)
    fig = Figure(figsize=(13, 11))  # no pyplot: no global backend state
    axes = fig.subplots(2, 2)
    ext_xz = [lo[0], hi[0], hi[2], lo[2]]
    xx, zz = np.meshgrid(xs, zs, indexing="ij")
    for ax, dy in zip(axes[0], heights_m, strict=True):
        y = walk.floor.y + dy
        sl = grid.sample(np.stack([xx, np.full_like(xx, y), zz], -1))
        im = ax.imshow(sl.T, extent=ext_xz, cmap="RdBu", norm=norm)
        ax.contour(xs, zs, sl.T, levels=[0.0], colors="k", linewidths=0.7)
        ax.set_title(f"SDF at y = {y:.2f} m (floor + {dy:g} m); red = inside")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("z (m)")
    zmid = 0.5 * (lo[2] + hi[2])
    xv, yv = np.meshgrid(xs, ys, indexing="ij")
    vert = grid.sample(np.stack([xv, yv, np.full_like(xv, zmid)], -1))
    ax = axes[1, 0]
    ax.imshow(vert.T, extent=[lo[0], hi[0], lo[1], hi[1]], origin="lower", cmap="RdBu", norm=norm)
    ax.contour(xs, ys, vert.T, levels=[0.0], colors="k", linewidths=0.7)
    ax.axhline(walk.floor.y, color="g", lw=0.8, ls="--")
    ax.set_title(f"SDF at z = {zmid:.2f} m (x-y section); green = floor")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    fig.colorbar(im, ax=axes[0, :], shrink=0.8, label="signed distance (m)")
    shown = np.where(walk.walkable, 2, np.where(walk.support, 1, 0))
    ax = axes[1, 1]
    ax.imshow(
        shown.T,
        extent=ext_xz,
        cmap=ListedColormap(["black", "0.6", "#9be39b"]),
        vmin=-0.5,
        vmax=2.5,
    )
    if route is not None:
        ax.plot(route[:, 0], route[:, 2], color="tab:orange", lw=2)
        ax.plot(route[[0, -1], 0], route[[0, -1], 2], "o", color="tab:orange")
    ax.set_title(
        f"walkable (green), r = {walk.radius:.2f} m; grey: floor, blocked; black: no floor\n"
        f"floor y = {walk.floor.y:.2f} m ({walk.floor.kind})"
    )
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    fig.suptitle(f"{title}  voxel {spec.voxel * 100:.1f} cm, grid {tuple(spec.shape)}")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=72)
    return path
