"""`goalmotion bench contact`: the contact task (paper Task 3, Table 3) against captured motion.

Episodes: the grounded test-split windows with clutter of the training types (the pipeline
bench's set, same seeds). Goals come from the captured motion itself, at intermediate frames
(20 .. N - 21): for each foot, the middle frame of its longest planted segment (the toe joint
within 7 cm of the floor and slower than 0.5 m/s, `models.data.contacts`), and for one hand
(alternating by episode) its slowest frame if it moves slower than `HOLD_SPEED_MPS` there (a
hold). The start pose is the captured frame 0 on the captured subject's skeleton. Figures, per
method: mean distance to the intermediate goals (Table 3's "distance to goal"), the share of
episodes with every goal within 10 cm, MJPE and root-translation error against the captured
motion, penetration and grounding on every skinned vertex (`models.skinned_metrics`), foot
skating, mean joint acceleration, seconds per sample. Rows: the captured motion scored by the
same metrics, the two-stage pipeline (default options) and the single-stage baseline (the
Stage 2 base model alone, guided through FK by the Stage 1 objective on the same goals).
"""

from __future__ import annotations

import time

import numpy as np
import torch

from bench.pipeline import single_stage
from bench.stage1 import test_episodes
from models.body import BodyModel
from models.data.build import MotionData
from models.data.contacts import foot_contacts
from models.data.windows import WindowSampler
from models.environment import Frame
from models.kinematics import fk
from models.metrics import foot_skating_ratio, mean_acceleration
from models.pipeline import Pipeline, Prepared
from models.request import FPS, JobRequest
from models.rotations import sixd_to_matrix
from models.skeleton import JOINT_INDEX
from models.skinned_metrics import skinned_report

TASK = "contact"
MARGIN = 20  # goals at frames MARGIN .. N - 1 - MARGIN
HOLD_SPEED_MPS = 0.3
TOES = {"left_foot": 2, "right_foot": 3}  # columns of foot_contacts (FEET order)


def contact_goals(positions: np.ndarray, episode: int) -> list[tuple[str, int, np.ndarray]]:
    """(joint, frame, position) goals read off a captured window (N, 22, 3), floor y = 0."""
    n = len(positions)
    lo, hi = MARGIN, n - 1 - MARGIN
    on = foot_contacts(positions, FPS)
    goals = []
    for joint, col in TOES.items():
        seg, best = [], []
        for f in range(lo, hi + 1):
            if on[f, col]:
                seg.append(f)
            else:
                best, seg = max(best, seg, key=len), []
        best = max(best, seg, key=len)
        if best:
            f = best[len(best) // 2]
            goals.append((joint, f, positions[f, JOINT_INDEX[joint]].astype(np.float64)))
    hand = ("left_wrist", "right_wrist")[episode % 2]
    p = positions[:, JOINT_INDEX[hand]]
    speed = np.linalg.norm(np.gradient(p, axis=0), axis=-1) * FPS
    f = lo + int(np.argmin(speed[lo : hi + 1]))
    if speed[f] < HOLD_SPEED_MPS:
        goals.append((hand, f, p[f].astype(np.float64)))
    return goals


def _score(env, pipe: Pipeline, rot6d, root, offsets, gt, goals) -> dict:
    pos, _ = fk(sixd_to_matrix(rot6d), root, offsets)
    pos = pos.numpy()
    rep = skinned_report(env, Frame((0.0, 0.0, 0.0), 0.0), pipe.body, rot6d, root, offsets)
    gpos = gt["positions"].numpy()
    dist = [float(np.linalg.norm(pos[f, JOINT_INDEX[j]] - p)) for j, f, p in goals]
    return {
        "goal_m": float(np.mean(dist)),
        "goal_max_m": float(np.max(dist)),
        "mjpe_m": float(np.linalg.norm(pos - gpos, axis=-1).mean()),
        "root_err_m": float(np.linalg.norm(root.numpy() - gt["root"].numpy(), axis=-1).mean()),
        "max_pen_m": rep.max_penetration_m,
        "grounded": float(rep.grounded),
        "skating": foot_skating_ratio(pos, 0.0),
        "accel_mps2": mean_acceleration(pos),
    }


def run_contact_bench(
    data: MotionData, body: BodyModel, cache_dir, episodes: int = 50, threads: int = 2, log=print
) -> dict:
    torch.set_num_threads(threads)
    pipe = Pipeline.load(threads=threads)
    if TASK not in pipe.stage1:
        raise RuntimeError("no Stage 1 checkpoint for the contact task (goalmotion train stage1)")
    ep = test_episodes(data, body, cache_dir, grounded=True)["seen"]
    sampler = WindowSampler(data, "test", mirror_prob=0.0, grounded=True)
    row_of = {tuple(r): k for k, r in enumerate(sampler.index)}
    names = ("captured motion", "two-stage (default)", "single-stage")
    rows: dict[str, list[dict]] = {k: [] for k in names}
    secs: dict[str, list[float]] = {k: [] for k in names}
    counts = []
    for i in range(min(episodes, len(ep))):
        b = sampler.batch(np.array([row_of[tuple(ep.rows[i])]]))
        gt = {key: v[0] for key, v in b.items()}
        gt["rot6d"], gt["root"] = gt["rot6d"].float(), gt["root"].float()
        goals = contact_goals(gt["positions"].numpy(), i)
        if not goals:
            continue
        counts.append(len(goals))
        env = ep.environment(i)
        _ = env.planner  # built before timing (a cached scene has it)
        n = gt["root"].shape[0]
        off = gt["offsets"].float()
        prep = Prepared(
            Frame((0.0, 0.0, 0.0), 0.0),
            off.numpy(),
            gt["rot6d"][0].double().numpy(),
            gt["root"][0].double().numpy(),
            goals,
            np.zeros(3),
        )
        rows["captured motion"].append(_score(env, pipe, gt["rot6d"], gt["root"], off, gt, goals))
        req = JobRequest(
            task=TASK,
            start={"position": [0.0, 0.0]},
            goals=[{"joint": j, "position": p.tolist(), "frame": f} for j, f, p in goals],
            frames=n,
            seed=i,
        )
        t0 = time.perf_counter()
        m = pipe.generate(env, req, prepared=prep).motions[0]
        secs["two-stage (default)"].append(time.perf_counter() - t0)
        rot6d, root = torch.tensor(m["rotations_6d"]), torch.tensor(m["root_translation"])
        rows["two-stage (default)"].append(_score(env, pipe, rot6d, root, off, gt, goals))
        t0 = time.perf_counter()
        r6, rt = single_stage(pipe, env, prep, n, 20, i, task=TASK)
        secs["single-stage"].append(time.perf_counter() - t0)
        rows["single-stage"].append(_score(env, pipe, r6, rt, off, gt, goals))
        if len(counts) % 10 == 0:
            log(f"{len(counts)} episodes")
    table = []
    for name in names:
        rs = rows[name]
        row = {"method": name, "episodes": len(rs)}
        row.update({k: round(float(np.mean([r[k] for r in rs])), 4) for k in rs[0]})
        row["goals_within_10cm"] = round(float(np.mean([r["goal_max_m"] <= 0.10 for r in rs])), 3)
        if secs[name]:
            row["seconds"] = round(float(np.mean(secs[name])), 3)
        table.append(row)
        log(row)
    return {
        "episodes": len(counts),
        "goals_per_episode": round(float(np.mean(counts)), 2),
        "threads": threads,
        "rows": table,
    }
