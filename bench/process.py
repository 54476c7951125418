"""`goalmotion bench process`: what a process costs before and around its jobs.

- CLI: wall clock of `goalmotion generate` (a reach on a cached real scene), start to exit, the
  median of `runs` fresh processes, with the command's own per-stage seconds beside it.
- Worker cold start: a fresh process that imports the worker and loads the pipeline the way
  `goalmotion worker` does before it takes its first job (`jobs.runtime.get_pipeline`), start
  to ready; median of `runs`.
- Worker memory: one fresh process runs `jobs` reach jobs round-robin over three real scenes
  through the worker's own objects (`get_pipeline`, `SceneLRU` over the scene cache,
  `release_memory` after each job), and
  reports its resident set (VmRSS) after the pipeline loads and after jobs 1, 10, 25, 50, 100
  (growth = the last minus the one after job 10), and its peak (VmHWM).

Every figure comes from a subprocess, so the benchmark's own imports do not count.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

SCENES = (  # (mesh under the scenes folder, up axis): three real meshes of ../shared
    ("adept_kitchen/adept_kitchen_assembled_visual_yup.glb", "y"),
    ("drake_furnished_living_room_composite/furnished_living_room_geometry_yup.glb", "y"),
    ("habitat_simple_room/simple_room.glb", "z"),
)
# the README's living-room reach, on SCENES[1]: as a request (`goalmotion bench profile`) and
# as `goalmotion generate`'s arguments
REACH_GOAL, REACH_START = (-2.15, 1.0, -1.19), (-2.5, -1.79, 0.0)
REACH = {
    "start": {"position": list(REACH_START[:2]), "facing_deg": REACH_START[2]},
    "goals": [{"joint": "right_wrist", "position": list(REACH_GOAL)}],
}
GENERATE = (
    "--scene",
    "{scenes}/" + SCENES[1][0],
    "--goal",
    "right_wrist=" + ",".join(f"{v:g}" for v in REACH_GOAL),
    "--start=" + ",".join(f"{v:g}" for v in REACH_START),
)
CHECKPOINTS = (1, 10, 25, 50, 100)

_COLD = """
import time
t0 = time.perf_counter()
from jobs.runtime import get_pipeline
from jobs.settings import get_job_settings
from worker.worker import GoalmotionWorker  # noqa: F401  (what `goalmotion worker` imports)
get_pipeline(get_job_settings())
print(time.perf_counter() - t0, time.time())
"""


def _rss_kb(field: str = "VmRSS") -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    return 0


def cli_wall(scenes_dir: Path, out: Path, runs: int = 3) -> dict:
    args = [a.format(scenes=scenes_dir) for a in GENERATE]
    cmd = [sys.executable, "-m", "cli.app", "generate", *args, "--out", str(out), "--json"]
    subprocess.run(cmd, check=True, capture_output=True)  # the scene's cache, built once
    walls, seconds = [], []
    for _ in range(runs):
        t0 = time.perf_counter()
        p = subprocess.run(cmd, check=True, capture_output=True, text=True)
        walls.append(time.perf_counter() - t0)
        seconds.append(json.loads(p.stdout)["seconds"])
    mid = sorted(range(runs), key=lambda i: walls[i])[runs // 2]
    return {
        "wall_s": round(walls[mid], 2),
        "walls_s": [round(w, 2) for w in walls],
        "seconds": seconds[mid],
        "command": "goalmotion generate " + " ".join(args),
    }


def worker_cold_start(runs: int = 3) -> dict:
    """Start to ready: from spawning the process to the pipeline loaded (the child's clock at
    that moment; its exit afterwards is not part of a worker's start)."""
    to_ready, loads, walls = [], [], []
    for _ in range(runs):
        spawned, t0 = time.time(), time.perf_counter()
        p = subprocess.run(
            [sys.executable, "-c", _COLD], check=True, capture_output=True, text=True
        )
        walls.append(time.perf_counter() - t0)
        load_s, ready_at = map(float, p.stdout.strip().splitlines()[-1].split())
        to_ready.append(ready_at - spawned)
        loads.append(load_s)
    return {
        "start_to_ready_s": round(statistics.median(to_ready), 2),
        "imports_and_load_s": round(statistics.median(loads), 2),
        "process_wall_s": round(statistics.median(walls), 2),
    }


def worker_memory(jobs: int = 100) -> dict:
    p = subprocess.run(
        [sys.executable, "-m", "bench.process", "--memory-child", str(jobs)],
        check=True,
        capture_output=True,
        text=True,
    )
    return json.loads(p.stdout.strip().splitlines()[-1])


def _memory_child(jobs: int) -> dict:
    """Runs in the child process: the worker's objects, `jobs` reach jobs on three scenes."""
    import torch

    from bench.real_episodes import MESHES, feasible_episodes
    from bench.service import JOB as SERVICE_JOB
    from jobs.runtime import SceneLRU, get_pipeline, make_scene_cache, release_memory
    from jobs.settings import get_job_settings
    from models.request import JobRequest, PipelineError

    settings = get_job_settings()
    t0 = time.perf_counter()
    pipe = get_pipeline(settings)
    rss = {"loaded": _rss_kb()}
    cache = make_scene_cache(settings)
    lru = SceneLRU(cache, settings.scene_lru)
    from models.settings import get_settings

    scenes_dir = get_settings().scenes_dir
    ids, episodes = [], []
    for (mesh, up), real in zip(SCENES, _real_meshes(MESHES), strict=True):
        scene, _ = cache.get_or_build(scenes_dir / mesh, up_axis=up)
        ids.append(scene.key)
        eps = feasible_episodes(real, scene, 0)[:5] if real is not None else []
        episodes.append(eps)
    t_jobs = time.perf_counter()
    done = failed = 0
    for k in range(jobs):
        s = k % len(ids)
        scene = lru.get(ids[s])
        eps = episodes[s]
        if eps:
            ep = eps[(k // len(ids)) % len(eps)]
            req = JobRequest.model_validate(ep.request("bench", k) | {"scene_id": None})
        else:  # the simple room: the service benchmark's reach
            req = JobRequest.model_validate(SERVICE_JOB | {"seed": k})
        try:
            pipe.generate(scene, req)
            done += 1
        except PipelineError:  # a refused episode (validation) still exercises the process
            failed += 1
        finally:
            release_memory()  # as the worker's job function does
        if k + 1 in CHECKPOINTS:
            rss[f"after_{k + 1}"] = _rss_kb()
    last = max(c for c in CHECKPOINTS if c <= jobs)
    mb = {k: round(v / 1024, 1) for k, v in rss.items()}
    return {
        "jobs": jobs,
        "succeeded_runs": done,
        "refused": failed,
        "threads": torch.get_num_threads(),
        "rss_mb": mb,
        "growth_mb_10_to_last": round(
            (rss[f"after_{last}"] - rss.get("after_10", rss["loaded"])) / 1024, 1
        ),
        "peak_mb": round(_rss_kb("VmHWM") / 1024, 1),
        "load_s": round(t_jobs - t0, 2),
        "seconds_per_job": round((time.perf_counter() - t_jobs) / jobs, 3),
    }


def _real_meshes(meshes) -> list:
    """The `bench.real_episodes` mesh of each of SCENES (None: none there)."""
    by_file = {m.files[0]: m for m in meshes}
    return [by_file.get(mesh) for mesh, _ in SCENES]


def run_process_bench(
    scenes_dir: Path, out_dir: Path, runs: int = 3, jobs: int = 100, log=print
) -> dict:
    out_dir.mkdir(parents=True, exist_ok=True)
    res = {"cli": cli_wall(scenes_dir, out_dir / "motion.json", runs)}
    log(f"cli: {res['cli']}")
    res["worker_cold_start"] = worker_cold_start(runs)
    log(f"worker cold start: {res['worker_cold_start']}")
    res["worker_memory"] = worker_memory(jobs)
    log(f"worker memory: {res['worker_memory']}")
    return res


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--memory-child":
        print(json.dumps(_memory_child(int(sys.argv[2]))))
