"""`goalmotion bench stage1`: key-joint-level evaluation on held-out takes with clutter.

Episodes: every test-split window with one clutter draw of the training types (seed 1) and
one of the held-out types (seed 2, "novel scenes"); `--episodes` of each, in a fixed order.
The start state and goal (right wrist at the last frame) come from the captured motion.
Per configuration: goal distance of the key joint (median, mean), success (goal <= 10 cm and
max box penetration <= 4 cm, measured at the fixed `REPORT_BOX_GRID` points of the predicted
boxes), the collision rate (episodes whose boxes penetrate > 4 cm), the mean key-joint
acceleration (jitter; m/s^2) and the seconds per
request: one returned trajectory, which is the best of `draws` samples drawn as one batch
(the pipeline's default draws 4). The captured motion itself is scored the same way for
reference.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from models.body import BodyModel
from models.data.build import MotionData
from models.environment import Frame
from models.metrics import mean_acceleration
from models.request import GuidanceConfig
from models.stage1.checkpoint import load_stage1, stage1_path
from models.stage1.clutter import NOVEL_TYPES, TRAIN_TYPES
from models.stage1.episodes import GOAL_JOINT, Episodes, build_episodes
from models.stage1.guidance import Goal, Objective
from models.stage1.sampler import Stage1Sampler
from models.tasks import ALL_KEY_JOINTS

SUCCESS_GOAL_M = 0.10
SUCCESS_PEN_M = 0.04

FAST = "full (DDIM-15, best-of-4)"  # the pipeline's default when this was made (reach: now 6)
CONFIGS = {
    FAST: {"kind": "ddim", "steps": 15, "path": True, "collision": True, "draws": 4},
    "full (DDIM-15, 1 draw)": {
        "kind": "ddim",
        "steps": 15,
        "path": True,
        "collision": True,
        "draws": 1,
    },
    "full (DDIM-20, best-of-4)": {
        "kind": "ddim",
        "steps": 20,
        "path": True,
        "collision": True,
        "draws": 4,
    },
    "no collision guidance": {
        "kind": "ddim",
        "steps": 15,
        "path": True,
        "collision": False,
        "draws": 4,
    },
    "no path feature": {"kind": "ddim", "steps": 15, "path": False, "collision": True, "draws": 4},
    "DDPM-100 (1 draw)": {
        "kind": "ddpm",
        "steps": 100,
        "path": True,
        "collision": True,
        "draws": 1,
    },
}


def test_episodes(
    data: MotionData, body: BodyModel, cache_dir, task: str = "reach", grounded: bool = False
) -> dict[str, Episodes]:
    """Clutter episodes on the test windows (`grounded`: only those whose actor stands on the
    floor, `models.data.support`)."""
    return {
        name: build_episodes(
            data, body, "test", task, types, 1, False, seed, cache_dir, grounded=grounded
        )
        for name, types, seed in (("seen", TRAIN_TYPES, 1), ("novel", NOVEL_TYPES, 2))
    }


def objective_for(
    ep: Episodes, i: int, sampler: Stage1Sampler, guidance: GuidanceConfig
) -> tuple[Objective, torch.Tensor, torch.Tensor]:
    cfg = sampler.model.config
    sel = [ALL_KEY_JOINTS.index(j) for j in cfg.joints]
    feats = torch.from_numpy(ep.features[i][:, sel])
    gj = cfg.joints.index(GOAL_JOINT[cfg.task])
    n = feats.shape[0]
    goal = Goal(gj, n - 1, feats[-1, gj, :3].numpy().astype(np.float64))
    obj = Objective(
        guidance,
        ep.environment(i),
        Frame((0.0, 0.0, 0.0), 0.0),
        sampler.box_mlp,
        torch.from_numpy(ep.shape[i]),
        feats[0],
        [goal],
    )
    hint = sampler.model.hint(torch.from_numpy(ep.path[i])[None], torch.from_numpy(ep.bps[i])[None])
    return obj, feats, hint


def run_bench(
    data: MotionData,
    body: BodyModel,
    cache_dir,
    task: str = "reach",
    episodes: int = 100,
    configs: dict | None = None,
    threads: int = 2,
    log=print,
) -> dict:
    torch.set_num_threads(threads)
    model, box = load_stage1(stage1_path(task))
    sampler = Stage1Sampler(model, box)
    sets = test_episodes(data, body, cache_dir, task)
    configs = configs or CONFIGS
    rows = []
    for set_name, ep in sets.items():
        idx = list(range(min(episodes, len(ep))))
        names = list(configs) if set_name == "seen" else [n for n in configs if n == FAST]
        # the captured motion, scored with the same boxes and SDF
        gt = {"goal": [], "pen": [], "acc": []}
        for i in idx:
            obj, feats, _ = objective_for(ep, i, sampler, GuidanceConfig())
            rep = obj.report(feats[None])
            gt["goal"].append(float(rep["goal_error_m"][0]))
            gt["pen"].append(float(rep["max_penetration_m"][0]))
            gt["acc"].append(mean_acceleration(feats[..., :3]))
        rows.append(_row(set_name, "captured motion", gt, [0.0] * len(idx)))
        for name in names:
            c = configs[name]
            g = GuidanceConfig(collision=c["collision"])
            res = {"goal": [], "pen": [], "acc": []}
            secs = []
            for i in idx:
                obj, _, hint = objective_for(ep, i, sampler, g)
                t0 = time.perf_counter()
                out = sampler.sample(
                    obj,
                    model.config.frames,
                    c["draws"],
                    c["steps"],
                    c["kind"],
                    hint if c["path"] else None,
                    seed=i,
                )
                secs.append(time.perf_counter() - t0)
                res["goal"].append(float(out.report["goal_error_m"][out.best]))
                res["pen"].append(float(out.report["max_penetration_m"][out.best]))
                res["acc"].append(mean_acceleration(out.features[out.best, ..., :3]))
            rows.append({**_row(set_name, name, res, secs), "draws": c["draws"]})
            log(rows[-1])
    one = next((r for r in rows if r["config"] == "full (DDIM-15, 1 draw)"), None)
    slow = next((r for r in rows if r["config"] == "DDPM-100 (1 draw)"), None)
    return {
        "task": task,
        "episodes_per_set": episodes,
        "threads": threads,
        "rows": rows,
        "ddpm100_over_ddim15_time": (
            round(slow["seconds_per_sample"] / one["seconds_per_sample"], 2)
            if slow and one
            else None
        ),
    }


def _row(set_name: str, config: str, res: dict, secs: list[float]) -> dict:
    goal, pen = np.array(res["goal"]), np.array(res["pen"])
    return {
        "set": set_name,
        "config": config,
        "episodes": len(goal),
        "goal_m_median": round(float(np.median(goal)), 4),
        "goal_m_mean": round(float(goal.mean()), 4),
        "success": round(float(((goal <= SUCCESS_GOAL_M) & (pen <= SUCCESS_PEN_M)).mean()), 3),
        "collision_rate": round(float((pen > SUCCESS_PEN_M).mean()), 3),
        "max_penetration_m_mean": round(float(pen.mean()), 4),
        "accel_mps2": round(float(np.mean(res["acc"])), 2),
        "seconds_per_sample": round(float(np.mean(secs)), 3),
    }


def episode_figure(
    data: MotionData,
    body: BodyModel,
    cache_dir,
    path,
    task: str = "reach",
    picks: tuple[tuple[str, int], ...] = (("seen", 0), ("seen", 3), ("novel", 1)),
):
    """Top and side views of a few test episodes with a guided Stage 1 sample each."""
    from bench.stage1_figure import plot_episodes

    model, box = load_stage1(stage1_path(task))
    sampler = Stage1Sampler(model, box)
    sets = test_episodes(data, body, cache_dir, task)
    panels = []
    names = model.config.joints
    for set_name, i in picks:
        ep = sets[set_name]
        obj, feats, hint = objective_for(ep, i, sampler, GuidanceConfig())
        out = sampler.sample(obj, model.config.frames, 4, 15, "ddim", hint, seed=i)
        best = out.features[out.best].numpy()
        rep = {k: float(v[out.best]) for k, v in out.report.items()}
        goal_cm, pen_cm = rep["goal_error_m"] * 100, rep["max_penetration_m"] * 100
        title = f"{set_name} clutter, episode {i}: goal {goal_cm:.1f} cm, box pen. {pen_cm:.1f} cm"
        panels.append(
            {
                "title": title,
                "boxes": ep.boxes[i, : ep.n_boxes[i]],
                "captured": {n: feats[:, k, :3].numpy() for k, n in enumerate(names)},
                "sample": {n: best[:, k, :3] for k, n in enumerate(names)},
                "path": ep.path[i],
                "goal": obj.goals[0].position,
            }
        )
    return plot_episodes(panels, path)
