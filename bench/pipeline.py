"""`goalmotion bench pipeline`: the two-stage pipeline against the captured motion.

Episodes: the grounded test-split windows (the actor on the floor, `models.data.support`)
with clutter of the training types (the Stage 1 bench's "seen" set, same seeds). For each,
the start pose (frame 0) and the right-wrist goal (last frame) are taken from the captured
motion, on the captured subject's skeleton, and the motion is
synthesized in the episode's clutter. Figures: MJPE and root-translation error against the
captured motion (mean over frames and joints), right-hand JPE, distance to goal, success
(wrist <= 10 cm from the goal and max body penetration <= 4 cm, the paper's definition, and
grounded: no-support frames <= 5 %, nothing > 2 cm below the floor; `success_ungrounded`
without that condition), penetration and grounding measured on every vertex of the skinned
body against the boxes' exact SDF and the floor (`models.skinned_metrics`),
collision-frame ratio (> 5 cm), foot-skating ratio, mean joint acceleration (m/s^2, jitter),
seconds per sample by stage. Rows: the
two-stage pipeline (default options), without the suggestive-path feature, with Stage 1's
guidance gradient taken on x_0 instead of through the denoiser, without the Stage 2 body
collision, without the Stage 2 key-joint projection, with the
IK polish after sampling (with and without the projection), and the single-stage baseline (the
Stage 2 base model alone, guided through FK by the Stage 1 objective), plus the captured
motion itself scored by the same metrics.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from bench.stage1 import test_episodes
from models.body import BodyModel
from models.data.build import MotionData
from models.data.windows import WindowSampler
from models.environment import Frame
from models.kinematics import fk
from models.metrics import foot_skating_ratio, mean_acceleration
from models.pipeline import Pipeline, Prepared
from models.request import GuidanceConfig, JobRequest
from models.rotations import sixd_to_matrix
from models.skeleton import JOINT_INDEX, shape_vector
from models.skinned_metrics import skinned_report
from models.stage1.guidance import Goal, Objective
from models.stage1.keyjoints import key_joint_features
from models.tasks import TASK_KEY_JOINTS

WRIST = JOINT_INDEX["right_wrist"]


def _prepared(gt: dict) -> Prepared:
    goal = gt["positions"][-1, WRIST].numpy().astype(np.float64)
    n = gt["positions"].shape[0]
    return Prepared(
        Frame((0.0, 0.0, 0.0), 0.0),
        gt["offsets"].numpy(),
        gt["rot6d"][0].double().numpy(),
        gt["root"][0].double().numpy(),
        [("right_wrist", n - 1, goal)],
        np.zeros(3),
    )


def _score(env, pipe: Pipeline, rot6d, root, offsets, gt, goal) -> dict:
    pos, _ = fk(sixd_to_matrix(rot6d), root, offsets)
    pos = pos.numpy()
    rep = skinned_report(env, Frame((0.0, 0.0, 0.0), 0.0), pipe.body, rot6d, root, offsets)
    gpos = gt["positions"].numpy()
    wrist_goal = float(np.linalg.norm(pos[-1, WRIST] - goal))
    return {
        "mjpe_m": float(np.linalg.norm(pos - gpos, axis=-1).mean()),
        "root_err_m": float(np.linalg.norm(root.numpy() - gt["root"].numpy(), axis=-1).mean()),
        "hand_jpe_m": float(np.linalg.norm(pos[:, WRIST] - gpos[:, WRIST], axis=-1).mean()),
        "goal_m": wrist_goal,
        "max_pen_m": rep.max_penetration_m,
        "collision_frames": rep.collision_frame_ratio,
        "below_floor_m": rep.below_floor_m,
        "unsupported": rep.unsupported_ratio,
        "hover_m": rep.max_hover_m,
        "grounded": float(rep.grounded),
        "skating": foot_skating_ratio(pos, 0.0),
        "accel_mps2": mean_acceleration(pos),
    }


def single_stage(
    pipe: Pipeline, env, prep: Prepared, n_frames: int, steps: int, seed: int, task: str = "reach"
) -> tuple[torch.Tensor, torch.Tensor]:
    """The base full-body model guided directly on the task's key joints and every goal of
    `prep` (no Stage 1, no key-joint condition)."""
    joints = TASK_KEY_JOINTS[task]
    off = torch.as_tensor(prep.offsets, dtype=torch.float32)
    shape = torch.from_numpy(shape_vector(prep.offsets)).float()
    rot0 = torch.as_tensor(prep.start_rot6d, dtype=torch.float32)
    root0 = torch.as_tensor(prep.start_root, dtype=torch.float32)
    p0, g0 = fk(sixd_to_matrix(rot0)[None], root0[None], off)
    start = key_joint_features(p0, g0, joints)[0]
    goals = [Goal(joints.index(j), f, prep.frame.to_canonical(p)) for j, f, p in prep.goals]
    s1 = pipe.stage1[task]
    obj = Objective(GuidanceConfig(), env, prep.frame, s1.box_mlp, shape, start, goals)
    res = pipe.stage2.sample(
        shape,
        off,
        n_frames,
        None,
        None,
        1,
        steps,
        "ddim",
        seed,
        objective=obj,
        task_joints=joints,
        start=(rot0, root0),
    )
    return res.rot6d[0], res.root[0]


_BARE = {"projection": False, "body_collision": False}
VARIANTS = {  # row -> request options
    "two-stage (default)": {},
    "two-stage, no path feature": {"path_feature": False},
    "two-stage, Stage 1 guidance on x_0 only": {"guidance": {"through_denoiser": False}},
    "two-stage, no body collision": {"body_collision": False},
    "two-stage, no projection, no body collision": _BARE,
    "two-stage, no projection, no body collision + IK polish": {**_BARE, "polish": True},
    "two-stage + IK polish": {"polish": True},
}
SINGLE = "single-stage"


def run_bench(
    data: MotionData,
    body: BodyModel,
    cache_dir,
    episodes: int = 50,
    threads: int = 2,
    only: list[str] | None = None,
    log=print,
) -> dict:
    """`only`: the rows (method names) to run besides the captured motion (default: all)."""
    unknown = set(only or ()) - set(VARIANTS) - {SINGLE}
    if unknown:
        raise ValueError(f"unknown rows {sorted(unknown)}; rows: {[*VARIANTS, SINGLE]}")
    variants = {k: v for k, v in VARIANTS.items() if not only or k in only}
    single = not only or SINGLE in only
    torch.set_num_threads(threads)
    pipe = Pipeline.load(threads=threads)
    # grounded windows only: a start pose that floats cannot be followed by a grounded motion
    ep = test_episodes(data, body, cache_dir, grounded=True)["seen"]
    sampler = WindowSampler(data, "test", mirror_prob=0.0, grounded=True)
    idx = list(range(min(episodes, len(ep))))
    rows: dict[str, list[dict]] = {
        "captured motion": [],
        **{k: [] for k in variants},
        **({SINGLE: []} if single else {}),
    }
    secs: dict[str, list[dict]] = {k: [] for k in rows}
    row_of = {tuple(r): k for k, r in enumerate(sampler.index)}
    for i in idx:
        k = row_of[tuple(ep.rows[i])]
        b = sampler.batch(np.array([k]))
        gt = {key: v[0] for key, v in b.items()}
        gt["rot6d"], gt["root"] = gt["rot6d"].float(), gt["root"].float()
        env = ep.environment(i)
        _ = env.planner  # the SDF grid + A* planner built before timing (a cached scene has them)
        prep = _prepared(gt)
        goal = prep.goals[0][2]
        n = gt["root"].shape[0]
        off = gt["offsets"].float()
        rows["captured motion"].append(_score(env, pipe, gt["rot6d"], gt["root"], off, gt, goal))
        secs["captured motion"].append({})
        for name, options in variants.items():
            req = JobRequest(
                task="reach",
                start={"position": [0.0, 0.0]},
                goals=[{"joint": "right_wrist", "position": goal.tolist()}],
                frames=n,
                seed=i,
                options=options,
            )
            res = pipe.generate(env, req, prepared=prep)
            m = res.motions[0]
            # the episode's frame is the world frame, so the JSON's rotations are canonical
            rows[name].append(
                _score(
                    env,
                    pipe,
                    torch.tensor(m["rotations_6d"]),
                    torch.tensor(m["root_translation"]),
                    off,
                    gt,
                    goal,
                )
            )
            secs[name].append(res.seconds)
        if single:
            t0 = time.perf_counter()
            r6, rt = single_stage(pipe, env, prep, n, 20, i)
            secs[SINGLE].append({"total": time.perf_counter() - t0})
            rows[SINGLE].append(_score(env, pipe, r6, rt, off, gt, goal))
        if (i + 1) % 10 == 0:
            log(f"{i + 1}/{len(idx)} episodes")
    table = []
    for name, rs in rows.items():
        agg = {key: float(np.mean([r[key] for r in rs])) for key in rs[0]}
        goal_m = np.array([r["goal_m"] for r in rs])
        pen = np.array([r["max_pen_m"] for r in rs])
        grounded = np.array([r["grounded"] for r in rs]) > 0.5
        row = {
            "method": name,
            "episodes": len(rs),
            **{k: round(v, 4) for k, v in agg.items()},
            "goal_m_median": round(float(np.median(goal_m)), 4),
            "success": round(float(((goal_m <= 0.10) & (pen <= 0.04) & grounded).mean()), 3),
            "success_ungrounded": round(float(((goal_m <= 0.10) & (pen <= 0.04)).mean()), 3),
            "goal_within_10cm": round(float((goal_m <= 0.10).mean()), 3),
            "penetration_within_4cm": round(float((pen <= 0.04).mean()), 3),
        }
        if secs[name] and secs[name][0]:
            for key in secs[name][0]:
                row[f"seconds_{key}"] = round(float(np.mean([s[key] for s in secs[name]])), 3)
        table.append(row)
        log(row)
    return {"episodes": len(idx), "threads": threads, "rows": table}
