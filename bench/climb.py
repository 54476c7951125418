"""`goalmotion bench climb`: the climb task (paper Task 2, Table 2) on held-out climbing takes.

Episodes: windows of the test and validation splits' climbing takes (01_02, 01_11, 01_04; no
model saw them) of 90, 120 or 150 frames that are climb windows (`models.data.climb`: all four
limbs holding at the first and the last frame, one of those eight holds off the floor, a limb
moving >= 25 cm between them; "holding" here is slower than `EPISODE_HOLD_SPEED_MPS`), the start
frames of one length at least `MIN_GAP` apart. Goals: the captured limb positions at both ends
(8 per episode), as a user would send them: no start pose, the service solves it
(`models.climb_start`); the body is the captured subject's (height and segment scales fitted to
its skeleton, `matching_body`), so MJPE compares like with like.

The climbing structure, built around the captured motion (the data has no geometry for the
jungle gym): a hold under every place a limb rests off the floor — each run of >= 4 frames in
which it holds, and each of the eight goals — as a box whose top is `FOOT_TOP_M` below a foot
joint or `HAND_TOP_M` below a wrist (holds closer than 8 cm merged), plus the floor.

Figures per method (the paper's columns): success (all eight goals within 20 cm), mean
distance to the goals, MJPE and root-translation error against the captured window; plus the
frames in which a hand and a foot are within 8 cm of the structure (holds or floor: hanging
on), acceleration and seconds. Rows: the captured motion; two-stage (the service's defaults:
the start solved from the holds); two-stage from the captured start pose and skeleton (the
paper's setting: its start is given); single-stage (the Stage 2 base alone guided through FK by
the same objective, from the solved start).
"""

from __future__ import annotations

import math
import time

import numpy as np
import torch

from bench.pipeline import single_stage
from models.body import BodyModel
from models.data.build import MotionData
from models.data.climb import climb_clips, is_climb_window, limb_holds
from models.environment import BoxEnvironment, Frame
from models.kinematics import fk
from models.metrics import mean_acceleration
from models.pipeline import Pipeline, Prepared
from models.request import JobRequest, PipelineError
from models.rotations import matrix_to_6d, sixd_to_matrix, yaw_matrix
from models.skeleton import JOINT_INDEX, LIMB_IDS, LIMBS, SEGMENTS, bone_lengths, standing_height

TASK = "climb"
LENGTHS = (90, 120, 150)
MIN_GAP = 15
EPISODE_HOLD_SPEED_MPS = 0.5
SUCCESS_M = 0.20
HOLD_M = 0.08
FOOT_TOP_M, HAND_TOP_M = 0.03, 0.05
FOOT_HALF, HAND_HALF = (0.08, 0.02, 0.08), (0.06, 0.02, 0.06)
MIN_RUN = 4


def climb_episodes(data: MotionData) -> list[tuple[int, int, int]]:
    """(clip, start frame, length) of every held-out climb episode (module doc)."""
    out = []
    for split in ("test", "val"):
        for c in climb_clips(data, split):
            pos = np.asarray(data.clip_arrays(c)["positions"])
            for n in LENGTHS:
                last = -MIN_GAP
                for s in range(0, len(pos) - n + 1):
                    if s - last < MIN_GAP:
                        continue
                    if is_climb_window(pos[s : s + n], EPISODE_HOLD_SPEED_MPS):
                        out.append((c, s, n))
                        last = s
    return out


def climb_structure(positions: np.ndarray) -> np.ndarray:
    """Hold boxes (M, 7) around a captured window (N, 22, 3), floor y = 0 (module doc)."""
    holds = limb_holds(positions)
    spots: list[tuple[int, np.ndarray]] = []
    for k, j in enumerate(LIMB_IDS):
        run: list[int] = []
        for f in range(len(positions) + 1):
            if f < len(positions) and holds[f, k]:
                run.append(f)
                continue
            if len(run) >= MIN_RUN:
                spots.append((k, positions[run, j].mean(0)))
            run = []
        spots += [(k, positions[0, j]), (k, positions[-1, j])]
    boxes: list[np.ndarray] = []
    kept: list[np.ndarray] = []
    for k, p in spots:
        foot = k >= 2
        top = p[1] - (FOOT_TOP_M if foot else HAND_TOP_M)
        if foot and top < 0.10:  # on the floor
            continue
        if any(np.linalg.norm(p - q) < 0.08 for q in kept):
            continue
        kept.append(p)
        h = FOOT_HALF if foot else HAND_HALF
        boxes.append(np.array([p[0], top - h[1], p[2], *h, 0.0]))
    return np.stack(boxes) if boxes else np.zeros((0, 7))


def matching_body(body: BodyModel, offsets: np.ndarray) -> dict:
    """The request body (height + per-segment scales, `BodySpec`) whose skeleton matches a
    captured subject's offsets (22, 3) best within the API's limits."""
    ref = body.offsets_for_height(1.70)
    height = 1.70 * float(standing_height(offsets)) / float(standing_height(ref))
    height = float(np.clip(height, 1.2, 2.2))
    ours = bone_lengths(body.offsets_for_height(height))
    theirs = bone_lengths(offsets)
    scales = {}
    for seg, names in SEGMENTS.items():
        idx = [JOINT_INDEX[n] for n in names]
        scales[seg] = round(float(np.clip(theirs[idx].sum() / ours[idx].sum(), 0.8, 1.25)), 4)
    return {"height_m": round(height, 4), "segment_scales": scales}


def held_frames(env: BoxEnvironment, pos: np.ndarray) -> float:
    """Share of frames with a hand and a foot joint within HOLD_M of the structure (a hold or
    the floor): the climber hangs on. pos (N, 22, 3) world."""
    d = env.sdf_numpy(pos[:, list(LIMB_IDS)])  # (N, 4)
    return float(((d[:, :2].min(1) <= HOLD_M) & (d[:, 2:].min(1) <= HOLD_M)).mean())


def captured_start(pipe: Pipeline, rot6d_w, root_w, offsets: np.ndarray, goals) -> Prepared:
    """A Prepared request whose start is the captured frame 0 (pose and skeleton): the
    paper's setting, which gives the start pose; the service solves it from the holds."""
    m = sixd_to_matrix(torch.as_tensor(np.asarray(rot6d_w[0]), dtype=torch.float32))
    fwd = m[0, :, 2]
    yaw = math.atan2(float(fwd[0]), float(fwd[2]))
    r0 = np.asarray(root_w[0], dtype=np.float64)
    frame = Frame((float(r0[0]), 0.0, float(r0[2])), yaw)
    m = m.clone()
    m[0] = yaw_matrix(torch.tensor(-yaw)) @ m[0]
    root_c = frame.to_canonical(r0)
    clearance = pipe.validator.sole_height(m.double().numpy(), offsets)[1]
    return Prepared(
        frame,
        offsets,
        matrix_to_6d(m).double().numpy(),
        root_c,
        goals,
        np.array(frame.origin),
        clearance,
    )


def _score(pos: np.ndarray, root: np.ndarray, gt_pos, gt_root, goals, env) -> dict:
    dist = [float(np.linalg.norm(pos[f, JOINT_INDEX[j]] - p)) for j, f, p in goals]
    return {
        "held_frames": held_frames(env, pos),
        "success": float(max(dist) <= SUCCESS_M),
        "goal_m": float(np.mean(dist)),
        "goal_max_m": float(np.max(dist)),
        "mjpe_m": float(np.linalg.norm(pos - gt_pos, axis=-1).mean()),
        "root_err_m": float(np.linalg.norm(root - gt_root, axis=-1).mean()),
        "accel_mps2": mean_acceleration(pos),
    }


def run_climb_bench(
    data: MotionData, body: BodyModel, episodes: int = 200, threads: int = 2, log=print
) -> dict:
    torch.set_num_threads(threads)
    pipe = Pipeline.load(threads=threads)
    if TASK not in pipe.stage1:
        raise RuntimeError("no Stage 1 checkpoint for the climb task (goalmotion train stage1)")
    names = ("captured motion", "two-stage (default)", "two-stage, captured start", "single-stage")
    rows: dict[str, list[dict]] = {k: [] for k in names}
    secs: dict[str, list[float]] = {k: [] for k in names}
    refused: list[str] = []
    eps = climb_episodes(data)[:episodes]
    for i, (c, s, n) in enumerate(eps):
        a = data.clip_arrays(c)
        gt_pos = np.asarray(a["positions"][s : s + n])
        gt_root = np.asarray(a["root"][s : s + n])
        # the body fitted to the captured subject's skeleton (through the API's body spec)
        fitted = matching_body(body, np.asarray(a["offsets"]))
        goals = [
            {"joint": j, "frame": f, "position": gt_pos[f, JOINT_INDEX[j]].tolist()}
            for f in (0, n - 1)
            for j in LIMBS
        ]
        lo = np.minimum(gt_pos.reshape(-1, 3).min(0), 0) - 1.5
        hi = np.maximum(gt_pos.reshape(-1, 3).max(0), 0) + 1.5
        lo[1], hi[1] = 0.0, max(2.8, float(hi[1]))
        env = BoxEnvironment(climb_structure(gt_pos), bounds=(lo, hi))
        req = JobRequest(task=TASK, goals=goals, frames=n, seed=i, body=fitted)
        try:
            t0 = time.perf_counter()
            prep = pipe.validate(env, req)
            m = pipe.generate(env, req, prepared=prep).motions[0]
            secs["two-stage (default)"].append(time.perf_counter() - t0)
        except PipelineError as e:
            refused.append(f"{data.clips[c]['name']}:{s}+{n}: {e.code}: {e.detail}")
            continue
        ok_goals = [(g["joint"], g["frame"], np.asarray(g["position"])) for g in goals]
        rows["captured motion"].append(_score(gt_pos, gt_root, gt_pos, gt_root, ok_goals, env))
        pos = np.asarray(m["positions"])
        rows["two-stage (default)"].append(
            _score(pos, np.asarray(m["root_translation"]), gt_pos, gt_root, ok_goals, env)
        )
        cap = captured_start(
            pipe, a["rot6d"][s : s + n], gt_root, np.asarray(a["offsets"]), ok_goals
        )
        t0 = time.perf_counter()
        mc = pipe.generate(env, req, prepared=cap).motions[0]
        secs["two-stage, captured start"].append(time.perf_counter() - t0)
        rows["two-stage, captured start"].append(
            _score(
                np.asarray(mc["positions"]),
                np.asarray(mc["root_translation"]),
                gt_pos,
                gt_root,
                ok_goals,
                env,
            )
        )
        t0 = time.perf_counter()
        r6, rt = single_stage(pipe, env, prep, n, 20, i, task=TASK)
        secs["single-stage"].append(time.perf_counter() - t0)
        p1, _ = fk(sixd_to_matrix(r6), rt, torch.as_tensor(prep.offsets, dtype=torch.float32))
        p1w = prep.frame.to_world(p1.numpy().astype(np.float64))
        rtw = prep.frame.to_world(rt.numpy().astype(np.float64))
        rows["single-stage"].append(_score(p1w, rtw, gt_pos, gt_root, ok_goals, env))
        if (i + 1) % 10 == 0:
            log(f"{i + 1} / {len(eps)} episodes")
    table = []
    for name in names:
        rs = rows[name]
        row: dict = {"method": name, "episodes": len(rs)}
        if rs:
            row.update({k: round(float(np.mean([r[k] for r in rs])), 4) for k in rs[0]})
        if secs[name]:
            row["seconds"] = round(float(np.mean(secs[name])), 3)
        table.append(row)
        log(row)
    return {"episodes": len(eps), "refused": refused, "threads": threads, "rows": table}
