"""The benchmark's gallery: motions of `goalmotion bench paper` drawn by the web viewer.

For every pick the bench kept (per reach set: ours' best successes and worst failures, each
with the non-learned baseline on the same episode), the motion is written as the service writes
it (`models.gltf.motion_to_glb`), the scene as the web client loads it (`scene_to_glb`), and
`clients/web/gallery.html` (the client's own `Viewer`) renders frames in headless Chromium
(`clients/web/scripts/gallery.mjs`). The two methods go side by side into one animated GIF per
episode, captioned with what the bench measured.
"""

from __future__ import annotations

import functools
import json
import pickle
import shutil
import subprocess
import tempfile
import threading
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import quote

import numpy as np
import torch
import trimesh
from PIL import Image, ImageDraw

from models.gltf import motion_to_glb, scene_to_glb
from models.kinematics import fk
from models.rotations import sixd_to_matrix
from models.settings import PROJECT_ROOT

WEB = PROJECT_ROOT / "clients" / "web"
FRAMES = 10
PANEL = (420, 320)


def boxes_mesh(boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and faces of oriented boxes (M, 7) = [cx, cy, cz, hx, hy, hz, yaw]."""
    parts = []
    for cx, cy, cz, hx, hy, hz, yaw in np.asarray(boxes, dtype=np.float64):
        m = trimesh.transformations.rotation_matrix(yaw, [0, 1, 0])
        m[:3, 3] = [cx, cy, cz]
        parts.append(trimesh.creation.box(extents=[2 * hx, 2 * hy, 2 * hz], transform=m))
    mesh = trimesh.util.concatenate(parts)
    return np.asarray(mesh.vertices), np.asarray(mesh.faces)


def _camera(pos: np.ndarray, goal: np.ndarray) -> dict:
    """Seen from the right of the way from the start to the goal, a little behind and above
    (as the web client frames a motion)."""
    pts = np.concatenate([pos.reshape(-1, 3), goal[None]])
    lo, hi = pts.min(0), pts.max(0)
    center = 0.5 * (lo + hi)
    radius = max(1.2, 0.6 * float(np.linalg.norm(hi - lo)))
    way = goal - pos[0, 0]
    way[1] = 0.0
    if np.linalg.norm(way) < 0.2:
        way = np.array([0.0, 0.0, 1.0])
    way /= np.linalg.norm(way)
    up = np.array([0.0, 1.0, 0.0])
    right = np.cross(way, up)
    direction = 0.9 * right - 0.35 * way + 0.45 * up
    return {"center": center, "radius": radius, "dir": direction}


def _caption(img: Image.Image, text: str, ok: bool) -> Image.Image:
    draw = ImageDraw.Draw(img)
    draw.rectangle([0, 0, img.width, 22], fill=(235, 248, 235) if ok else (252, 232, 232))
    draw.text((6, 5), text, fill=(20, 20, 20))
    return img


def _label(p: dict) -> str:
    s = p["score"]
    ok = "success" if s["success"] else "failure"
    return (
        f"{p['method'].split(' (')[0]}: {ok}, goal {100 * s['goal_m']:.0f} cm, "
        f"pen {100 * s['penetration_m']:.1f} cm, skate {100 * s['skating']:.0f} %"
    )


class _Quiet(SimpleHTTPRequestHandler):
    def log_message(self, *args) -> None:
        pass


def render_gallery(
    picks_path: Path,
    out_dir: Path,
    log=print,
    keep: Path | None = None,
    frames: int = FRAMES,
) -> list[Path]:
    """GIFs of the picks in `picks_path` (the bench's gallery.pkl) into `out_dir`."""
    with open(picks_path, "rb") as f:
        picks: list[dict] = pickle.load(f)
    dist = WEB / "dist"
    if not (dist / "gallery.html").exists():
        raise RuntimeError("clients/web/dist/gallery.html missing: run `npm run build` there")
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="gallery-") as tmp:
        root = Path(tmp)
        shutil.copytree(dist, root, dirs_exist_ok=True)
        handler = functools.partial(_Quiet, directory=str(root))
        server = ThreadingHTTPServer(("127.0.0.1", 0), handler)
        threading.Thread(target=server.serve_forever, daemon=True).start()
        jobs, scenes = [], {}
        try:
            for k, p in enumerate(picks):
                key = (p["set"], p["episode"])
                if key not in scenes:
                    mesh = p["mesh"] if p["boxes"] is None else boxes_mesh(p["boxes"])
                    if mesh is None:
                        continue
                    name = f"scene_{len(scenes)}.glb"
                    (root / name).write_bytes(scene_to_glb(mesh))
                    scenes[key] = name
                motion = {
                    "fps": 30.0,
                    "rotations_6d": p["rot6d"].tolist(),
                    "root_translation": p["root"].tolist(),
                    "offsets": p["offsets"].tolist(),
                }
                (root / f"motion_{k}.glb").write_bytes(motion_to_glb(motion, markers=False))
                pos, _ = fk(
                    sixd_to_matrix(torch.as_tensor(p["rot6d"]).float()),
                    torch.as_tensor(p["root"]).float(),
                    torch.as_tensor(p["offsets"]).float(),
                )
                cam = _camera(pos.numpy(), np.asarray(p["goal"], dtype=np.float64))
                fmt = lambda v: ",".join(f"{x:.4f}" for x in np.atleast_1d(v))  # noqa: E731
                query = (
                    f"scene={quote(scenes[key])}&motion=motion_{k}.glb&floor={p['floor_y']:.4f}"
                    f"&goal={fmt(p['goal'])}&center={fmt(cam['center'])}"
                    f"&radius={cam['radius']:.3f}&dir={fmt(cam['dir'])}"
                )
                n = len(p["root"])
                times = [round(t, 4) for t in np.linspace(0, (n - 1) / 30.0, frames)]
                p["frames"] = [str(root / f"frame_{k}_{i}.png") for i in range(frames)]
                jobs.append({"query": query, "times": times, "out": p["frames"]})
            spec = {
                "base": f"http://127.0.0.1:{server.server_port}",
                "width": PANEL[0],
                "height": PANEL[1],
                "jobs": jobs,
            }
            (root / "jobs.json").write_text(json.dumps(spec))
            subprocess.run(
                ["node", str(WEB / "scripts" / "gallery.mjs"), str(root / "jobs.json")],
                cwd=WEB,
                check=True,
            )
        finally:
            server.shutdown()
            if keep is not None:
                shutil.copytree(root, keep, dirs_exist_ok=True)
        written = []
        episodes: dict[tuple, list[dict]] = {}
        for p in picks:
            if "frames" in p:
                episodes.setdefault((p["set"], p["label"], p["episode"]), []).append(p)
        for (set_name, label, ep), group in episodes.items():
            images = []
            for i in range(frames):
                panels = [
                    _caption(
                        Image.open(p["frames"][i]).convert("RGB"),
                        _label(p),
                        bool(p["score"]["success"]),
                    )
                    for p in group
                ]
                sheet = Image.new("RGB", (PANEL[0] * len(panels), PANEL[1]), "white")
                for j, im in enumerate(panels):
                    sheet.paste(im, (j * PANEL[0], 0))
                images.append(sheet.convert("P", palette=Image.Palette.ADAPTIVE, colors=128))
            path = out_dir / f"{set_name}_{label}_{ep}.gif"
            images[0].save(
                path, save_all=True, append_images=images[1:], duration=300, loop=0, optimize=True
            )
            written.append(path)
            log(f"gallery: {path.name}")
    return written
