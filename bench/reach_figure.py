"""A picture of a motion as the user receives it: the skinned body of the motion.glb at a few
moments, drawn over the scene mesh, from the side and from above (flat-shaded triangles,
painter's order; matplotlib, no GPU). Used for the README's living-room reach and for the
real-scene benchmark's failure pictures."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.collections import PolyCollection

from bench.glb_skin import skinned_faces, skinned_vertices

LIGHT = np.array([0.4, 0.8, 0.45]) / np.linalg.norm([0.4, 0.8, 0.45])


def _shade(tri: np.ndarray, base: np.ndarray) -> np.ndarray:
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-12
    lum = 0.45 + 0.55 * np.abs(n @ LIGHT)
    return np.clip(base[None, :3] * lum[:, None], 0, 1)


def _draw(
    ax, tris: np.ndarray, colors: np.ndarray, axes: tuple[int, int], depth: int, sign: float
) -> None:
    order = np.argsort(sign * tris[:, :, depth].mean(1))
    ax.add_collection(
        PolyCollection(
            tris[order][:, :, list(axes)],
            facecolors=colors[order],
            edgecolors="none",
            antialiased=False,
        )
    )


def reach_figure(
    glb: bytes,
    scene_vertices: np.ndarray,
    scene_faces: np.ndarray,
    goal: np.ndarray,
    out: Path,
    moments: int = 5,
    title: str = "",
    crop_m: float = 1.2,
    side_axis: int | None = None,
) -> Path:
    """Side view (along the axis across the motion, or the horizontal axis `side_axis`: 0 = x,
    2 = z, shown against y) and top view of the body at `moments` evenly spaced frames, the
    scene around the motion (`crop_m` margin) and the goal(s) (3,) or (G, 3)."""
    verts = skinned_vertices(glb)
    faces = skinned_faces(glb)
    frames = np.linspace(0, len(verts) - 1, moments).round().astype(int)
    goals = np.atleast_2d(np.asarray(goal, dtype=np.float64))
    lo = np.minimum(verts.min((0, 1)), goals.min(0)) - crop_m
    hi = np.maximum(verts.max((0, 1)), goals.max(0)) + crop_m
    sv = np.asarray(scene_vertices)
    st = sv[np.asarray(scene_faces)]
    keep = ((st.max(1) > lo) & (st.min(1) < hi)).all(1)
    st = st[keep]
    travel = verts[-1, :, [0, 2]].mean(1) - verts[0, :, [0, 2]].mean(1)
    across = 0 if abs(travel[0]) >= abs(travel[1]) else 2  # the side view looks across it
    across = across if side_axis is None else side_axis
    side_axes, side_depth = (across, 1), 2 - across
    cmap = plt.get_cmap("viridis")
    fig, axs = plt.subplots(1, 2, figsize=(12, 5.2), dpi=110)
    for ax, axes, depth, sign in ((axs[0], side_axes, side_depth, -1.0), (axs[1], (0, 2), 1, 1.0)):
        _draw(ax, st, _shade(st, np.array([0.78, 0.76, 0.72])), axes, depth, sign)
        for k, f in enumerate(frames):
            tri = verts[f][faces]
            color = np.array(cmap(0.15 + 0.7 * k / max(1, moments - 1)))
            _draw(ax, tri, _shade(tri, color), axes, depth, sign)
        ax.plot(
            goals[:, axes[0]],
            goals[:, axes[1]],
            linestyle="none",
            marker="*",
            color="crimson",
            markersize=16,
            markeredgecolor="white",
        )
        ax.set_xlim(lo[axes[0]], hi[axes[0]])
        ax.set_ylim(lo[axes[1]], hi[axes[1]]) if axes[1] == 2 else ax.set_ylim(
            min(lo[1], -0.05), hi[1]
        )
        ax.set_aspect("equal")
        ax.set_xlabel("xyz"[axes[0]] + " (m)")
        ax.set_ylabel("xyz"[axes[1]] + " (m)")
    axs[0].axhline(0.0 if lo[1] < 0 else lo[1], color="0.3", lw=0.8)
    axs[0].set_title("side: the body at " + ", ".join(f"{f / 30:.1f}" for f in frames) + " s")
    axs[1].set_title("from above (the goal: red star)")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out
