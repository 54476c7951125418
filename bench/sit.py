"""`goalmotion bench sit`: sitting on the chair, stool and sofa meshes of shared/data/scenes.

The data has no chair sitting (its only lowering of the pelvis: playground sits, crouches), so
this measures what the sit model and the guidance achieve, not a learned skill.

Seats are found on the ingested scene (floor found, meters, +Y up) by `find_seat`: the seat's
height is the first surface met going down at the footprint's centre within 0.3..0.8 m above
the floor; the backrest is the nearest geometry 12-20 cm above the seat along the footprint's
axes (none: a stool; the front is then +Z); armrests are surfaces 10..45 cm above the seat
beside it. Episodes per seat: the pelvis 10 cm above the seat point (5 cm toward the front),
alone or with both hands (on an armrest where one is within reach of the pelvis spot, else
on the seat beside the hips, 4 cm up), from a start 1.2 m in front or 1.4 m diagonally in
front, facing the seat.

Figures per episode, on what a user gets (the motion's skinned mesh against the exact
geometry, `models.skinned_metrics` via motion.json's metrics): pelvis and hand distances at the
last frame, the deepest penetration, grounding, the job's warnings; a picture from the glb.
Targets (issue "The other tasks"): pelvis <= 10 cm, hands <= 10 cm, penetration <= 4 cm.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from models.environment import SceneEnvironment
from models.pipeline import Pipeline
from models.request import JobRequest, PipelineError
from models.scene.cache import SceneCache
from models.scene.config import SceneConfig
from models.scene.scene import Scene
from models.settings import get_settings

SEATS = (
    ("chair", "habitat_chair/chair.glb"),
    ("stool", "polyhaven_painted_wooden_stool/painted_wooden_stool_1k.gltf"),
    ("sofa", "polyhaven_sofa_03/sofa_03_1k.gltf"),
)
PELVIS_ABOVE_SEAT_M, PELVIS_FORWARD_M = 0.10, 0.05
HAND_ABOVE_M, HAND_BESIDE_M, HAND_FORWARD_M = 0.04, 0.22, 0.08
BACKREST_PROBE_M = (0.12, 0.2)  # heights above the seat probed for a backrest
ARM_REACH_SIDE_M = 0.45  # an armrest within this of the pelvis spot (sideways) takes a hand
TARGET_M, TARGET_PENETRATION_M = 0.10, 0.04
UP = np.array([0.0, 1.0, 0.0])


@dataclass
class Seat:
    point: np.ndarray  # (3,) world: the seat surface at its centre
    front: np.ndarray  # (3,) unit, horizontal: the way a sitter faces
    side: np.ndarray  # (3,) unit, horizontal: the sitter's left
    armrests: list[np.ndarray]  # tops (3,) world, beside the seat
    floor_y: float


def _first_surface(scene: Scene, x: float, z: float, top: float, bottom: float) -> float | None:
    ys = np.arange(top, bottom, -0.01)
    pts = np.stack([np.full_like(ys, x), ys, np.full_like(ys, z)], 1)
    with torch.no_grad():
        d = scene.sdf(torch.tensor(pts, dtype=torch.float32)).numpy()
    hit = np.flatnonzero(d < 0.01)
    return float(ys[hit[0]]) if len(hit) else None


def find_seat(scene: Scene) -> Seat:
    v = np.asarray(scene.vertices)
    lo, hi = v.min(0), v.max(0)
    c = (lo + hi) / 2
    floor = float(scene.floor.y)
    y = _first_surface(scene, c[0], c[2], floor + 0.8, floor + 0.3)
    if y is None:
        raise ValueError("no seat surface 0.3..0.8 m above the floor at the centre")
    back = None  # (direction, distance) of the nearest tall geometry: the backrest
    for d in (
        np.array([1.0, 0, 0]),
        np.array([-1.0, 0, 0]),
        np.array([0, 0, 1.0]),
        np.array([0, 0, -1.0]),
    ):
        reach = 0.5 * float(np.abs(d[[0, 2]] * (hi - lo)[[0, 2]]).sum()) + 0.05
        rs = np.arange(0.05, reach, 0.02)
        for up in BACKREST_PROBE_M:
            pts = c + d * rs[:, None]
            pts[:, 1] = y + up
            with torch.no_grad():
                inside = scene.sdf(torch.tensor(pts, dtype=torch.float32)).numpy() < 0
            if inside.any() and (back is None or rs[np.argmax(inside)] < back[1]):
                back = (d, float(rs[np.argmax(inside)]))
    front = -back[0] if back is not None else np.array([0.0, 0.0, 1.0])
    side = np.array([front[2], 0.0, -front[0]])  # facing +Z, the left is +X
    arms = []
    for sgn in (1.0, -1.0):
        half = 0.5 * float(np.abs(side[[0, 2]] * (hi - lo)[[0, 2]]).sum())
        for r in np.arange(0.15, half, 0.03):
            p = c + sgn * side * r + 0.08 * front
            top = _first_surface(scene, p[0], p[2], y + 0.45, y + 0.10)
            if top is not None:
                arms.append(np.array([p[0], top, p[2]]))
                break
    return Seat(np.array([c[0], y, c[2]]), front, side, arms, floor)


def sit_goals(seat: Seat, hands: bool) -> list[dict]:
    """The pelvis goal (and hand goals) for a seat (module doc). On a long seat (a sofa) the
    pelvis goes beside an armrest: the seat spot nearest one that a hand can reach."""
    spot = seat.point + PELVIS_FORWARD_M * seat.front
    if seat.armrests:
        arm = min(seat.armrests, key=lambda a: float(np.linalg.norm((a - spot)[[0, 2]])))
        lateral = float(np.dot(arm - spot, seat.side))
        if abs(lateral) > ARM_REACH_SIDE_M:  # move along the seat toward that armrest
            spot = spot + seat.side * (lateral - math.copysign(ARM_REACH_SIDE_M - 0.1, lateral))
    goals = [{"joint": "pelvis", "position": (spot + UP * PELVIS_ABOVE_SEAT_M).tolist()}]
    if hands:
        for joint, sgn in (("left_wrist", 1.0), ("right_wrist", -1.0)):
            beside = spot + sgn * HAND_BESIDE_M * seat.side + HAND_FORWARD_M * seat.front
            p = beside + UP * HAND_ABOVE_M
            for a in seat.armrests:
                lateral = float(np.dot(a - spot, seat.side))
                if lateral * sgn > 0 and abs(lateral) <= ARM_REACH_SIDE_M:
                    p = a + UP * HAND_ABOVE_M
            goals.append({"joint": joint, "position": np.asarray(p).tolist()})
    return goals


def _starts(seat: Seat) -> list[tuple[list[float], float]]:
    out = []
    for ahead, sideways in ((1.2, 0.0), (1.0, 1.0)):
        p = seat.point + ahead * seat.front + sideways * seat.side
        to_seat = seat.point - p
        out.append(([float(p[0]), float(p[2])], math.degrees(math.atan2(to_seat[0], to_seat[2]))))
    return out


def run_sit_bench(
    threads: int = 2, figures: Path | None = None, limit: int | None = None, log=print
) -> dict:
    """`limit`: stop after this many episodes (seats in order)."""
    from models.gltf import motion_to_glb

    torch.set_num_threads(threads)
    s = get_settings()
    pipe = Pipeline.load(threads=threads)
    if "sit" not in pipe.stage1:
        raise RuntimeError("no Stage 1 checkpoint for the sit task (goalmotion train stage1)")
    cache = SceneCache.local(s.cache_dir / "scenes", SceneConfig())
    rows = []
    for name, rel in SEATS:
        if limit is not None and len(rows) >= limit:
            break
        path = s.scenes_dir / rel
        files = [path, *sorted(path.parent.glob("*.bin"))]
        scene, _ = cache.get_or_build(files if len(files) > 1 else path)
        seat = find_seat(scene)
        log(
            f"{name}: seat {seat.point.round(2)}, front {seat.front.round(2)}, "
            f"{len(seat.armrests)} armrest(s)"
        )
        for hands in (False, True):
            for k, (start, facing) in enumerate(_starts(seat)):
                if limit is not None and len(rows) >= limit:
                    break
                goals = sit_goals(seat, hands)
                req = JobRequest(
                    task="sit",
                    start={"position": start, "facing_deg": facing},
                    goals=goals,
                    frames=120,
                    seed=k,
                )
                row: dict = {"seat": name, "hands": hands, "start": k}
                t0 = time.perf_counter()
                try:
                    m = pipe.generate(SceneEnvironment(scene), req).motions[0]
                except PipelineError as e:
                    rows.append({**row, "refused": f"{e.code}: {e.detail}"})
                    log(rows[-1])
                    continue
                met = m["metrics"]
                d = met["dist_to_goal_m"]
                row.update(
                    {
                        "pelvis_m": d[0],
                        "hands_m": max(d[1:]) if hands else None,
                        "max_penetration_m": met["max_penetration_m"],
                        "grounded": met["grounded"],
                        "warnings": met["warnings"],
                        "seconds": round(time.perf_counter() - t0, 2),
                    }
                )
                row["meets_targets"] = bool(
                    d[0] <= TARGET_M
                    and (not hands or max(d[1:]) <= TARGET_M)
                    and met["max_penetration_m"] <= TARGET_PENETRATION_M
                )
                rows.append(row)
                log(row)
                if figures is not None:
                    from bench.reach_figure import reach_figure

                    reach_figure(
                        motion_to_glb(m, markers=False),
                        np.asarray(scene.vertices),
                        np.asarray(scene.faces),
                        np.array([g["position"] for g in goals]),
                        figures / f"sit-{name}-{'hands' if hands else 'pelvis'}-{k}.png",
                        title=f"sit on the {name}: pelvis {100 * d[0]:.0f} cm"
                        + (f", hands {100 * max(d[1:]):.0f} cm" if hands else "")
                        + f", penetration {100 * met['max_penetration_m']:.1f} cm",
                        crop_m=0.6,
                    )
    done = [r for r in rows if "refused" not in r]
    summary = {
        "episodes": len(rows),
        "refused": len(rows) - len(done),
        "meets_targets": round(float(np.mean([r["meets_targets"] for r in done])), 3)
        if done
        else 0.0,
    }
    for name, _ in SEATS:
        rs = [r for r in done if r["seat"] == name]
        if rs:
            summary[name] = {
                "pelvis_m": round(float(np.mean([r["pelvis_m"] for r in rs])), 4),
                "hands_m": round(float(np.mean([r["hands_m"] for r in rs if r["hands"]])), 4)
                if any(r["hands"] for r in rs)
                else None,
                "max_penetration_m": round(max(r["max_penetration_m"] for r in rs), 4),
                "meets_targets": sum(r["meets_targets"] for r in rs),
                "episodes": len(rs),
            }
    return {"summary": summary, "rows": rows, "threads": threads}
