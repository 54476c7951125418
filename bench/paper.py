"""`goalmotion bench paper`: the paper's Tables 1, 4 and 5 on our data, plus the other tasks.

Sets (seeded, built by committed code):
- reach-random (Table 1): the grounded test-split windows (held-out subjects and takes), each
  with two clutter draws of the training types (`bench.stage1.test_episodes`'s families, seed 1);
  start pose (frame 0) and right-wrist goal (last frame) from the captured motion.
- reach-novel (Table 4): the same windows with two draws of the held-out clutter types (seed 2).
- reach-real: the feasible episodes of `bench.real_episodes` on the real meshes (no captured
  motion there: the columns against it stay empty).
- climb, contact, sit: the task benchmarks (`bench.climb`, `bench.contact`, `bench.sit`).

Methods (reach): the captured motion itself; ours (the service's defaults); the paper's
configuration (DDPM-100 in both stages, one draw; on the first `paper_episodes` of each reach
set); single-stage; without collision guidance; without the path feature; and the non-learned
baseline (`bench.baseline`). Every method is scored by `bench.metrics` on the skinned body.
Reference FIDs per set: the held-out captured motion (the floor) and the same motion with
Gaussian noise of 1, 3 and 10 cm (per axis) on every joint.
"""

from __future__ import annotations

import os
import pickle
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from bench import metrics as M
from bench.baseline import WalkCycle, find_walk_cycle, reach_motion
from bench.pipeline import single_stage
from models.body import BodyModel
from models.data.build import MotionData
from models.data.windows import WindowSampler
from models.environment import Environment, Frame, SceneEnvironment
from models.fid.encoder import MotionAutoencoder
from models.kinematics import fk
from models.pipeline import Pipeline, Prepared
from models.request import JobRequest, Options, PipelineError
from models.rotations import matrix_to_6d, sixd_to_matrix
from models.skeleton import JOINT_INDEX
from models.skinned_metrics import skinned_report
from models.stage1.clutter import NOVEL_TYPES, TRAIN_TYPES
from models.stage1.episodes import build_episodes
from models.tasks import TASKS
from models.training import git_commit

WRIST = JOINT_INDEX["right_wrist"]
WORLD = Frame((0.0, 0.0, 0.0), 0.0)

CAPTURED = "captured motion"
_DEFAULTS = Options()
OURS = (  # the service's reach defaults (older runs' result.json say "ours (DDIM-15/10, ...)")
    f"ours (DDIM-{TASKS['reach'].stage1_steps}/{_DEFAULTS.stage2_steps}, "
    f"best-of-{_DEFAULTS.best_of})"
)
PAPER = "paper config (DDPM-100 both stages)"
SINGLE = "single-stage"
NO_COLLISION = "ours w/o collision guidance"
NO_PATH = "ours w/o path feature"
BASELINE = "non-learned baseline"
LEARNED = {  # method -> request options
    OURS: {},
    NO_COLLISION: {"collision_guidance": False},
    NO_PATH: {"path_feature": False},
}
PAPER_OPTIONS = {"sampler": "ddpm", "stage1_steps": 100, "stage2_steps": 100, "best_of": 1}
NOISE_CM = (1, 3, 10)
GALLERY_METHODS = (OURS, BASELINE)
ABLATIONS = (NO_COLLISION, NO_PATH)
SWEEP_STEPS = (5, 10, 15, 30, 60)  # Stage 1 DDIM steps of the steps-vs-success plot

# the paper's numbers (CIRCLE data, RTX 3090): Tables 1, 4, 5
PAPER_TABLES = {  # the paper's row names
    "reach-random": {
        "Ours": [0.319, 69.07, 7.22, 11.62, 13.24, 8.39, 10.38],
        "Ours single-stage": [0.391, 61.55, 7.55, 23.81, 16.05, 11.57, 13.54],
        "Ours w/o collision": [0.355, 56.16, 7.09, 26.16, 20.70, 12.18, 16.97],
        "Ours w/o feature": [0.331, 66.28, 7.63, 13.88, 15.68, 9.57, 11.56],
        "CIRCLE": [0.338, 67.06, 7.97, 11.77, 12.93, 8.03, 13.15],
        "OmniControl": [0.372, 62.40, 8.03, 19.43, 15.84, 10.59, 12.09],
    },
    "reach-novel": {
        "Ours": [0.341, 66.41, 8.34, 14.21, 15.15, 12.86, 13.32],
        "Ours single-stage": [0.423, 58.72, 9.14, 28.14, 19.57, 13.91, 14.28],
        "Ours w/o collision": [0.371, 52.50, 7.94, 31.42, 22.61, 14.84, 16.39],
        "Ours w/o feature": [0.359, 62.16, 8.82, 15.21, 16.52, 13.78, 14.36],
        "OmniControl": [0.394, 61.13, 8.49, 27.43, 17.52, 13.02, 14.88],
    },
}
PAPER_SECONDS = {"Ours": 28.32, "Ours single-stage": 52.90, "OmniControl": 143.74, "CIRCLE": 0.28}


@dataclass
class Episode:
    set: str
    index: int
    env: Environment
    prep: Prepared
    request: JobRequest
    gt_positions: np.ndarray | None = None  # (F, 22, 3) world: the captured motion
    gt_root: np.ndarray | None = None  # (F, 3)
    gt_rot6d: torch.Tensor | None = None  # (F, 22, 6)

    @property
    def goal(self) -> np.ndarray:
        return np.asarray(self.prep.goals[0][2], dtype=np.float64)

    @property
    def frames(self) -> int:
        return self.request.frames


@dataclass
class Sample:
    rot6d: torch.Tensor  # (F, 22, 6) world
    root: torch.Tensor  # (F, 3) world
    seconds: dict = field(default_factory=dict)
    metrics: dict | None = None  # the motion JSON's (skinned) metrics, where the service gave them


@dataclass
class Sizes:
    """Episodes per part of the run (`--quick` shrinks them all)."""

    reach: int = 158  # per reach set (all: 79 windows x 2 clutter draws)
    ablation: int = 40  # w/o collision, w/o path: the first episodes of each set
    real: int = 20
    paper: int = 10  # the paper's configuration, first episodes of each reach set
    sweep: int = 12  # the steps sweep, first episodes of reach-random
    diversity: int = 8
    climb: int = 20
    contact: int = 20
    sit: int = 6
    real_meshes: tuple[str, ...] | None = None  # None: every mesh, in order
    sweep_steps: tuple[int, ...] = SWEEP_STEPS
    sample_reach: bool = False  # build only `reach` clutter episodes (a seeded sample)
    tasks: tuple[str, ...] = ("climb", "contact", "sit")
    gallery_frames: int = 10
    diversity_samples: int = 4
    paper_sets: tuple[str, ...] = ("reach-random", "reach-novel", "reach-real")

    @classmethod
    def quick(cls) -> Sizes:
        return cls(
            reach=2,
            ablation=1,
            real=1,
            paper=1,
            sweep=1,
            diversity=1,
            climb=1,
            contact=1,
            sit=1,
            real_meshes=("wooden_bookshelf",),  # the smallest: its scene builds in seconds
            sweep_steps=(5, 15),
            sample_reach=True,
            tasks=("climb", "sit"),  # contact builds its own episode cache (a minute)
            gallery_frames=3,
            diversity_samples=2,
            paper_sets=("reach-random",),
        )


# ---------------------------------------------------------------------------- sets
def _request(goal: np.ndarray, frames: int, seed: int) -> JobRequest:
    return JobRequest(
        task="reach",
        start={"position": [0.0, 0.0]},
        goals=[{"joint": "right_wrist", "position": [float(v) for v in goal]}],
        frames=frames,
        seed=seed,
    )


def clutter_set(
    name: str, data: MotionData, body: BodyModel, cache_dir, limit: int, sample: bool = False
) -> list[Episode]:
    """reach-random / reach-novel: grounded test windows x 2 clutter draws (`sample`: only
    `limit` of them, drawn by the episode builder's seeded shuffle: a quick run builds few)."""
    types, seed = (TRAIN_TYPES, 1) if name == "reach-random" else (NOVEL_TYPES, 2)
    ep = build_episodes(
        data,
        body,
        "test",
        "reach",
        types,
        2,
        False,
        seed,
        cache_dir,
        limit=limit if sample else None,
        grounded=True,
    )
    sampler = WindowSampler(data, "test", mirror_prob=0.0, grounded=True)
    row_of = {tuple(r): k for k, r in enumerate(sampler.index)}
    out = []
    for i in range(min(limit, len(ep))):
        b = sampler.batch(np.array([row_of[tuple(ep.rows[i])]]))
        rot6d, root, off = b["rot6d"][0].float(), b["root"][0].float(), b["offsets"][0]
        n = root.shape[0]
        goal = b["positions"][0, -1, WRIST].numpy().astype(np.float64)
        prep = Prepared(
            WORLD,
            off.numpy(),
            rot6d[0].double().numpy(),
            root[0].double().numpy(),
            [("right_wrist", n - 1, goal)],
            np.zeros(3),
        )
        out.append(
            Episode(
                name,
                i,
                ep.environment(i),
                prep,
                _request(goal, n, i),
                b["positions"][0].numpy().astype(np.float64),
                root.numpy(),
                rot6d,
            )
        )
    return out


def real_set(
    pipe: Pipeline, limit: int, log, meshes: tuple[str, ...] | None = None
) -> list[Episode]:
    """The first `limit` feasible episodes of `bench.real_episodes`, mesh by mesh (`meshes`:
    only these)."""
    from bench.real_episodes import MESHES, feasible_episodes
    from models.scene.cache import SceneCache
    from models.scene.config import SceneConfig
    from models.settings import get_settings

    s = get_settings()
    cache = SceneCache.local(s.cache_dir / "scenes", SceneConfig())
    out: list[Episode] = []
    for k, mesh in enumerate(MESHES):
        if meshes is not None and mesh.name not in meshes:
            continue
        scene, _ = cache.get_or_build(s.scenes_dir / mesh.files[0], up_axis=mesh.up_axis)
        env = SceneEnvironment(scene)
        for ep in feasible_episodes(mesh, scene, k):
            if len(out) >= limit:
                return out
            req = JobRequest.model_validate(ep.request("bench", 0) | {"scene_id": None})
            try:
                prep = pipe.validate(env, req)
            except PipelineError as e:
                log(f"reach-real {mesh.name} #{ep.index} refused: {e}")
                continue
            out.append(Episode("reach-real", len(out), env, prep, req))
    return out


# ---------------------------------------------------------------------------- methods
def _to_world(frame: Frame, rot6d: torch.Tensor, root: torch.Tensor) -> Sample:
    r = frame.rotation_torch(rot6d.dtype)
    rot = sixd_to_matrix(rot6d).clone()
    rot[:, 0] = r @ rot[:, 0]
    return Sample(matrix_to_6d(rot), frame.to_world_torch(root))


def run_learned(pipe: Pipeline, ep: Episode, options: dict, seed: int, samples: int = 1):
    req = ep.request.model_copy(
        update={"options": Options(**options), "seed": seed, "samples": samples}
    )
    res = pipe.generate(ep.env, req, prepared=ep.prep)
    return [
        Sample(
            torch.tensor(m["rotations_6d"]),
            torch.tensor(m["root_translation"]),
            res.seconds,
            m["metrics"],
        )
        for m in res.motions
    ]


def run_single(pipe: Pipeline, ep: Episode, seed: int) -> Sample:
    t0 = time.perf_counter()
    r6, rt = single_stage(pipe, ep.env, ep.prep, ep.frames, 20, seed)
    out = _to_world(ep.prep.frame, r6, rt)
    out.seconds = {"total": time.perf_counter() - t0}
    return out


def run_baseline(ep: Episode, cycle: WalkCycle) -> Sample:
    t0 = time.perf_counter()
    r0 = torch.as_tensor(ep.prep.start_rot6d, dtype=torch.float32)
    start = _to_world(ep.prep.frame, r0[None], torch.as_tensor(ep.prep.start_root).float()[None])
    rot, root = reach_motion(
        ep.env,
        cycle,
        start.rot6d[0].numpy(),
        start.root[0].numpy(),
        ep.prep.offsets,
        ep.goal,
        ep.frames,
    )
    t = time.perf_counter() - t0
    return Sample(
        matrix_to_6d(torch.from_numpy(rot)).float(), torch.from_numpy(root).float(), {"total": t}
    )


# ---------------------------------------------------------------------------- scoring
def positions(s: Sample, offsets: np.ndarray) -> np.ndarray:
    p, _ = fk(sixd_to_matrix(s.rot6d.float()), s.root.float(), torch.as_tensor(offsets).float())
    return p.numpy().astype(np.float64)


def score(ep: Episode, body: BodyModel, s: Sample, pos: np.ndarray | None = None) -> dict:
    """Every per-episode figure of one motion (world)."""
    off = torch.as_tensor(ep.prep.offsets, dtype=torch.float32)
    pos = positions(s, ep.prep.offsets) if pos is None else pos
    if s.metrics is not None:  # what the user receives: the same skinned report, as the JSON
        rep = s.metrics
    else:
        rep = skinned_report(ep.env, WORLD, body, s.rot6d.float(), s.root.float(), off).as_dict()
    goal_m = float(np.linalg.norm(pos[-1, WRIST] - ep.goal))
    pen = float(rep["max_penetration_m"])
    out = {
        "goal_m": goal_m,
        "penetration_m": pen,
        "collision_frames": float(rep["collision_frame_ratio"]),
        "grounded": float(rep["grounded"]),
        "unsupported": float(rep["unsupported_frame_ratio"]),
        "below_floor_m": float(rep["below_floor_m"]),
        "skating": M.foot_skating_ratio(pos, ep.env.floor_y),
        "accel_mps2": M.mean_acceleration(pos),
        "jerk_mps3": M.mean_jerk(pos),
        "path_ratio": M.path_ratio(pos[:, WRIST]),
        "success": float(M.succeeded(goal_m, pen, bool(rep["grounded"]))),
        **{f"seconds_{k}": float(v) for k, v in s.seconds.items()},
    }
    if ep.gt_positions is not None:
        out["hand_jpe_m"] = M.joint_error(pos[:, WRIST], ep.gt_positions[:, WRIST])
        out["mjpe_m"] = M.joint_error(pos, ep.gt_positions)
        out["root_err_m"] = M.joint_error(s.root.numpy(), ep.gt_root)
    return out


def _fid(a: np.ndarray | None, b: np.ndarray | None) -> float | None:
    if a is None or b is None or len(a) < 2 or len(b) < 2:
        return None
    return round(M.frechet_distance(a, b), 2)


def aggregate(
    rows: list[dict],
    feats: np.ndarray | None = None,
    fid: FidSpace | None = None,
    captured: np.ndarray | None = None,
) -> dict:
    """The table row of a method: means over episodes (medians where named), FID against the
    set's captured motion (`captured` features: the paper's definition) and against the
    training split's grounded windows."""
    col = {k: np.array([r[k] for r in rows], dtype=float) for k in rows[0]}
    out: dict = {"episodes": len(rows)}
    out["fid"] = _fid(feats, captured)
    out["fid_train"] = _fid(feats, None if fid is None else fid.train)
    out["success_pct"] = round(100 * float(col["success"].mean()), 1)
    out["goal_cm"] = round(100 * float(col["goal_m"].mean()), 2)
    out["goal_cm_median"] = round(100 * float(np.median(col["goal_m"])), 2)
    out["collision_pct"] = round(100 * float(col["collision_frames"].mean()), 2)
    for k in ("hand_jpe_m", "mjpe_m", "root_err_m"):
        out[k.replace("_m", "_cm")] = round(100 * float(col[k].mean()), 2) if k in col else None
    out["penetration_cm"] = round(100 * float(col["penetration_m"].mean()), 2)
    out["grounded_pct"] = round(100 * float(col["grounded"].mean()), 1)
    out["skating_pct"] = round(100 * float(col["skating"].mean()), 2)
    out["accel_mps2"] = round(float(col["accel_mps2"].mean()), 2)
    out["jerk_mps3"] = round(float(col["jerk_mps3"].mean()), 1)
    out["path_ratio"] = round(float(np.median(col["path_ratio"])), 3)
    for k in [k for k in col if k.startswith("seconds_")]:
        out[k] = round(float(col[k].mean()), 3)
    return out


# ---------------------------------------------------------------------------- the run
class FidSpace:
    """The encoder and the features of the training split's grounded windows."""

    def __init__(self, encoder: MotionAutoencoder, data: MotionData) -> None:
        self.encoder = encoder
        # the training windows chosen as the reach sets' are: grounded ones
        train = WindowSampler(data, "train", mirror_prob=0.0, grounded=True)
        rows = np.arange(len(train))
        self.train = np.concatenate(
            [
                self.embed(train.batch(rows[i : i + 256])["positions"].numpy())
                for i in range(0, len(rows), 256)
            ]
        )

    def embed(self, pos: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return self.encoder.embed(torch.as_tensor(np.asarray(pos), dtype=torch.float32)).numpy()


def run_reach_set(
    episodes: list[Episode],
    pipe: Pipeline,
    body: BodyModel,
    fid: FidSpace,
    cycle: WalkCycle,
    sizes: Sizes,
    log,
) -> dict:
    name = episodes[0].set if episodes else "?"
    has_gt = bool(episodes) and episodes[0].gt_positions is not None
    methods = [
        *([CAPTURED] if has_gt else []),
        OURS,
        PAPER,
        SINGLE,
        NO_COLLISION,
        NO_PATH,
        BASELINE,
    ]
    rows: dict[str, list[dict]] = {m: [] for m in methods}
    pos: dict[str, list[np.ndarray]] = {m: [] for m in methods}
    kept: dict[str, list[tuple]] = {m: [] for m in GALLERY_METHODS}
    for i, ep in enumerate(episodes):
        for m in methods:
            paper_off = name not in sizes.paper_sets or i >= sizes.paper
            if (m == PAPER and paper_off) or (m in ABLATIONS and i >= sizes.ablation):
                continue
            if m == CAPTURED:
                s = Sample(ep.gt_rot6d, torch.from_numpy(ep.gt_root).float())
                p = ep.gt_positions
            elif m == SINGLE:
                s = run_single(pipe, ep, ep.index)
                p = positions(s, ep.prep.offsets)
            elif m == BASELINE:
                s = run_baseline(ep, cycle)
                p = positions(s, ep.prep.offsets)
            else:
                opts = PAPER_OPTIONS if m == PAPER else LEARNED[m]
                s = run_learned(pipe, ep, opts, ep.index)[0]
                p = positions(s, ep.prep.offsets)
            rows[m].append(score(ep, body, s, p))
            pos[m].append(p.astype(np.float32))
            if m in GALLERY_METHODS:
                kept[m].append((s.rot6d.numpy(), s.root.numpy()))
        if (i + 1) % 10 == 0 or i + 1 == len(episodes):
            log(f"{name}: {i + 1}/{len(episodes)} episodes")
    captured = fid.embed(np.stack(pos[CAPTURED])) if has_gt else None
    table = []
    for m in methods:
        if not rows[m]:
            continue
        row = {"method": m, **aggregate(rows[m], fid.embed(np.stack(pos[m])), fid, captured)}
        if m == OURS and sizes.paper < len(episodes):  # ours on the paper config's episodes
            sub = aggregate(rows[m][: sizes.paper])
            row["on_paper_episodes"] = {
                k: sub[k] for k in ("success_pct", "goal_cm", "seconds_total")
            }
        table.append(row)
        log(f"{name} {m}: {row}")
    refs = {}
    if has_gt:
        gt = np.stack([ep.gt_positions for ep in episodes])
        rng = np.random.default_rng(0)
        for cm in NOISE_CM:
            noisy = fid.embed(gt + rng.normal(0, cm / 100, gt.shape))
            refs[f"captured + {cm} cm noise"] = {
                "fid": _fid(noisy, captured),
                "fid_train": _fid(noisy, fid.train),
            }
    res = {"set": name, "episodes": len(episodes), "rows": table, "fid_references": refs}
    return res, rows, _gallery_picks(episodes, rows, kept)


def _mesh_arrays(env: Environment) -> tuple[np.ndarray, np.ndarray] | None:
    if not isinstance(env, SceneEnvironment):
        return None
    return np.asarray(env.scene.vertices, np.float32), np.asarray(env.scene.faces, np.int32)


def _gallery_picks(episodes: list[Episode], rows: dict, kept: dict, n: int = 2) -> list[dict]:
    """Ours' best successes and worst failures (by goal distance, then penetration), each
    with the baseline on the same episode: what the gallery draws."""
    ours = rows[OURS]
    order = sorted(range(len(ours)), key=lambda i: (ours[i]["goal_m"], ours[i]["penetration_m"]))
    good = [i for i in order if ours[i]["success"]][:n]
    bad = [i for i in reversed(order) if not ours[i]["success"]][:n]
    picks = []
    for label, idx in (("success", good), ("failure", bad)):
        for i in idx:
            ep = episodes[i]
            for m in GALLERY_METHODS:
                rot6d, root = kept[m][i]
                picks.append(
                    {
                        "set": ep.set,
                        "episode": ep.index,
                        "label": label,
                        "method": m,
                        "rot6d": rot6d,
                        "root": root,
                        "offsets": np.asarray(ep.prep.offsets),
                        "goal": ep.goal,
                        "score": rows[m][i],
                        "floor_y": ep.env.floor_y,
                        "boxes": getattr(ep.env, "boxes", None),
                        "mesh": _mesh_arrays(ep.env) if m == OURS else None,
                    }
                )
    return picks


def run_diversity(
    episodes: list[Episode], pipe: Pipeline, cycle: WalkCycle, n: int = 4
) -> dict[str, float]:
    """Mean pairwise distance of `n` motions for one request, averaged over the episodes."""
    out: dict[str, list[float]] = {
        OURS: [],
        NO_COLLISION: [],
        NO_PATH: [],
        SINGLE: [],
        BASELINE: [],
    }
    for ep in episodes:
        for m in (OURS, NO_COLLISION, NO_PATH):
            ss = run_learned(pipe, ep, LEARNED[m], ep.index, samples=n)
            out[m].append(M.diversity(np.stack([positions(s, ep.prep.offsets) for s in ss])))
        ss = [run_single(pipe, ep, 1000 * k + ep.index) for k in range(n)]
        out[SINGLE].append(M.diversity(np.stack([positions(s, ep.prep.offsets) for s in ss])))
        ss = [run_baseline(ep, cycle) for _ in range(n)]  # deterministic: 0 by construction
        out[BASELINE].append(M.diversity(np.stack([positions(s, ep.prep.offsets) for s in ss])))
    return {m: round(100 * float(np.mean(v)), 2) for m, v in out.items() if v}


def run_sweep(
    episodes: list[Episode],
    pipe: Pipeline,
    body: BodyModel,
    paper_rows: list[dict],
    log,
    steps: tuple[int, ...] = SWEEP_STEPS,
) -> list[dict]:
    """Success against Stage 1 denoising steps (DDIM, Stage 2 at its default), and the paper's
    DDPM-100 configuration on the same episodes."""
    out = []
    for k in steps:
        rows = [
            score(ep, body, run_learned(pipe, ep, {"stage1_steps": k}, ep.index)[0])
            for ep in episodes
        ]
        out.append({"config": f"DDIM-{k} / DDIM-10", "stage1_steps": k, **_brief(rows)})
        log(f"sweep {out[-1]}")
    if paper_rows:
        out.append(
            {
                "config": "DDPM-100 / DDPM-100 (paper)",
                "stage1_steps": 100,
                **_brief(paper_rows[: len(episodes)]),
            }
        )
    return out


def _brief(rows: list[dict]) -> dict:
    return {
        "episodes": len(rows),
        "success_pct": round(100 * float(np.mean([r["success"] for r in rows])), 1),
        "goal_cm": round(100 * float(np.mean([r["goal_m"] for r in rows])), 2),
        "seconds_total": round(float(np.mean([r["seconds_total"] for r in rows])), 3),
    }


def run_tasks(
    data: MotionData, body: BodyModel, cache_dir, sizes: Sizes, threads: int, log
) -> dict:
    from bench.climb import run_climb_bench
    from bench.contact import run_contact_bench
    from bench.sit import run_sit_bench

    out = {}
    if "climb" in sizes.tasks:
        out["climb"] = run_climb_bench(data, body, episodes=sizes.climb, threads=threads, log=log)
    if "contact" in sizes.tasks:
        out["contact"] = run_contact_bench(
            data, body, cache_dir, episodes=sizes.contact, threads=threads, log=log
        )
    if "sit" in sizes.tasks:
        out["sit"] = run_sit_bench(threads=threads, limit=sizes.sit, log=log)
    return out


def machine() -> str:
    """The CPU model, its cores, the torch threads and version: the report's machine line."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (
        f"{cpu}, {os.cpu_count()} cores, {torch.get_num_threads()} torch threads, "
        f"torch {torch.__version__}"
    )


def run_paper_bench(
    data: MotionData,
    body: BodyModel,
    cache_dir,
    sizes: Sizes,
    threads: int = 2,
    tasks: bool = True,
    gallery_out: Path | None = None,
    log=print,
) -> dict:
    from models.fid.train import load_motion_encoder

    t_all = time.perf_counter()
    torch.set_num_threads(threads)
    pipe = Pipeline.load(threads=threads)
    fid = FidSpace(load_motion_encoder(), data)
    cycle = find_walk_cycle(data)
    sets = {
        name: clutter_set(name, data, body, cache_dir, sizes.reach, sizes.sample_reach)
        for name in ("reach-random", "reach-novel")
    }
    sets["reach-real"] = real_set(pipe, sizes.real, log, sizes.real_meshes)
    for eps in sets.values():
        for ep in eps:  # the SDF grid and planners a cached scene has, built before timing
            if not isinstance(ep.env, SceneEnvironment):
                _ = ep.env.planner, ep.env.walkable
    result: dict = {
        "commit": git_commit(),
        "sizes": sizes.__dict__,
        "threads": threads,
        "machine": machine(),
        "walk_cycle": cycle.source,
        "sets": {},
    }
    per_episode = {}
    gallery = []
    for name, eps in sets.items():
        res, rows, picks = run_reach_set(eps, pipe, body, fid, cycle, sizes, log)
        result["sets"][name] = res
        per_episode[name] = rows
        gallery += picks
    if gallery_out is not None:  # the motions the gallery draws (not part of the result)
        gallery_out.parent.mkdir(parents=True, exist_ok=True)
        with open(gallery_out, "wb") as f:
            pickle.dump(gallery, f)
    random_eps = sets["reach-random"]
    result["diversity_cm"] = run_diversity(
        random_eps[: sizes.diversity], pipe, cycle, sizes.diversity_samples
    )
    result["sweep"] = run_sweep(
        random_eps[: sizes.sweep],
        pipe,
        body,
        per_episode["reach-random"][PAPER],
        log,
        sizes.sweep_steps,
    )
    if tasks:
        result["tasks"] = run_tasks(data, body, cache_dir, sizes, threads, log)
    result["seconds"] = round(time.perf_counter() - t_all, 1)
    return result
