"""`goalmotion bench real`: reach on the real meshes of shared/data/scenes, through the service.

The benchmark starts `goalmotion serve` (the embedded mode: in-process Redis, one worker thread,
a private scene cache), uploads each mesh of `bench.real_episodes.MESHES` over HTTP, posts the
seeded episodes as jobs, and measures what a user receives: the motion.glb, skinned frame by
frame from the file alone (`bench/glb_skin.py`), tested against the scene's exact geometry
(`models.skinned_metrics.vertex_report`), plus the motion.json's joints.

Per episode: wrist distance to the goal at the last frame; the deepest skinned vertex inside the
scene or below the floor; collision frames (a vertex > 5 cm inside); the deepest vertex below
the floor; frames with no foot within 3 cm of the floor; the highest lowest vertex; foot
skating; mean joint acceleration; the wrist path's length over the straight-line distance; the
job's seconds. Success: wrist <= 10 cm, max skinned penetration <= 4 cm (floor included) and
grounded (no-support frames <= 5 %, nothing > 2 cm below the floor). Infeasible episodes must
be refused with their code. Captured motion (held-out walking and reaching windows, skinned on
the same body) is measured the same way for reference.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import httpx
import numpy as np

from bench.glb_skin import skinned_vertices
from bench.metrics import path_ratio
from bench.real_episodes import MESHES, Episode, feasible_episodes, infeasible_episodes
from models.environment import SceneEnvironment
from models.metrics import foot_skating_ratio, mean_acceleration
from models.scene.cache import SceneCache
from models.scene.config import SceneConfig
from models.settings import PROJECT_ROOT, get_settings
from models.skeleton import JOINT_INDEX
from models.skinned_metrics import MAX_BELOW_FLOOR_M, MAX_UNSUPPORTED, vertex_report

SUCCESS_GOAL_M = 0.10
SUCCESS_PENETRATION_M = 0.04
TARGETS = {
    "success": 0.85,
    "median_goal_m": 0.05,
    "worst_below_floor_m": 0.02,
    "unsupported_frame_ratio": 0.05,
    "collision_frame_ratio": 0.05,
}
WRIST = JOINT_INDEX["right_wrist"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class EmbeddedService:
    """`python -m cli.serve` on a free port with a private scene cache, until closed."""

    def __init__(self, workdir: Path, threads: int) -> None:
        self.port = _free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        env = {
            **os.environ,
            "GOALMOTION_SCENE_CACHE_DIR": str(workdir / "scenes"),
            "GOALMOTION_UPLOAD_DIR": str(workdir / "uploads"),
            "GOALMOTION_TORCH_THREADS": str(threads),
        }
        env.pop("REDIS_URL", None)
        self.log = (workdir / "serve.log").open("w")
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "cli.serve",
                "serve",
                "--port",
                str(self.port),
                "--log-level",
                "warning",
            ],
            cwd=PROJECT_ROOT,
            env=env,
            stdout=self.log,
            stderr=subprocess.STDOUT,
        )
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline:
            try:
                if httpx.get(f"{self.url}/readyz", timeout=2).status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            if self.proc.poll() is not None:
                self.log.close()
                tail = (workdir / "serve.log").read_text()[-2000:]
                raise RuntimeError(f"goalmotion serve exited:\n{tail}")
            time.sleep(0.5)
        raise RuntimeError("goalmotion serve did not become ready in 180 s")

    def close(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        self.log.close()


def upload(http: httpx.Client, files: list[Path], timeout_s: float = 600) -> str:
    """POST the mesh (with its side files as further `file` parts); wait until ready."""
    parts = [("file", (p.name, p.read_bytes())) for p in files]
    r = http.post("/v1/scenes", files=parts, timeout=120)
    if r.status_code not in (200, 201, 202):
        raise RuntimeError(f"upload of {files[0].name}: {r.status_code} {r.text}")
    scene_id = r.json()["id"]
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        rec = http.get(f"/v1/scenes/{scene_id}").json()
        if rec["status"] == "ready":
            return scene_id
        if rec["status"] == "failed":
            raise RuntimeError(f"scene {files[0].name} failed: {rec}")
        time.sleep(0.5)
    raise RuntimeError(f"scene {files[0].name} not ready in {timeout_s} s")


def _wait_job(http: httpx.Client, job_id: str, timeout_s: float = 600) -> dict:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        rec = http.get(f"/v1/jobs/{job_id}").json()
        if rec["status"] in ("succeeded", "failed", "canceled"):
            return rec
        time.sleep(0.2)
    raise RuntimeError(f"job {job_id} did not finish in {timeout_s} s")


def measure(env: SceneEnvironment, motion: dict, glb: bytes, feet: list[np.ndarray]) -> dict:
    """The figures of one motion from what the service returned."""
    verts = skinned_vertices(glb)
    rep = vertex_report(env, verts, feet)
    pos = np.asarray(motion["positions"])
    goal = np.asarray(motion["goals"][-1]["position"])
    dist = float(np.linalg.norm(pos[-1, WRIST] - goal))
    out = {
        "goal_m": dist,
        "penetration_m": rep.max_penetration_m,
        "grid_penetration_m": float(rep.grid_penetration.max()),
        "collision_frames": rep.collision_frame_ratio,
        "below_floor_m": rep.below_floor_m,
        "unsupported": rep.unsupported_ratio,
        "hover_m": rep.max_hover_m,
        "start_sole_m": rep.start_sole_m,
        "skating": foot_skating_ratio(pos, env.floor_y),
        "accel_mps2": mean_acceleration(pos),
        "path_ratio": path_ratio(pos[:, WRIST]),
        "reported_penetration_m": motion["metrics"]["max_penetration_m"],
        "seconds": motion["metrics"]["seconds"].get("total", float("nan")),
    }
    out["grounded"] = (
        rep.unsupported_ratio <= MAX_UNSUPPORTED and rep.below_floor_m <= MAX_BELOW_FLOOR_M
    )
    out["success"] = bool(
        dist <= SUCCESS_GOAL_M
        and rep.max_penetration_m <= SUCCESS_PENETRATION_M
        and out["grounded"]
    )
    return out


def summarize(rows: list[dict]) -> dict:
    if not rows:
        return {"episodes": 0}
    col = {
        k: np.array([r[k] for r in rows], dtype=float) for k in rows[0] if k not in ("mesh", "kind")
    }
    return {
        "episodes": len(rows),
        "success": round(float(col["success"].mean()), 3),
        "median_goal_m": round(float(np.median(col["goal_m"])), 4),
        "collision_frame_ratio": round(float(col["collision_frames"].mean()), 4),
        "worst_penetration_m": round(float(col["penetration_m"].max()), 4),
        "worst_below_floor_m": round(float(col["below_floor_m"].max()), 4),
        "unsupported_frame_ratio": round(float(col["unsupported"].mean()), 4),
        "worst_hover_m": round(float(col["hover_m"].max()), 4),
        "grounded": round(float(col["grounded"].mean()), 3),
        "foot_skating": round(float(col["skating"].mean()), 4),
        "accel_mps2": round(float(col["accel_mps2"].mean()), 2),
        "path_ratio": round(float(np.median(col["path_ratio"])), 3),
        "seconds": round(float(np.median(col["seconds"])), 3),
        "grid_vs_exact_penetration_m": round(
            float(np.abs(col["grid_penetration_m"] - col["penetration_m"]).max()), 4
        ),
    }


def captured_reference(n: int = 24) -> dict:
    """Held-out captured windows (test split, grounded or not) skinned on our body on a flat
    floor, measured like the motions: what 'natural' scores."""
    import torch

    from models.body import load_body
    from models.data.build import build
    from models.data.windows import WindowSampler
    from models.environment import BoxEnvironment
    from models.stage2.grounding import foot_vertex_ids

    s = get_settings()
    data = build(s.mocap_dir, s.cache_dir)
    body = load_body(s.body_dir)
    feet = foot_vertex_ids(body)
    env = BoxEnvironment(np.zeros((0, 7)))
    out = {}
    for name, cats in (("captured walking", ("walk",)), ("captured, all test takes", None)):
        sampler = WindowSampler(data, "test", mirror_prob=0.0)
        rows = [
            i
            for i, (c, _) in enumerate(sampler.index)
            if cats is None or data.clips[int(c)]["category"] in cats
        ]
        rows = np.array(rows[:: max(1, len(rows) // n)][:n])
        if len(rows) == 0:
            continue
        b = sampler.batch(rows)
        res = []
        for k in range(len(rows)):
            with torch.no_grad():
                v = body.skin(b["rot6d"][k], b["root"][k], b["offsets"][k]).double().numpy()
            rep = vertex_report(env, v, feet)
            res.append(
                {
                    "unsupported": rep.unsupported_ratio,
                    "below_floor_m": rep.below_floor_m,
                    "accel_mps2": mean_acceleration(b["positions"][k]),
                    "skating": foot_skating_ratio(b["positions"][k].numpy(), 0.0),
                }
            )
        out[name] = {
            "windows": len(res),
            **{k: round(float(np.mean([r[k] for r in res])), 4) for k in res[0]},
        }
    return out


def run_real_bench(
    seed: int = 0,
    only: tuple[str, ...] = (),
    threads: int = 2,
    figures: Path | None = None,
    log: Callable[[str], None] = print,
) -> dict:
    """`figures`: a folder for pictures of every failure and of each mesh's first success."""
    s = get_settings()
    local = SceneCache.local(s.cache_dir / "scenes", SceneConfig())
    meshes = [m for m in MESHES if not only or m.name in only]
    rows: list[dict] = []
    refusals: list[dict] = []
    per_mesh: dict[str, dict] = {}
    from models.body import load_body
    from models.stage2.grounding import foot_vertex_ids

    feet = foot_vertex_ids(load_body(s.body_dir))
    t_all = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="bench-real-") as tmp:
        svc = EmbeddedService(Path(tmp), threads)
        try:
            http = httpx.Client(base_url=svc.url, timeout=60)
            for k, mesh in enumerate(meshes):
                files = [s.scenes_dir / f for f in mesh.files]
                scene, _ = local.get_or_build(files[0], up_axis=mesh.up_axis)
                env = SceneEnvironment(scene)
                eps: list[Episode] = feasible_episodes(mesh, scene, seed + k)
                eps += infeasible_episodes(mesh, scene, seed + k)
                t0 = time.perf_counter()
                scene_id = upload(http, files)
                log(
                    f"{mesh.name}: {len(eps)} episodes, uploaded in "
                    f"{time.perf_counter() - t0:.1f} s"
                )
                mesh_rows = []
                for ep in eps:
                    r = http.post("/v1/jobs", json=ep.request(scene_id, seed))
                    if ep.expect is not None:
                        code = r.json().get("code") if r.status_code == 422 else None
                        refusals.append(
                            {
                                "mesh": mesh.name,
                                "kind": ep.kind,
                                "expect": ep.expect,
                                "status": r.status_code,
                                "code": code,
                                "ok": code == ep.expect,
                            }
                        )
                        if r.status_code == 202:
                            _wait_job(http, r.json()["id"])
                        continue
                    if r.status_code != 202:
                        row = {
                            "mesh": mesh.name,
                            "episode": ep.index,
                            "kind": ep.kind,
                            "refused": r.json().get("code"),
                            "success": False,
                        }
                        refusals.append(
                            {
                                "mesh": mesh.name,
                                "kind": ep.kind,
                                "expect": None,
                                "status": r.status_code,
                                "code": r.json().get("code"),
                                "ok": False,
                                "detail": r.json().get("detail"),
                            }
                        )
                        log(f"  {ep.kind} #{ep.index} refused: {r.json().get('detail')}")
                        mesh_rows.append(row)
                        continue
                    rec = _wait_job(http, r.json()["id"])
                    if rec["status"] != "succeeded":
                        mesh_rows.append(
                            {
                                "mesh": mesh.name,
                                "episode": ep.index,
                                "kind": ep.kind,
                                "failed": rec.get("error"),
                                "success": False,
                            }
                        )
                        continue
                    jid = r.json()["id"]
                    motion = http.get(f"/v1/jobs/{jid}/motion.json").json()
                    glb = http.get(f"/v1/jobs/{jid}/motion.glb").content
                    m = measure(env, motion, glb, feet)
                    first = not any(r.get("success") for r in mesh_rows)
                    if figures is not None and (not m["success"] or first):
                        from bench.reach_figure import reach_figure

                        tag = "ok" if m["success"] else "fail"
                        reach_figure(
                            glb,
                            np.asarray(scene.vertices),
                            np.asarray(scene.faces),
                            np.asarray(ep.goal),
                            figures / f"{mesh.name}-{ep.index:02d}-{ep.kind}-{tag}.png",
                            title=f"{mesh.name} #{ep.index} "
                            f"({ep.kind}): goal {100 * m['goal_m']:.1f} cm, penetration "
                            f"{100 * m['penetration_m']:.1f} cm, no-support "
                            f"{100 * m['unsupported']:.0f} %",
                        )
                    mesh_rows.append(
                        {
                            "mesh": mesh.name,
                            "episode": ep.index,
                            "kind": ep.kind,
                            **{
                                k2: (round(v, 4) if isinstance(v, float) else v)
                                for k2, v in m.items()
                            },
                        }
                    )
                    log(
                        f"  {ep.kind} #{ep.index}: goal {m['goal_m']:.3f} pen "
                        f"{m['penetration_m']:.3f} below {m['below_floor_m']:.3f} nosup "
                        f"{m['unsupported']:.2f} {'ok' if m['success'] else 'FAIL'}"
                    )
                measured = [r for r in mesh_rows if "goal_m" in r]
                per_mesh[mesh.name] = {
                    **summarize(measured),
                    "accepted": len(measured),
                    "feasible": sum(1 for e in eps if e.expect is None),
                }
                per_mesh[mesh.name]["success"] = round(
                    sum(r["success"] for r in mesh_rows) / max(1, len(mesh_rows)), 3
                )
                rows += mesh_rows
        finally:
            svc.close()
    measured = [r for r in rows if "goal_m" in r]
    overall = summarize(measured)
    overall["success"] = round(sum(r["success"] for r in rows) / max(1, len(rows)), 3)
    overall["feasible"] = len(rows)
    overall["accepted"] = len(measured)
    return {
        "overall": overall,
        "per_mesh": per_mesh,
        "refusals": {
            "infeasible": [r for r in refusals if r["expect"] is not None],
            "feasible_refused": [r for r in refusals if r["expect"] is None],
        },
        "captured": captured_reference(),
        "targets": TARGETS,
        "rows": rows,
        "seconds": round(time.perf_counter() - t_all, 1),
        "seed": seed,
        "threads": threads,
    }


def table(res: dict) -> str:
    """The README table (markdown)."""
    head = (
        "| scene | episodes | success | median goal | collision frames | worst below floor "
        "| no-support frames | foot skating | accel. m/s² | wrist path ratio | s |"
    )
    lines = [head, "|" + "---|" * 11]

    def row(name: str, r: dict) -> str:
        return (
            f"| {name} | {r.get('feasible', r['episodes'])} | {r['success']:.2f} | "
            f"{100 * r['median_goal_m']:.1f} cm | {100 * r['collision_frame_ratio']:.1f} % | "
            f"{100 * r['worst_below_floor_m']:.1f} cm | "
            f"{100 * r['unsupported_frame_ratio']:.1f} % | {r['foot_skating']:.3f} | "
            f"{r['accel_mps2']:.1f} | {r['path_ratio']:.2f} | {r['seconds']:.2f} |"
        )

    for name, r in res["per_mesh"].items():
        if r.get("episodes"):
            lines.append(row(name, r))
    lines.append(row("**all**", res["overall"]))
    for name, c in res["captured"].items():
        lines.append(
            f"| {name} | {c['windows']} windows | | | | "
            f"{100 * c['below_floor_m']:.1f} cm | {100 * c['unsupported']:.1f} % | "
            f"{c['skating']:.3f} | {c['accel_mps2']:.1f} | | |"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    print(json.dumps(run_real_bench(), indent=1))
