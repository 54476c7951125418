"""A picture of Stage 1 episodes: clutter boxes (top view and side view), the captured
right-wrist and pelvis paths, the suggestive path and a guided Stage 1 sample."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _box_corners_xz(box: np.ndarray) -> np.ndarray:
    cx, _, cz, hx, _, hz, yaw = box
    c, s = np.cos(yaw), np.sin(yaw)
    pts = np.array([[-hx, -hz], [hx, -hz], [hx, hz], [-hx, hz], [-hx, -hz]])
    return np.stack([c * pts[:, 0] + s * pts[:, 1] + cx, -s * pts[:, 0] + c * pts[:, 1] + cz], 1)


def plot_episodes(panels: list[dict], path: Path) -> Path:
    """panels: [{"title", "boxes" (M, 7), "captured" {joint: (N, 3)}, "path" (N, 3),
    "sample" {joint: (N, 3)}, "goal" (3,)}] -> one column per panel, top and side views."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(
        2, len(panels), figsize=(4.2 * len(panels), 7.5), dpi=110, squeeze=False
    )
    for k, p in enumerate(panels):
        top, side = axes[0, k], axes[1, k]
        for b in p["boxes"]:
            xz = _box_corners_xz(b)
            top.fill(xz[:, 0], xz[:, 1], color="0.75", ec="0.4", lw=0.6)
            y0, y1 = b[1] - b[4], b[1] + b[4]
            zs = xz[:, 1]
            side.fill(
                [zs.min(), zs.max(), zs.max(), zs.min()],
                [y0, y0, y1, y1],
                color="0.8",
                ec="0.5",
                lw=0.5,
                alpha=0.6,
            )
        styles = {"captured": ("k", "-"), "sample": ("tab:red", "-")}
        for key, (col, ls) in styles.items():
            for j, traj in p.get(key, {}).items():
                a = 1.0 if j == "right_wrist" else 0.45
                top.plot(
                    traj[:, 0], traj[:, 2], color=col, ls=ls, lw=1.4, alpha=a, label=f"{key} {j}"
                )
                side.plot(traj[:, 2], traj[:, 1], color=col, ls=ls, lw=1.4, alpha=a)
        if p.get("path") is not None:
            top.plot(
                p["path"][:, 0],
                p["path"][:, 2],
                color="tab:blue",
                ls="--",
                lw=1.2,
                label="suggestive path (A*)",
            )
            side.plot(p["path"][:, 2], p["path"][:, 1], color="tab:blue", ls="--", lw=1.2)
        g = p["goal"]
        top.plot(g[0], g[2], "*", color="gold", ms=14, mec="k", label="goal")
        side.plot(g[2], g[1], "*", color="gold", ms=14, mec="k")
        top.set_title(p["title"], fontsize=9)
        top.set_aspect("equal")
        side.set_aspect("equal")
        top.set_xlabel("x (m)")
        top.set_ylabel("z (m), start faces +z")
        side.set_xlabel("z (m)")
        side.set_ylabel("y (m)")
        side.set_ylim(0, 2.2)
        for ax in (top, side):
            ax.grid(alpha=0.25)
        if k == 0:
            top.legend(fontsize=6, loc="lower left")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path
